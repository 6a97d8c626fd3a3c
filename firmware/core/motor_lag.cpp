// The motors' lag, estimated online. See motor_lag.h.
#include "motor_lag.h"

#include <string.h>

#include "float_bits.h"

namespace htetro {
namespace {

// A block's fit counts only when its commands moved the rates by more than
// this on average (rad/s per hinge sample): below it the speed readings' own
// resolution and the noise make the slope meaningless (the robot at rest, or
// commands that stay put). 0.01 rad/s is 0.6 deg/s of hinge rate, ~100 of the
// wheels' QPPS steps.
constexpr float kMinStepRadS = 0.01f;
// The estimate stays within these (a lag of nothing .. ~20 cycles).
constexpr float kRhoMin = 0.0f;
constexpr float kRhoMax = 0.95f;
// Each fit after the first moves the estimate half-way to it (one block's fit
// of noisy data is not trusted alone; two agreeing ones are).
constexpr float kFitWeight = 0.5f;

}  // namespace

void MotorLag::reset(const MotorLagConfig& config) {
  prev_mask_ = 0;
  skip_ = 0;
  count_ = 0;
  sum_m_ = 0.0f;
  sum_c_ = 0.0f;
  sum_p_ = 0.0f;
  fits_ = 0;
  set_rho(config, config.rho_start);
}

void MotorLag::set_rho(const MotorLagConfig& config, float rho) {
  rho_ = rho < kRhoMin ? kRhoMin : (rho > kRhoMax ? kRhoMax : rho);
  const float e = (rho_ - config.rho_engage) * config.engage_per_rho;
  engagement_ = e > 0.0f ? (e < 1.0f ? e : 1.0f) : 0.0f;  // NaN (a config without a span): 0
}

bool MotorLag::engaged() const { return !fbits::is_zero(engagement_); }  // 0.0f exactly or positive

void MotorLag::update(const MotorLagConfig& config, const float cmd_rad_s[kHingeCount],
                      const float measured_rad_s[kHingeCount], uint8_t mask) {
  if (!config.estimate) return;
  if (mask == 0) {  // nothing measured or nothing driven: no sample, no cost
    prev_mask_ = 0;
    return;
  }
  // Two of the three hinges a cycle, the one left out in turn (~1.0k AVR
  // cycles a cycle instead of ~1.5k; each hinge still gives two steps in three,
  // and an odd turn keeps the Roboclaw reads' own two-cycle pattern out of it).
  const uint8_t skip = skip_;
  skip_ = static_cast<uint8_t>(skip + 1 < kHingeCount ? skip + 1 : 0);
  // Hinges measured now and a cycle ago, driven in between: the step y = m - p
  // the rate took against the step x = c - p the command asked (p the rate a
  // cycle ago), summed as sign(x) y and |x|: the slope with sign(x) as its
  // instrument, as consistent as least squares against noise in y, with no
  // multiplication (a float multiply is a ~150-cycle library call on the AVR,
  // and this runs every cycle). Kept as sign(x) m, sign(x) c and sign(x) p,
  // the sign from the floats' order (an integer compare): three additions a
  // hinge.
  const uint8_t both = static_cast<uint8_t>(mask & prev_mask_ & ~(1u << skip));
  for (uint8_t h = 0; h < kHingeCount; ++h) {
    if (both & (1u << h)) {
      const float c = cmd_rad_s[h];
      const float m = measured_rad_s[h];
      const float p = prev_rad_s_[h];
      if (fbits::less(c, p)) {
        sum_m_ -= m;
        sum_c_ -= c;
        sum_p_ -= p;
      } else {
        sum_m_ += m;
        sum_c_ += c;
        sum_p_ += p;
      }
    }
  }
  memcpy(prev_rad_s_, measured_rad_s, sizeof prev_rad_s_);
  prev_mask_ = mask;
  if (++count_ < kBlockCycles) return;
  const float sum_x = sum_c_ - sum_p_;  // sum of |x|
  constexpr float kMinSumX = kBlockCycles * (kHingeCount - 1) * kMinStepRadS;
  if (sum_x >= kMinSumX) {
    const float fit = 1.0f - (sum_m_ - sum_p_) / sum_x;
    set_rho(config, fits_ == 0 ? fit : rho_ + kFitWeight * (fit - rho_));
    if (fits_ < 0xFF) ++fits_;
  }
  count_ = 0;
  sum_m_ = 0.0f;
  sum_c_ = 0.0f;
  sum_p_ = 0.0f;
}

}  // namespace htetro
