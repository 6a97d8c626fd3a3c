#include "disturbance_counter.h"

#include <string.h>

namespace htetro {
namespace {

// The counter waits after a twist change until the wheels have at most this
// share of it still to go (motor_lag.h's persistence, cycle by cycle): 5 %,
// three lags (15 cycles on the combined plant's 0.2 s motors).
constexpr float kTwistSettled = 0.05f;

}  // namespace

// While the counter is off (quick motors) the model just follows the
// measurement, at no cost, and starts from it when it engages.
void DisturbanceCounter::update(const ControllerConfig& config, const float cmd_rad_s[kHingeCount],
                                const ControllerInput& in, bool drove) {
  const uint8_t measured = static_cast<uint8_t>(in.hinge_rate_mask & ~in.hinge_invalid_mask);
  lag_.update(config.motor_lag, cmd_rad_s, in.hinge_rate_rad_s, drove ? measured : 0);
  // A new twist's wheels reach their speeds through the same lag, each read at
  // its own time of the cycle: the chain fit reads their acceleration as hinge
  // motion the hinge commands did not give, and a counter to it moved the
  // hinges (on the combined plant 2.5 -> 3.4 deg right after a move began). So
  // the counter waits until the wheels are within kTwistSettled of the twist.
  const float rho = lag_.persistence();
  const bool twist_settled = twist_left_ < kTwistSettled;
  if (!twist_settled) twist_left_ *= rho;
  on_ = lag_.engaged() && twist_settled && config.kdist > 0.0f;
  if (on_) {
    const float blend = 1.0f - rho;
    for (uint8_t h = 0; h < kHingeCount; ++h) {
      rate_model_rad_s_[h] += blend * (cmd_rad_s[h] - rate_model_rad_s_[h]);
    }
  } else {
    memcpy(rate_model_rad_s_, in.hinge_rate_rad_s, sizeof rate_model_rad_s_);
  }
}

// The share of a disturbance still there a measurement (a cycle old) and a
// command (a cycle on) later, as far as the lag makes the counter useful.
float DisturbanceCounter::gain(float kdist) const {
  if (!on_) return 0.0f;
  const float rho = lag_.persistence();
  return kdist * lag_.engagement() * rho * rho;
}

}  // namespace htetro
