// What the controller takes and gives each cycle, and its configuration
// (made from the parameter table by make_controller_config, config.h).
#pragma once

#include <stdint.h>

#include "constants.h"
#include "hinge_estimate.h"
#include "kinematics.h"
#include "motor_lag.h"
#include "params.h"
#include "path.h"
#include "pid.h"
#include "reference.h"
#include "trajectory_hold.h"

namespace htetro {

// Which controller runs (parameter `controller`).
enum class ControllerKind : uint8_t { kPaper = 0, kFast = 1 };

// Everything the controller learns from the world in one cycle.
struct ControllerInput {
  float theta_rad[kHingeCount] = {0.0f, 0.0f, 0.0f};  // last accepted hinge angles
  uint8_t hinge_invalid_mask = 0;    // bit i: hinge i has no good, fresh reading
  uint8_t hinge_jump_mask = 0;       // bit i: hinge i's last reading was an implausible jump
  bool roboclaw_ready = true;        // the start-up probe has finished
  uint8_t roboclaw_missing_mask = 0; // bit c: controller c not answering
  bool host_timeout = false;         // no valid host frame for host_timeout_ms
  bool overrun_fault = false;        // overrun_limit late cycles in a row
  uint8_t hinge_disagree_mask = 0;   // bit i: hinge i's encoder disagrees with the wheels (HingeCheck)
  uint32_t device_faults = 0;        // DeviceHealth's live faults (kFaultDeviceMask bits)
  float hinge_rate_rad_s[kHingeCount] = {0.0f, 0.0f, 0.0f};  // the hinge rates the wheels measured
  uint8_t hinge_rate_mask = 0;       // bit i: hinge i's rate was measured (chain odometry)
  Pose2 pose{0.0f, 0.0f, 0.0f};      // block 1's pose estimate (odometry + external fixes)
  bool pose_valid = false;           // the estimate tracked this cycle
  float pose_var_rad2 = 0.0f;        // its heading's variance (Odometry::variance_rad2)
};

struct ControllerOutput {
  float wheel_rad_s[kWheelCount];    // after the common scaling, wheel 4*b+k
  int32_t speed_qpps[kRoboclawCount][kRoboclawChannelCount];
  float scale;                       // factor scale_to_limit applied (1 = none)
};

struct ControllerConfig {
  Geometry geom;
  ControllerKind kind = ControllerKind::kFast;
  PidGains gains[kHingeCount];
  PidGains fast_gains;             // fast: feedback on the reference (every hinge)
  float rate_max_rad_s = 0.09f;    // paper: the PIDs' output cap
  float dt_s = 0.066f;
  float per_cycle_1_s = 1.0f / 0.066f;  // 1 / dt_s (a division is ~500 cycles on the AVR)
  float settle_band_rad = 0.026f;
  uint16_t settle_cycles = 16;
  float handback_rad = 0.07f;
  bool simultaneous = false;       // paper: all hinges at once (fast: always)
  bool move_correct = true;        // resolved: "auto" is on under fast, off under paper
  bool morph_moving = true;
  float wheel_margin = 0.08f;
  float wheel_limit_rad_s = kNominalMotorMaxRadS * (1.0f - 0.08f);  // motor_max_rad_s * (1 - wheel_margin)
  float accel_per_speed_1_s = 5.12f;  // motor accel / motor limit (1/s)
  float track_lag_cycles = 1.5f;   // the reference's age the measurement is compared with
  LagSplit lag{1, 0.5f};           // track_lag_cycles, split
  LagSplit lag_ahead{0, 0.5f};     // track_lag_cycles - 1, split (the estimate a cycle ahead)
  float feedback_cap_rad_s = 0.656f;  // fast: cap of each hinge's feedback
  // fast, holding: the gain on the hinge-rate disturbance the wheels measure
  // (fast_kdist); the controller scales it by the share of a disturbance still
  // there when the counter acts (the persistence squared: a measurement a cycle
  // old, a command a cycle on) and by how far the motors' lag makes it useful
  // (MotorLag::engagement()); 0 = off
  float kdist = 0.0f;
  MotorLagConfig motor_lag;        // the motors' lag: estimated online or as set (motor_lag.h)
  bool integrate_reading = false;  // fast, moving in a held shape: the integrator on the reading (coarse encoders)
  PathConfig path;                 // sample step and the paper's hinge order
  float theta_min_rad = 0.0f;
  float theta_max_rad = kPi;
  float v_max_m_s = 0.2f;
  float w_max_rad_s = 1.0f;
  float motor_max_rad_s = kNominalMotorMaxRadS;
  float wheel_counts_per_rad = static_cast<float>(kNominalWheelCpr) / kTwoPi;  // wheel_cpr / (2 pi)
  WheelFactors wheel_factors{0.0f, 0.0f};  // 1 / r and L / r of geom (kinematics.h)
  uint16_t boot_grace_cycles = 4;  // cycles after the probe for the first hinge readings
  WheelRoute route[kWheelCount];
  bool routes_ok = false;
  HoldConfig hold{0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f};  // position and heading feedback of a move
  bool hold_reshaping = false;     // fast: block 1 held in place while reshaping too (hold_reshape)
  // A move begun from rest waits until the heading's variance is at most this
  // (move_wait_rad squared; 0 = never), for at most move_wait_max_cycles.
  float move_wait_var_rad2 = 0.0f;
  uint16_t move_wait_max_cycles = 0;
  HingeEstimateConfig estimate{0.0f};  // fast: the hinges between the encoder's steps
};

// A hinge encoder found to step by step_rad rather than 2 pi / enc_cpr
// (encoder_step.h; config.cpp, beside make_controller_config): the estimate's cell for that hinge, and the integrator on
// the reading while moving as for an encoder that coarse.
void apply_measured_encoder_step(ControllerConfig& c, uint8_t hinge, float step_rad);

// The hinges' PIDs: the feedback both controllers drive (each with its own
// gains), reset on every transition of the state machine.
struct HingePids {
  Pid pid[kHingeCount];
  void reset() {
    for (uint8_t h = 0; h < kHingeCount; ++h) pid[h].reset();
  }
  // Anti-windup against the wheels: the PIDs learn the share of their output
  // the 16 wheels actually got.
  void achieved(float scale) {
    for (uint8_t h = 0; h < kHingeCount; ++h) pid[h].achieved(scale);
  }
};

}  // namespace htetro
