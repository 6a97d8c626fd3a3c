// Hinge estimate between encoder steps. See hinge_estimate.h.
#include "hinge_estimate.h"

#include <math.h>

#include "float_bits.h"

namespace htetro {
namespace {

// How far past the new cell's edge a hinge that crossed it during the last
// cycle can be, as a share of the way the measured rate gives in a cycle: the
// wheels' rate is off by their gain error and slip (5 % and 8 % on the harsh
// plants), and the reading's time within the cycle moves by a fraction of one.
constexpr float kCrossingSlack = 1.5f;

}  // namespace

void HingeEstimate::update(const HingeEstimateConfig& config, const float reading_rad[kHingeCount],
                           const float previous_rad[kHingeCount], const float rate_rad_s[kHingeCount],
                           uint8_t rate_mask, float dt_s) {
  for (uint8_t h = 0; h < kHingeCount; ++h) {
    const uint8_t bit = static_cast<uint8_t>(1u << h);
    const float step_rad = config.measured_step_rad[h] != 0.0f ? config.measured_step_rad[h] : config.step_rad;
    const float half = 0.5f * step_rad;
    const float y = reading_rad[h];
    if (!(rate_mask & bit) || !(known_mask_ & bit)) {
      // Start (or fall back) on the reading; the rates join from the next cycle.
      angle_rad_[h] = y;
      known_mask_ = static_cast<uint8_t>((rate_mask & bit) ? (known_mask_ | bit) : (known_mask_ & ~bit));
      continue;
    }
    const float rate = rate_rad_s[h];
    // Where the prediction is, from the reading (the cell is |off| <= half).
    const float off = angle_rad_[h] + rate * dt_s - y;
    if (y == previous_rad[h]) {
      // Same cell: kept inside it.
      angle_rad_[h] = fbits::abs_of(off) > half ? y + (off < 0.0f ? -half : half) : y + off;
      continue;
    }
    // A crossing: the hinge came in by the new cell's near edge during the last
    // cycle, so it is at most `reach` past it.
    const float reach = kCrossingSlack * fbits::abs_of(rate) * dt_s;
    const bool up = y > previous_rad[h];
    const float edge = up ? -half : half;
    const float inner = reach < step_rad ? (up ? edge + reach : edge - reach) : -edge;
    const float lo = up ? edge : inner;
    const float hi = up ? inner : edge;
    angle_rad_[h] = y + (off < lo ? lo : (off > hi ? hi : off));
  }
}

}  // namespace htetro
