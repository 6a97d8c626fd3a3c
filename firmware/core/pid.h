// One PID loop per hinge: hinge angle error (rad) -> hinge rate command (rad/s).
//
// - Derivative on the measurement, not the error, so a new target gives no kick.
// - The integrator holds ki * integral(e dt) (rad/s), so changing ki live does not
//   bump the output, and it is clamped to the output cap.
// - Conditional integration: while the output is saturated, the integrator only
//   moves in the direction that takes it out of saturation (no windup).
// - The output is capped at +-out_max_rad_s (the rate parameter, 0.09 rad/s).
// - The rate achieved can be lower still: the controller scales all 16 wheels
//   down together at the motor limit. achieved() tells the loop; a cycle whose
//   output was cut integrates nothing that pushed further the same way, so the
//   wheels' saturation never winds the integrator either.
// - dt comes from the loop period; a non-positive or non-finite dt, or non-finite
//   inputs, give 0 and reset the loop (the safe command).
#pragma once

namespace htetro {

struct PidGains {
  float kp = 0.0f;  // (rad/s) per rad of error
  float ki = 0.0f;  // (rad/s) per rad*s of error
  float kd = 0.0f;  // (rad/s) per rad/s of measured rate
};

class Pid {
 public:
  // Forget history: zero integrator, no previous measurement.
  void reset();

  // One step. error_rad = target - measured; measured_rad for the derivative.
  float update(float error_rad, float measured_rad, float dt_s, const PidGains& gains,
               float out_max_rad_s);
  // The same with the derivative on a rate error the caller measured (the
  // reference's rate minus the hinge's, as the wheels see it: no finite
  // difference of a reading that moves in encoder steps).
  float update_with_rate(float error_rad, float rate_error_rad_s, float dt_s, const PidGains& gains,
                         float out_max_rad_s);
  // The same, the integrator fed `integral_error_rad` in place of error_rad.
  float update_with_rate(float error_rad, float rate_error_rad_s, float integral_error_rad, float dt_s,
                         const PidGains& gains, float out_max_rad_s);

  // The rate actually commanded was scale * the last output (0 <= scale < 1:
  // the 16 wheels were scaled to the motor limit): undo the last integration
  // step when it pushed the same way as the output.
  void achieved(float scale);

  float integral_rad_s() const { return integral_rad_s_; }
  float last_output_rad_s() const { return output_rad_s_; }

 private:
  bool inputs_ok(float a, float b, float dt_s, float out_max_rad_s);
  // step: the integrator's step this update (ki * error * dt); four floats,
  // so every argument travels in registers on the AVR.
  float finish(float p, float d, float step, float out_max_rad_s);

  float integral_rad_s_ = 0.0f;
  float prev_measured_rad_ = 0.0f;
  float output_rad_s_ = 0.0f;
  float last_step_rad_s_ = 0.0f;  // what the last update added to the integrator
  bool has_prev_ = false;
};

}  // namespace htetro
