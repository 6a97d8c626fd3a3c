// Hinge estimate between encoder steps. See hinge_estimate.h.
#include "hinge_estimate.h"

namespace htetro {
namespace {

// How far past the new cell's edge a hinge that crossed it during the last
// cycle can be, as a share of the way the measured rate gives in a cycle: the
// wheels' rate is off by their gain error and slip (5 % and 8 % on the harsh
// plants), and the reading's time within the cycle moves by a fraction of one.
constexpr float kCrossingSlack = 1.5f;

float absf(float v) { return v < 0.0f ? -v : v; }
float clampf(float v, float lo, float hi) { return v < lo ? lo : (v > hi ? hi : v); }

}  // namespace

void HingeEstimate::update(const HingeEstimateConfig& config, const float reading_rad[kHingeCount],
                           const float previous_rad[kHingeCount], const float rate_rad_s[kHingeCount],
                           uint8_t rate_mask, float dt_s) {
  const float half = 0.5f * config.step_rad;
  for (uint8_t h = 0; h < kHingeCount; ++h) {
    const uint8_t bit = static_cast<uint8_t>(1u << h);
    const float y = reading_rad[h];
    if (!(rate_mask & bit) || !(known_mask_ & bit)) {
      // Start (or fall back) on the reading; the rates join from the next cycle.
      angle_rad_[h] = y;
      bias_rad_s_[h] = 0.0f;
      known_mask_ = static_cast<uint8_t>((rate_mask & bit) ? (known_mask_ | bit) : (known_mask_ & ~bit));
      continue;
    }
    const float rate = rate_rad_s[h] + bias_rad_s_[h];
    const float predicted = angle_rad_[h] + rate * dt_s;
    float lo = y - half;
    float hi = y + half;
    const float reach = kCrossingSlack * absf(rate) * dt_s;
    if (y > previous_rad[h]) {
      hi = clampf(lo + reach, lo, hi);  // came in across the lower edge
    } else if (y < previous_rad[h]) {
      lo = clampf(hi - reach, lo, hi);  // across the upper edge
    }
    const float kept = clampf(predicted, lo, hi);
    const float correction = kept - predicted;
    angle_rad_[h] = kept;
    bias_rad_s_[h] = clampf(bias_rad_s_[h] + correction * config.bias_gain_1_s, -config.bias_max_rad_s,
                            config.bias_max_rad_s);
  }
}

}  // namespace htetro
