// The main loop and the App side of the host link. See firmware.h.
#include "firmware.h"

#include <math.h>
#include <string.h>

#include "config.h"
#include "float_bits.h"
#include "timeout.h"

#ifndef HTETRO_BUILD_ID
#define HTETRO_BUILD_ID 0ul  // the build system passes e.g. the commit hash prefix
#endif

namespace htetro {
namespace {

constexpr uint32_t kUsPerMs = 1000;
constexpr int32_t kOneFloatBits = 0x3F800000;  // 1.0f in IEEE-754 binary32
// The path check uses the spare time between control cycles one sample a pass
// (a sample, one collides() call, takes up to ~2.2 ms on the 16 MHz Mega), so
// the UARTs are serviced between samples.
constexpr uint16_t kPathSamplesPerPass = 1;
// No pass starts work that could still run when the control tick is due: a
// path sample, or a host command (set_shape runs one collides() inline), or the
// odometry's refresh of its chain fit (chain walk + factor, ~4.3 ms with the
// UART interrupts). The longest such unit is that refresh; with less than this left before
// the tick a pass only services the buses and sends (byte-level work, < 0.5
// ms): the link reads no frame, the host's bytes wait in the UART's 256-byte
// RX buffer (75 bytes at 250 kbaud).
// Without it a unit begun just before the tick delays the cycle by its length.
constexpr uint32_t kTickGuardUs = 5000;

// x < 1.0f by the float's bits read as a signed integer (a float compare is a library call on the AVR,
// and faults() runs three times a cycle): a float's order is its bits' order among non-negative floats,
// and every negative float (negative bits) is below one as well. The same answer for every float but NaN
// (the scale is never NaN: scale_to_limit()).
bool below_one(float x) { return static_cast<int32_t>(fbits::bits_of(x)) < kOneFloatBits; }

int16_t saturate_i16(int32_t v) {
  return static_cast<int16_t>(v > INT16_MAX ? INT16_MAX : (v < INT16_MIN ? INT16_MIN : v));
}

proto::ParamType wire_type(ParamType t) {
  switch (t) {
    case ParamType::kFloat: return proto::ParamType::kFloat;
    case ParamType::kBool: return proto::ParamType::kBool;
    default: return proto::ParamType::kInt;
  }
}

// NUL-padded copy of a NUL-terminated (or full) text of at most src_size chars.
void copy_text(char* dst, size_t dst_size, const char* src, size_t src_size) {
  size_t i = 0;
  for (; i + 1 < dst_size && i < src_size && src[i] != '\0'; ++i) dst[i] = src[i];
  for (; i < dst_size; ++i) dst[i] = '\0';
}

static_assert(kOdomValid == proto::mask_of(proto::OdomFlag::kValid) &&
                  kOdomGap == proto::mask_of(proto::OdomFlag::kGap) &&
                  kOdomUnmapped == proto::mask_of(proto::OdomFlag::kUnmapped),
              "odometry flag bits must match the protocol's OdomFlag");

bool is_encoder_param(uint8_t id) { return id >= kEncCpr && id <= kEncStaleCycles; }

// The robot's geometry and wheel routing: the kinematics of a moving robot must not change under it.
bool is_geometry_param(uint8_t id) {
  switch (id) {
    case kBlockSizeM:
    case kHinge1Side:
    case kHinge2Side:
    case kHinge3Side:
    case kWheelRadiusM:
    case kWheelDistM:
    case kWheelCpr:
      return true;
    default:
      return id >= kWheelMapB1W1 && id < kWheelMapB1W1 + kWheelCount;
  }
}

// A wheel's commanded QPPS in its own sense. A routed wheel's is the command the
// controller already converted, its wiring sign taken back out (the rounding
// is symmetric, so this is the conversion with sign +1 exactly; the int32 edge
// maps to the other edge, beyond int16 either way). Saves 16 conversions of
// ~1200 cycles each per telemetry frame on the AVR.
// A count on a Roboclaw channel in the wheel's own sense: the wiring sign (+1 or -1) taken out by a
// branch, not a multiply (an int32 product is a library call on the AVR, 16 x 2 a frame).
int32_t own_sense(int32_t wired, int8_t sign) {
  if (sign > 0) return wired;
  return wired == INT32_MIN ? INT32_MAX : -wired;
}

int32_t own_sense_qpps(const ControllerOutput& out, const ControllerConfig& cfg, uint8_t wheel) {
  const WheelRoute& r = cfg.route[wheel];
  if (r.sign == 0) return wheel_rad_s_to_qpps_per_rad(out.wheel_rad_s[wheel], cfg.wheel_counts_per_rad, 1);
  return own_sense(out.speed_qpps[r.controller][r.channel], r.sign);
}

}  // namespace

// ---------------------------------------------------------------- start-up

void Firmware::setup(Board& board) {
  board_ = &board;
  reset_cause_ = board.reset_cause();
  if (reset_cause_ == ResetCause::kWatchdog) info_flags_ |= proto::mask_of(proto::FaultBit::kWatchdogReset);
  ParamMerge merge;
  param_load_ = params_.load(board.eeprom(), &merge);
  const bool params_kept = param_load_ == ParamLoad::kLoaded || param_load_ == ParamLoad::kMerged;
  if (!params_kept) info_flags_ |= proto::mask_of(proto::FaultBit::kParamsDefaulted);
  apply_params();

  // The ports' baud rates take effect here only (a change waits for the next boot).
  PortConfig ports;
  make_port_config(params_, ports);
  RoboclawConfig rc;
  make_roboclaw_config(params_, rc);
  EncoderConfig ec;
  make_encoder_config(params_, ec);
  board.port(PortId::kHost).begin(ports.host_baud);
  board.port(PortId::kRoboclaw).begin(rc.baud);
  board.port(PortId::kEncoder).begin(ec.baud);

  const uint32_t now_us = board.micros();
  begin_buses(now_us);
  host_port_.attach(board.port(PortId::kHost));
  link_.begin(host_port_, *this);  // its heartbeat period: apply_params() above
  event(proto::EventCode::kBooted, proto::EventLevel::kInfo, static_cast<int32_t>(reset_cause_),
        static_cast<int32_t>(param_table_hash()));
  if (!params_kept) {
    event(proto::EventCode::kParamsDefaulted, proto::EventLevel::kWarning,
          static_cast<int32_t>(Status::kStorageCorrupt), static_cast<int32_t>(param_load_));
  }
  if (param_load_ == ParamLoad::kMerged) {
    event(proto::EventCode::kParamsMerged, merge.reset != 0 ? proto::EventLevel::kWarning : proto::EventLevel::kInfo,
          static_cast<int32_t>(merge.reset), static_cast<int32_t>(merge.added));
  }
  next_tick_us_ = now_us + period_us();
  board.feed_watchdog();
}

void Firmware::begin_buses(uint32_t now_us) {
  RoboclawConfig rc;
  make_roboclaw_config(params_, rc);
  roboclaw_.begin(board_->port(PortId::kRoboclaw), rc);
  roboclaw_.start_probe(now_us);
  begin_encoders();
}

void Firmware::begin_encoders() {
  ModbusConfig mc;
  make_modbus_config(params_, mc);
  modbus_.configure(mc.register_address, mc.counts_per_rev);
  EncoderConfig ec;
  make_encoder_config(params_, ec);
  encoders_.begin(board_->port(PortId::kEncoder), modbus_, ec);
  hinge_check_.trust_all();  // recalibrated (or first set): the cross-check starts afresh
}

// Parameters that take effect at once (ports, baud rates and Roboclaw bus
// settings only at the next boot; encoder calibration when it is set). Every
// module's config comes from config.h; this only hands them over.
void Firmware::apply_params() {
  make_firmware_config(params_, config_);
  controller_.configure(params_);
  EncoderConfig ec;
  make_encoder_config(params_, ec);
  if (ec.counts_per_rev != encoder_cpr_) {  // other counts: what was measured no longer holds
    encoder_cpr_ = ec.counts_per_rev;
    encoder_steps_.reset(encoder_cpr_);
  }
  apply_encoder_steps();
  OdometryConfig oc;
  make_odometry_config(params_, oc);
  odometry_.configure(oc);
  fit_ready_ = false;  // made for the old configuration
  HingeCheckConfig hc;
  make_hinge_check_config(params_, hc);
  hinge_check_.configure(hc);
  DeviceHealthConfig dc;
  make_device_health_config(params_, dc);
  health_.configure(dc);
  PortConfig ports;
  make_port_config(params_, ports);
  link_.set_heartbeat_period_us(ports.heartbeat_period_us);
  params_seen_ = params_.generation();
}

// ---------------------------------------------------------------- main loop

uint32_t Firmware::period_us() const { return config_.period_us; }

bool Firmware::moving() const {
  return state() == RobotState::kReconfiguring || state() == RobotState::kLocomoting;
}

void Firmware::poll() {
  if (board_ == nullptr) return;
  const uint32_t now_us = board_->micros();
  const bool room = time_to_spare(now_us);
  host_port_.hold(!room);  // the link still sends; it starts no command in the guard
  link_.poll(now_us);
  roboclaw_.poll(now_us);
  encoders_.poll(now_us);
  if (time_reached(now_us, next_tick_us_)) {
    control_cycle(now_us);
  } else if (room && !chain_prepared_ && encoders_.cycle_done() && time_to_spare(board_->micros())) {
    // The hinges of this period are read: their chain walk (~1 ms) now, not in the next cycle.
    float theta_rad[kHingeCount];
    for (uint8_t h = 0; h < kHingeCount; ++h) theta_rad[h] = encoders_.angle_rad(h);
    controller_.prepare_chain(theta_rad);
    chain_prepared_ = true;
  } else if (room && odometry_.refresh_pending() && time_to_spare(board_->micros())) {
    float theta_rad[kHingeCount];
    for (uint8_t h = 0; h < kHingeCount; ++h) theta_rad[h] = encoders_.angle_rad(h);
    // The chain fit for a new shape (~3 ms; the walk is the controller's when at these angles).
    // A fit made already keeps its factor, at most a cycle old, as an in-cycle fit would.
    odometry_.refresh(controller_.config().geom, theta_rad, controller_.chain_at(theta_rad));
  } else if (room && !fit_ready_ && roboclaw_.cycle_done() && encoders_.cycle_done() &&
             time_to_spare(board_->micros())) {
    // Both buses are done: every reading the next cycle integrates is in. Its fit now (~1.6 ms).
    fit_wheels(next_tick_us_);
  } else if (room && health_due_ && roboclaw_.cycle_done() && time_to_spare(board_->micros())) {
    // The period's Roboclaw replies are in: their health judged now (~3k AVR cycles), not in the
    // next cycle, which was over its 10 % budget with it (bench/avr_costs.md); the faults reach
    // the controller at that cycle as before.
    update_health(board_->micros());
    health_due_ = false;
  } else if (room && controller_.checking_path() && time_to_spare(board_->micros())) {
    const RobotState before = state();
    controller_.background(kPathSamplesPerPass);
    report_changes(now_us, before, faults());
  }
  board_->feed_watchdog();  // only here: a hung loop lets the watchdog reset the board
}

bool Firmware::time_to_spare(uint32_t now_us) const {
  // A due (or overdue) tick leaves no time either: the cycle runs first.
  return !time_reached(now_us, next_tick_us_) && next_tick_us_ - now_us > kTickGuardUs;
}

// Fixed period without drift: the next tick is the last tick plus the period.
// When a whole period or more was missed, the missed ticks are skipped (not run
// back to back) and counted as overruns.
void Firmware::update_timing(uint32_t now_us) {
  const uint32_t period = period_us();
  const uint32_t late_us = now_us - next_tick_us_;
  if (late_us >= period) {
    const uint32_t missed = late_us / period;
    loop_.overruns += missed;
    next_tick_us_ += missed * period;
    if (loop_.late_in_row < 0xFF) ++loop_.late_in_row;
  } else {
    loop_.late_in_row = 0;
  }
  next_tick_us_ += period;
}

void Firmware::check_encoder_steps() {
  for (uint8_t h = 0; h < kHingeCount; ++h) {
    if (encoders_.valid(h)) encoder_steps_.observe(h, encoders_.raw_counts(h));
  }
  const uint8_t found = encoder_steps_.take_new_mismatches();
  if (found == 0) return;
  apply_encoder_steps();
  for (uint8_t h = 0; h < kHingeCount; ++h) {
    if (found & (1u << h)) {
      event(proto::EventCode::kEncoderStepMismatch, proto::EventLevel::kWarning, h + 1,
            static_cast<int32_t>(encoder_steps_.step_counts(h)));
    }
  }
}

void Firmware::apply_encoder_steps() {
  for (uint8_t h = 0; h < kHingeCount; ++h) {
    const uint16_t step = encoder_steps_.step_counts(h);
    if (step > 1) {
      controller_.set_measured_encoder_step(h, static_cast<float>(step) * kTwoPi / static_cast<float>(encoder_cpr_));
    }
  }
}

ControllerInput Firmware::gather_input(uint32_t now_us) const {
  ControllerInput in;
  for (uint8_t h = 0; h < kHingeCount; ++h) {
    in.theta_rad[h] = encoders_.angle_rad(h);
    if (!encoders_.valid(h)) in.hinge_invalid_mask = static_cast<uint8_t>(in.hinge_invalid_mask | (1u << h));
    if (encoders_.fault_bits(h) & kHingeFaultJump) {
      in.hinge_jump_mask = static_cast<uint8_t>(in.hinge_jump_mask | (1u << h));
    }
  }
  in.roboclaw_ready = roboclaw_.probe_done();
  in.roboclaw_missing_mask = roboclaw_.missing_mask();
  in.host_timeout = link_.host_seen() && now_us - link_.last_valid_frame_us() > config_.host_timeout_us;
  in.overrun_fault = config_.overrun_limit != 0 && loop_.late_in_row >= config_.overrun_limit;
  in.hinge_disagree_mask = hinge_check_.distrusted_mask();
  in.device_faults = health_.live_faults();
  for (uint8_t h = 0; h < kHingeCount; ++h) in.hinge_rate_rad_s[h] = odometry_.hinge_rate_rad_s()[h];
  in.hinge_rate_mask = odometry_.hinges_observed();
  in.pose = odometry_.pose();
  in.pose_valid = odometry_.valid();
  in.pose_var_rad2 = odometry_.variance_rad2();
  return in;
}

void Firmware::control_cycle(uint32_t now_us) {
  const uint32_t start_us = board_->micros();
  update_timing(now_us);
  if (params_.generation() != params_seen_) apply_params();
  const RobotState before = state();
  const uint32_t faults_before = faults();
  update_odometry(now_us);
  end_timed_motion(now_us);
  check_encoder_steps();
  if (health_due_) update_health(now_us);  // not judged between cycles (a bus still busy): now
  health_due_ = true;
  controller_.cycle(gather_input(now_us), out_);
  send_outputs(now_us);
  encoders_.start_cycle(now_us);
  chain_prepared_ = false;
  report_changes(now_us, before, faults_before);
  link_.on_control_cycle(now_us);
  ++loop_.cycles;
  loop_.exec_last_us = board_->micros() - start_us;
  if (loop_.exec_last_us > loop_.exec_max_us) loop_.exec_max_us = loop_.exec_last_us;
}

// The wheel speeds as the Roboclaw bus last read them (during the previous
// cycle), before this cycle's start_cycle() begins new reads, with the hinge
// angles read in the same cycle, integrated over the time since the last
// cycle; then the encoders are checked against the hinge rates the wheels
// measured, while reconfiguring (moving, the floor's pull on the chain is as
// large as a hinge's correction: hinge_check.h). The fit of those readings
// (usable blocks, block twists, the chain least squares: ~25k AVR cycles)
// depends on nothing that changes once both buses are done, so the main loop
// makes it then (fit_wheels(), poll()); only when a bus was still busy at the
// tick is it made here.
void Firmware::update_odometry(uint32_t now_us) {
  if (!fit_ready_) fit_wheels(now_us);  // not made between cycles (a bus still busy): now
  fit_ready_ = false;                   // the next cycle's readings are new
  float theta_rad[kHingeCount];
  uint8_t encoder_ok = 0;
  for (uint8_t h = 0; h < kHingeCount; ++h) {
    theta_rad[h] = encoders_.angle_rad(h);
    if (encoders_.valid(h)) encoder_ok = static_cast<uint8_t>(encoder_ok | (1u << h));
  }
  const uint32_t before_us = odometry_.pose_time_us();
  const float step_s = odometry_.integrate(fit_, now_us);
  // The same interval in seconds as the odometry's step, converted once: float(int32) and
  // float(uint32) of one positive count are one float. With no step (+0) it is converted here.
  const float dt_s = fbits::bits_of(step_s) != 0 ? step_s : static_cast<float>(now_us - before_us) * 1.0e-6f;
  uint8_t jumped = 0;
  for (uint8_t h = 0; h < kHingeCount; ++h) {
    if (encoders_.fault_bits(h) & kHingeFaultJump) jumped = static_cast<uint8_t>(jumped | (1u << h));
  }
  const bool fresh = odometry_.chain_fresh();
  hinge_check_.update(theta_rad, encoder_ok, odometry_.hinge_rate_rad_s(), fresh ? odometry_.hinges_observed() : 0,
                      dt_s, hinge_motion(), body_motion(), jumped, driven_hinges());
}

// What the encoder cross-check compares (hinge_check.h): reshaping, locomoting with the
// shape held by the hinge feedback, or nothing.
HingeMotion Firmware::hinge_motion() const {
  if (state() == RobotState::kReconfiguring) return HingeMotion::kReshaping;
  if (state() == RobotState::kLocomoting && controller_.config().move_correct) return HingeMotion::kLocomoting;
  return HingeMotion::kRest;
}

// The hinges a reshape drives now: the paper controller's one at a time (the others held), else all.
uint8_t Firmware::driven_hinges() const {
  const uint8_t active = controller_.active_hinge();
  return active < kHingeCount ? static_cast<uint8_t>(1u << active) : static_cast<uint8_t>(0x7);
}

float Firmware::body_motion() const {
  if (state() != RobotState::kLocomoting) return 0.0f;
  const Twist2 cmd{controller_.motion_vx_m_s(), controller_.motion_vy_m_s(), controller_.motion_omega_rad_s()};
  return body_motion_rad_s(cmd, controller_.config().geom.block_size_m);
}

// The odometry's fit of the wheel readings the cycle at tick_us integrates, with the hinge
// angles read for it; the readings' ages count to that tick.
void Firmware::fit_wheels(uint32_t tick_us) {
  const uint32_t now_us = tick_us;
  const ControllerConfig& cfg = controller_.config();
  // Each controller's reading age and presence once (8, not 16 times), then the wheels.
  uint32_t age_us[kRoboclawMax];
  const uint8_t missing = roboclaw_.missing_mask();
  uint8_t present = 0;
  for (uint8_t c = 0, bit = 1; c < kRoboclawMax; ++c, bit = static_cast<uint8_t>(bit << 1)) {
    age_us[c] = roboclaw_.measurement_age_us(c, now_us);
    if ((missing & bit) == 0) present = static_cast<uint8_t>(present | bit);
  }
  WheelSample sample;
  for (uint8_t w = 0; w < kWheelCount; ++w) {
    const WheelRoute& r = cfg.route[w];
    const bool driven = r.sign != 0 && r.controller < kRoboclawMax;
    sample.measured_qpps[w] = driven ? roboclaw_.measured_qpps(r.controller, r.channel) : 0;
    sample.age_us[w] = driven ? age_us[r.controller] : 0xFFFFFFFFu;
    sample.present[w] = driven && ((present >> r.controller) & 1u) != 0;
  }
  float theta_rad[kHingeCount];
  for (uint8_t h = 0; h < kHingeCount; ++h) theta_rad[h] = encoders_.angle_rad(h);
  odometry_.fit(sample, theta_rad, &fit_);
  fit_ready_ = true;
}

// The Roboclaws' health readings against the speeds the last cycle sent (out_ still holds them; they
// drove the wheels only if that cycle was moving, i.e. the state before this cycle runs).
void Firmware::update_health(uint32_t now_us) {
  health_.update(roboclaw_, controller_.config().route, out_.speed_qpps, moving(), now_us, 2u * period_us());
  if (health_.take_warning()) {
    event(proto::EventCode::kBatteryWarning, proto::EventLevel::kWarning,
          static_cast<int32_t>(health_.battery_dv()) * 100,
          static_cast<int32_t>(roboclaw_.first_address() + health_.battery_controller()));
  }
}

void Firmware::send_outputs(uint32_t now_us) {
  // The controller zeroes the output outside RECONFIGURING/LOCOMOTING; the
  // explicit stop makes FAULT/ESTOP independent of that.
  if (!moving()) {
    roboclaw_.stop_all();
  } else if (hinge_check_.rechecking_mask() != 0) {
    // A hinge under re-check (hinge_check.h): the same motion, slower, until it is decided.
    int32_t slowed[kRoboclawCount][kRoboclawChannelCount];
    for (uint8_t c = 0; c < kRoboclawCount; ++c) {
      for (uint8_t m = 0; m < kRoboclawChannelCount; ++m) {
        slowed[c][m] = out_.speed_qpps[c][m] * kRecheckSpeedNum / (1 << kRecheckSpeedShift);
      }
    }
    roboclaw_.set_speeds(slowed);
  } else {
    roboclaw_.set_speeds(out_.speed_qpps);
  }
  roboclaw_.start_cycle(now_us);
}

void Firmware::event(proto::EventCode code, proto::EventLevel level, int32_t arg0, int32_t arg1) {
  link_.send_event(code, level, arg0, arg1, board_ != nullptr ? board_->micros() : 0);
}

void Firmware::report_changes(uint32_t now_us, RobotState before, uint32_t faults_before) {
  // Walk the raised bits by shifting them down: a variable 32-bit shift is a
  // loop on the AVR, and 32 of them cost ~4.5k cycles every cycle for nothing.
  uint32_t raised = controller_.faults() & ~faults_before & ~info_flags_;
  for (uint8_t bit = 0; raised != 0; ++bit, raised >>= 1) {
    if (raised & 1u) event(proto::EventCode::kFaultRaised, proto::EventLevel::kError, bit, fault_detail(bit));
  }
  EventRecord e;
  while (controller_.pop_event(e)) {
    switch (e.event) {
      case ControllerEvent::kSettled:
        event(proto::EventCode::kSettled, proto::EventLevel::kInfo,
              static_cast<int32_t>(e.detail * (period_us() / kUsPerMs)), 0);
        break;
      case ControllerEvent::kHandBack:
        event(proto::EventCode::kLocomotionAborted, proto::EventLevel::kWarning,
              static_cast<int32_t>(e.detail), 0);
        break;
      case ControllerEvent::kPathRefused:
        event(proto::EventCode::kShapeRefused, proto::EventLevel::kError, static_cast<int32_t>(e.detail), 0);
        break;
      case ControllerEvent::kHostTimeout:
        event(proto::EventCode::kHostTimeout, proto::EventLevel::kError,
              static_cast<int32_t>((now_us - link_.last_valid_frame_us()) / kUsPerMs), 0);
        break;
      case ControllerEvent::kMoveWaited:
        event(proto::EventCode::kMoveWaited, proto::EventLevel::kInfo,
              static_cast<int32_t>(e.detail * (period_us() / kUsPerMs)), 0);
        break;
      case ControllerEvent::kNone:
        break;
    }
  }
  if (state() != before) {
    event(proto::EventCode::kStateChanged, proto::EventLevel::kInfo, static_cast<int32_t>(state()),
          static_cast<int32_t>(before));
  }
  reported_state_ = state();
  reported_faults_ = faults();
}

// Which device a health fault is about (the protocol's FAULT_RAISED arg1).
int32_t Firmware::fault_detail(uint8_t bit) const {
  constexpr int32_t kAddressShift = 65536;
  const uint8_t first = roboclaw_.first_address();
  if (bit == static_cast<uint8_t>(proto::FaultBit::kRoboclawError)) {
    const uint8_t errors = roboclaw_.error_mask();
    for (uint8_t c = 0; c < kRoboclawMax; ++c) {
      if ((errors >> c) & 1u) return (first + c) * kAddressShift + roboclaw_.health(c).error_bits;
    }
    return 0;
  }
  if (bit == static_cast<uint8_t>(proto::FaultBit::kBatteryLow)) {
    return (first + health_.battery_controller()) * kAddressShift + static_cast<int32_t>(health_.battery_dv()) * 10;
  }
  if (bit == static_cast<uint8_t>(proto::FaultBit::kWheelStalled)) return health_.stalled_wheel();
  return 0;
}

uint32_t Firmware::faults() const {
  uint32_t f = controller_.faults() | info_flags_;
  if (below_one(out_.scale)) f |= proto::mask_of(proto::FaultBit::kWheelSaturated);
  return f;
}

// ---------------------------------------------------------------- App: commands

Status Firmware::set_shape(const float theta_rad[3]) {
  const RobotState before = state();
  const Status s = controller_.set_shape(theta_rad, config_.path_inline_samples);
  if (s == Status::kCollision) {
    event(proto::EventCode::kShapeRefused, proto::EventLevel::kError, static_cast<int32_t>(s), 0);
  }
  if (board_ != nullptr) report_changes(board_->micros(), before, faults());
  return s;
}

Status Firmware::set_motion(float v_m_s, float phi_rad, float omega_rad_s, uint32_t duration_ms) {
  if (duration_ms > kMaxMotionDurationMs) return Status::kOutOfRange;
  const RobotState before = state();
  const Status s = controller_.set_motion(v_m_s, phi_rad, omega_rad_s);
  if (s == Status::kOk) {
    // A new motion replaces the last one's end, timed or not.
    motion_duration_ms_ = duration_ms;
    if (board_ != nullptr) motion_end_us_ = board_->micros() + duration_ms * 1000u;
  }
  if (board_ != nullptr) report_changes(board_->micros(), before, faults());
  return s;
}

// A timed motion ends here whatever the host does: a shape sent meanwhile, a hand-back to
// reconfiguring, or no host at all. The stop holds the shape reached, as the host's stop would.
void Firmware::end_timed_motion(uint32_t now_us) {
  if (motion_duration_ms_ == 0 || !time_reached(now_us, motion_end_us_)) return;
  const uint32_t duration_ms = motion_duration_ms_;
  motion_duration_ms_ = 0;
  const RobotState before = state();
  controller_.stop();
  event(proto::EventCode::kMotionEnded, proto::EventLevel::kInfo, static_cast<int32_t>(duration_ms), 0);
  report_changes(now_us, before, faults());
}

Status Firmware::stop() {
  motion_duration_ms_ = 0;
  const RobotState before = state();
  const Status s = controller_.stop();
  if (board_ != nullptr) report_changes(board_->micros(), before, faults());
  return s;
}

Status Firmware::estop() {
  motion_duration_ms_ = 0;
  const RobotState before = state();
  roboclaw_.stop_all();  // the very next command 37 carries zeros
  const Status s = controller_.estop();
  if (before != RobotState::kEstop) event(proto::EventCode::kEstop, proto::EventLevel::kWarning, 0, 0);
  if (board_ != nullptr) report_changes(board_->micros(), before, faults());
  return s;
}

Status Firmware::clear_fault() {
  motion_duration_ms_ = 0;  // a motion a fault or e-stop ended does not come back to be stopped
  const RobotState before = state();
  const uint32_t cleared = faults();
  encoders_.clear_faults();  // the next good reading is the new jump reference
  const Status s = controller_.clear();
  if (s == Status::kOk) {
    info_flags_ = 0;
    health_.forget_stall();
    loop_.late_in_row = 0;
    event(proto::EventCode::kFaultsCleared, proto::EventLevel::kInfo, static_cast<int32_t>(cleared), 0);
  }
  if (board_ != nullptr) report_changes(board_->micros(), before, faults());
  return s;
}

Status Firmware::reset_pose(float x_m, float y_m, float heading_rad) {
  if (!isfinite(x_m) || !isfinite(y_m) || !isfinite(heading_rad)) return Status::kNotFinite;
  odometry_.reset(Pose2{x_m, y_m, heading_rad}, board_ != nullptr ? board_->micros() : 0);
  return Status::kOk;
}

Status Firmware::external_pose(float x_m, float y_m, float heading_rad, uint32_t time_us) {
  PoseCorrection c{};
  const Status s = odometry_.fuse(Pose2{x_m, y_m, heading_rad}, time_us,
                                  board_ != nullptr ? board_->micros() : 0, &c);
  // A first fix moves the estimate into the localisation frame: a move in
  // progress keeps its trajectory, expressed in the new frame.
  if (s == Status::kOk && c.fused && c.reframe) controller_.reframe_pose(c);
  return s;
}

// ---------------------------------------------------------------- App: reports

void Firmware::fill_hello(proto::Hello& out) {
  for (uint8_t i = 0; i < 3; ++i) out.fw_version[i] = kFirmwareVersion[i];
  out.build_id = static_cast<uint32_t>(HTETRO_BUILD_ID);
  out.param_table_hash = param_table_hash();
  out.reset_cause = static_cast<uint8_t>(reset_cause_);
  out.state = static_cast<uint8_t>(state());
  out.param_count = kParamCount;
  out.control_period_us = period_us();
}

void Firmware::fill_heartbeat(proto::Heartbeat& out) {
  out.time_us = board_ != nullptr ? board_->micros() : 0;
  out.state = static_cast<uint8_t>(state());
  out.faults = faults();
}

void Firmware::fill_telemetry(proto::Telemetry& out) {
  out.time_us = board_ != nullptr ? board_->micros() : 0;
  out.cycle = loop_.cycles;
  out.state = static_cast<uint8_t>(state());
  out.faults = faults();
  const ControllerConfig& cfg = controller_.config();
  for (uint8_t h = 0; h < kHingeCount; ++h) {
    out.theta_rad[h] = controller_.theta_rad()[h];
    out.theta_target_rad[h] = controller_.has_target() ? controller_.target_rad()[h] : out.theta_rad[h];
  }
  // Block 1 in its own frame: the locomotion command (it never moves while reconfiguring).
  const bool loco = state() == RobotState::kLocomoting;
  out.block1_twist_cmd[0] = loco ? controller_.motion_vx_m_s() : 0.0f;
  out.block1_twist_cmd[1] = loco ? controller_.motion_vy_m_s() : 0.0f;
  out.block1_twist_cmd[2] = loco ? controller_.motion_omega_rad_s() : 0.0f;
  const Pose2& pose = odometry_.pose();
  out.odom_x_m = pose.x_m;
  out.odom_y_m = pose.y_m;
  out.odom_heading_rad = pose.heading_rad;
  out.odom_flags = odometry_.flags();
  // Both wheel arrays in the wheel's own sense (wiring sign taken out), block-major. One pass over the
  // routes with the two tables read in place (no call a wheel: ~90 cycles a wheel on the AVR, ~210 before).
  const int32_t* measured = roboclaw_.measured_table();
  for (uint8_t w = 0; w < kWheelCount; ++w) {
    const WheelRoute& r = cfg.route[w];
    if (r.sign == 0) {
      out.wheel_cmd_qpps[w] = saturate_i16(own_sense_qpps(out_, cfg, w));
      out.wheel_meas_qpps[w] = 0;
    } else {
      out.wheel_cmd_qpps[w] = own_sense_i16(out_.speed_qpps[r.controller][r.channel], r.sign);
      out.wheel_meas_qpps[w] = r.controller < kRoboclawMax && r.channel < kRoboclawChannels
                                   ? own_sense_i16(measured[r.controller * kRoboclawChannels + r.channel], r.sign)
                                   : 0;
    }
  }
  out.loop_last_us = loop_.exec_last_us;
  out.loop_max_us = loop_.exec_max_us;
  out.overruns = loop_.overruns;
  const BusStats* bus[2] = {&roboclaw_.stats(), &encoders_.stats()};
  for (uint8_t b = 0; b < 2; ++b) {
    out.bus_transactions[b] = bus[b]->transactions;
    out.bus_crc_errors[b] = bus[b]->crc_errors;
    out.bus_timeouts[b] = bus[b]->timeouts;
  }
  const uint16_t battery_dv = health_.battery_dv();
  out.battery_dv = static_cast<uint8_t>(battery_dv > 0xFFu ? 0xFFu : battery_dv);
  out.rc_error_mask = roboclaw_.error_mask();
  out.stalled_wheel = health_.stalled_wheel();
}

// ---------------------------------------------------------------- App: parameters

Status Firmware::param_info(uint8_t index, proto::ParamInfo& out) {
  ParamInfo row;
  if (!htetro::param_info(index, row)) return Status::kNoSuchItem;
  out.type = static_cast<uint8_t>(wire_type(row.type));
  out.value = params_.get(static_cast<ParamId>(index));
  out.default_value = row.def;
  out.min_value = row.min;
  out.max_value = row.max;
  copy_text(out.name, sizeof(out.name), row.name, sizeof(row.name));
  copy_text(out.unit, sizeof(out.unit), row.unit, sizeof(row.unit));
  return Status::kOk;
}

Status Firmware::param_get(uint8_t index, float* value, proto::ParamType* type) {
  ParamInfo row;
  if (!htetro::param_info(index, row)) return Status::kNoSuchItem;
  *value = params_.get(static_cast<ParamId>(index));
  *type = wire_type(row.type);
  return Status::kOk;
}

Status Firmware::param_set(uint8_t index, float value, float* in_force) {
  // Recalibrating an encoder under a moving robot would make the hinges jump; a new geometry or
  // wheel map would change the wheel speeds of the motion under way.
  if ((is_encoder_param(index) || is_geometry_param(index)) && moving()) return Status::kBusy;
  const Status s = params_.set(index, value);
  if (s != Status::kOk) return s;
  *in_force = params_.get(static_cast<ParamId>(index));
  if (is_encoder_param(index)) begin_encoders();
  apply_params();
  return Status::kOk;
}

Status Firmware::param_save() {
  if (board_ == nullptr) return Status::kBusy;
  // An EEPROM save stalls the loop for up to a second (3.4 ms a byte): never while the
  // wheels are driven, or the Roboclaws' serial failsafe and the host RX buffer overflow.
  if (moving()) return Status::kBusy;
  const Status s = params_.save(board_->eeprom());
  if (s == Status::kOk) event(proto::EventCode::kParamsSaved, proto::EventLevel::kInfo, 0, 0);
  return s;
}

Status Firmware::param_load() {
  if (board_ == nullptr) return Status::kBusy;
  if (moving()) return Status::kBusy;
  Params loaded;
  const ParamLoad result = loaded.load(board_->eeprom());
  if (result != ParamLoad::kLoaded && result != ParamLoad::kMerged) return Status::kStorageCorrupt;
  params_ = loaded;
  begin_encoders();
  apply_params();
  event(proto::EventCode::kParamsLoaded, proto::EventLevel::kInfo, 0, 0);
  return Status::kOk;
}

// ---------------------------------------------------------------- App: bus scan

namespace {
constexpr uint8_t kScanEncoderFirst = kRoboclawMax;  // devices 8..10: hinge encoders 1..3
}  // namespace

Status Firmware::scan(uint8_t device, proto::ScanResult& out) {
  if (device >= kScanEncoderFirst + kHingeCount) return Status::kOutOfRange;
  if (moving()) return Status::kBusy;
  out.device = device;
  if (device >= kScanEncoderFirst) {
    const uint8_t h = static_cast<uint8_t>(device - kScanEncoderFirst);
    EncoderConfig ec;
    make_encoder_config(params_, ec);
    out.done = 1;
    out.present = encoders_.valid(h) ? 1 : 0;
    out.address = ec.address[h];
    out.angle_rad = encoders_.angle_rad(h);
    return Status::kOk;
  }
  out.address = static_cast<uint8_t>(roboclaw_.first_address() + device);
  const bool mine = roboclaw_.scan_controller() == device;
  if (!(mine && roboclaw_.scan_done())) {
    // Not this device's finished scan: start one, unless one runs (its own goes on; another's ends
    // within a cycle, and the host asks again).
    if (!roboclaw_.scan_running()) roboclaw_.start_scan(device);
    out.done = 0;
    return Status::kOk;
  }
  out.done = 1;
  out.present = roboclaw_.scan_present() ? 1 : 0;
  if (out.present) {
    const RoboclawHealth& h = roboclaw_.health(device);
    out.battery_dv = h.battery_dv;
    out.error_bits = h.error_bits;
    out.temp_c = h.temp_c;
    out.current_da[0] = h.current_da[0];
    out.current_da[1] = h.current_da[1];
  }
  scanned_present_ = out.present != 0;
  roboclaw_.end_scan();  // handed over once; the version stays until the next scan starts
  return Status::kOk;
}

Status Firmware::scan_version(uint8_t device, proto::ScanVersion& out) {
  if (device >= kRoboclawMax || roboclaw_.scan_controller() != device || !scanned_present_) {
    return Status::kOutOfRange;
  }
  out.device = device;
  copy_text(out.text, sizeof(out.text), roboclaw_.scan_version(), RoboclawBus::kVersionTextMax);
  return Status::kOk;
}

Status Firmware::param_reset() {
  if (moving()) return Status::kBusy;
  params_.reset_defaults();
  begin_encoders();
  apply_params();
  return Status::kOk;
}

}  // namespace htetro
