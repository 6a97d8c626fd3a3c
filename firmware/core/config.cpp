// Parameters -> module configurations. See config.h.
#include "config.h"

#include <math.h>

namespace htetro {
namespace {

constexpr float kMsPerS = 1000.0f;
constexpr uint32_t kUsPerMs = 1000;
constexpr uint32_t kMsPer100Ms = 100;
constexpr uint8_t kAuto = 2;  // move_correct / morph_moving: on under fast, off under paper
// Odometry skips a cycle whose block-1 readings are older than this many
// control periods: the round-robin speed reads reach every controller at least
// once a cycle when the bus is healthy, so two periods means reads were lost.
constexpr uint32_t kOdomStaleCycles = 2;

bool resolve_auto(const Params& p, ParamId id, bool fast) {
  const int32_t v = p.get_int(id);
  return v == kAuto ? fast : v != 0;
}

// Per-hinge rows follow each other in the table (no id arrays: on the AVR a
// const array is a copy in SRAM).
constexpr uint8_t kPidRowsPerHinge = 3;
static_assert(kPid2Kp == kPid1Kp + kPidRowsPerHinge && kPid3Kd == kPid1Kd + 2 * kPidRowsPerHinge,
              "PID rows: kp, ki, kd per hinge");
static_assert(kEnc3Addr == kEnc1Addr + 2 && kEnc3Zero == kEnc1Zero + 2 && kEnc3Dir == kEnc1Dir + 2,
              "encoder rows: one per hinge");
ParamId per_hinge(ParamId first, uint8_t hinge, uint8_t stride) {
  return static_cast<ParamId>(first + hinge * stride);
}

uint32_t us_of_ms(const Params& p, ParamId id) { return static_cast<uint32_t>(p.get_int(id)) * kUsPerMs; }

}  // namespace

void make_geometry(const Params& p, Geometry& g) {
  g.block_size_m = p.get(kBlockSizeM);
  g.hinge_side[0] = static_cast<int8_t>(p.get_int(kHinge1Side));
  g.hinge_side[1] = static_cast<int8_t>(p.get_int(kHinge2Side));
  g.hinge_side[2] = static_cast<int8_t>(p.get_int(kHinge3Side));
  g.wheel_radius_m = p.get(kWheelRadiusM);
  g.wheel_distance_m = p.get(kWheelDistM);
}

bool make_wheel_routes(const Params& p, WheelRoute route[kWheelCount]) {
  bool ok = true;
  uint16_t used = 0;  // bit 2*controller+channel: slot already taken
  for (uint8_t w = 0; w < kWheelCount; ++w) {
    WheelRoute& r = route[w];
    if (!decode_wheel_map(p.get(static_cast<ParamId>(kWheelMapB1W1 + w)), r)) {
      r = WheelRoute{0, 0, 0};
      ok = false;
      continue;
    }
    if (r.sign == 0) continue;  // not driven
    const uint16_t bit = static_cast<uint16_t>(1u << (2 * r.controller + r.channel));
    if (used & bit) ok = false;
    used = static_cast<uint16_t>(used | bit);
  }
  return ok;
}

// The disturbance counter is fully in at this multiple of lag_engage_s: the
// bench's quick motors (0.05 s) read 0.10-0.18 s (persistence up to 0.69) and
// its slow ones (0.2 s) 0.23-0.4 s (0.75-0.85), so the ramp (0.19-0.24 s) lies
// between them.
constexpr float kLagFullOverEngage = 1.25f;
// Moving in a held shape, the fast integrator works on the encoder's reading for
// encoders coarser than 1 deg a step: the estimate's cell, and so what it can
// carry of what the wheels miss, is wider than the default encoder's (a 2 deg
// encoder: 2.0 -> 1.2 deg worst deviation moving; on the 1 deg one the
// estimate is the finer signal, and the reading's made no difference there).
constexpr float kFineEncoderCpr = 360.0f;

void apply_measured_encoder_step(ControllerConfig& c, uint8_t hinge, float step_rad) {
  if (hinge >= kHingeCount || !(step_rad > 0.0f)) return;
  c.estimate.measured_step_rad[hinge] = step_rad;
  if (step_rad > kTwoPi / kFineEncoderCpr) c.integrate_reading = true;
}

bool make_controller_config(const Params& p, ControllerConfig& c) {
  make_geometry(p, c.geom);
  c.kind = p.get_int(kController) == 0 ? ControllerKind::kPaper : ControllerKind::kFast;
  const bool fast = c.kind == ControllerKind::kFast;
  for (uint8_t h = 0; h < kHingeCount; ++h) {
    c.gains[h].kp = p.get(per_hinge(kPid1Kp, h, kPidRowsPerHinge));
    c.gains[h].ki = p.get(per_hinge(kPid1Ki, h, kPidRowsPerHinge));
    c.gains[h].kd = p.get(per_hinge(kPid1Kd, h, kPidRowsPerHinge));
  }
  c.fast_gains.kp = p.get(kFastKp);
  c.fast_gains.ki = p.get(kFastKi);
  c.fast_gains.kd = p.get(kFastKd);
  c.rate_max_rad_s = p.get(kRateMaxRadS);
  const float period_ms = p.get(kLoopPeriodMs);
  c.dt_s = period_ms / kMsPerS;
  c.per_cycle_1_s = kMsPerS / period_ms;
  // The motors' lag as a persistence per cycle (motor_lag.h): where the estimate
  // starts (or, not estimating, stays), and the range over which the
  // disturbance counter comes in: from a lag of lag_engage_s, fully at 1.25 times it.
  c.kdist = p.get(kFastKdist);
  c.integrate_reading = p.get(kEncCpr) < kFineEncoderCpr;
  c.motor_lag.estimate = p.get_bool(kMotorLagEst);
  c.motor_lag.rho_start = static_cast<float>(exp(static_cast<double>(-c.dt_s / p.get(kMotorTauS))));
  const float engage_s = p.get(kLagEngageS);
  c.motor_lag.rho_engage = static_cast<float>(exp(static_cast<double>(-c.dt_s / engage_s)));
  const float rho_full = static_cast<float>(exp(static_cast<double>(-c.dt_s / (kLagFullOverEngage * engage_s))));
  c.motor_lag.engage_per_rho = 1.0f / (rho_full - c.motor_lag.rho_engage);  // > 0: exp rises with the lag
  c.settle_band_rad = p.get(kSettleBandRad);
  // t_T in whole cycles, rounded up: "stayed in the band for at least t_T".
  c.settle_cycles = static_cast<uint16_t>(ceilf(p.get(kSettleMs) / period_ms));
  // A hand-back threshold inside the settle band would flap between the handlers
  // every cycle (settled, yet past the threshold): it is never below the band.
  c.handback_rad = fmaxf(p.get(kHandbackRad), c.settle_band_rad);
  c.simultaneous = p.get_bool(kSimultaneous);
  c.move_correct = resolve_auto(p, kMoveCorrect, fast);
  c.morph_moving = resolve_auto(p, kMorphMoving, fast);
  c.wheel_margin = p.get(kWheelMargin);
  c.motor_max_rad_s = p.get(kMotorMaxRadS);
  c.wheel_limit_rad_s = c.motor_max_rad_s * (1.0f - c.wheel_margin);
  c.accel_per_speed_1_s = p.get(kMotorAccelRadS2) / c.motor_max_rad_s;
  c.track_lag_cycles = fminf(p.get(kTrackLagS) / c.dt_s, static_cast<float>(Reference::kMaxLag));
  c.lag = Reference::split(c.track_lag_cycles);
  c.lag_ahead = Reference::split(c.track_lag_cycles - 1.0f);
  // The hinge rate one wheel at top speed gives across one block: a scale for
  // the feedback's own cap (the wheels' scaling limits it further).
  c.feedback_cap_rad_s = c.motor_max_rad_s * c.geom.wheel_radius_m / c.geom.block_size_m;
  c.theta_min_rad = p.get(kThetaMinRad);
  c.theta_max_rad = p.get(kThetaMaxRad);
  c.v_max_m_s = p.get(kVMaxMS);
  c.w_max_rad_s = p.get(kWMaxRadS);
  c.hold_reshaping = p.get_bool(kHoldReshape);
  c.move_wait_var_rad2 = p.get(kMoveWaitRad) * p.get(kMoveWaitRad);
  c.move_wait_max_cycles = static_cast<uint16_t>(p.get(kMoveWaitMaxS) * c.per_cycle_1_s);
  c.hold = make_hold_config(p.get(kHoldKp), p.get(kHoldKh), p.get(kHoldVMax), p.get(kHoldVMax) / c.geom.block_size_m,
                            c.dt_s);
  c.wheel_counts_per_rad = p.get(kWheelCpr) / kTwoPi;
  c.estimate = HingeEstimateConfig{kTwoPi / p.get(kEncCpr)};
  if (wheel_factors(c.geom, &c.wheel_factors) != Status::kOk) c.wheel_factors = WheelFactors{0.0f, 0.0f};
  // The encoders get stale_cycles to deliver a first reading, plus one cycle
  // for the request in flight when the probe ends.
  c.boot_grace_cycles = static_cast<uint16_t>(p.get_int(kEncStaleCycles) + 1);
  c.path.step_rad = p.get(kPathStepRad);
  c.path.clearance_m = p.get(kPathMarginM);
  const bool order_ok = decode_hinge_order(p.get(kHingeOrder), c.path.order);
  const bool routes_ok = make_wheel_routes(p, c.route);
  c.routes_ok = order_ok && routes_ok && check_geometry(c.geom) == Status::kOk && c.theta_min_rad < c.theta_max_rad;
  return c.routes_ok;
}

// Odometry follows the controller's view of the robot: its geometry, counts per
// revolution and the wheel routes (the parameter table's wheel map).
void make_odometry_config(const Params& p, OdometryConfig& oc) {
  make_geometry(p, oc.geom);
  oc.counts_per_rev = p.get(kWheelCpr);
  // Routes that failed to decode are unusable: treat the wheels as not driven.
  if (!make_wheel_routes(p, oc.route)) {
    for (uint8_t w = 0; w < kWheelCount; ++w) oc.route[w].sign = 0;
  }
  oc.stale_after_us = kOdomStaleCycles * us_of_ms(p, kLoopPeriodMs);
  const float noise_m = p.get(kPoseNoiseM);
  const float noise_rad = p.get(kPoseNoiseRad);
  const float drift_m = p.get(kOdomDriftM);
  const float drift_rad = p.get(kOdomDriftRad);
  oc.sensor_var_m2 = noise_m * noise_m;
  oc.sensor_var_rad2 = noise_rad * noise_rad;
  oc.drift_var_m2_per_m = drift_m * drift_m;
  oc.drift_var_rad2_per_m = drift_rad * drift_rad;
  oc.turn_lever_m = oc.geom.block_size_m;
  oc.gate_m = p.get(kPoseGateM);
  oc.gate_rad = p.get(kPoseGateRad);
}

void make_hinge_check_config(const Params& p, HingeCheckConfig& hc) {
  hc.base_rad = p.get(kHingeCheckRad);
  hc.step_rad = kTwoPi / p.get(kEncCpr);
  hc.stop_low_rad = p.get(kThetaMinRad);
  hc.stop_high_rad = p.get(kThetaMaxRad);
}

void make_encoder_config(const Params& p, EncoderConfig& ec) {
  for (uint8_t h = 0; h < kHingeCount; ++h) {
    ec.address[h] = static_cast<uint8_t>(p.get_int(per_hinge(kEnc1Addr, h, 1)));
    ec.zero_offset_counts[h] = p.get_int(per_hinge(kEnc1Zero, h, 1));
    ec.direction[h] = static_cast<int8_t>(p.get_int(per_hinge(kEnc1Dir, h, 1)));
  }
  ec.baud = static_cast<uint32_t>(p.get_int(kEncoderBaud));
  ec.counts_per_rev = static_cast<uint32_t>(p.get_int(kEncCpr));
  ec.reply_timeout_us = us_of_ms(p, kEncTimeoutMs);
  ec.max_step_rad = p.get(kEncMaxStepRad);
  ec.stale_after_cycles = static_cast<uint8_t>(p.get_int(kEncStaleCycles));
}

void make_modbus_config(const Params& p, ModbusConfig& mc) {
  mc.register_address = static_cast<uint16_t>(p.get_int(kEncRegister));
  mc.counts_per_rev = static_cast<uint32_t>(p.get_int(kEncCpr));
}

void make_roboclaw_config(const Params& p, RoboclawConfig& rc) {
  rc.count = kRoboclawMax;
  rc.baud = static_cast<uint32_t>(p.get_int(kRoboclawBaud));
  rc.reply_timeout_us = us_of_ms(p, kRcTimeoutMs);
  rc.cycle_budget_us = us_of_ms(p, kRcBudgetMs);
  rc.retries = static_cast<uint8_t>(p.get_int(kRcRetries));
  rc.fault_after_failures = static_cast<uint8_t>(p.get_int(kRcMissLimit));
  // Command 14 counts in 100 ms; round up so the motors never stop earlier than asked.
  rc.serial_timeout_100ms =
      static_cast<uint8_t>((static_cast<uint32_t>(p.get_int(kRcFailsafeMs)) + kMsPer100Ms - 1) / kMsPer100Ms);
}

namespace {

// A wheel commanded below this share of the motor's top speed is not judged for a stall: near zero a
// reading's noise and the motor's lag are as large as the command.
constexpr float kStallMinShare = 0.1f;
constexpr float kDeciPerUnit = 10.0f;

uint16_t deci_of(const Params& p, ParamId id) {
  return static_cast<uint16_t>(lroundf(p.get(id) * kDeciPerUnit));
}

}  // namespace

void make_device_health_config(const Params& p, DeviceHealthConfig& hc) {
  hc.battery_warn_dv = deci_of(p, kBatteryWarnV);
  hc.battery_stop_dv = deci_of(p, kBatteryStopV);
  hc.battery_hyst_dv = deci_of(p, kBatteryHystV);
  const uint32_t period_ms = static_cast<uint32_t>(p.get_int(kLoopPeriodMs));
  const uint32_t stall_ms = static_cast<uint32_t>(p.get_int(kStallMs));
  // Whole cycles, rounded up so that a stall is never named sooner than asked (0 stays off).
  const uint32_t cycles = (stall_ms + period_ms - 1u) / period_ms;
  hc.stall_cycles = static_cast<uint8_t>(cycles > 0xFFu ? 0xFFu : cycles);
  const uint16_t amps_da = deci_of(p, kStallAmps);
  hc.stall_current_da = static_cast<uint8_t>(amps_da > 0xFFu ? 0xFFu : amps_da);
  const float top_qpps = p.get(kMotorMaxRadS) * static_cast<float>(p.get_int(kWheelCpr)) / (2.0f * kPi);
  const long min_qpps = lroundf(kStallMinShare * top_qpps);
  hc.stall_min_qpps = static_cast<uint16_t>(min_qpps > 0xFFFF ? 0xFFFF : min_qpps);
}

void make_firmware_config(const Params& p, FirmwareConfig& fc) {
  fc.period_us = us_of_ms(p, kLoopPeriodMs);
  fc.host_timeout_us = us_of_ms(p, kHostTimeoutMs);
  fc.path_inline_samples = static_cast<uint16_t>(p.get_int(kPathInline));
  fc.overrun_limit = static_cast<uint8_t>(p.get_int(kOverrunLimit));
}

void make_port_config(const Params& p, PortConfig& pc) {
  pc.host_baud = static_cast<uint32_t>(p.get_int(kHostBaud));
  pc.heartbeat_period_us = us_of_ms(p, kHeartbeatMs);
}

}  // namespace htetro
