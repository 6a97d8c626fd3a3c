// Hinge estimate between encoder steps. See hinge_estimate.h.
#include "hinge_estimate.h"

#include <string.h>

#include "float_bits.h"

namespace htetro {
namespace {

// How far past the new cell's edge a hinge that crossed it during the last
// cycle can be, as a share of the way the measured rate gives in a cycle: the
// wheels' rate is off by their gain error and slip (5 % and 8 % on the harsh
// plants), and the reading's time within the cycle moves by a fraction of one.
constexpr float kCrossingSlack = 1.5f;

// The float's bits: the magnitude of finite floats orders as the integers of
// their bits without the sign, a few instructions on the AVR, where a float
// compare is a library call (the update runs every cycle for three hinges).
uint32_t bits_of(float x) {
  uint32_t bits;
  memcpy(&bits, &x, sizeof bits);
  return bits;
}
uint32_t magnitude_bits(float x) { return bits_of(x) & 0x7FFFFFFFu; }
bool negative(float x) { return (bits_of(x) >> 31) != 0; }
float absf(float x) { return negative(x) ? -x : x; }

}  // namespace

void HingeEstimate::update(const HingeEstimateConfig& config, const float reading_rad[kHingeCount],
                           const float previous_rad[kHingeCount], const float rate_rad_s[kHingeCount],
                           uint8_t rate_mask, float dt_s) {
  const float half = 0.5f * config.step_rad;
  const uint32_t half_bits = magnitude_bits(half);
  for (uint8_t h = 0; h < kHingeCount; ++h) {
    const uint8_t bit = static_cast<uint8_t>(1u << h);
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
    if (bits_of(y) == bits_of(previous_rad[h])) {
      // Same cell: kept inside it.
      angle_rad_[h] = magnitude_bits(off) > half_bits ? y + (negative(off) ? -half : half) : y + off;
      continue;
    }
    // A crossing: the hinge came in by the new cell's near edge during the last
    // cycle, so it is at most `reach` past it.
    // (The compares on the floats' bits, float_bits.h: the readings are
    // finite, reach and the step >= 0.)
    const float reach = kCrossingSlack * absf(rate) * dt_s;
    const bool up = fbits::greater(y, previous_rad[h]);
    const float edge = up ? -half : half;
    const float inner = magnitude_bits(reach) < magnitude_bits(config.step_rad) ? (up ? edge + reach : edge - reach)
                                                                               : -edge;
    const float lo = up ? edge : inner;
    const float hi = up ? inner : edge;
    angle_rad_[h] = y + fbits::clamp_to(off, lo, hi);
  }
}

}  // namespace htetro
