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
// Reshaping: share of the other hinges' recent travel allowed as disagreement, and
// added to the frozen threshold. The least squares of the wheels knows no hinge
// friction: a stiff hinge (the twin's hinge_friction x10) shows in the wheels as
// up to ~10 % of its neighbours' motion (bench/hinge_check_bench.py).
constexpr float kChainShare = 0.25f;
// A frozen reading: the wheels' turn (rad) past this many encoder steps plus kFrozenRad
// (the wheels' own noise over a few cycles, and the reading's one-cycle lag).
constexpr float kFrozenSteps = 1.5f;
constexpr float kFrozenRad = 0.01f;
constexpr float kFrozenChainShare = 0.15f;
// A re-check lasts at least kRecheckS; a disagreement's re-check decides once the wheels
// turned the hinge kRecheckSteps steps (else it ends without a latch at kRecheckMaxS):
// latched when the encoder followed less than kFollowShare of that turn.
constexpr float kRecheckS = 0.2f;
constexpr float kFrozenRecheckS = 0.13f;  // two cycles: a frozen reading is named within ~0.5 s
constexpr float kRecheckMaxS = 1.0f;
constexpr float kRecheckSteps = 2.0f;
constexpr float kFollowShare = 0.25f;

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
  step_rad_ = config.step_rad;
  stop_low_rad_ = config.stop_low_rad;
  stop_high_rad_ = config.stop_high_rad;
  if (!(base_rad_ > 0.0f)) trust_all();
}

void HingeCheck::restart_hinge(uint8_t j) {
  disagreement_rad_[j] = 0.0f;
  travel_rad_[j] = 0.0f;
  frozen_rad_[j] = 0.0f;
  frozen_others_rad_[j] = 0.0f;
}

void HingeCheck::restart() {
  for (uint8_t j = 0; j < kHingeCount; ++j) restart_hinge(j);
  motion_rad_ = 0.0f;
  rechecking_ = 0;
  recheck_frozen_ = 0;
}

void HingeCheck::trust_all() {
  distrusted_ = 0;
  have_last_ = 0;
  jumped_ = 0;
  restart();
}

float HingeCheck::allowance_rad(uint8_t hinge) const {
  if (motion_ == HingeMotion::kLocomoting) {
    return base_rad_ + kMotionShare * motion_rad_ + kMovingTravelShare * travel_rad_[hinge];
  }
  float others_rad = 0.0f;
  for (uint8_t i = 0; i < kHingeCount; ++i) {
    if (i != hinge) others_rad += travel_rad_[i];
  }
  return base_rad_ + kTravelShare * travel_rad_[hinge] + kChainShare * others_rad;
}

// The wheels push hinge j into the stop its reading is at: the stop holds it, so the reading
// rightly stays while the wheels slip.
bool HingeCheck::pushed_into_stop(float theta_rad, float wheels_rad) const {
  const float margin_rad = kFrozenSteps * step_rad_;
  if (wheels_rad < 0.0f && theta_rad <= stop_low_rad_ + margin_rad) return true;
  return wheels_rad > 0.0f && theta_rad >= stop_high_rad_ - margin_rad;
}

// The wheels turned hinge j past the frozen threshold while its reading stayed.
bool HingeCheck::frozen_too_long(uint8_t j) const {
  const float threshold_rad = kFrozenSteps * step_rad_ + kFrozenRad + kFrozenChainShare * frozen_others_rad_[j];
  return above(abs_of(frozen_rad_[j]), threshold_rad);
}

// A jump: the anchor follows the wheels until the encoder's reading is accepted again, then
// the two must agree.
void HingeCheck::follow_jump(uint8_t j, float theta_rad, bool have_reading, bool jumped, float wheels_rad) {
  const uint8_t bit = static_cast<uint8_t>(1u << j);
  if (jumped && !(jumped_ & bit)) {
    jumped_ = static_cast<uint8_t>(jumped_ | bit);
    anchor_rad_[j] = (have_last_ & bit) ? last_theta_rad_[j] : theta_rad;  // the last reading accepted
  }
  if (!(jumped_ & bit)) return;
  anchor_rad_[j] += wheels_rad;
  if (jumped || !have_reading) return;  // still refused
  jumped_ = static_cast<uint8_t>(jumped_ & ~bit);
  if (above(abs_of(theta_rad - anchor_rad_[j]), base_rad_)) distrusted_ = static_cast<uint8_t>(distrusted_ | bit);
}

// A tripped hinge is watched for kRecheckS (a frozen one) or until the wheels turned it enough to
// tell (a disagreement), the wheels slowed meanwhile; then latched, or started afresh.
void HingeCheck::recheck(uint8_t j, float encoder_rad, float wheels_rad, float dt_s, bool tripped, bool frozen) {
  const uint8_t bit = static_cast<uint8_t>(1u << j);
  if (!(rechecking_ & bit)) {
    if (!tripped) return;
    rechecking_ = static_cast<uint8_t>(rechecking_ | bit);
    recheck_frozen_ = static_cast<uint8_t>(frozen ? recheck_frozen_ | bit : recheck_frozen_ & ~bit);
    recheck_s_[j] = 0.0f;
    recheck_wheels_rad_[j] = 0.0f;
    recheck_encoder_rad_[j] = 0.0f;
    return;
  }
  recheck_s_[j] += dt_s;
  recheck_wheels_rad_[j] += wheels_rad;
  recheck_encoder_rad_[j] += encoder_rad;
  const bool frozen_recheck = (recheck_frozen_ & bit) != 0;
  if (recheck_s_[j] < (frozen_recheck ? kFrozenRecheckS : kRecheckS)) return;
  bool latch = false;
  if (frozen_recheck) {
    latch = fbits::bits_of(recheck_encoder_rad_[j]) << 1 == 0;  // still not one count in the re-check
  } else {
    const float turned_rad = abs_of(recheck_wheels_rad_[j]);
    if (turned_rad >= kRecheckSteps * step_rad_) {
      const float followed_rad =
          recheck_wheels_rad_[j] < 0.0f ? -recheck_encoder_rad_[j] : recheck_encoder_rad_[j];
      latch = followed_rad < kFollowShare * turned_rad;
    } else if (abs_of(recheck_encoder_rad_[j]) >= step_rad_) {
      latch = false;  // the hinge turns, its encoder sees it, the wheels' fit does not: the floor
    } else if (recheck_s_[j] < kRecheckMaxS) {
      return;  // neither has turned it enough to tell yet
    } else {
      latch = tripped;  // a reading that stepped on its own and stays off (an offset)
    }
  }
  rechecking_ = static_cast<uint8_t>(rechecking_ & ~bit);
  if (latch) {
    distrusted_ = static_cast<uint8_t>(distrusted_ | bit);
  } else {
    restart_hinge(j);  // the encoder follows the wheels: what tripped was the floor, not the encoder
  }
}

void HingeCheck::update(const float theta_rad[kHingeCount], uint8_t encoder_ok,
                        const float rate_rad_s[kHingeCount], uint8_t observed, float dt_s, HingeMotion motion,
                        float body_rad_s, uint8_t jumped, uint8_t driven) {
  if (!fbits::positive(base_rad_)) return;  // the float tests by their bits (float_bits.h), exactly
  // A change of what is compared starts afresh: a reshaping's travel is no
  // allowance for the move after it, nor the other way round.
  if (motion != motion_) restart();
  motion_ = motion;
  const float keep = fbits::less(dt_s, kWindowS) ? 1.0f - dt_s * (1.0f / kWindowS) : 0.0f;
  const bool locomoting = motion == HingeMotion::kLocomoting;
  if (locomoting) motion_rad_ = keep * motion_rad_ + body_rad_s * dt_s;
  const float travel_share = locomoting ? kMovingTravelShare : kTravelShare;
  // The hinges' travel by the wheels, all three: this cycle's (the frozen threshold's neighbours)
  // and the leaky one as the last cycle left it (the reshaping allowance's).
  float turned_now_rad = 0.0f;
  float travel_sum_rad = 0.0f;
  for (uint8_t j = 0; j < kHingeCount; ++j) {
    if (observed & (1u << j)) turned_now_rad += abs_of(rate_rad_s[j] * dt_s);
    travel_sum_rad += travel_rad_[j];
  }
  tripped_ = 0;
  uint8_t bit = 1;
  for (uint8_t j = 0; j < kHingeCount; ++j, bit = static_cast<uint8_t>(bit << 1)) {
    const float wheels_rad = (observed & bit) ? rate_rad_s[j] * dt_s : 0.0f;
    if ((jumped_ | jumped) & bit) follow_jump(j, theta_rad[j], (encoder_ok & bit) != 0, (jumped & bit) != 0, wheels_rad);
    if (motion != HingeMotion::kRest && (encoder_ok & bit) && (observed & bit) && (have_last_ & bit) &&
        !pushed_into_stop(theta_rad[j], wheels_rad)) {
      const float encoder_rad = theta_rad[j] - last_theta_rad_[j];
      disagreement_rad_[j] = keep * disagreement_rad_[j] + encoder_rad - wheels_rad;
      // Locomoting, the travel is the encoder's (a held hinge's feedback
      // against the floor moves the wheels, not the hinge).
      const float travel = locomoting ? abs_of(encoder_rad) : abs_of(wheels_rad);
      const float others_rad = travel_sum_rad - travel_rad_[j];
      travel_rad_[j] = keep * travel_rad_[j] + travel;
      const float allowed_rad = base_rad_ + (locomoting ? kMotionShare * motion_rad_ : kChainShare * others_rad);
      // Reshaping only: a hinge held while locomoting rightly reads the same while the wheels show
      // the feedback's answer to the floor.
      if (!locomoting && (driven & bit) && fbits::bits_of(encoder_rad) << 1 == 0) {  // +0 or -0: stayed
        frozen_rad_[j] += wheels_rad;
        frozen_others_rad_[j] += turned_now_rad - abs_of(wheels_rad);
      } else {
        frozen_rad_[j] = 0.0f;
        frozen_others_rad_[j] = 0.0f;
      }
      // Within the allowance's fixed part (a healthy hinge, nearly always) it is within the whole: a
      // non-negative added never lowers a float sum. Only then is the travel's part worked out.
      const float off_rad = abs_of(disagreement_rad_[j]);
      const bool disagrees =
          above(off_rad, allowed_rad) && above(off_rad, allowed_rad + travel_share * travel_rad_[j]);
      if (disagrees) tripped_ = static_cast<uint8_t>(tripped_ | bit);
      const bool frozen = !locomoting && frozen_too_long(j);
      if (!(distrusted_ & bit)) recheck(j, encoder_rad, wheels_rad, dt_s, disagrees || frozen, frozen);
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
