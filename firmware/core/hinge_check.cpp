// Hinge encoder cross-check. See hinge_check.h.
#include "hinge_check.h"

#include <stdint.h>

#include "float_bits.h"

namespace htetro {
namespace {

// Window of the comparison: long enough that a stuck encoder under the paper's
// 0.09 rad/s rate cap builds up base + share * travel (0.1 + 0.5 * 0.26 rad)
// within ~3 s, short enough that a healthy hinge's slow disagreement (held
// against floor gain errors while driving, a few mrad/s) stays far below base.
constexpr float kWindowS = 5.0f;
// Share of the hinge's own recent travel allowed as disagreement: gain errors,
// slip and the encoder's one-cycle lag at fast rates stay well inside it.
constexpr float kTravelShare = 0.5f;
// Locomoting: share of the hinge's own recent travel by its encoder (a morph on
// the move: the floor's gain errors act on the hinges' motion too, unlike when
// block 1 is held).
constexpr float kMovingTravelShare = 0.75f;
// Locomoting: share of the body's recent motion (body_motion_rad_s) allowed as
// disagreement. The floor's pull on a held chain with 10 % gain errors, 8 %
// slip, motor lag and speed noise answered by the hinge feedback stays within
// 0.52 of the allowance in the twin over 40-60 s moves (0.90 with the fast
// feedback before its D term; bench/hinge_check_bench.py); a stuck encoder's
// runaway feedback passes it in 1-6 s.
constexpr float kMotionShare = 0.3f;

using fbits::abs_of;
using fbits::bits_of;

constexpr uint32_t kInfinityBits = 0x7F800000u;

// a > b for a float a >= +0 (or NaN) and a float b >= +0, by the bits (a float compare is a library
// call on the AVR): non-negative floats order as their bits; a NaN compares false either side.
bool above(float a, float b) {
  const uint32_t a_bits = bits_of(a);
  const uint32_t b_bits = bits_of(b);
  return a_bits > b_bits && a_bits <= kInfinityBits;
}

}  // namespace

void HingeCheck::configure(const HingeCheckConfig& config) {
  base_rad_ = config.base_rad;
  if (!(base_rad_ > 0.0f)) trust_all();
}

void HingeCheck::restart() {
  for (uint8_t j = 0; j < kHingeCount; ++j) {
    disagreement_rad_[j] = 0.0f;
    travel_rad_[j] = 0.0f;
  }
  motion_rad_ = 0.0f;
}

void HingeCheck::trust_all() {
  distrusted_ = 0;
  have_last_ = 0;
  restart();
}

float HingeCheck::allowance_rad(uint8_t hinge) const {
  if (motion_ == HingeMotion::kLocomoting) {
    return base_rad_ + kMotionShare * motion_rad_ + kMovingTravelShare * travel_rad_[hinge];
  }
  return base_rad_ + kTravelShare * travel_rad_[hinge];
}

void HingeCheck::update(const float theta_rad[kHingeCount], uint8_t encoder_ok,
                        const float rate_rad_s[kHingeCount], uint8_t observed, float dt_s, HingeMotion motion,
                        float body_rad_s) {
  if (!fbits::positive(base_rad_)) return;  // the float tests by their bits (float_bits.h), exactly
  // A change of what is compared starts afresh: a reshaping's travel is no
  // allowance for the move after it, nor the other way round.
  if (motion != motion_) restart();
  motion_ = motion;
  const float keep = fbits::less(dt_s, kWindowS) ? 1.0f - dt_s * (1.0f / kWindowS) : 0.0f;
  const bool locomoting = motion == HingeMotion::kLocomoting;
  if (locomoting) motion_rad_ = keep * motion_rad_ + body_rad_s * dt_s;
  const float allowed_rad = base_rad_ + (locomoting ? kMotionShare * motion_rad_ : 0.0f);
  const float travel_share = locomoting ? kMovingTravelShare : kTravelShare;
  uint8_t bit = 1;
  for (uint8_t j = 0; j < kHingeCount; ++j, bit = static_cast<uint8_t>(bit << 1)) {
    if (motion != HingeMotion::kRest && (encoder_ok & bit) && (observed & bit) && (have_last_ & bit)) {
      const float wheels_rad = rate_rad_s[j] * dt_s;
      const float encoder_rad = theta_rad[j] - last_theta_rad_[j];
      disagreement_rad_[j] = keep * disagreement_rad_[j] + encoder_rad - wheels_rad;
      // Locomoting, the travel is the encoder's (a held hinge's feedback
      // against the floor moves the wheels, not the hinge).
      const float travel = locomoting ? abs_of(encoder_rad) : abs_of(wheels_rad);
      travel_rad_[j] = keep * travel_rad_[j] + travel;
      // Within the allowance's fixed part (a healthy hinge, nearly always) it is within the whole: a
      // non-negative added never lowers a float sum. Only then is the travel's part worked out.
      const float off_rad = abs_of(disagreement_rad_[j]);
      if (above(off_rad, allowed_rad) && above(off_rad, allowed_rad + travel_share * travel_rad_[j])) {
        distrusted_ = static_cast<uint8_t>(distrusted_ | bit);
      }
    }
    if (encoder_ok & bit) {
      last_theta_rad_[j] = theta_rad[j];
      have_last_ = static_cast<uint8_t>(have_last_ | bit);
    } else {
      have_last_ = static_cast<uint8_t>(have_last_ & ~bit);
    }
  }
}

}  // namespace htetro
