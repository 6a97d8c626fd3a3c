// Handlers, selector and state machine. See controller.h and docs/state_machine.md.
#include "controller.h"

#include "config.h"
#include "float_bits.h"

#include <math.h>
#include <string.h>

namespace htetro {
namespace {

// |v| by clearing the sign bit (a float compare is a library call on the AVR;
// -0 gives +0, which every use here compares alike).
float absf(float v) {
  uint32_t bits;
  memcpy(&bits, &v, sizeof bits);
  bits &= 0x7FFFFFFFu;
  memcpy(&v, &bits, sizeof v);
  return v;
}

bool finite3(const float v[kHingeCount]) {
  return isfinite(v[0]) && isfinite(v[1]) && isfinite(v[2]);
}

// The float's sign bit (set for negatives and -0) and "is +-0", read from its
// bits: a few instructions on the AVR, where a float compare is a library call.
uint32_t float_bits(float x) {
  uint32_t bits;
  memcpy(&bits, &x, sizeof bits);
  return bits;
}
bool sign_set(float x) { return (float_bits(x) >> 31) != 0; }
bool is_zero(float x) { return (float_bits(x) << 1) == 0; }
// The disturbance counter waits after a twist change until the wheels have at
// most this share of it still to go (motor_lag.h's persistence, cycle by cycle):
// 5 %, three lags (15 cycles on the combined plant's 0.2 s motors).
constexpr float kTwistSettled = 0.05f;

// log2(num / |den|) in units of 2^-23, to within +-0.0861 * 2^23, for a finite
// num >= 0 and a finite den != 0: the difference of the bits without the sign
// (a positive float's bits are 2^23 (e + m) for the value 2^e (1 + m), and
// m - log2(1 + m) lies in [0, 0.0861)). Two such keys more than kRatioKeySlack
// apart order their ratios for certain.
int32_t ratio_key(float num, float den) {
  return static_cast<int32_t>(float_bits(num) & 0x7FFFFFFFu) - static_cast<int32_t>(float_bits(den) & 0x7FFFFFFFu);
}
constexpr int32_t kRatioKeySlack = 0x200000;  // 2^21: 0.25 in log2, > 2 x 0.0861

// The largest magnitude of finite values, by their bits (finite floats
// without their sign bit order as their unsigned integers).
float max_abs_finite(const float* v, uint8_t n) {
  uint32_t largest_bits = 0;
  for (uint8_t k = 0; k < n; ++k) {
    const uint32_t bits = float_bits(v[k]) & 0x7FFFFFFFu;
    if (bits > largest_bits) largest_bits = bits;
  }
  float m;
  memcpy(&m, &largest_bits, sizeof m);
  return m;
}

// wheel_limited_speed's first pass: each moving wheel's room in b's
// direction (never below 0) into room_rad_s, and the smallest key of
// room / |b| (the unloaded bound's included).
__attribute__((noinline)) int32_t wheel_rooms(const float a_rad_s[kWheelCount], const float b_rad_s[kWheelCount],
                                              float limit_rad_s, float largest_b_rad_s,
                                              float room_rad_s[kWheelCount]) {
  int32_t key_min = ratio_key(limit_rad_s, largest_b_rad_s);  // the unloaded bound competes too
  for (uint8_t k = 0; k < kWheelCount; ++k) {
    const uint32_t b_bits = float_bits(b_rad_s[k]);
    if ((b_bits << 1) == 0) continue;  // no bound from a wheel b does not move
    float room = (b_bits >> 31) == 0 ? limit_rad_s - a_rad_s[k] : limit_rad_s + a_rad_s[k];
    if (sign_set(room)) room = 0.0f;
    room_rad_s[k] = room;
    const int32_t key = static_cast<int32_t>(float_bits(room)) - static_cast<int32_t>(b_bits & 0x7FFFFFFFu);
    if (key < key_min) key_min = key;
  }
  return key_min;
}

// Its second pass: the exact tests, in wheel order, of the wheels whose key is
// at most key_max; the smallest room / |b| as that fraction.
__attribute__((noinline)) float smallest_ratio(const float b_rad_s[kWheelCount], const float room_rad_s[kWheelCount],
                                               int32_t key_max, float limit_rad_s, float largest_b_rad_s) {
  float best_room = limit_rad_s;
  float best_b = largest_b_rad_s;
  for (uint8_t k = 0; k < kWheelCount; ++k) {
    const uint32_t b_bits = float_bits(b_rad_s[k]);
    if ((b_bits << 1) == 0) continue;
    const float room = room_rad_s[k];
    const uint32_t mag_bits = b_bits & 0x7FFFFFFFu;
    if (static_cast<int32_t>(float_bits(room)) - static_cast<int32_t>(mag_bits) > key_max) continue;
    float mag;
    memcpy(&mag, &mag_bits, sizeof mag);
    if (room * best_b < best_room * mag) {
      best_room = room;
      best_b = mag;
    }
  }
  return !is_zero(best_b) && !sign_set(best_b) ? best_room / best_b : 0.0f;  // best_b > 0 (finite inputs)
}

float max_abs(const float* v, uint8_t n) {
  float m = 0.0f;
  for (uint8_t k = 0; k < n; ++k) m = fmaxf(m, absf(v[k]));
  return m;
}

}  // namespace

float wheel_limited_speed(const float a_rad_s[kWheelCount], const float b_rad_s[kWheelCount], float limit_rad_s,
                          float largest_b_rad_s) {
  // The smallest room_k / |b_k| (room_k: what wheel k has left in b's
  // direction), kept as a fraction: one division instead of sixteen (a float
  // division is ~500 cycles on the AVR). The ratios are ranked first by the
  // floats' bits: for a positive float, bits / 2^23 - 127 is its log2 to
  // within 0.0861, so a wheel whose bits(room) - bits(|b|) lies more than
  // kRatioKeySlack above the smallest cannot hold the smallest ratio. Only
  // the others get the exact test (two products and a compare each), in wheel
  // order as before: the same choice, for a few integer operations a wheel.
  // Only the rooms are kept (the keys are a subtraction of bits, made again
  // in the second pass), in this frame: each pass is a function of its own,
  // whose locals then stay within the AVR's short frame displacements.
  float room_rad_s[kWheelCount];
  const int32_t key_min = wheel_rooms(a_rad_s, b_rad_s, limit_rad_s, largest_b_rad_s, room_rad_s);
  return smallest_ratio(b_rad_s, room_rad_s, key_min + kRatioKeySlack, limit_rad_s, largest_b_rad_s);
}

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

// ---------------------------------------------------------------- reference (fast)

void Reference::start(const PathCheck& path) {
  path_ = path;
  path_.cancel();
  legs_ = path.plan().legs;
  leg_ = 0;
  speed_rad_s_ = 0.0f;
  for (uint8_t h = 0; h < kHingeCount; ++h) final_[h] = path.target_rad()[h];
  for (uint8_t k = 0; k <= kMaxLag; ++k) {
    for (uint8_t h = 0; h < kHingeCount; ++h) hist_[k][h] = path.start_rad()[h];
  }
  head_ = 0;
  ++version_;
  begin_leg();
}

void Reference::hold(const float at_rad[kHingeCount]) {
  legs_ = 0;
  leg_ = 0;
  speed_rad_s_ = 0.0f;
  for (uint8_t h = 0; h < kHingeCount; ++h) final_[h] = at_rad[h];
  ++version_;
  begin_leg();
  // The history keeps where the reference was: a held shape is approached at
  // the feedback's pace, not by a jump of the delayed reference.
}

void Reference::begin_leg() {
  for (; leg_ < legs_; ++leg_) {
    path_.leg_start(leg_, from_);
    path_.leg_end(leg_, to_);
    leg_len_rad_ = 0.0f;
    for (uint8_t h = 0; h < kHingeCount; ++h) leg_len_rad_ = fmaxf(leg_len_rad_, absf(to_[h] - from_[h]));
    if (leg_len_rad_ > 0.0f) {
      float len2 = 0.0f;
      for (uint8_t h = 0; h < kHingeCount; ++h) {
        const float delta = to_[h] - from_[h];
        dir_[h] = delta / leg_len_rad_;
        len2 += delta * delta;
      }
      inv_len2_ = len2 > 0.0f ? 1.0f / len2 : 0.0f;
      dir_norm2_inv_ = leg_len_rad_ * leg_len_rad_ * inv_len2_;  // |dir|^2 >= 1: its largest component is +-1
      along_rad_ = 0.0f;
      return;
    }
  }
  for (uint8_t h = 0; h < kHingeCount; ++h) {
    from_[h] = to_[h] = final_[h];
    dir_[h] = 0.0f;
  }
  leg_len_rad_ = along_rad_ = inv_len2_ = dir_norm2_inv_ = 0.0f;
}

float Reference::along_leg(const float rate_rad_s[kHingeCount]) const {
  return (rate_rad_s[0] * dir_[0] + rate_rad_s[1] * dir_[1] + rate_rad_s[2] * dir_[2]) * dir_norm2_inv_;
}

void Reference::advance(float speed_rad_s, float dt_s) {
  speed_rad_s_ = speed_rad_s;
  float at[kHingeCount];
  if (done()) {
    push(final_);
    return;
  }
  along_rad_ += speed_rad_s * dt_s;
  if (!fbits::less(along_rad_, leg_len_rad_)) {  // along >= len (both finite)
    for (uint8_t h = 0; h < kHingeCount; ++h) at[h] = to_[h];
    ++leg_;
    begin_leg();
    speed_rad_s_ = 0.0f;  // a corner is taken at rest
  } else {
    for (uint8_t h = 0; h < kHingeCount; ++h) at[h] = from_[h] + dir_[h] * along_rad_;
  }
  push(at);
}

void Reference::push(const float at_rad[kHingeCount]) {
  ++version_;
  head_ = static_cast<uint8_t>((head_ + 1) % (kMaxLag + 1));
  for (uint8_t h = 0; h < kHingeCount; ++h) hist_[head_][h] = at_rad[h];
}

LagSplit Reference::split(float cycles) {
  const float c = cycles < 0.0f ? 0.0f : (cycles > kMaxLag ? static_cast<float>(kMaxLag) : cycles);
  const uint8_t whole = static_cast<uint8_t>(c);
  return LagSplit{whole, c - static_cast<float>(whole)};
}

void Reference::delayed_rad(float cycles, float out_rad[kHingeCount]) const { delayed_rad(split(cycles), out_rad); }

void Reference::delayed_rad(const LagSplit& lag, float out_rad[kHingeCount]) const {
  constexpr uint8_t kRing = kMaxLag + 1;
  // Ring positions whole and whole + 1 back from head_ (head_, whole < kRing):
  // one conditional wrap each, no division.
  uint8_t newer_at = static_cast<uint8_t>(head_ + kRing - lag.whole);
  if (newer_at >= kRing) newer_at = static_cast<uint8_t>(newer_at - kRing);
  const uint8_t older_at = newer_at == 0 ? static_cast<uint8_t>(kRing - 1) : static_cast<uint8_t>(newer_at - 1);
  const float* newer = hist_[newer_at];
  const float* older = hist_[older_at];
  for (uint8_t h = 0; h < kHingeCount; ++h) {
    out_rad[h] = lag.whole < kMaxLag ? newer[h] + (older[h] - newer[h]) * lag.frac : newer[h];
  }
}

// ---------------------------------------------------------------- controller

Controller::Controller() {
  Params defaults;
  configure(defaults);
}

void Controller::configure(const Params& params) {
  make_controller_config(params, config_);
  motor_lag_.reset(config_.motor_lag);
  chain_valid_ = false;  // the geometry may have changed
  unit_valid_ = false;
  lead_ready_ = false;   // and the reference's delay
}

Status Controller::command_allowed() const {
  if (phase_ == Phase::kFault || phase_ == Phase::kEstop) return Status::kFaulted;
  if (phase_ == Phase::kBoot || !theta_known_) return Status::kBusy;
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

  // Morph on the move: the path is a straight line (paper) or planned (fast).
  const bool morph = config_.morph_moving && state() == RobotState::kLocomoting;
  const PathMode mode = fast() ? PathMode::kPlanned
                               : (morph || config_.simultaneous ? PathMode::kStraightOnly
                                                                : PathMode::kHingeByHinge);
  PathCheck check;
  check.start(theta_rad_, target_rad, config_.path, mode);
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
  reset_pids();
  if (state() == RobotState::kReconfiguring) {
    // A re-target: enter() would return early, but the run to the new target starts now, so
    // Settled reports its own duration and paper mode begins again from the first hinge.
    reconfig_cycles_ = 0;
    active_hinge_ = kHingeCount;
    started_pos_ = 0;
  }
  if (path_.running()) {
    enter(Phase::kCheckingPath);
  } else {
    begin_reshaping();
  }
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
    const bool mid_morph = phase_ == Phase::kMorphing;
    motion_active_ = false;
    hold_.cancel();
    if (state() == RobotState::kLocomoting) enter(Phase::kIdle);
    if (mid_morph) drop_targets();
    return Status::kOk;
  }
  // A move begun from rest holds the trajectory from where the robot is; one
  // changed on the move chains on from the old one's reference.
  if (!motion_active_) hold_.cancel();
  v_m_s_ = v_m_s;
  phi_rad_ = phi_rad;
  omega_rad_s_ = omega_rad_s;
  v1x_m_s_ = v_m_s * static_cast<float>(cosf(phi_rad));
  v1y_m_s_ = v_m_s * static_cast<float>(sinf(phi_rad));
  motion_active_ = true;
  twist_left_ = 1.0f;  // the wheels' way to the new twist: all of it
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

bool Controller::background(uint16_t max_samples) {
  if (!path_.running()) return false;
  const bool refused = path_.advance(config_.geom, config_.path, max_samples) != Status::kOk;
  if (refused) push_event(ControllerEvent::kPathRefused, static_cast<uint32_t>(Status::kCollision));
  if (phase_ == Phase::kMorphChecking) {
    // A refused morph changes nothing: the robot keeps moving in its shape.
    if (refused) {
      phase_ = Phase::kLocomoting;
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

void Controller::enter(Phase next) {
  if (next == phase_) return;
  phase_ = next;
  reset_pids();
  reconfig_cycles_ = 0;
  active_hinge_ = kHingeCount;
  started_pos_ = 0;
  if (next != Phase::kCheckingPath && next != Phase::kMorphChecking) path_.cancel();
  // Locomoting in a held shape: the fast reference rests at the target.
  if (next == Phase::kLocomoting) ref_.hold(target_rad_);
}

// RECONFIGURING with a clear path: the hinges move. The paper's waiting hinges
// are held where they were; the fast reference starts along the path.
void Controller::begin_reshaping() {
  enter(Phase::kReshaping);
  ref_.start(path_);
  prepare_new_leg();
}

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
  motion_active_ = false;
  hold_.cancel();
  path_.cancel();
  for (uint8_t h = 0; h < kHingeCount; ++h) settle_[h] = 0;
}

void Controller::reset_pids() {
  for (uint8_t h = 0; h < kHingeCount; ++h) {
    pid_[h].reset();
    rate_cmd_rad_s_[h] = 0.0f;
  }
}

// ---------------------------------------------------------------- morph while moving

void Controller::stage_morph(const PathCheck& check) {
  path_ = check;
  phase_ = Phase::kMorphChecking;
  if (!path_.running()) begin_morph();  // checked whole inside the command
}

void Controller::begin_morph() {
  for (uint8_t h = 0; h < kHingeCount; ++h) {
    target_rad_[h] = path_.target_rad()[h];
    settle_[h] = 0;
  }
  has_target_ = true;
  phase_ = Phase::kMorphing;
  reconfig_cycles_ = 0;
  reset_pids();
  ref_.start(path_);
  prepare_new_leg();
}

// The morph's hand-back measure (in place of the error to the target, which is
// large by intent): how far each hinge is from the nearest point of the checked
// leg it is on (paper: the straight line start..target). Leaving it by more
// than handback_rad means the hinges are where no collision check looked.
// Returns the first such hinge, kHingeCount when none.
uint8_t Controller::off_path_hinge() const {
  // (The reference starts on the path in both controllers; paper's rests at its
  // one leg's start, the straight line start..target.)
  const float* from = ref_.leg_start_rad();
  const float* to = ref_.leg_end_rad();
  float delta_rad[kHingeCount];
  float from_start_rad[kHingeCount];  // theta - from, for the fraction and the deviation alike
  float along = 0.0f;
  for (uint8_t h = 0; h < kHingeCount; ++h) {
    delta_rad[h] = to[h] - from[h];
    from_start_rad[h] = theta_rad_[h] - from[h];
    along += from_start_rad[h] * delta_rad[h];
  }
  // Fraction of the line covered (by the leg's 1 / |delta|^2, made when the
  // leg began), clamped to the segment; a zero-length line is its end (the
  // plain error rule). The compares on the floats' bits: they are finite.
  const float inv_len2 = ref_.leg_inv_len2();
  float f = fbits::is_zero(inv_len2) ? 1.0f : along * inv_len2;
  f = fbits::sign_set(f) ? 0.0f : (fbits::greater(f, 1.0f) ? 1.0f : f);
  const uint32_t band_bits = fbits::bits_of(config_.handback_rad);
  for (uint8_t h = 0; h < kHingeCount; ++h) {
    // The deviation from the nearest point from + f delta; |x| > band for a
    // finite x and band >= 0: magnitudes order as their bits.
    const float off_line_rad = from_start_rad[h] - f * delta_rad[h];
    if ((fbits::bits_of(off_line_rad) & 0x7FFFFFFFu) > band_bits) return h;
  }
  return kHingeCount;
}

void Controller::morph_cycle(const float error_rad[kHingeCount], ControllerOutput& out) {
  ++reconfig_cycles_;
  if (all_settled() && (!fast() || ref_.done())) {
    push_event(ControllerEvent::kSettled, reconfig_cycles_);
    phase_ = Phase::kLocomoting;
    reset_pids();
    ref_.hold(target_rad_);
    locomote(error_rad, out);
    return;
  }
  const uint8_t off = off_path_hinge();
  if (off < kHingeCount) {
    hand_back(off, error_rad, out);
    return;
  }
  if (fast()) {
    fast_cycle(true, out);
    return;
  }
  Twist2 twists[kBlockCount];
  Twist2 hinges[kBlockCount];
  if (locomotion_command_twists(twists) && paper_twists(error_rad, hinges, true) &&
      add_twists(twists, hinges, twists) == Status::kOk) {
    drive(twists, out);
  }
}

// LOCOMOTING -> RECONFIGURING (the selector's hand-back). A shape whose path is
// still being checked is dropped (ShapeRefused(Busy)): the robot is no longer
// where that check started. After a morph the way to the target starts off the
// checked path, so it is checked again before anything moves.
void Controller::hand_back(uint8_t hinge, const float error_rad[kHingeCount], ControllerOutput& out) {
  const bool was_morphing = phase_ == Phase::kMorphing;
  if (phase_ == Phase::kMorphChecking) {
    path_.cancel();
    push_event(ControllerEvent::kPathRefused, static_cast<uint32_t>(Status::kBusy));
  }
  push_event(ControllerEvent::kHandBack, hinge + 1u);
  if (was_morphing) {
    const PathMode mode = fast() ? PathMode::kPlanned
                                 : (config_.simultaneous ? PathMode::kStraightOnly : PathMode::kHingeByHinge);
    path_.start(theta_rad_, target_rad_, config_.path, mode);
    enter(Phase::kCheckingPath);
    return;  // wheels at zero until the path is clear
  }
  reshape_from_here();
  reshape_cycle(error_rad, out);
}

// ---------------------------------------------------------------- handlers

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

// Paper PID rates. One hinge at a time: the first in the order not yet settled
// moves to its target; every other hinge is held by its own PID (the ones
// before it at the target, the ones after it where they were when the
// reconfiguration began, the path the check sampled). Simultaneous
// (all_hinges): every hinge moves and each one's cap is its share of the
// largest error, so a saturated move is a straight line in angle space.
void Controller::paper_rates(const float error_rad[kHingeCount], float rate_rad_s[kHingeCount],
                             bool all_hinges) {
  const float max_err = max_abs(error_rad, kHingeCount);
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
  uint8_t active_pos = kHingeCount;
  for (uint8_t k = 0; k < kHingeCount && active_pos == kHingeCount; ++k) {
    if (settle_[config_.path.order[k]] < config_.settle_cycles) active_pos = k;
  }
  const uint8_t active = active_pos < kHingeCount ? config_.path.order[active_pos] : kHingeCount;
  active_hinge_ = active;
  // A hinge that has started keeps going to its target when an earlier one leaves
  // the band again (slip, a coarse encoder): sending it back to its start made the
  // two chase each other and never settle.
  if (active_pos < kHingeCount && active_pos > started_pos_) {
    started_pos_ = active_pos;
    pid_[active].reset();  // a new set-point: its hold integrator no longer applies
  }
  const uint8_t moving_to = active_pos > started_pos_ ? active_pos : started_pos_;
  for (uint8_t k = 0; k < kHingeCount; ++k) {
    const uint8_t h = config_.path.order[k];
    const float e = k <= moving_to ? error_rad[h] : path_.start_rad()[h] - theta_rad_[h];
    rate_rad_s[h] = pid_[h].update(e, theta_rad_[h], config_.dt_s, config_.gains[h], config_.rate_max_rad_s);
  }
}

bool Controller::walk_chain_now() { return walk_chain(theta_rad_); }

bool Controller::walk_chain(const float at_rad[kHingeCount]) {
  // Bitwise: the walk is a pure function of the angles' bits.
  if (chain_valid_ && memcmp(chain_theta_rad_, at_rad, sizeof chain_theta_rad_) == 0) return true;
  unit_valid_ = false;  // made at the old chain
  chain_valid_ = chain_poses(config_.geom, at_rad, &chain_) == Status::kOk;
  memcpy(chain_theta_rad_, at_rad, sizeof chain_theta_rad_);
  return chain_valid_;
}

void Controller::prepare_chain(const float theta_rad[kHingeCount]) {
  if (theta_rad != prepared_theta_rad_) memcpy(prepared_theta_rad_, theta_rad, sizeof prepared_theta_rad_);
  prepared_ = true;
  if (!fast()) {
    walk_chain(theta_rad);
    return;
  }
  // The fast cycle walks the chain at the lead angles: they follow from the
  // reading and the reference as the last cycle left it. With a leg under way,
  // its unit wheels too: the next cycle's b.
  ref_.delayed_rad(config_.lag, prepared_ref_fb_rad_);
  lead_angles(theta_rad, prepared_ref_fb_rad_, prepared_lead_rad_);
  prepared_ref_version_ = ref_.version();
  lead_ready_ = true;
  if (walk_chain(prepared_lead_rad_) && !ref_.done()) unit_wheels();
}

const float* Controller::unit_wheels() {
  const float* dir = ref_.direction();
  if (!unit_valid_ || memcmp(unit_dir_, dir, sizeof unit_dir_) != 0) {
    memcpy(unit_dir_, dir, sizeof unit_dir_);
    unit_valid_ = chain_valid_ && chain_wheel_speeds(config_.geom, config_.wheel_factors, chain_, dir, nullptr,
                                                     unit_rad_s_) == Status::kOk;
    if (unit_valid_) {
      // What follows from b alone: its largest wheel and the path acceleration
      // the motors allow along it (motor accel / top speed times the unloaded bound).
      unit_largest_rad_s_ = max_abs_finite(unit_rad_s_, kWheelCount);  // checked finite above
      const float unloaded = unit_largest_rad_s_ > 0.0f ? config_.wheel_limit_rad_s / unit_largest_rad_s_ : 0.0f;
      unit_unloaded_rad_s_ = unloaded;
      unit_accel_rad_s2_ = unloaded * config_.accel_per_speed_1_s;
      const float a_dt2 = unit_accel_rad_s2_ * config_.dt_s * config_.dt_s;
      unit_stop_gain_ = a_dt2 > 0.0f ? 2.0f / a_dt2 : 0.0f;
    }
  }
  return unit_valid_ ? unit_rad_s_ : nullptr;
}

const ChainPoses* Controller::chain_at(const float theta_rad[kHingeCount]) const {
  return chain_valid_ && memcmp(chain_theta_rad_, theta_rad, sizeof chain_theta_rad_) == 0 ? &chain_ : nullptr;
}

bool Controller::paper_twists(const float error_rad[kHingeCount], Twist2 twists[kBlockCount], bool all_hinges) {
  paper_rates(error_rad, rate_cmd_rad_s_, all_hinges);
  return walk_chain_now() && reconfiguration_twists(config_.geom, chain_, rate_cmd_rad_s_, twists) == Status::kOk;
}

// The one place the locomotion command (V, phi, omega of block 1) becomes the
// command the LKM gets, once a locomotion cycle: the move's world-frame
// trajectory held by feedback on the pose estimate (trajectory_hold.h). Not
// moving (fast, reshaping), the command is zero and the same feedback holds
// block 1 where the reconfiguration began, or where a handed-back move's
// reference paused: the RKM keeps block 1 still only as far as the wheels do
// what they are told (docs/state_machine.md).
BodyCommand Controller::held_command(bool moving) {
  const BodyCommand motion = moving ? BodyCommand{v1x_m_s_, v1y_m_s_, omega_rad_s_} : BodyCommand{0.0f, 0.0f, 0.0f};
  return in_ != nullptr ? hold_.command(config_.hold, motion, in_->pose, in_->pose_valid, config_.dt_s) : motion;
}

// Block 1 is held in place while reshaping: asked for (hold_reshape), a pose to
// hold by and the hold on (hold_kp > 0). Off by default: on odometry alone, or
// a centimetre-class pose sensor, the estimate is no better than the drift it
// would correct, and holding it moved block 1 more, not less (docs/state_machine.md).
bool Controller::holds_place() const {
  return config_.hold_reshaping && in_ != nullptr && in_->pose_valid && config_.hold.kp_per_s > 0.0f;
}

// The four blocks' twists for block 1's `cmd` at the chain last walked.
bool Controller::body_twists(const BodyCommand& cmd, Twist2 twists[kBlockCount]) const {
  return locomotion_twists(config_.geom, chain_, cmd.vx_m_s, cmd.vy_m_s, cmd.omega_rad_s, twists) == Status::kOk;
}

bool Controller::locomotion_command_twists(Twist2 twists[kBlockCount]) {
  const BodyCommand cmd = held_command(true);
  return walk_chain_now() && body_twists(cmd, twists);
}


void Controller::reshape_cycle(const float error_rad[kHingeCount], ControllerOutput& out) {
  ++reconfig_cycles_;
  if (all_settled() && (!fast() || ref_.done())) {
    push_event(ControllerEvent::kSettled, reconfig_cycles_);
    if (motion_active_) {
      enter(Phase::kLocomoting);
      locomote(error_rad, out);
    } else {
      enter(Phase::kIdle);
    }
    return;
  }
  if (fast()) {
    fast_cycle(false, out);
    return;
  }
  Twist2 twists[kBlockCount];
  if (paper_twists(error_rad, twists, config_.simultaneous)) drive(twists, out);
}

void Controller::locomotion_cycle(const float error_rad[kHingeCount], ControllerOutput& out) {
  for (uint8_t h = 0; h < kHingeCount; ++h) {
    if (absf(error_rad[h]) > config_.handback_rad) {
      hand_back(h, error_rad, out);
      return;
    }
  }
  locomote(error_rad, out);
}

void Controller::locomote(const float error_rad[kHingeCount], ControllerOutput& out) {
  if (config_.move_correct && fast()) {
    fast_cycle(true, out);
    return;
  }
  Twist2 twists[kBlockCount];
  if (!locomotion_command_twists(twists)) return;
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

// The fast cycle's kinematic shape: the reading plus the reference's way since
// ref_fb, the reference it is compared with (fast_cycle).
void Controller::lead_angles(const float theta_rad[kHingeCount], const float ref_fb[kHingeCount],
                             float lead_rad[kHingeCount]) const {
  const float* ref_now = ref_.now_rad();
  for (uint8_t h = 0; h < kHingeCount; ++h) {
    const float lead = theta_rad[h] + (ref_now[h] - ref_fb[h]);
    // Not past a stop of the hinge range the kinematics take (a reference
    // braking onto 0 or pi while the hinge is there already).
    lead_rad[h] = lead < 0.0f || lead > kPi ? theta_rad[h] : lead;
  }
}

// One cycle of the fast controller. Wheel speeds are linear in the hinge rates
// and the twist, so the cycle's wheels are w = a + s * b: a from the locomotion
// and the feedback, b from a unit speed along the present leg. s, the path
// speed, is the largest that keeps every |a_k + s b_k| within the margin of the
// motor limit, that the motors can reach from last cycle's (motor acceleration
// / top speed times the unloaded bound), and that still stops at the leg's end.
void Controller::fast_cycle(bool with_locomotion, ControllerOutput& out) {
  // The reference of track_lag ago and the lead angles (below) as prepare_chain()
  // made them for this reading and this reference, else worked out here.
  const bool prepared = lead_ready_ && prepared_ref_version_ == ref_.version() &&
                        memcmp(prepared_theta_rad_, theta_rad_, sizeof prepared_theta_rad_) == 0;
  float ref_fb[kHingeCount];
  if (prepared) {
    memcpy(ref_fb, prepared_ref_fb_rad_, sizeof ref_fb);
  } else {
    ref_.delayed_rad(config_.lag, ref_fb);
  }
  float feedback[kHingeCount];
  fast_feedback(ref_fb, with_locomotion, feedback);
  {
    // The kinematics run at the shape the hinges have while the wheels act: the
    // measurement plus the reference's way since the reference it is compared
    // with (at the wheels' limit a hinge turns ~4 deg a cycle, and a chain
    // walked a cycle behind moves block 1 when the RKM means it to stay). At rest
    // that is the measurement, whose walk is kept while it reads the same.
    float lead_rad[kHingeCount];
    if (prepared) {
      memcpy(lead_rad, prepared_lead_rad_, sizeof lead_rad);
    } else {
      lead_angles(theta_rad_, ref_fb, lead_rad);
    }
    if (!walk_chain(lead_rad)) return;
  }
  // a: the feedback's hinge rates (and block 1's motion, or the hold of its
  // place) straight to the wheels, RKM + LKM + BKM in one pass
  // (kinematics.h chain_wheel_speeds).
  {
    const bool with_body = with_locomotion || holds_place();
    Twist2 motion{0.0f, 0.0f, 0.0f};
    if (with_body) {
      const BodyCommand cmd = held_command(with_locomotion);
      motion = Twist2{cmd.vx_m_s, cmd.vy_m_s, cmd.omega_rad_s};
    }
    if (chain_wheel_speeds(config_.geom, config_.wheel_factors, chain_, feedback, with_body ? &motion : nullptr,
                           out.wheel_rad_s) != Status::kOk) {
      zero(out);
      return;
    }
  }
  float speed_rad_s = 0.0f;
  if (!ref_.done()) {
    const float* unit_rad_s = unit_wheels();  // b: usually made between cycles (prepare_chain)
    if (unit_rad_s == nullptr) {
      zero(out);
      return;
    }
    speed_rad_s = path_speed(out.wheel_rad_s, unit_rad_s, feedback);
    // Block 1's four wheels (and any other that b leaves still) have b = 0:
    // nothing to add (a -0 stays -0, which every use reads as 0).
    for (uint8_t k = 0; k < kWheelCount; ++k) {
      if (!fbits::is_zero(unit_rad_s[k])) out.wheel_rad_s[k] += speed_rad_s * unit_rad_s[k];
    }
  }
  send(out);
  const float* dir = ref_.direction();  // zero when done
  for (uint8_t h = 0; h < kHingeCount; ++h) {
    const float rate_rad_s = ref_.done() ? feedback[h] : feedback[h] + speed_rad_s * dir[h];
    rate_cmd_rad_s_[h] = rate_rad_s * out.scale;
  }
  saw_scale(out.scale);
  ref_.advance(speed_rad_s * out.scale, config_.dt_s);
}

// The fast feedback's hinge rates on the reference of track_lag ago, ref_fb.
// (Its own function, as path_speed(), so that each one's locals stay within
// the AVR's short frame displacements.)
__attribute__((noinline)) void Controller::fast_feedback(const float ref_fb[kHingeCount], bool with_locomotion,
                                                         float feedback[kHingeCount]) {
  // The feedback's hinge angles: the estimate (hinge_estimate.h; reading and
  // wheel rates, both taken during the last cycle) a cycle on, where the hinges
  // are as this command reaches the wheels, so compared with the reference a
  // cycle younger; without measured rates, the reading.
  float ref_ahead[kHingeCount];
  ref_.delayed_rad(config_.lag_ahead, ref_ahead);
  const bool holding = ref_.done();
  const float counter_gain = counter_on_ ? disturbance_gain() : 0.0f;
  const bool reading_integral = with_locomotion && config_.integrate_reading;
  for (uint8_t h = 0; h < kHingeCount; ++h) {
    const bool ahead = estimate_.known(h);
    const float at_rad = ahead ? estimate_.ahead_rad(h, in_->hinge_rate_rad_s[h], config_.dt_s) : theta_rad_[h];
    // Holding a shape (the reference at rest: moving in it, or settling), the
    // rate the wheels measured over the last cycle against the reference's over
    // the same stretch: damping that acts as soon as the wheels move the hinge,
    // a motor lag before its angle shows it. (Along a moving reference it only
    // dragged: the hinges lag its braking, and time to the band grew by 10 %.)
    const float rate_error = ahead && holding
                                 ? (ref_ahead[h] - ref_fb[h]) * config_.per_cycle_1_s - in_->hinge_rate_rad_s[h]
                                 : 0.0f;
    const float error = (ahead ? ref_ahead[h] : ref_fb[h]) - at_rad;
    // Moving in a held shape on a coarse encoder (config.cpp), the
    // integrator works on the encoder's reading (against the reference as old
    // as it): what the wheels do not see (a gain error, slip, the floor's pull)
    // biases the estimate inside its cell, while the hinges' wander dithers the
    // reading across the cells, so over the integrator's second the reading is
    // the unbiased one. At rest nothing dithers it (docs/state_machine.md).
    const float i_error =
        reading_integral && ahead && holding ? ref_fb[h] - theta_rad_[h] : error;
    feedback[h] = pid_[h].update_with_rate(error, rate_error, i_error, config_.dt_s, config_.fast_gains,
                                           config_.feedback_cap_rad_s);
    // Holding, the disturbance the motors' own loops leave (speed noise): the
    // rate the wheels measured against the one the commands give through the
    // motors' lag, countered at once, not a lag later by its angle; only on
    // motors slow enough for it to help (update_motor_lag(), motor_lag.h).
    if (ahead && holding && counter_on_) {
      const float counter = counter_gain * (rate_model_rad_s_[h] - in_->hinge_rate_rad_s[h]);
      const float cap = config_.feedback_cap_rad_s;
      feedback[h] = fminf(fmaxf(feedback[h] + counter, -cap), cap);
    }
  }
}

// The path speed s of a leg under way: the largest that keeps every
// |a_k + s b_k| within the wheel limit, that the motors reach from last
// cycle's, and from which the reference still stops at the leg's end.
__attribute__((noinline)) float Controller::path_speed(const float a_rad_s[kWheelCount],
                                                       const float unit_rad_s[kWheelCount],
                                                       const float feedback[kHingeCount]) const {
  const float limit_rad_s = config_.wheel_limit_rad_s;
  const float largest = unit_largest_rad_s_;  // made with b (unit_wheels)
  // The feedback's share along the leg, where the hinges are behind the
  // reference (catching up), takes its wheels from the margin, not from the
  // path speed: what puts them behind (slip, hinge friction, the motors' gain)
  // lasts as long as the move, and charged to the path speed it slowed the
  // reference by as much, cycle after cycle (random changes on the twin: 2-3 %
  // of the time, up to 7 %). Should it need more than the margin, send()
  // scales every wheel to the motor limit and the PIDs see what was achieved.
  // (Capped at the margin, the hinges met the reference's end farther
  // behind, and I->[35,20,90] hovered at the 1 deg band's edge on 2 of 20 seeds.)
  const float along = ref_.along_leg(feedback);
  const float catching_up = fbits::sign_set(along) ? 0.0f : along;
  const float bound = fminf(wheel_limited_speed(a_rad_s, unit_rad_s, limit_rad_s, largest) + catching_up,
                            unit_unloaded_rad_s_);
  const float accel = unit_accel_rad_s2_;
  const float remaining = ref_.remaining_rad();
  // The fastest speed from which, a cycle at a time, the reference still
  // stops at the leg's end: v dt + v^2 / (2 a) <= remaining, solved for v.
  // (2 / (a dt^2) was made with b: no division here.)
  const float a_dt = accel * config_.dt_s;
  // (A braking run shorter than a cycle is one step: at most remaining / dt.)
  const float one_step = remaining * config_.per_cycle_1_s;
  float stop = one_step;
  if (!fbits::is_zero(unit_stop_gain_)) {
    stop = fminf(a_dt * (sqrtf(0.25f + remaining * unit_stop_gain_) - 0.5f), one_step);
  }
  const float speed_rad_s = fminf(fminf(ref_.speed_rad_s() + accel * config_.dt_s, bound), stop);
  return fbits::positive(speed_rad_s) ? speed_rad_s : 0.0f;
}

// Anti-windup against the wheels: the PIDs learn the share of their output the
// 16 wheels actually got.
void Controller::saw_scale(float scale) {
  for (uint8_t h = 0; h < kHingeCount; ++h) pid_[h].achieved(scale);
}

void Controller::zero(ControllerOutput& out) {
  for (uint8_t w = 0; w < kWheelCount; ++w) out.wheel_rad_s[w] = 0.0f;
  for (uint8_t c = 0; c < kRoboclawCount; ++c) {
    for (uint8_t ch = 0; ch < kRoboclawChannelCount; ++ch) out.speed_qpps[c][ch] = 0;
  }
  out.scale = 1.0f;
}

void Controller::drive(const Twist2 twists[kBlockCount], ControllerOutput& out) {
  if (all_wheel_speeds(config_.geom, twists, out.wheel_rad_s) != Status::kOk) {
    zero(out);
    return;
  }
  send(out);
  for (uint8_t h = 0; h < kHingeCount; ++h) rate_cmd_rad_s_[h] *= out.scale;
  saw_scale(out.scale);
}

// out.wheel_rad_s -> one common scale to the motor limit -> QPPS per motor output.
void Controller::send(ControllerOutput& out) {
  if (!config_.routes_ok) {
    zero(out);
    return;
  }
  out.scale = scale_to_limit(out.wheel_rad_s, config_.motor_max_rad_s);
  for (uint8_t c = 0; c < kRoboclawCount; ++c) {
    for (uint8_t ch = 0; ch < kRoboclawChannelCount; ++ch) out.speed_qpps[c][ch] = 0;
  }
  int8_t sign[kWheelCount];
  for (uint8_t w = 0; w < kWheelCount; ++w) sign[w] = config_.route[w].sign;
  int32_t qpps[kWheelCount];
  wheels_rad_s_to_qpps_per_rad(out.wheel_rad_s, config_.wheel_counts_per_rad, sign, qpps);
  for (uint8_t w = 0; w < kWheelCount; ++w) {
    const WheelRoute& r = config_.route[w];
    if (r.sign != 0) out.speed_qpps[r.controller][r.channel] = qpps[w];  // 0: not driven
  }
}

// The motors' lag from last cycle's commands and the rates the wheels measured
// over it (motor_lag.h), then the disturbance counter's model: last cycle's
// commanded hinge rates through that lag, what the wheels should have measured
// without a disturbance. While the counter is off (quick motors) the model
// just follows the measurement, at no cost, and starts from it when it engages.
void Controller::update_motor_lag(const ControllerInput& in) {
  // Samples from reshaping only, where the commands excite the lag (the hinges
  // at the wheels' limit) and nothing else moves the wheels: moving in a held
  // shape the hinge commands are small corrections, and a wheel that does not
  // follow its command there (stalled) read as slow motors and engaged the
  // counter; a morph on the move is the control cycle's heaviest mode.
  const bool drove = phase_ == Phase::kReshaping;
  const uint8_t measured = static_cast<uint8_t>(in.hinge_rate_mask & ~in.hinge_invalid_mask);
  motor_lag_.update(config_.motor_lag, rate_cmd_rad_s_, in.hinge_rate_rad_s, drove ? measured : 0);
  // A new twist's wheels reach their speeds through the same lag, each read at
  // its own time of the cycle: the chain fit reads their acceleration as hinge
  // motion the hinge commands did not give, and a counter to it moved the
  // hinges (on the combined plant 2.5 -> 3.4 deg right after a move began). So
  // the counter waits until the wheels are within kTwistSettled of the twist.
  const float rho = motor_lag_.persistence();
  const bool twist_settled = fbits::less(twist_left_, kTwistSettled);
  if (!twist_settled) twist_left_ *= rho;
  counter_on_ = motor_lag_.engaged() && twist_settled && config_.kdist > 0.0f;
  if (counter_on_) {
    const float blend = 1.0f - rho;
    for (uint8_t h = 0; h < kHingeCount; ++h) {
      rate_model_rad_s_[h] += blend * (rate_cmd_rad_s_[h] - rate_model_rad_s_[h]);
    }
  } else {
    memcpy(rate_model_rad_s_, in.hinge_rate_rad_s, sizeof rate_model_rad_s_);
  }
}

// fast_kdist times the engagement times the persistence squared: the share of a
// disturbance still there a measurement (a cycle old) and a command (a cycle
// on) later, as far as the lag makes the counter useful; 0 while it is off.
float Controller::disturbance_gain() const {
  if (!counter_on_) return 0.0f;
  const float rho = motor_lag_.persistence();
  return config_.kdist * motor_lag_.engagement() * rho * rho;
}

void Controller::cycle(const ControllerInput& in, ControllerOutput& out) {
  prepared_ = false;  // made for this cycle's reading; the next is prepared anew
  run_cycle(in, out);
  lead_ready_ = false;
}

void Controller::run_cycle(const ControllerInput& in, ControllerOutput& out) {
  zero(out);
  update_motor_lag(in);
  // Nothing driven unless a handler says so this cycle (an angle the kinematics
  // refuse, say, leaves every wheel and every hinge rate at zero).
  for (uint8_t h = 0; h < kHingeCount; ++h) rate_cmd_rad_s_[h] = 0.0f;
  if (finite3(in.theta_rad)) {
    const uint8_t rates = theta_known_ ? static_cast<uint8_t>(in.hinge_rate_mask & ~in.hinge_invalid_mask) : 0;
    estimate_.update(config_.estimate, in.theta_rad, theta_rad_, in.hinge_rate_rad_s, rates, config_.dt_s);
    for (uint8_t h = 0; h < kHingeCount; ++h) theta_rad_[h] = in.theta_rad[h];
    theta_known_ = theta_known_ || in.hinge_invalid_mask == 0;
  }
  if (phase_ == Phase::kBoot) ++boot_cycles_;
  in_ = &in;  // for this cycle only
  update_faults(in);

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
      return;
    case Phase::kCheckingPath:
      return;  // nothing moves before the path is known clear
    case Phase::kReshaping:
      reshape_cycle(error_rad, out);
      return;
    case Phase::kLocomoting:
    case Phase::kMorphChecking:  // moving in the present shape meanwhile
      locomotion_cycle(error_rad, out);
      return;
    case Phase::kMorphing:
      morph_cycle(error_rad, out);
      return;
    case Phase::kIdle:
    case Phase::kFault:
    case Phase::kEstop:
      return;  // every wheel at zero
  }
}

}  // namespace htetro
