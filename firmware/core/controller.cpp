// Handlers, selector and state machine. See controller.h and docs/state_machine.md.
#include "controller.h"

#include <math.h>
#include <string.h>

namespace htetro {
namespace {

constexpr float kMsPerS = 1000.0f;

float absf(float v) { return v < 0.0f ? -v : v; }


bool finite3(const float v[kHingeCount]) {
  return isfinite(v[0]) && isfinite(v[1]) && isfinite(v[2]);
}

}  // namespace

// ---------------------------------------------------------------- configuration

bool make_controller_config(const Params& p, ControllerConfig& c) {
  c.geom.block_size_m = p.get(kBlockSizeM);
  c.geom.hinge_side[0] = static_cast<int8_t>(p.get_int(kHinge1Side));
  c.geom.hinge_side[1] = static_cast<int8_t>(p.get_int(kHinge2Side));
  c.geom.hinge_side[2] = static_cast<int8_t>(p.get_int(kHinge3Side));
  c.geom.wheel_radius_m = p.get(kWheelRadiusM);
  c.geom.wheel_distance_m = p.get(kWheelDistM);
  const ParamId gains[kHingeCount][3] = {
      {kPid1Kp, kPid1Ki, kPid1Kd}, {kPid2Kp, kPid2Ki, kPid2Kd}, {kPid3Kp, kPid3Ki, kPid3Kd}};
  for (uint8_t h = 0; h < kHingeCount; ++h) {
    c.gains[h].kp = p.get(gains[h][0]);
    c.gains[h].ki = p.get(gains[h][1]);
    c.gains[h].kd = p.get(gains[h][2]);
  }
  c.rate_max_rad_s = p.get(kRateMaxRadS);
  const float period_ms = p.get(kLoopPeriodMs);
  c.dt_s = period_ms / kMsPerS;
  c.settle_band_rad = p.get(kSettleBandRad);
  // t_T in whole cycles, rounded up: "stayed in the band for at least t_T".
  c.settle_cycles = static_cast<uint16_t>(ceilf(p.get(kSettleMs) / period_ms));
  // A hand-back threshold inside the settle band would flap between the handlers
  // every cycle (settled, yet past the threshold): it is never below the band.
  c.handback_rad = fmaxf(p.get(kHandbackRad), c.settle_band_rad);
  c.simultaneous = p.get_bool(kSimultaneous);
  c.move_correct = p.get_bool(kMoveCorrect);
  c.morph_moving = p.get_bool(kMorphMoving);
  c.path_step_rad = p.get(kPathStepRad);
  c.theta_min_rad = p.get(kThetaMinRad);
  c.theta_max_rad = p.get(kThetaMaxRad);
  c.v_max_m_s = p.get(kVMaxMS);
  c.w_max_rad_s = p.get(kWMaxRadS);
  c.motor_max_rad_s = p.get(kMotorMaxRadS);
  c.wheel_cpr = p.get(kWheelCpr);
  // The encoders get stale_cycles to deliver a first reading, plus one cycle
  // for the reading to arrive (angles come one cycle late).
  c.boot_grace_cycles = static_cast<uint16_t>(p.get_int(kEncStaleCycles) + 1);

  bool ok = decode_hinge_order(p.get(kHingeOrder), c.order);
  uint16_t used = 0;  // bit 2*controller+channel: slot already taken
  for (uint8_t w = 0; w < kWheelCount; ++w) {
    WheelRoute& r = c.route[w];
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
  c.routes_ok = ok && check_geometry(c.geom) == Status::kOk && c.theta_min_rad < c.theta_max_rad;
  return c.routes_ok;
}

// ---------------------------------------------------------------- path check

void PathCheck::start(const float start_rad[kHingeCount], const float target_rad[kHingeCount],
                      const ControllerConfig& config, bool straight) {
  float max_delta = 0.0f;
  for (uint8_t h = 0; h < kHingeCount; ++h) {
    start_[h] = start_rad[h];
    target_[h] = target_rad[h];
    sample_[h] = start_rad[h];
    const float d = absf(target_rad[h] - start_rad[h]);
    if (d > max_delta) max_delta = d;
  }
  count_ = static_cast<uint16_t>(ceilf(max_delta / config.path_step_rad));
  index_ = 0;
  leg_ = 0;
  checked_ = 0;
  straight_ = straight;
  running_ = true;
}

bool PathCheck::next_sample(const ControllerConfig& config) {
  if (straight_) {
    if (index_ >= count_) return false;
    ++index_;
    const float f = static_cast<float>(index_) / static_cast<float>(count_);
    for (uint8_t h = 0; h < kHingeCount; ++h) sample_[h] = start_[h] + (target_[h] - start_[h]) * f;
    return true;
  }
  // Paper mode: one hinge at a time, in order, the others where they are.
  while (leg_ < kHingeCount) {
    const uint8_t h = config.order[leg_];
    const float remaining = target_[h] - sample_[h];
    if (absf(remaining) > 0.0f) {
      const float step = absf(remaining) < config.path_step_rad
                             ? remaining
                             : (remaining > 0.0f ? config.path_step_rad : -config.path_step_rad);
      sample_[h] += step;
      if (absf(target_[h] - sample_[h]) < 1.0e-6f) sample_[h] = target_[h];
      return true;
    }
    ++leg_;
  }
  return false;
}

Status PathCheck::advance(const ControllerConfig& config, uint16_t max_samples) {
  for (uint16_t n = 0; running_ && n < max_samples; ++n) {
    if (!next_sample(config)) {
      running_ = false;
      break;
    }
    ++checked_;
    bool hit = false;
    // Samples stay inside [start, target], both already range-checked.
    const Status s = collides(config.geom, sample_, &hit);
    if (s != Status::kOk || hit) {
      running_ = false;
      return Status::kCollision;
    }
  }
  return Status::kOk;
}

// ---------------------------------------------------------------- controller

Controller::Controller() {
  Params defaults;
  configure(defaults);
  for (uint8_t i = 0; i < kEventQueue; ++i) events_[i] = EventRecord{ControllerEvent::kNone, 0};
}

void Controller::configure(const Params& params) {
  make_controller_config(params, config_);
  chain_valid_ = false;  // the geometry may have changed
}

Status Controller::command_allowed() const {
  if (state_ == RobotState::kFault || state_ == RobotState::kEstop) return Status::kFaulted;
  if (state_ == RobotState::kBoot || !theta_known_) return Status::kBusy;
  return Status::kOk;
}

Status Controller::set_shape(const float target_rad[kHingeCount], uint16_t inline_samples) {
  if (!finite3(target_rad)) return Status::kNotFinite;
  for (uint8_t h = 0; h < kHingeCount; ++h) {
    if (target_rad[h] < config_.theta_min_rad || target_rad[h] > config_.theta_max_rad) {
      return Status::kOutOfRange;
    }
  }
  const Status allowed = command_allowed();
  if (allowed != Status::kOk) return allowed;
  bool hit = false;
  const Status s = collides(config_.geom, target_rad, &hit);
  if (s != Status::kOk) return s;
  if (hit) return Status::kCollision;

  // Morph on the move: the path is the straight line the morph's rates follow.
  const bool morph = config_.morph_moving && state_ == RobotState::kLocomoting;
  PathCheck check;
  check.start(theta_rad_, target_rad, config_, morph || config_.simultaneous);
  if (check.advance(config_, inline_samples) != Status::kOk) return Status::kCollision;
  if (morph) {
    stage_morph(check);
    return Status::kOk;
  }

  path_ = check;
  for (uint8_t h = 0; h < kHingeCount; ++h) {
    target_rad_[h] = target_rad[h];
    settle_[h] = 0;
  }
  has_target_ = true;
  reset_pids();
  if (state_ == RobotState::kReconfiguring) {
    // A re-target: enter() would return early, but the run to the new target starts now, so
    // Settled reports its own duration and paper mode begins again from the first hinge.
    reconfig_cycles_ = 0;
    active_hinge_ = kHingeCount;
  }
  enter(RobotState::kReconfiguring);
  return Status::kOk;
}

Status Controller::set_motion(float v_m_s, float phi_rad, float omega_rad_s) {
  if (!isfinite(v_m_s) || !isfinite(phi_rad) || !isfinite(omega_rad_s)) return Status::kNotFinite;
  if (absf(v_m_s) > config_.v_max_m_s || absf(omega_rad_s) > config_.w_max_rad_s) {
    return Status::kOutOfRange;
  }
  const Status allowed = command_allowed();
  if (allowed != Status::kOk) return allowed;
  if (v_m_s == 0.0f && omega_rad_s == 0.0f) {
    // Stopped half-way through a morph, the target is dropped: reaching it later
    // from where the hinges stopped would take a path nobody checked.
    const bool mid_morph = morphing_;
    motion_active_ = false;
    if (state_ == RobotState::kLocomoting) enter(RobotState::kIdle);
    if (mid_morph) drop_targets();
    return Status::kOk;
  }
  v_m_s_ = v_m_s;
  phi_rad_ = phi_rad;
  omega_rad_s_ = omega_rad_s;
  v1x_m_s_ = v_m_s * static_cast<float>(cosf(phi_rad));
  v1y_m_s_ = v_m_s * static_cast<float>(sinf(phi_rad));
  motion_active_ = true;
  if (!has_target_) {
    // Hold the shape the robot has now; it is settled by definition.
    for (uint8_t h = 0; h < kHingeCount; ++h) {
      target_rad_[h] = theta_rad_[h];
      settle_[h] = config_.settle_cycles;
    }
    has_target_ = true;
  }
  // The selector decides between the handlers at the next cycle.
  if (state_ == RobotState::kIdle) enter(RobotState::kReconfiguring);
  return Status::kOk;
}

Status Controller::stop() {
  if (state_ == RobotState::kReconfiguring || state_ == RobotState::kLocomoting) {
    enter(RobotState::kIdle);
  }
  drop_targets();
  return Status::kOk;
}

Status Controller::estop() {
  enter(RobotState::kEstop);
  drop_targets();
  return Status::kOk;
}

Status Controller::clear() {
  const uint32_t persisting = live_faults_ & kFaultPersistentMask;
  if (persisting != 0) {
    // The cause is still there: stay (an e-stop with a live fault becomes FAULT).
    faults_ |= persisting;
    if (state_ == RobotState::kEstop) enter(RobotState::kFault);
    return Status::kFaulted;
  }
  // Transient causes (a jump, late cycles, the host timeout) are over once seen.
  faults_ = 0;
  // A fault or e-stop during start-up returns to BOOT, which finishes it.
  if (state_ == RobotState::kFault || state_ == RobotState::kEstop) {
    enter(booted_ ? RobotState::kIdle : RobotState::kBoot);
  }
  return Status::kOk;
}

bool Controller::background(uint16_t max_samples) {
  if (!path_.running()) return false;
  const bool refused = path_.advance(config_, max_samples) != Status::kOk;
  if (refused) push_event(ControllerEvent::kPathRefused, static_cast<uint32_t>(Status::kCollision));
  if (morph_pending_) {
    // A refused morph changes nothing: the robot keeps moving in its shape.
    if (refused) {
      morph_pending_ = false;
    } else if (!path_.running()) {
      begin_morph();
    }
    return path_.running();
  }
  if (refused) {
    drop_targets();
    if (state_ == RobotState::kReconfiguring) enter(RobotState::kIdle);
  }
  return path_.running();
}

// ---------------------------------------------------------------- morph while moving

void Controller::stage_morph(const PathCheck& check) {
  path_ = check;
  morph_pending_ = true;
  if (!path_.running()) begin_morph();  // checked whole inside the command
}

void Controller::begin_morph() {
  for (uint8_t h = 0; h < kHingeCount; ++h) {
    target_rad_[h] = path_.target_rad()[h];
    morph_start_rad_[h] = path_.start_rad()[h];
    settle_[h] = 0;
  }
  has_target_ = true;
  morph_pending_ = false;
  morphing_ = true;
  reconfig_cycles_ = 0;
  reset_pids();
}

void Controller::end_morph() {
  morph_pending_ = false;
  morphing_ = false;
}

// The morph's hand-back measure (in place of the error to the target, which is
// large by intent): how far each hinge is from the nearest point of the checked
// straight line start..target. Leaving that line by more than handback_rad
// means the hinges are where no collision check looked. Returns the first such
// hinge, kHingeCount when none.
uint8_t Controller::off_path_hinge() const {
  float delta_rad[kHingeCount];
  float len2 = 0.0f;
  float along = 0.0f;
  for (uint8_t h = 0; h < kHingeCount; ++h) {
    delta_rad[h] = target_rad_[h] - morph_start_rad_[h];
    len2 += delta_rad[h] * delta_rad[h];
    along += (theta_rad_[h] - morph_start_rad_[h]) * delta_rad[h];
  }
  // Fraction of the line covered, clamped to the segment; a zero-length line is
  // its target (the plain error rule).
  float f = len2 > 0.0f ? along / len2 : 1.0f;
  f = f < 0.0f ? 0.0f : (f > 1.0f ? 1.0f : f);
  for (uint8_t h = 0; h < kHingeCount; ++h) {
    const float on_line_rad = morph_start_rad_[h] + f * delta_rad[h];
    if (absf(theta_rad_[h] - on_line_rad) > config_.handback_rad) return h;
  }
  return kHingeCount;
}

void Controller::morph_cycle(const float error_rad[kHingeCount], ControllerOutput& out) {
  ++reconfig_cycles_;
  if (all_settled()) {
    push_event(ControllerEvent::kSettled, reconfig_cycles_);
    end_morph();
    reset_pids();
    locomote(error_rad, out);
    return;
  }
  const uint8_t off = off_path_hinge();
  if (off < kHingeCount) {
    hand_back(off, error_rad, out);
    return;
  }
  Twist2 twists[kBlockCount];
  if (locomotion_twists_now(error_rad, twists, true)) drive(twists, out);
}

bool Controller::pop_event(EventRecord& out) {
  if (event_count_ == 0) return false;
  out = events_[event_head_];
  event_head_ = static_cast<uint8_t>((event_head_ + 1) % kEventQueue);
  --event_count_;
  return true;
}

void Controller::push_event(ControllerEvent event, uint32_t detail) {
  if (event_count_ == kEventQueue) {  // keep the newest: drop the oldest
    event_head_ = static_cast<uint8_t>((event_head_ + 1) % kEventQueue);
    --event_count_;
  }
  events_[(event_head_ + event_count_) % kEventQueue] = EventRecord{event, detail};
  ++event_count_;
}

void Controller::enter(RobotState next) {
  if (next == state_) return;
  state_ = next;
  if (next != RobotState::kLocomoting) end_morph();
  reset_pids();
  reconfig_cycles_ = 0;
  active_hinge_ = kHingeCount;
  if (next != RobotState::kReconfiguring && next != RobotState::kLocomoting) path_.cancel();
}

void Controller::drop_targets() {
  has_target_ = false;
  motion_active_ = false;
  path_.cancel();
  for (uint8_t h = 0; h < kHingeCount; ++h) settle_[h] = 0;
}

void Controller::reset_pids() {
  for (uint8_t h = 0; h < kHingeCount; ++h) {
    pid_[h].reset();
    rate_cmd_rad_s_[h] = 0.0f;
  }
}

void Controller::update_faults(const ControllerInput& in) {
  uint32_t live = 0;
  const bool booting = state_ == RobotState::kBoot;
  // While booting the encoders get a grace period for their first readings.
  if (!booting || boot_cycles_ > config_.boot_grace_cycles) {
    live |= static_cast<uint32_t>(in.hinge_invalid_mask & 0x7u)
            << static_cast<uint8_t>(proto::FaultBit::kHinge1Stale);
  }
  live |= static_cast<uint32_t>(in.hinge_jump_mask & 0x7u)
          << static_cast<uint8_t>(proto::FaultBit::kHinge1Implausible);
  if (in.roboclaw_ready) {
    live |= static_cast<uint32_t>(in.roboclaw_missing_mask)
            << static_cast<uint8_t>(proto::FaultBit::kRoboclaw80Missing);
  }
  if (in.overrun_fault) live |= kFaultOverrun;
  // The host link matters only while something moves (the host may be away in IDLE).
  if (in.host_timeout && (state_ == RobotState::kReconfiguring || state_ == RobotState::kLocomoting)) {
    live |= kFaultHostTimeout;
    push_event(ControllerEvent::kHostTimeout, 0);
  }
  live_faults_ = live;
  if (live == 0) return;
  faults_ |= live;
  if (state_ != RobotState::kFault && state_ != RobotState::kEstop) {
    enter(RobotState::kFault);
    drop_targets();
  }
}

void Controller::update_settle(const float error_rad[kHingeCount]) {
  for (uint8_t h = 0; h < kHingeCount; ++h) {
    if (absf(error_rad[h]) <= config_.settle_band_rad) {
      if (settle_[h] < 0xFFFF) ++settle_[h];
    } else {
      settle_[h] = 0;
    }
  }
}

bool Controller::all_settled() const {
  for (uint8_t h = 0; h < kHingeCount; ++h) {
    if (settle_[h] < config_.settle_cycles) return false;
  }
  return true;
}

// PID rates. Paper mode: only the first hinge in the order not yet settled
// moves. Simultaneous (all_hinges): every hinge moves and each one's cap is its
// share of the largest error, so a saturated move is a straight line in angle
// space (the path PathCheck sampled) instead of a staircase.
void Controller::reconfigure_rates(const float error_rad[kHingeCount],
                                   float rate_rad_s[kHingeCount], bool all_hinges) {
  float max_err = 0.0f;
  for (uint8_t h = 0; h < kHingeCount; ++h) {
    rate_rad_s[h] = 0.0f;
    if (absf(error_rad[h]) > max_err) max_err = absf(error_rad[h]);
  }
  if (all_hinges) {
    active_hinge_ = kHingeCount;
    for (uint8_t h = 0; h < kHingeCount; ++h) {
      const float share = max_err > 0.0f ? absf(error_rad[h]) / max_err : 1.0f;
      // A tiny floor keeps the cap valid (> 0) for a hinge with no error.
      const float cap = config_.rate_max_rad_s * (share > 1.0e-3f ? share : 1.0e-3f);
      rate_rad_s[h] = pid_[h].update(error_rad[h], theta_rad_[h], config_.dt_s, config_.gains[h], cap);
    }
    return;
  }
  uint8_t active = kHingeCount;
  for (uint8_t k = 0; k < kHingeCount && active == kHingeCount; ++k) {
    if (settle_[config_.order[k]] < config_.settle_cycles) active = config_.order[k];
  }
  if (active != active_hinge_) reset_pids();  // a hinge starts from a clean integrator
  active_hinge_ = active;
  if (active == kHingeCount) return;
  rate_rad_s[active] = pid_[active].update(error_rad[active], theta_rad_[active], config_.dt_s,
                                           config_.gains[active], config_.rate_max_rad_s);
}

bool Controller::walk_chain_now() {
  // Bitwise: the walk is a pure function of the angles' bits.
  if (chain_valid_ && memcmp(chain_theta_rad_, theta_rad_, sizeof chain_theta_rad_) == 0) return true;
  chain_valid_ = chain_poses(config_.geom, theta_rad_, &chain_) == Status::kOk;
  memcpy(chain_theta_rad_, theta_rad_, sizeof chain_theta_rad_);
  return chain_valid_;
}

bool Controller::reconfiguration_twists_now(Twist2 twists[kBlockCount], bool all_hinges,
                                            const float error_rad[kHingeCount]) {
  float rate[kHingeCount];
  reconfigure_rates(error_rad, rate, all_hinges);
  for (uint8_t h = 0; h < kHingeCount; ++h) rate_cmd_rad_s_[h] = rate[h];
  return walk_chain_now() && reconfiguration_twists(config_.geom, chain_, rate, twists) == Status::kOk;
}

bool Controller::locomotion_twists_now(const float error_rad[kHingeCount], Twist2 twists[kBlockCount],
                                       bool with_hinges) {
  if (!walk_chain_now() ||
      locomotion_twists(config_.geom, chain_, v1x_m_s_, v1y_m_s_, omega_rad_s_, twists) != Status::kOk) {
    return false;
  }
  if (!with_hinges) {
    for (uint8_t h = 0; h < kHingeCount; ++h) rate_cmd_rad_s_[h] = 0.0f;
    return true;
  }
  // Past the paper: superpose the hinge rates (all hinges, straight line in
  // angle space) on the rigid-body motion; drive() then scales all 16 wheels by
  // one factor, which slows both parts alike and keeps the shape.
  Twist2 correction[kBlockCount];
  if (!reconfiguration_twists_now(correction, true, error_rad)) return false;
  return add_twists(twists, correction, twists) == Status::kOk;
}

void Controller::locomote(const float error_rad[kHingeCount], ControllerOutput& out) {
  Twist2 twists[kBlockCount];
  if (locomotion_twists_now(error_rad, twists, config_.move_correct)) drive(twists, out);
}

// LOCOMOTING -> RECONFIGURING (the selector's hand-back). A shape whose path is
// still being checked is dropped (ShapeRefused(Busy)): the robot is no longer
// where that check started. After a morph the way to the target starts off the
// checked line, so it is checked again before anything moves.
void Controller::hand_back(uint8_t hinge, const float error_rad[kHingeCount], ControllerOutput& out) {
  const bool was_morphing = morphing_;
  if (morph_pending_) {
    path_.cancel();
    push_event(ControllerEvent::kPathRefused, static_cast<uint32_t>(Status::kBusy));
  }
  enter(RobotState::kReconfiguring);
  push_event(ControllerEvent::kHandBack, hinge + 1u);
  if (was_morphing) {
    path_.start(theta_rad_, target_rad_, config_, config_.simultaneous);
    return;  // wheels at zero until the path is clear
  }
  Twist2 twists[kBlockCount];
  if (reconfiguration_twists_now(twists, config_.simultaneous, error_rad)) drive(twists, out);
}

void Controller::zero(ControllerOutput& out) {
  for (uint8_t w = 0; w < kWheelCount; ++w) out.wheel_rad_s[w] = 0.0f;
  for (uint8_t c = 0; c < kRoboclawCount; ++c) {
    for (uint8_t ch = 0; ch < kRoboclawChannelCount; ++ch) out.speed_qpps[c][ch] = 0;
  }
  out.scale = 1.0f;
}

void Controller::drive(const Twist2 twists[kBlockCount], ControllerOutput& out) {
  zero(out);
  if (!config_.routes_ok || all_wheel_speeds(config_.geom, twists, out.wheel_rad_s) != Status::kOk) {
    zero(out);
    return;
  }
  out.scale = scale_to_limit(out.wheel_rad_s, config_.motor_max_rad_s);
  for (uint8_t w = 0; w < kWheelCount; ++w) {
    const WheelRoute& r = config_.route[w];
    if (r.sign == 0) continue;  // not driven
    out.speed_qpps[r.controller][r.channel] =
        wheel_rad_s_to_qpps(out.wheel_rad_s[w], config_.wheel_cpr, r.sign);
  }
}

void Controller::cycle(const ControllerInput& in, ControllerOutput& out) {
  zero(out);
  if (finite3(in.theta_rad)) {
    for (uint8_t h = 0; h < kHingeCount; ++h) theta_rad_[h] = in.theta_rad[h];
    theta_known_ = theta_known_ || in.hinge_invalid_mask == 0;
  }
  if (state_ == RobotState::kBoot) ++boot_cycles_;
  update_faults(in);

  float error_rad[kHingeCount] = {0.0f, 0.0f, 0.0f};
  if (has_target_) {
    for (uint8_t h = 0; h < kHingeCount; ++h) error_rad[h] = target_rad_[h] - theta_rad_[h];
    update_settle(error_rad);
  }

  Twist2 twists[kBlockCount];
  switch (state_) {
    case RobotState::kBoot:
      if (in.roboclaw_ready && in.hinge_invalid_mask == 0 && live_faults_ == 0) {
        booted_ = true;
        enter(RobotState::kIdle);
      }
      return;
    case RobotState::kReconfiguring:
      if (path_.running()) return;  // nothing moves before the path is known clear
      ++reconfig_cycles_;
      if (all_settled()) {
        push_event(ControllerEvent::kSettled, reconfig_cycles_);
        if (motion_active_) {
          enter(RobotState::kLocomoting);
          locomote(error_rad, out);
        } else {
          enter(RobotState::kIdle);
        }
        return;
      }
      if (reconfiguration_twists_now(twists, config_.simultaneous, error_rad)) drive(twists, out);
      return;
    case RobotState::kLocomoting:
      if (morphing_) {
        morph_cycle(error_rad, out);
        return;
      }
      for (uint8_t h = 0; h < kHingeCount; ++h) {
        if (absf(error_rad[h]) > config_.handback_rad) {
          hand_back(h, error_rad, out);
          return;
        }
      }
      locomote(error_rad, out);
      return;
    case RobotState::kIdle:
    case RobotState::kFault:
    case RobotState::kEstop:
      return;  // every wheel at zero
  }
}

}  // namespace htetro
