#include "fast_controller.h"

#include <math.h>
#include <string.h>

#include "wheel_limit.h"
#include "wheel_output.h"

namespace htetro {

void FastController::prepare(const ControllerConfig& config, ChainCache& chain, const float theta_rad[kHingeCount]) {
  memcpy(lead_theta_rad_, theta_rad, sizeof lead_theta_rad_);
  ref_.delayed_rad(config.lag, lead_ref_fb_rad_);
  lead_angles(theta_rad, lead_ref_fb_rad_, lead_rad_);
  lead_ref_version_ = ref_.version();
  lead_ready_ = true;
  if (chain.walk(config.geom, lead_rad_) && !ref_.done()) chain.unit_wheels(config, ref_.direction());
}

// The fast cycle's kinematic shape: the reading plus the reference's way since
// ref_fb, the reference it is compared with.
void FastController::lead_angles(const float theta_rad[kHingeCount], const float ref_fb[kHingeCount],
                                 float lead_rad[kHingeCount]) const {
  const float* ref_now = ref_.now_rad();
  for (uint8_t h = 0; h < kHingeCount; ++h) {
    const float lead = theta_rad[h] + (ref_now[h] - ref_fb[h]);
    // Not past a stop of the hinge range the kinematics take (a reference
    // braking onto 0 or pi while the hinge is there already).
    lead_rad[h] = lead < 0.0f || lead > kPi ? theta_rad[h] : lead;
  }
}

bool FastController::begin_cycle(const ControllerConfig& config, const ControllerInput& in,
                                 const float theta_rad[kHingeCount], const DisturbanceCounter& counter,
                                 bool with_locomotion, HingePids& pids, ChainCache& chain,
                                 float feedback_rad_s[kHingeCount]) {
  // The reference of track_lag ago and the lead angles (below) as prepare()
  // made them for this reading and this reference, else worked out here.
  const bool prepared = lead_ready_ && lead_ref_version_ == ref_.version() &&
                        memcmp(lead_theta_rad_, theta_rad, sizeof lead_theta_rad_) == 0;
  float ref_fb[kHingeCount];
  if (prepared) {
    memcpy(ref_fb, lead_ref_fb_rad_, sizeof ref_fb);
  } else {
    ref_.delayed_rad(config.lag, ref_fb);
  }
  feedback(config, in, theta_rad, counter, ref_fb, with_locomotion, pids, feedback_rad_s);
  // The kinematics run at the shape the hinges have while the wheels act: the
  // measurement plus the reference's way since the reference it is compared
  // with (at the wheels' limit a hinge turns ~4 deg a cycle, and a chain
  // walked a cycle behind moves block 1 when the RKM means it to stay). At rest
  // that is the measurement, whose walk is kept while it reads the same.
  float lead_rad[kHingeCount];
  if (prepared) {
    memcpy(lead_rad, lead_rad_, sizeof lead_rad);
  } else {
    lead_angles(theta_rad, ref_fb, lead_rad);
  }
  return chain.walk(config.geom, lead_rad);
}

// Wheel speeds are linear in the hinge rates and the twist, so the cycle's
// wheels are w = a + s * b: a from the locomotion and the feedback, b from a
// unit speed along the present leg. s, the path speed, is the largest that
// keeps every |a_k + s b_k| within the margin of the motor limit, that the
// motors can reach from last cycle's, and that still stops at the leg's end.
void FastController::finish_cycle(const ControllerConfig& config, const float feedback_rad_s[kHingeCount],
                                  const Twist2* motion, HingePids& pids, ChainCache& chain, ControllerOutput& out,
                                  float rate_cmd_rad_s[kHingeCount]) {
  // a: the feedback's hinge rates (and block 1's motion, or the hold of its
  // place) straight to the wheels, RKM + LKM + BKM in one pass
  // (kinematics.h chain_wheel_speeds).
  if (chain_wheel_speeds(config.geom, config.wheel_factors, chain.poses(), feedback_rad_s, motion,
                         out.wheel_rad_s) != Status::kOk) {
    zero_output(out);
    return;
  }
  float speed_rad_s = 0.0f;
  if (!ref_.done()) {
    const UnitWheels* unit = chain.unit_wheels(config, ref_.direction());  // b: usually made by prepare()
    if (unit == nullptr) {
      zero_output(out);
      return;
    }
    speed_rad_s = path_speed(config, out.wheel_rad_s, *unit, feedback_rad_s);
    // Block 1's four wheels (and any other that b leaves still) have b = 0:
    // nothing to add.
    for (uint8_t k = 0; k < kWheelCount; ++k) {
      if (unit->rad_s[k] != 0.0f) out.wheel_rad_s[k] += speed_rad_s * unit->rad_s[k];
    }
  }
  send_output(config, out);
  const float* dir = ref_.direction();  // zero when done
  for (uint8_t h = 0; h < kHingeCount; ++h) {
    const float rate_rad_s = ref_.done() ? feedback_rad_s[h] : feedback_rad_s[h] + speed_rad_s * dir[h];
    rate_cmd_rad_s[h] = rate_rad_s * out.scale;
  }
  pids.achieved(out.scale);
  ref_.advance(speed_rad_s * out.scale, config.dt_s);
}

// The fast feedback's hinge rates on the reference of track_lag ago, ref_fb.
// (Its own function, as path_speed(), so that each one's locals stay within
// the AVR's short frame displacements.)
__attribute__((noinline)) void FastController::feedback(const ControllerConfig& config, const ControllerInput& in,
                                                        const float theta_rad[kHingeCount],
                                                        const DisturbanceCounter& counter,
                                                        const float ref_fb[kHingeCount], bool with_locomotion,
                                                        HingePids& pids, float feedback_rad_s[kHingeCount]) {
  // The feedback's hinge angles: the estimate (hinge_estimate.h; reading and
  // wheel rates, both taken during the last cycle) a cycle on, where the hinges
  // are as this command reaches the wheels, so compared with the reference a
  // cycle younger; without measured rates, the reading.
  float ref_ahead[kHingeCount];
  ref_.delayed_rad(config.lag_ahead, ref_ahead);
  const bool holding = ref_.done();
  const bool counter_on = counter.on();
  const float counter_gain = counter_on ? counter.gain(config.kdist) : 0.0f;
  const bool reading_integral = with_locomotion && config.integrate_reading;
  for (uint8_t h = 0; h < kHingeCount; ++h) {
    const bool ahead = estimate_.known(h);
    const float at_rad = ahead ? estimate_.ahead_rad(h, in.hinge_rate_rad_s[h], config.dt_s) : theta_rad[h];
    // Holding a shape (the reference at rest: moving in it, or settling), the
    // rate the wheels measured over the last cycle against the reference's over
    // the same stretch: damping that acts as soon as the wheels move the hinge,
    // a motor lag before its angle shows it. (Along a moving reference it only
    // dragged: the hinges lag its braking, and time to the band grew by 10 %.)
    const float rate_error = ahead && holding
                                 ? (ref_ahead[h] - ref_fb[h]) * config.per_cycle_1_s - in.hinge_rate_rad_s[h]
                                 : 0.0f;
    const float error = (ahead ? ref_ahead[h] : ref_fb[h]) - at_rad;
    // Moving in a held shape on a coarse encoder (config.cpp), the
    // integrator works on the encoder's reading (against the reference as old
    // as it): what the wheels do not see (a gain error, slip, the floor's pull)
    // biases the estimate inside its cell, while the hinges' wander dithers the
    // reading across the cells, so over the integrator's second the reading is
    // the unbiased one. At rest nothing dithers it (docs/state_machine.md).
    const float i_error = reading_integral && ahead && holding ? ref_fb[h] - theta_rad[h] : error;
    feedback_rad_s[h] = pids.pid[h].update_with_rate(error, rate_error, i_error, config.dt_s, config.fast_gains,
                                                     config.feedback_cap_rad_s);
    // Holding, the disturbance the motors' own loops leave (speed noise): the
    // rate the wheels measured against the one the commands give through the
    // motors' lag, countered at once, not a lag later by its angle; only on
    // motors slow enough for it to help (disturbance_counter.h).
    if (ahead && holding && counter_on) {
      const float counter_rad_s = counter_gain * (counter.model_rad_s(h) - in.hinge_rate_rad_s[h]);
      const float cap = config.feedback_cap_rad_s;
      feedback_rad_s[h] = fminf(fmaxf(feedback_rad_s[h] + counter_rad_s, -cap), cap);
    }
  }
}

// The path speed s of a leg under way: the largest that keeps every
// |a_k + s b_k| within the wheel limit, that the motors reach from last
// cycle's, and from which the reference still stops at the leg's end.
__attribute__((noinline)) float FastController::path_speed(const ControllerConfig& config,
                                                           const float a_rad_s[kWheelCount], const UnitWheels& unit,
                                                           const float feedback_rad_s[kHingeCount]) const {
  // The feedback's share along the leg, where the hinges are behind the
  // reference (catching up), takes its wheels from the margin, not from the
  // path speed: what puts them behind (slip, hinge friction, the motors' gain)
  // lasts as long as the move, and charged to the path speed it slowed the
  // reference by as much, cycle after cycle. Should it need more than the
  // margin, the output's common scaling brings every wheel to the motor limit
  // and the PIDs see what was achieved (docs/state_machine.md).
  const float along = ref_.along_leg(feedback_rad_s);
  const float catching_up = along < 0.0f ? 0.0f : along;
  const float bound =
      fminf(wheel_limited_speed(a_rad_s, unit.rad_s, config.wheel_limit_rad_s, unit.largest_rad_s) + catching_up,
            unit.unloaded_rad_s);
  const float accel = unit.accel_rad_s2;
  const float remaining = ref_.remaining_rad();
  // The fastest speed from which, a cycle at a time, the reference still
  // stops at the leg's end: v dt + v^2 / (2 a) <= remaining, solved for v
  // (2 / (a dt^2) was made with b: no division here). A braking run shorter
  // than a cycle is one step: at most remaining / dt.
  const float a_dt = accel * config.dt_s;
  const float one_step = remaining * config.per_cycle_1_s;
  float stop = one_step;
  if (unit.stop_gain != 0.0f) {
    stop = fminf(a_dt * (sqrtf(0.25f + remaining * unit.stop_gain) - 0.5f), one_step);
  }
  const float speed_rad_s = fminf(fminf(ref_.speed_rad_s() + accel * config.dt_s, bound), stop);
  return speed_rad_s > 0.0f ? speed_rad_s : 0.0f;
}

}  // namespace htetro
