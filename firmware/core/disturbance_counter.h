// The fast controller's counter to the disturbance the motors' own loops leave
// (speed noise), while a shape is held: the motors' lag estimated online from
// the commanded and measured hinge rates (motor_lag.h), the rates the commands
// should give through that lag, and whether the counter acts this cycle.
#pragma once

#include <stdint.h>

#include "constants.h"
#include "controller_types.h"
#include "motor_lag.h"

namespace htetro {

class DisturbanceCounter {
 public:
  void configure(const MotorLagConfig& config) { lag_.reset(config); }
  // A new twist was commanded: the wheels have all of its change still to go.
  void new_twist() { twist_left_ = 1.0f; }
  // Last cycle's commanded hinge rates against what the wheels measured over it
  // (the lag learnt only from cycles that `drove` the hinges), then the model.
  void update(const ControllerConfig& config, const float cmd_rad_s[kHingeCount], const ControllerInput& in,
              bool drove);
  bool on() const { return on_; }
  // fast_kdist times the engagement times the persistence squared; 0 while off.
  float gain(float kdist) const;
  // The hinge rate the commands give through the motors' lag (what the wheels
  // should measure this cycle without a disturbance).
  float model_rad_s(uint8_t hinge) const { return rate_model_rad_s_[hinge]; }
  const MotorLag& lag() const { return lag_; }

 private:
  MotorLag lag_;
  float rate_model_rad_s_[kHingeCount] = {0.0f, 0.0f, 0.0f};
  bool on_ = false;
  float twist_left_ = 0.0f;  // share of the last twist change the wheels have still to go
};

}  // namespace htetro
