// The state machine, the selector and the handlers. See controller.h and docs/state_machine.md.
#include "controller.h"

#include <math.h>
#include <string.h>

#include "config.h"
#include "float_bits.h"
#include "morph.h"
#include "wheel_output.h"

namespace htetro {
namespace {

bool finite3(const float v[kHingeCount]) { return isfinite(v[0]) && isfinite(v[1]) && isfinite(v[2]); }

// Transitions that keep the motion and its feedback going: a new shape's path
// checked while moving (from LOCOMOTING, or from a morph under way), and back
// to LOCOMOTING when that path is refused (the robot keeps moving in its shape).
bool keeps_feedback(Phase from, Phase to) {
  if (to == Phase::kMorphChecking) return from == Phase::kLocomoting || from == Phase::kMorphing;
  return from == Phase::kMorphChecking && to == Phase::kLocomoting;
}

}  // namespace

RobotState state_of(Phase phase) {
  switch (phase) {
    case Phase::kBoot: return RobotState::kBoot;
    case Phase::kIdle: return RobotState::kIdle;
    case Phase::kCheckingPath:
    case Phase::kReshaping: return RobotState::kReconfiguring;
    case Phase::kLocomoting:
    case Phase::kMorphChecking:
    case Phase::kMorphing: return RobotState::kLocomoting;
    case Phase::kFault: return RobotState::kFault;
    case Phase::kEstop: return RobotState::kEstop;
  }
  return RobotState::kFault;
}

Controller::Controller() {
  Params defaults;
  configure(defaults);
}

void Controller::configure(const Params& params) {
  make_controller_config(params, config_);
  counter_.configure(config_.motor_lag);
  chain_.invalidate();  // the geometry may have changed
  fast_.configure();    // and the reference's delay
}

Status Controller::command_allowed() const {
  if (phase_ == Phase::kFault || phase_ == Phase::kEstop) return Status::kFaulted;
  if (phase_ == Phase::kBoot || !theta_known_) return Status::kBusy;
  return Status::kOk;
}

// The path a shape change takes: planned around a collision (fast), else the
// paper's hinge-by-hinge path, or the straight line (simultaneous, a morph).
PathMode Controller::path_mode(bool morph) const {
  if (fast()) return PathMode::kPlanned;
  return morph || config_.simultaneous ? PathMode::kStraightOnly : PathMode::kHingeByHinge;
}

// ---------------------------------------------------------------- host commands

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

  // Morph on the move: the path is a straight line (paper) or planned (fast).
  const bool morph = config_.morph_moving && state() == RobotState::kLocomoting;
  PathCheck check;
  check.start(theta_rad_, target_rad, config_.path, path_mode(morph));
  if (check.advance(config_.geom, config_.path, inline_samples) != Status::kOk) return Status::kCollision;
  if (morph) {
    stage_morph(check);
    return Status::kOk;
  }

  // A reconfiguration from rest holds block 1 where it begins (a re-target keeps
  // the place the first one began at; a move's hand-back, its paused reference).
  if (phase_ == Phase::kIdle) hold_.cancel();
  path_ = check;
  for (uint8_t h = 0; h < kHingeCount; ++h) {
    target_rad_[h] = target_rad[h];
    settle_[h] = 0;
  }
  has_target_ = true;
  // A re-target while reconfiguring starts its run afresh too (restart), so Settled reports
  // its own duration and paper mode begins again from the first hinge.
  enter(path_.running() ? Phase::kCheckingPath : Phase::kReshaping, true);
  return Status::kOk;
}

Status Controller::set_motion(float v_m_s, float phi_rad, float omega_rad_s) {
  if (!isfinite(v_m_s) || !isfinite(phi_rad) || !isfinite(omega_rad_s)) return Status::kNotFinite;
  if (fbits::abs_of(v_m_s) > config_.v_max_m_s || fbits::abs_of(omega_rad_s) > config_.w_max_rad_s) {
    return Status::kOutOfRange;
  }
  const Status allowed = command_allowed();
  if (allowed != Status::kOk) return allowed;
  if (v_m_s == 0.0f && omega_rad_s == 0.0f) {
    // Stopped half-way through a morph, the target is dropped: reaching it later
    // from where the hinges stopped would take a path nobody checked.
    const bool mid_morph = phase_ == Phase::kMorphing;
    motion_.active = false;
    hold_.cancel();
    if (state() == RobotState::kLocomoting) enter(Phase::kIdle);
    if (mid_morph) drop_targets();
    return Status::kOk;
  }
  // A move begun from rest holds the trajectory from where the robot is; one
  // changed on the move chains on from the old one's reference.
  if (!motion_.active) {
    hold_.cancel();
    move_wait_cycles_ = 0;
  }
  motion_.v_m_s = v_m_s;
  motion_.phi_rad = phi_rad;
  motion_.omega_rad_s = omega_rad_s;
  motion_.vx_m_s = v_m_s * static_cast<float>(cosf(phi_rad));
  motion_.vy_m_s = v_m_s * static_cast<float>(sinf(phi_rad));
  motion_.active = true;
  counter_.new_twist();
  if (!has_target_) {
    // Hold the shape the robot has now; it is settled by definition.
    for (uint8_t h = 0; h < kHingeCount; ++h) {
      target_rad_[h] = theta_rad_[h];
      settle_[h] = config_.settle_cycles;
    }
    has_target_ = true;
  }
  // The selector decides between the handlers at the next cycle; the way from
  // an IDLE robot's shape to its settled target is short and not checked again.
  if (phase_ == Phase::kIdle) reshape_from_here();
  return Status::kOk;
}

Status Controller::stop() {
  if (state() == RobotState::kReconfiguring || state() == RobotState::kLocomoting) enter(Phase::kIdle);
  drop_targets();
  return Status::kOk;
}

Status Controller::estop() {
  enter(Phase::kEstop);
  drop_targets();
  return Status::kOk;
}

Status Controller::clear() {
  const uint32_t persisting = live_faults_ & kFaultPersistentMask;
  if (persisting != 0) {
    // The cause is still there: stay (an e-stop with a live fault becomes FAULT).
    faults_ |= persisting;
    if (phase_ == Phase::kEstop) enter(Phase::kFault);
    return Status::kFaulted;
  }
  // Transient causes (a jump, late cycles, the host timeout) are over once seen.
  faults_ = 0;
  // A fault or e-stop during start-up returns to BOOT, which finishes it.
  if (phase_ == Phase::kFault || phase_ == Phase::kEstop) enter(booted_ ? Phase::kIdle : Phase::kBoot);
  return Status::kOk;
}

// ---------------------------------------------------------------- path check between cycles

bool Controller::background(uint16_t max_samples) {
  if (!path_.running()) return false;
  const bool refused = path_.advance(config_.geom, config_.path, max_samples) != Status::kOk;
  if (refused) push_event(ControllerEvent::kPathRefused, static_cast<uint32_t>(Status::kCollision));
  if (phase_ == Phase::kMorphChecking) {
    // A refused morph changes nothing: the robot keeps moving in its shape.
    if (refused) {
      enter(Phase::kLocomoting);
    } else if (!path_.running()) {
      begin_morph();
    }
    return path_.running();
  }
  if (refused) {
    drop_targets();
    if (phase_ == Phase::kCheckingPath) enter(Phase::kIdle);
  } else if (!path_.running() && phase_ == Phase::kCheckingPath) {
    begin_reshaping();
  }
  return path_.running();
}

// ---------------------------------------------------------------- transitions

// Every phase change comes here. `restart`: the phase starts again though it is
// the present one (a new target while reconfiguring). Entering a phase starts
// its run afresh (the hinge PIDs, the run's cycle count, the paper's order),
// except where keeps_feedback() says the motion goes on; a phase that moves the
// hinges along the checked path starts the fast reference on it, and LOCOMOTING
// rests it at the target (the shape held).
void Controller::enter(Phase next, bool restart) {
  if (next == phase_ && !restart) return;
  const Phase from = phase_;
  phase_ = next;
  if (keeps_feedback(from, next)) return;
  pids_.reset();
  for (uint8_t h = 0; h < kHingeCount; ++h) rate_cmd_rad_s_[h] = 0.0f;
  reconfig_cycles_ = 0;
  paper_.restart();
  if (next != Phase::kCheckingPath && next != Phase::kMorphChecking) path_.cancel();
  if (next == Phase::kLocomoting) fast_.reference().hold(target_rad_);
  if (next == Phase::kReshaping || next == Phase::kMorphing) {
    fast_.reference().start(path_);
    prepare_new_leg();
  }
}

// RECONFIGURING with a clear path: the hinges move. The paper's waiting hinges
// are held where they were; the fast reference starts along the path.
void Controller::begin_reshaping() { enter(Phase::kReshaping); }

// A leg begun between cycles, after prepare_chain() for the hinges the next
// cycle gets: the lead angles follow from the new reference, and the leg's
// unit wheels (~13k AVR cycles) are made now, not in the leg's first cycle.
// Both are pure functions of the reading and the reference, which nothing
// changes before the tick; inside a cycle (a hand-back) nothing is prepared.
void Controller::prepare_new_leg() {
  if (prepared_) prepare_chain(prepared_theta_rad_);
}

// Back to the target from the measured shape by the direct line, unchecked: the
// way is short (a hand-back, or an IDLE robot setting off from its settled shape).
void Controller::reshape_from_here() {
  path_.start(theta_rad_, target_rad_, config_.path, PathMode::kStraightOnly);
  path_.cancel();
  begin_reshaping();
}

void Controller::drop_targets() {
  has_target_ = false;
  motion_.active = false;
  hold_.cancel();
  path_.cancel();
  for (uint8_t h = 0; h < kHingeCount; ++h) settle_[h] = 0;
}

// ---------------------------------------------------------------- morph while moving

// LOCOMOTING, a new shape: its path is checked while the robot moves on in its
// shape (whole inside the command when it is short).
void Controller::stage_morph(const PathCheck& check) {
  path_ = check;
  enter(Phase::kMorphChecking);
  if (!path_.running()) begin_morph();
}

void Controller::begin_morph() {
  for (uint8_t h = 0; h < kHingeCount; ++h) {
    target_rad_[h] = path_.target_rad()[h];
    settle_[h] = 0;
  }
  has_target_ = true;
  enter(Phase::kMorphing);
}

void Controller::morph_cycle(const ControllerInput& in, const float error_rad[kHingeCount],
                             ControllerOutput& out) {
  ++reconfig_cycles_;
  if (reached_target()) {
    push_event(ControllerEvent::kSettled, reconfig_cycles_);
    enter(Phase::kLocomoting);
    locomote(in, error_rad, out);
    return;
  }
  const uint8_t off = off_path_hinge(fast_.reference(), theta_rad_, config_.handback_rad);
  if (off < kHingeCount) {
    hand_back(off, in, error_rad, out);
    return;
  }
  if (fast()) {
    fast_cycle(in, true, out);
    return;
  }
  Twist2 twists[kBlockCount];
  Twist2 hinges[kBlockCount];
  if (locomotion_command_twists(in, twists) && paper_twists(error_rad, hinges, true) &&
      add_twists(twists, hinges, twists) == Status::kOk) {
    drive(twists, out);
  }
}

// LOCOMOTING -> RECONFIGURING (the selector's hand-back). A shape whose path is
// still being checked is dropped (ShapeRefused(Busy)): the robot is no longer
// where that check started. After a morph the way to the target starts off the
// checked path, so it is checked again before anything moves.
void Controller::hand_back(uint8_t hinge, const ControllerInput& in, const float error_rad[kHingeCount],
                           ControllerOutput& out) {
  const bool was_morphing = phase_ == Phase::kMorphing;
  if (phase_ == Phase::kMorphChecking) {
    path_.cancel();
    push_event(ControllerEvent::kPathRefused, static_cast<uint32_t>(Status::kBusy));
  }
  push_event(ControllerEvent::kHandBack, hinge + 1u);
  if (was_morphing) {
    path_.start(theta_rad_, target_rad_, config_.path, path_mode(false));
    enter(Phase::kCheckingPath);
    return;  // wheels at zero until the path is clear
  }
  reshape_from_here();
  reshape_cycle(in, error_rad, out);
}

// ---------------------------------------------------------------- what the cycle sees

void Controller::update_faults(const ControllerInput& in) {
  uint32_t live = 0;
  const bool booting = phase_ == Phase::kBoot;
  // While booting the encoders get a grace period for their first readings.
  if (!booting || boot_cycles_ > config_.boot_grace_cycles) {
    live |= static_cast<uint32_t>(in.hinge_invalid_mask & 0x7u)
            << static_cast<uint8_t>(proto::FaultBit::kHinge1Stale);
  }
  live |= static_cast<uint32_t>(in.hinge_jump_mask & 0x7u)
          << static_cast<uint8_t>(proto::FaultBit::kHinge1Implausible);
  live |= static_cast<uint32_t>(in.hinge_disagree_mask & 0x7u)
          << static_cast<uint8_t>(proto::FaultBit::kHinge1Disagrees);
  if (in.roboclaw_ready) {
    live |= static_cast<uint32_t>(in.roboclaw_missing_mask)
            << static_cast<uint8_t>(proto::FaultBit::kRoboclaw80Missing);
  }
  if (in.overrun_fault) live |= kFaultOverrun;
  live |= in.device_faults & kFaultDeviceMask;
  // The host link matters only while something moves (the host may be away in IDLE).
  const RobotState s = state();
  if (in.host_timeout && (s == RobotState::kReconfiguring || s == RobotState::kLocomoting)) {
    live |= kFaultHostTimeout;
    push_event(ControllerEvent::kHostTimeout, 0);
  }
  live_faults_ = live;
  if (live == 0) return;
  faults_ |= live;
  if (phase_ != Phase::kFault && phase_ != Phase::kEstop) {
    enter(Phase::kFault);
    drop_targets();
  }
}

void Controller::update_settle(const float error_rad[kHingeCount]) {
  for (uint8_t h = 0; h < kHingeCount; ++h) {
    if (fbits::abs_of(error_rad[h]) <= config_.settle_band_rad) {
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

// Every hinge settled, and (fast) the reference at the path's end.
bool Controller::reached_target() const { return all_settled() && (!fast() || fast_.reference().done()); }

// ---------------------------------------------------------------- the chain between cycles

void Controller::prepare_chain(const float theta_rad[kHingeCount]) {
  if (theta_rad != prepared_theta_rad_) memcpy(prepared_theta_rad_, theta_rad, sizeof prepared_theta_rad_);
  prepared_ = true;
  if (fast()) {
    fast_.prepare(config_, chain_, theta_rad);
  } else {
    chain_.walk(config_.geom, theta_rad);
  }
}

// ---------------------------------------------------------------- handlers

bool Controller::paper_twists(const float error_rad[kHingeCount], Twist2 twists[kBlockCount], bool all_hinges) {
  const PaperHinges hinges{error_rad, theta_rad_, settle_, path_.start_rad()};
  paper_.rates(config_, hinges, all_hinges, pids_, rate_cmd_rad_s_);
  return chain_.walk(config_.geom, theta_rad_) &&
         reconfiguration_twists(config_.geom, chain_.poses(), rate_cmd_rad_s_, twists) == Status::kOk;
}

// The one place the locomotion command (V, phi, omega of block 1) becomes the
// command the LKM gets, once a locomotion cycle: the move's world-frame
// trajectory held by feedback on the pose estimate (trajectory_hold.h). Not
// moving (fast, reshaping), the command is zero and the same feedback holds
// block 1 where the reconfiguration began, or where a handed-back move's
// reference paused: the RKM keeps block 1 still only as far as the wheels do
// what they are told (docs/state_machine.md).
BodyCommand Controller::held_command(const ControllerInput& in, bool moving) {
  if (moving && !hold_.active()) {
    // A move about to anchor its line: with move_wait_rad, not before the
    // estimate's heading is that sure (a line anchored to the first fixes'
    // heading carries their error for the whole move); the robot stands meanwhile.
    if (waits_for_pose(in)) {
      ++move_wait_cycles_;
      return BodyCommand{0.0f, 0.0f, 0.0f};
    }
    if (move_wait_cycles_ != 0) push_event(ControllerEvent::kMoveWaited, move_wait_cycles_);
    move_wait_cycles_ = 0;
  }
  const BodyCommand motion =
      moving ? BodyCommand{motion_.vx_m_s, motion_.vy_m_s, motion_.omega_rad_s} : BodyCommand{0.0f, 0.0f, 0.0f};
  return hold_.command(config_.hold, motion, in.pose, in.pose_valid, config_.dt_s);
}

// Block 1 is held in place while reshaping: asked for (hold_reshape), a pose to
// hold by and the hold on (hold_kp > 0). Off by default: on odometry alone, or
// a centimetre-class pose sensor, the estimate is no better than the drift it
// would correct, and holding it moved block 1 more, not less (docs/state_machine.md).
bool Controller::holds_place(const ControllerInput& in) const {
  return config_.hold_reshaping && in.pose_valid && config_.hold.kp_per_s > 0.0f;
}

bool Controller::waits_for_pose(const ControllerInput& in) const {
  return config_.move_wait_var_rad2 > 0.0f && config_.hold.kp_per_s > 0.0f && in.pose_valid &&
         in.pose_var_rad2 > config_.move_wait_var_rad2 && move_wait_cycles_ < config_.move_wait_max_cycles;
}

bool Controller::locomotion_command_twists(const ControllerInput& in, Twist2 twists[kBlockCount]) {
  const BodyCommand cmd = held_command(in, true);
  return chain_.walk(config_.geom, theta_rad_) &&
         locomotion_twists(config_.geom, chain_.poses(), cmd.vx_m_s, cmd.vy_m_s, cmd.omega_rad_s, twists) ==
             Status::kOk;
}

void Controller::reshape_cycle(const ControllerInput& in, const float error_rad[kHingeCount],
                               ControllerOutput& out) {
  ++reconfig_cycles_;
  if (reached_target()) {
    push_event(ControllerEvent::kSettled, reconfig_cycles_);
    if (motion_.active) {
      enter(Phase::kLocomoting);
      locomote(in, error_rad, out);
    } else {
      enter(Phase::kIdle);
    }
    return;
  }
  if (fast()) {
    fast_cycle(in, false, out);
    return;
  }
  Twist2 twists[kBlockCount];
  if (paper_twists(error_rad, twists, config_.simultaneous)) drive(twists, out);
}

void Controller::locomotion_cycle(const ControllerInput& in, const float error_rad[kHingeCount],
                                  ControllerOutput& out) {
  for (uint8_t h = 0; h < kHingeCount; ++h) {
    if (fbits::abs_of(error_rad[h]) > config_.handback_rad) {
      hand_back(h, in, error_rad, out);
      return;
    }
  }
  locomote(in, error_rad, out);
}

void Controller::locomote(const ControllerInput& in, const float error_rad[kHingeCount], ControllerOutput& out) {
  if (config_.move_correct && fast()) {
    fast_cycle(in, true, out);
    return;
  }
  Twist2 twists[kBlockCount];
  if (!locomotion_command_twists(in, twists)) return;
  if (config_.move_correct) {
    // Past the paper: superpose the hinge rates (all hinges, straight line in
    // angle space) on the rigid-body motion; drive() then scales all 16 wheels
    // by one factor, which slows both parts alike and keeps the shape.
    Twist2 hinges[kBlockCount];
    if (!paper_twists(error_rad, hinges, true) || add_twists(twists, hinges, twists) != Status::kOk) return;
  } else {
    for (uint8_t h = 0; h < kHingeCount; ++h) rate_cmd_rad_s_[h] = 0.0f;
  }
  drive(twists, out);
}

// One cycle of the fast controller (fast_controller.h), around block 1's body
// command: its motion, or the hold of its place, only the state machine knows.
void Controller::fast_cycle(const ControllerInput& in, bool with_locomotion, ControllerOutput& out) {
  float feedback_rad_s[kHingeCount];
  if (!fast_.begin_cycle(config_, in, theta_rad_, counter_, with_locomotion, pids_, chain_, feedback_rad_s)) return;
  const bool with_body = with_locomotion || holds_place(in);
  Twist2 motion{0.0f, 0.0f, 0.0f};
  if (with_body) {
    const BodyCommand cmd = held_command(in, with_locomotion);
    motion = Twist2{cmd.vx_m_s, cmd.vy_m_s, cmd.omega_rad_s};
  }
  fast_.finish_cycle(config_, feedback_rad_s, with_body ? &motion : nullptr, pids_, chain_, out, rate_cmd_rad_s_);
}

void Controller::drive(const Twist2 twists[kBlockCount], ControllerOutput& out) {
  if (all_wheel_speeds(config_.geom, twists, out.wheel_rad_s) != Status::kOk) {
    zero_output(out);
    return;
  }
  send_output(config_, out);
  for (uint8_t h = 0; h < kHingeCount; ++h) rate_cmd_rad_s_[h] *= out.scale;
  pids_.achieved(out.scale);
}

// ---------------------------------------------------------------- the cycle

// This cycle's readings: the motors' lag from last cycle's commands and the
// rates the wheels measured over it (samples from reshaping only, where the
// commands excite the lag and nothing else moves the wheels: moving in a held
// shape the hinge commands are small corrections, and a wheel that does not
// follow its command there read as slow motors), then the hinge angles.
void Controller::observe(const ControllerInput& in) {
  counter_.update(config_, rate_cmd_rad_s_, in, phase_ == Phase::kReshaping);
  // Nothing driven unless a handler says so this cycle (an angle the kinematics
  // refuse, say, leaves every wheel and every hinge rate at zero).
  for (uint8_t h = 0; h < kHingeCount; ++h) rate_cmd_rad_s_[h] = 0.0f;
  if (finite3(in.theta_rad)) {
    const uint8_t rates = theta_known_ ? static_cast<uint8_t>(in.hinge_rate_mask & ~in.hinge_invalid_mask) : 0;
    fast_.estimate().update(config_.estimate, in.theta_rad, theta_rad_, in.hinge_rate_rad_s, rates, config_.dt_s);
    for (uint8_t h = 0; h < kHingeCount; ++h) theta_rad_[h] = in.theta_rad[h];
    theta_known_ = theta_known_ || in.hinge_invalid_mask == 0;
  }
  if (phase_ == Phase::kBoot) ++boot_cycles_;
  update_faults(in);
}

void Controller::cycle(const ControllerInput& in, ControllerOutput& out) {
  prepared_ = false;  // made for this cycle's reading; the next is prepared anew
  zero_output(out);
  observe(in);
  float error_rad[kHingeCount] = {0.0f, 0.0f, 0.0f};
  if (has_target_) {
    for (uint8_t h = 0; h < kHingeCount; ++h) error_rad[h] = target_rad_[h] - theta_rad_[h];
    update_settle(error_rad);
  }
  switch (phase_) {
    case Phase::kBoot:
      if (in.roboclaw_ready && in.hinge_invalid_mask == 0 && live_faults_ == 0) {
        booted_ = true;
        enter(Phase::kIdle);
      }
      break;
    case Phase::kCheckingPath:
      break;  // nothing moves before the path is known clear
    case Phase::kReshaping:
      reshape_cycle(in, error_rad, out);
      break;
    case Phase::kLocomoting:
    case Phase::kMorphChecking:  // moving in the present shape meanwhile
      locomotion_cycle(in, error_rad, out);
      break;
    case Phase::kMorphing:
      morph_cycle(in, error_rad, out);
      break;
    case Phase::kIdle:
    case Phase::kFault:
    case Phase::kEstop:
      break;  // every wheel at zero
  }
  fast_.end_cycle();
}

}  // namespace htetro
