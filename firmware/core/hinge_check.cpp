// Hinge encoder cross-check. See hinge_check.h.
#include "hinge_check.h"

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

float absf(float v) { return v < 0.0f ? -v : v; }

}  // namespace

void HingeCheck::configure(const HingeCheckConfig& config) {
  base_rad_ = config.base_rad;
  if (!(base_rad_ > 0.0f)) trust_all();
}

void HingeCheck::trust_all() {
  distrusted_ = 0;
  have_last_ = 0;
  for (uint8_t j = 0; j < kHingeCount; ++j) {
    disagreement_rad_[j] = 0.0f;
    travel_rad_[j] = 0.0f;
  }
}

void HingeCheck::update(const float theta_rad[kHingeCount], uint8_t encoder_ok,
                        const float rate_rad_s[kHingeCount], uint8_t observed, float dt_s, bool driving) {
  if (!(base_rad_ > 0.0f)) return;
  const float keep = dt_s < kWindowS ? 1.0f - dt_s * (1.0f / kWindowS) : 0.0f;
  for (uint8_t j = 0; j < kHingeCount; ++j) {
    const uint8_t bit = static_cast<uint8_t>(1u << j);
    const bool compare = driving && (encoder_ok & bit) && (observed & bit) && (have_last_ & bit);
    if (!driving) {
      disagreement_rad_[j] = 0.0f;
      travel_rad_[j] = 0.0f;
    } else if (compare) {
      const float wheels_rad = rate_rad_s[j] * dt_s;
      disagreement_rad_[j] = keep * disagreement_rad_[j] + (theta_rad[j] - last_theta_rad_[j]) - wheels_rad;
      travel_rad_[j] = keep * travel_rad_[j] + absf(wheels_rad);
      if (absf(disagreement_rad_[j]) > base_rad_ + kTravelShare * travel_rad_[j]) {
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
