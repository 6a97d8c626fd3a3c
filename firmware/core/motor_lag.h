// The motors' lag as the controller sees it, estimated online from what it has
// every cycle: the hinge rates it commanded and the hinge rates the wheels
// measured (chain odometry) one cycle later.
//
// A Roboclaw's velocity loop follows a new command like a first-order lag, and
// the speeds are read during the cycle after the command, so the measured hinge
// rates step from cycle to cycle as
//     m(n) = m(n-1) + (1 - rho) (c(n-1) - m(n-1)) + w(n)
// (c the commanded hinge rate after the wheels' scaling, w the new share of the
// motors' speed noise). rho, the persistence, is the share of a rate
// difference still there a cycle on: exp(-dt / tau) for a lag tau that
// includes the measurement's age, so it reads about 0.1 s on motors of
// 0.05 s, 0.25 s on motors of 0.2 s. The estimate is the least-squares fit of
// that line over blocks of kBlockCycles cycles (two of the three hinges a cycle;
// the slope with sign(x) as its instrument, motor_lag.cpp), smoothed from
// block to block:
//   - noise in the motors' speeds is the w of the fit: it does not bias it;
//   - a motor gain error or slip changes how the floor follows the wheels, not
//     how the wheels follow their commands: the wheels measure their own speeds;
//   - a wheel not driven (or a block not measured) leaves the hinge rates the
//     odometry measures from the others (bit j of the mask: hinge j measured);
//   - a block without enough excitation (the robot at rest, commands constant)
//     is skipped, and the estimate is kept inside [rho_min, rho_max].
// What it drives: the disturbance counter (controller.h, fast_kdist) acts only
// as far as the estimated lag makes it useful (engagement()): on quick motors a
// speed burst is gone before a counter a cycle late reaches the wheels, and
// feeding it back only adds it again.
#pragma once

#include <stdint.h>

#include "constants.h"

namespace htetro {

struct MotorLagConfig {
  bool estimate = true;         // false: rho stays at rho_start (motor_tau_s as set)
  float rho_start = 0.267f;     // exp(-dt / motor_tau_s): the start (and, not estimating, the value)
  float rho_engage = 0.707f;    // exp(-dt / lag_engage_s): the counter starts to act above it
  // 1 / (rho_full - rho_engage), rho_full = exp(-dt / (1.25 lag_engage_s)), where it acts
  // fully (> 0; a division is ~500 AVR cycles)
  float engage_per_rho = 20.0f;
};

class MotorLag {
 public:
  static constexpr uint8_t kBlockCycles = 24;  // cycles per fit (~1.6 s at 66 ms; 48 steps)
  // Back to rho_start, no data.
  void reset(const MotorLagConfig& config);
  // One cycle: `cmd_rad_s` the hinge rates commanded last cycle (after the
  // wheels' scaling), `measured_rad_s` the wheels' rates over last cycle, bit j
  // of `mask`: hinge j was measured and last cycle drove it.
  void update(const MotorLagConfig& config, const float cmd_rad_s[kHingeCount],
              const float measured_rad_s[kHingeCount], uint8_t mask);
  // The share of a hinge-rate difference still there a cycle on.
  float persistence() const { return rho_; }
  // 0 (quick motors: no counter) .. 1 (slow motors: the whole counter).
  float engagement() const { return engagement_; }
  bool engaged() const;  // engagement() > 0
  // Fits taken into the estimate since the reset (at most 255).
  uint8_t fits() const { return fits_; }

 private:
  void set_rho(const MotorLagConfig& config, float rho);
  float prev_rad_s_[kHingeCount] = {0.0f, 0.0f, 0.0f};
  uint8_t prev_mask_ = 0;
  uint8_t skip_ = 0;  // the hinge this cycle leaves out
  uint8_t count_ = 0;
  float sum_m_ = 0.0f;  // the block's sums of sign(x) m, sign(x) c and sign(x) p (motor_lag.cpp)
  float sum_c_ = 0.0f;
  float sum_p_ = 0.0f;
  float rho_ = 0.267f;
  float engagement_ = 0.0f;
  uint8_t fits_ = 0;
};

}  // namespace htetro
