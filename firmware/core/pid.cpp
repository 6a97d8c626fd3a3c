#include "pid.h"

#include <math.h>
#include <stdint.h>
#include <string.h>

namespace htetro {
namespace {

// For lo <= hi and v not NaN (the gains are finite, the inputs checked).
float clampf(float v, float lo, float hi) { return v < lo ? lo : (v > hi ? hi : v); }

}  // namespace

void Pid::reset() {
  integral_rad_s_ = 0.0f;
  prev_measured_rad_ = 0.0f;
  output_rad_s_ = 0.0f;
  last_step_rad_s_ = 0.0f;
  has_prev_ = false;
}

bool Pid::inputs_ok(float a, float b, float dt_s, float out_max_rad_s) {
  if (!isfinite(a) || !isfinite(b) || !isfinite(dt_s) || !(dt_s > 0.0f) || !isfinite(out_max_rad_s) ||
      !(out_max_rad_s > 0.0f)) {
    reset();
    return false;
  }
  return true;
}

float Pid::update(float error_rad, float measured_rad, float dt_s, const PidGains& gains,
                  float out_max_rad_s) {
  if (!inputs_ok(error_rad, measured_rad, dt_s, out_max_rad_s)) return 0.0f;
  const float p = gains.kp * error_rad;
  // Derivative on measurement: d(error)/dt = -d(measured)/dt for a fixed target.
  // (No D gain: no term, and no division, ~500 AVR cycles.)
  const float d = has_prev_ && gains.kd != 0.0f ? -gains.kd * (measured_rad - prev_measured_rad_) / dt_s : 0.0f;
  prev_measured_rad_ = measured_rad;
  has_prev_ = true;
  return finish(p, d, gains.ki * error_rad * dt_s, out_max_rad_s);
}

float Pid::update_with_rate(float error_rad, float rate_error_rad_s, float dt_s, const PidGains& gains,
                            float out_max_rad_s) {
  if (!inputs_ok(error_rad, rate_error_rad_s, dt_s, out_max_rad_s)) return 0.0f;
  return finish(gains.kp * error_rad, gains.kd * rate_error_rad_s, gains.ki * error_rad * dt_s, out_max_rad_s);
}

float Pid::update_with_rate(float error_rad, float rate_error_rad_s, float integral_error_rad, float dt_s,
                            const PidGains& gains, float out_max_rad_s) {
  if (!inputs_ok(error_rad, rate_error_rad_s, dt_s, out_max_rad_s)) return 0.0f;
  return finish(gains.kp * error_rad, gains.kd * rate_error_rad_s, gains.ki * integral_error_rad * dt_s,
                out_max_rad_s);
}

float Pid::finish(float p, float d, float step, float out_max_rad_s) {
  const bool with_d = d != 0.0f;  // no addition of a zero (no D gain, or no D this step)
  const float unsat = with_d ? p + integral_rad_s_ + d : p + integral_rad_s_;
  // Integrate only while unsaturated, or when the step pulls the output back in.
  const bool saturated_high = unsat >= out_max_rad_s && step > 0.0f;
  const bool saturated_low = unsat <= -out_max_rad_s && step < 0.0f;
  last_step_rad_s_ = 0.0f;
  float sum = unsat;  // the integrator unchanged: the output is the unsaturated sum, clamped
  if (!saturated_high && !saturated_low) {
    const float before = integral_rad_s_;
    integral_rad_s_ = clampf(integral_rad_s_ + step, -out_max_rad_s, out_max_rad_s);
    last_step_rad_s_ = integral_rad_s_ - before;
    sum = with_d ? p + integral_rad_s_ + d : p + integral_rad_s_;
  }
  output_rad_s_ = clampf(sum, -out_max_rad_s, out_max_rad_s);
  return output_rad_s_;
}

void Pid::achieved(float scale) {
  if (!(scale < 1.0f)) return;  // not cut (NaN included: the output was zeroed anyway)
  if (last_step_rad_s_ * output_rad_s_ > 0.0f) integral_rad_s_ -= last_step_rad_s_;
  last_step_rad_s_ = 0.0f;
  output_rad_s_ *= scale > 0.0f ? scale : 0.0f;
}

}  // namespace htetro
