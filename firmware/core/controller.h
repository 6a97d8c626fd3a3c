// Two controllers behind one parameter (`controller`): `paper`, the one of
// section 2.4 of the paper, and `fast` (the default), whose hinge rates are set
// each cycle by the wheels' limit along a planned joint-space path.
//
// paper, past it where marked:
//   - reconfiguration handler: PID per hinge -> theta_dot* -> RKM -> BKM;
//   - locomotion handler: block 1 twist -> LKM -> BKM (optionally plus the RKM
//     hinge correction while moving, "reconfigure-while-moving");
//   - morph while moving (morph_moving = 1, past the paper's main limitation): a
//     shape set while LOCOMOTING is reached on the move, LKM at the measured
//     shape + RKM of every hinge's PID rate (docs/model.md, superposition);
//   - controller selector and the robot's state machine (docs/state_machine.md);
//   - every hinge held by its PID while another moves (the settled ones at the
//     target, the ones still waiting where they were);
//   - all 16 wheel speeds scaled down together to the motor limit, then mapped to
//     Roboclaw (controller, channel, sign) and converted to QPPS.
//
// fast (docs/state_machine.md "The fast controller"):
//   - a reference moves along the planned path (path.h; around a self-collision
//     when the straight line has one) at the largest speed that keeps every one
//     of the 16 wheels at or under (1 - wheel_margin) of the motor limit, with
//     the path acceleration the motors allow, slowing to stop at the leg's end:
//     all hinges arrive together;
//   - every hinge follows that reference by PI feedback on the reference of
//     track_lag_s ago (the measurement's age plus the wheels' response), held
//     all the time;
//   - the integrators see the rate achieved after the 16 wheels were scaled;
//   - while moving, the same feedback holds the shape (move_correct) and a new
//     shape is reached on the move (morph_moving), the locomotion's wheel speeds
//     taking their share of the limit first.
//
// The controller never touches a port: the Firmware feeds it one ControllerInput
// per control cycle and sends the ControllerOutput. Host commands arrive through
// set_shape / set_motion / stop / estop / clear and are validated before any
// state changes.
#pragma once

#include <stdint.h>

#include "event_queue.h"
#include "hinge_estimate.h"
#include "kinematics.h"
#include "motor_lag.h"
#include "params.h"
#include "path.h"
#include "protocol_gen.h"
#include "pid.h"
#include "status.h"
#include "trajectory_hold.h"

namespace htetro {

// kRoboclawCount, kRoboclawChannelCount: constants.h.

// The state machine's states, numbered as the protocol reports them.
using RobotState = proto::RobotState;

// Fault bits use the protocol's numbering (proto::FaultBit) so telemetry carries
// them as they are. Which ones persist (block clear) is in docs/state_machine.md.
constexpr uint32_t fault_mask(proto::FaultBit bit) { return proto::mask_of(bit); }
constexpr uint32_t kFaultHingeStaleMask = 0x7ul << static_cast<uint8_t>(proto::FaultBit::kHinge1Stale);
constexpr uint32_t kFaultHingeJumpMask = 0x7ul << static_cast<uint8_t>(proto::FaultBit::kHinge1Implausible);
constexpr uint32_t kFaultRoboclawMask = 0xFFul << static_cast<uint8_t>(proto::FaultBit::kRoboclaw80Missing);
constexpr uint32_t kFaultHostTimeout = proto::mask_of(proto::FaultBit::kHostLinkTimeout);
constexpr uint32_t kFaultOverrun = proto::mask_of(proto::FaultBit::kLoopOverrun);
constexpr uint32_t kFaultHingeDisagreeMask = 0x7ul << static_cast<uint8_t>(proto::FaultBit::kHinge1Disagrees);
// The Roboclaws' own reports (device_health.h); a stall is not among the persistent causes: with the
// wheels at zero it shows no more.
constexpr uint32_t kFaultDeviceMask = proto::mask_of(proto::FaultBit::kRoboclawError) |
                                      proto::mask_of(proto::FaultBit::kBatteryLow) |
                                      proto::mask_of(proto::FaultBit::kWheelStalled);
constexpr uint32_t kFaultDevicePersistentMask =
    proto::mask_of(proto::FaultBit::kRoboclawError) | proto::mask_of(proto::FaultBit::kBatteryLow);
// Causes that clear() waits out: still there means still faulted.
constexpr uint32_t kFaultPersistentMask =
    kFaultHingeStaleMask | kFaultRoboclawMask | kFaultHingeDisagreeMask | kFaultDevicePersistentMask;

// Things the host should hear about beyond state and fault changes (which the
// Firmware reports by comparing before and after).
enum class ControllerEvent : uint8_t {
  kNone = 0,
  kSettled = 1,       // every hinge settled at the target; detail = cycles it took
  kHandBack = 2,      // a hinge error passed handback_rad while moving; detail = hinge 1..3
  kPathRefused = 3,   // the path to the target collides; detail = Status
  kHostTimeout = 4,   // motion stopped: no valid host frame in time
};

struct EventRecord {
  ControllerEvent event;
  uint32_t detail;
};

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
};

struct ControllerOutput {
  float wheel_rad_s[kWheelCount];    // after the common scaling, wheel 4*b+k
  int32_t speed_qpps[kRoboclawCount][kRoboclawChannelCount];
  float scale;                       // factor scale_to_limit applied (1 = none)
};

// Which controller runs (parameter `controller`).
enum class ControllerKind : uint8_t { kPaper = 0, kFast = 1 };

// What the controller is doing: one value per mode and morph phase. The
// protocol's RobotState is a function of it (state_of()).
enum class Phase : uint8_t {
  kBoot = 0,          // BOOT: waiting for the probe and the first hinge readings
  kIdle = 1,          // IDLE: wheels at zero
  kCheckingPath = 2,  // RECONFIGURING: the path is being checked, wheels at zero
  kReshaping = 3,     // RECONFIGURING: hinges on their way to the target
  kLocomoting = 4,    // LOCOMOTING in the target shape
  kMorphChecking = 5, // LOCOMOTING: a new shape's path is being checked, shape kept
  kMorphing = 6,      // LOCOMOTING: reaching the new shape on the move
  kFault = 7,         // FAULT: wheels at zero
  kEstop = 8,         // ESTOP: wheels at zero
};
RobotState state_of(Phase phase);

// Values derived from the parameter table (refreshed by configure()).
// A delay of the fast reference in cycles, clamped to its history: whole cycles
// and the fraction between two (Reference::split(); worked out once per
// configuration, where a float-to-integer conversion is a library call).
struct LagSplit {
  uint8_t whole;
  float frac;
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
  HingeEstimateConfig estimate{0.0f};  // fast: the hinges between the encoder's steps
};

// make_controller_config (config.h) fills it from the parameter table.

// fast: the largest s >= 0 with every |a_k + s b_k| <= limit_rad_s (each wheel's
// room in b's direction, never below 0, over |b_k|), and at most
// limit_rad_s / largest_b_rad_s (largest_b_rad_s = max |b_k| > 0). Finite inputs.
float wheel_limited_speed(const float a_rad_s[kWheelCount], const float b_rad_s[kWheelCount], float limit_rad_s,
                          float largest_b_rad_s);

// The fast controller's reference: a point moving along the legs of a checked
// path, and its last few positions (the feedback compares the measurement with
// the reference of track_lag_cycles ago, as old as the measurement is).
class Reference {
 public:
  static constexpr uint8_t kMaxLag = 6;  // cycles of history kept
  // At the start of `path`'s clear plan, at rest.
  void start(const PathCheck& path);
  // At rest at `at_rad`, nothing left to travel (a held shape).
  void hold(const float at_rad[kHingeCount]);
  bool done() const { return leg_ >= legs_; }
  // Unit direction of the present leg (largest component +-1); zero when done.
  const float* direction() const { return dir_; }
  float remaining_rad() const { return done() ? 0.0f : leg_len_rad_ - along_rad_; }
  // The component along the present leg of hinge rates `rate_rad_s`, in the
  // leg's speed units (rate . dir / |dir|^2); 0 when done.
  float along_leg(const float rate_rad_s[kHingeCount]) const;
  float speed_rad_s() const { return speed_rad_s_; }
  // Move on by speed * dt_s along the leg (the speed achieved this cycle). At a
  // leg's end the next leg begins at rest.
  void advance(float speed_rad_s, float dt_s);
  const float* now_rad() const { return hist_[head_]; }
  // Where the reference was `cycles` ago (fractions interpolate; at most kMaxLag).
  void delayed_rad(float cycles, float out_rad[kHingeCount]) const;
  void delayed_rad(const LagSplit& lag, float out_rad[kHingeCount]) const;  // the same, split
  static LagSplit split(float cycles);
  // Changes whenever the reference does (start, hold, advance): what was
  // worked out from it stays valid while this reads the same.
  uint8_t version() const { return version_; }
  const float* leg_start_rad() const { return from_; }
  const float* leg_end_rad() const { return to_; }
  // 1 / |end - start|^2 of the present leg (0 for a zero-length one), worked
  // out when the leg begins (a division is ~480 AVR cycles).
  float leg_inv_len2() const { return inv_len2_; }
  const float* final_rad() const { return final_; }

 private:
  void begin_leg();
  void push(const float at_rad[kHingeCount]);
  PathCheck path_;  // start, target and the plan (corners) of the legs
  uint8_t legs_ = 0;
  uint8_t leg_ = 0;
  float from_[kHingeCount] = {0.0f, 0.0f, 0.0f};
  float to_[kHingeCount] = {0.0f, 0.0f, 0.0f};
  float dir_[kHingeCount] = {0.0f, 0.0f, 0.0f};
  float final_[kHingeCount] = {0.0f, 0.0f, 0.0f};
  float leg_len_rad_ = 0.0f;
  float inv_len2_ = 0.0f;
  float dir_norm2_inv_ = 0.0f;  // 1 / |dir|^2 = leg_len^2 / |end - start|^2, once per leg
  float along_rad_ = 0.0f;
  float speed_rad_s_ = 0.0f;
  float hist_[kMaxLag + 1][kHingeCount] = {};
  uint8_t head_ = 0;
  uint8_t version_ = 0;
};

class Controller {
 public:
  Controller();

  // Take the parameters in force (call again whenever they change):
  // make_controller_config (config.h), and the chain walked afresh.
  void configure(const Params& params);

  // Host commands. Refused (state unchanged) with: kBusy in BOOT or without a
  // hinge reading, kFaulted in FAULT/ESTOP, kNotFinite / kOutOfRange for bad
  // numbers, kCollision when the target shape itself collides. A clear target
  // starts RECONFIGURING with the path check; inline_samples of it run at once
  // (a collision found there, with no detour left, is returned as kCollision and
  // nothing changes), the rest runs in background() and a collision found there
  // ends in IDLE with a kPathRefused event. Wheels stay at zero until a whole
  // path is clear. With morph_moving, a shape set while LOCOMOTING keeps the
  // robot moving in its present shape while the path is checked (same refusals;
  // a collision found between cycles is a kPathRefused event and nothing
  // changes), then morphs on the move and stays LOCOMOTING.
  Status set_shape(const float target_rad[kHingeCount], uint16_t inline_samples);
  // Block 1 twist. (0, any, 0) ends locomotion. Starts with reconfiguration if the
  // shape is not settled (the selector), holding the present shape when no
  // target was ever given.
  Status set_motion(float v_m_s, float phi_rad, float omega_rad_s);
  Status stop();    // RECONFIGURING/LOCOMOTING -> IDLE, targets dropped
  Status estop();   // any state -> ESTOP
  Status clear();   // FAULT/ESTOP -> IDLE unless a fault persists (kFaulted)

  // Work between control cycles (the path check); true while some remains.
  bool background(uint16_t max_samples);

  // One control cycle.
  void cycle(const ControllerInput& in, ControllerOutput& out);

  // The chain walk (the trigonometry of the shape, ~16k AVR cycles) for hinge
  // angles read between cycles: the Firmware calls it once the encoders have
  // delivered, and the next cycle at these angles finds the walk done (the fast
  // controller's at its lead angles, which follow from these and the reference
  // the last cycle left). The walk depends on the shape alone, so it is made
  // when the shape read changes.
  // A leg begun between cycles (a shape command, a path check done in
  // background()) after this call makes it again at the same angles, so the
  // first cycle of the leg finds its unit wheels made too.
  void prepare_chain(const float theta_rad[kHingeCount]);
  // The walked chain if it is at exactly these angles (their bits), else null.
  const ChainPoses* chain_at(const float theta_rad[kHingeCount]) const;

  Phase phase() const { return phase_; }
  RobotState state() const { return state_of(phase_); }
  uint32_t faults() const { return faults_; }          // latched
  uint32_t live_faults() const { return live_faults_; } // as of the last cycle
  bool has_target() const { return has_target_; }
  const float* target_rad() const { return target_rad_; }
  const float* theta_rad() const { return theta_rad_; }
  // Hinge rates commanded last cycle, after the common wheel scaling.
  const float* rate_cmd_rad_s() const { return rate_cmd_rad_s_; }
  float motion_v_m_s() const { return motion_active_ ? v_m_s_ : 0.0f; }
  float motion_phi_rad() const { return motion_active_ ? phi_rad_ : 0.0f; }
  float motion_omega_rad_s() const { return motion_active_ ? omega_rad_s_ : 0.0f; }
  // Block 1's commanded velocity in frame 1, (v cos phi, v sin phi), computed
  // once when the command came (trig costs ~1.8k cycles a call on the AVR).
  float motion_vx_m_s() const { return motion_active_ ? v1x_m_s_ : 0.0f; }
  float motion_vy_m_s() const { return motion_active_ ? v1y_m_s_ : 0.0f; }
  bool motion_pending() const { return motion_active_; }
  bool checking_path() const { return path_.running(); }
  bool morph_pending() const { return phase_ == Phase::kMorphChecking; }
  bool morphing() const { return phase_ == Phase::kMorphing; }
  uint16_t path_samples_checked() const { return path_.samples_checked(); }
  // The path being checked or executed (its plan: how many legs, through which corners).
  const PathCheck& path() const { return path_; }
  const Reference& reference() const { return ref_; }
  // The fast feedback's hinge angles: the reading refined by the wheels' rates.
  const float* estimate_rad() const { return estimate_.angle_rad(); }
  // The motors' lag as estimated (or as set), and the disturbance counter's gain this cycle.
  const MotorLag& motor_lag() const { return motor_lag_; }
  float disturbance_gain() const;
  // Hinge being moved in paper mode (0..2), kHingeCount when none / all.
  uint8_t active_hinge() const { return active_hinge_; }
  uint16_t settle_count(uint8_t hinge) const { return settle_[hinge]; }
  const ControllerConfig& config() const { return config_; }

  // The pose estimate changed frame (a first external fix): the held
  // trajectory moves with it.
  void reframe_pose(const PoseCorrection& c) { hold_.reframe(c); }
  const TrajectoryHold& hold() const { return hold_; }

  // Oldest unread event; false when none. Holds the last kEventQueue events.
  bool pop_event(EventRecord& out) { return events_.pop(out); }

 private:
  static constexpr uint8_t kEventQueue = 4;
  bool fast() const { return config_.kind == ControllerKind::kFast; }

  void run_cycle(const ControllerInput& in, ControllerOutput& out);
  Status command_allowed() const;
  void enter(Phase next);
  void push_event(ControllerEvent event, uint32_t detail) { events_.push_overwrite(EventRecord{event, detail}); }
  void drop_targets();
  void update_faults(const ControllerInput& in);
  void update_motor_lag(const ControllerInput& in);
  void update_settle(const float error_rad[kHingeCount]);
  bool all_settled() const;
  void reset_pids();
  void begin_reshaping();
  void prepare_new_leg();
  void reshape_from_here();
  // paper
  void paper_rates(const float error_rad[kHingeCount], float rate_rad_s[kHingeCount], bool all_hinges);
  bool paper_twists(const float error_rad[kHingeCount], Twist2 twists[kBlockCount], bool all_hinges);
  // fast
  void fast_cycle(bool with_locomotion, ControllerOutput& out);
  void fast_feedback(const float ref_fb[kHingeCount], bool with_locomotion, float feedback[kHingeCount]);
  float path_speed(const float a_rad_s[kWheelCount], const float unit_rad_s[kWheelCount],
                   const float feedback[kHingeCount]) const;
  // both
  void reshape_cycle(const float error_rad[kHingeCount], ControllerOutput& out);
  void locomotion_cycle(const float error_rad[kHingeCount], ControllerOutput& out);
  void locomote(const float error_rad[kHingeCount], ControllerOutput& out);
  // The one place a locomotion command (V, phi, omega) becomes block twists.
  bool locomotion_command_twists(Twist2 twists[kBlockCount]);
  BodyCommand held_command(bool moving);
  bool holds_place() const;
  bool body_twists(const BodyCommand& cmd, Twist2 twists[kBlockCount]) const;
  void hand_back(uint8_t hinge, const float error_rad[kHingeCount], ControllerOutput& out);
  void stage_morph(const PathCheck& check);
  void begin_morph();
  uint8_t off_path_hinge() const;
  void morph_cycle(const float error_rad[kHingeCount], ControllerOutput& out);
  void drive(const Twist2 twists[kBlockCount], ControllerOutput& out);
  void send(ControllerOutput& out);
  void saw_scale(float scale);
  bool walk_chain_now();
  bool walk_chain(const float at_rad[kHingeCount]);
  void lead_angles(const float theta_rad[kHingeCount], const float ref_fb[kHingeCount],
                   float lead_rad[kHingeCount]) const;
  // fast: the 16 wheels of a unit speed along the present leg at the walked
  // chain (made at most once per chain walk and leg); null when the
  // kinematics refuse them.
  const float* unit_wheels();
  void zero(ControllerOutput& out);

  ControllerConfig config_;
  Phase phase_ = Phase::kBoot;
  uint32_t faults_ = 0;
  uint32_t live_faults_ = 0;
  uint32_t reconfig_cycles_ = 0;  // cycles since the present reconfiguration (or morph) began
  uint16_t boot_cycles_ = 0;
  bool booted_ = false;  // BOOT has ended in IDLE once

  float theta_rad_[kHingeCount] = {0.0f, 0.0f, 0.0f};
  bool theta_known_ = false;
  float target_rad_[kHingeCount] = {0.0f, 0.0f, 0.0f};
  bool has_target_ = false;
  float rate_cmd_rad_s_[kHingeCount] = {0.0f, 0.0f, 0.0f};
  // fast_kdist: the hinge rates the commands give through the motors' lag (what
  // the wheels should measure this cycle without a disturbance); while the
  // counter is off, the measured rates (a warm start).
  float rate_model_rad_s_[kHingeCount] = {0.0f, 0.0f, 0.0f};
  bool counter_on_ = false;        // the disturbance counter acts this cycle (update_motor_lag)
  float twist_left_ = 0.0f;        // share of the last twist change the wheels have still to go
  MotorLag motor_lag_;             // the motors' lag, from commanded and measured hinge rates
  uint16_t settle_[kHingeCount] = {0, 0, 0};
  uint8_t active_hinge_ = kHingeCount;
  // Paper: the furthest place in the order that has started its move this run. A
  // hinge that has started keeps its target even when an earlier one drifts out of
  // the band (it is not sent back to where it started).
  uint8_t started_pos_ = 0;
  Pid pid_[kHingeCount];
  PathCheck path_;   // checked, then (RECONFIGURING, morph) executed
  Reference ref_;    // fast: where the hinges should be

  HingeEstimate estimate_;  // fast: the feedback's hinge angles (reading + wheels' rates)
  TrajectoryHold hold_;
  const ControllerInput* in_ = nullptr;  // the cycle's input (pose, hinge rates), set by cycle()

  bool motion_active_ = false;
  float v_m_s_ = 0.0f;
  float phi_rad_ = 0.0f;
  float omega_rad_s_ = 0.0f;
  float v1x_m_s_ = 0.0f;
  float v1y_m_s_ = 0.0f;

  // The chain walked at chain_theta_rad_ (valid when chain_valid_): one walk a
  // cycle serves the LKM and the RKM, and none when the angles read the same
  // as last cycle (the encoders resolve 1 deg, so a still hinge repeats).
  ChainPoses chain_{};
  float chain_theta_rad_[kHingeCount] = {0.0f, 0.0f, 0.0f};
  bool chain_valid_ = false;
  // fast: the wheels of a unit speed along unit_dir_ at chain_ (valid when
  // unit_valid_): they depend only on the shape and the leg, so prepare_chain()
  // makes them with the walk, between cycles.
  float unit_rad_s_[kWheelCount] = {};
  float unit_dir_[kHingeCount] = {0.0f, 0.0f, 0.0f};
  float unit_largest_rad_s_ = 0.0f;  // max |b_k|
  float unit_accel_rad_s2_ = 0.0f;   // the path acceleration along b the motors allow
  float unit_stop_gain_ = 0.0f;      // 2 / (accel dt^2) for the stop distance (0: no acceleration)
  float unit_unloaded_rad_s_ = 0.0f; // the path speed that puts b's largest wheel at the limit
  bool unit_valid_ = false;
  // The angles prepare_chain() was last given since the last cycle (valid when
  // prepared_): a leg begun after it is prepared for again at them.
  float prepared_theta_rad_[kHingeCount] = {0.0f, 0.0f, 0.0f};
  bool prepared_ = false;
  // fast: what prepare_chain() worked out on the way to the walk, the delayed
  // reference and the lead angles: the next cycle takes them while the
  // reference is the version they came from and the reading the angles they
  // were made for (lead_ready_ lasts until the end of the next cycle).
  float prepared_ref_fb_rad_[kHingeCount] = {0.0f, 0.0f, 0.0f};
  float prepared_lead_rad_[kHingeCount] = {0.0f, 0.0f, 0.0f};
  uint8_t prepared_ref_version_ = 0;
  bool lead_ready_ = false;

  EventQueue<EventRecord, kEventQueue> events_;
};

}  // namespace htetro
