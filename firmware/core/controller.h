// The controller of section 2.4 of the paper, past it where marked:
//   - reconfiguration handler: PID per hinge -> theta_dot* -> RKM -> BKM;
//   - locomotion handler: block 1 twist -> LKM -> BKM (optionally plus the RKM
//     hinge correction while moving, "reconfigure-while-moving");
//   - morph while moving (morph_moving = 1, past the paper's main limitation): a
//     shape set while LOCOMOTING is reached on the move, LKM at the measured
//     shape + RKM of every hinge's PID rate (docs/model.md, superposition);
//   - controller selector and the robot's state machine (docs/state_machine.md);
//   - all 16 wheel speeds scaled down together to the motor limit, then mapped to
//     Roboclaw (controller, channel, sign) and converted to QPPS.
//
// The controller never touches a port: the Firmware feeds it one ControllerInput
// per control cycle and sends the ControllerOutput. Host commands arrive through
// set_shape / set_motion / stop / estop / clear and are validated before any
// state changes.
#pragma once

#include <stdint.h>

#include "kinematics.h"
#include "params.h"
#include "protocol_gen.h"
#include "pid.h"
#include "status.h"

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
// Causes that clear() waits out: still there means still faulted.
constexpr uint32_t kFaultPersistentMask = kFaultHingeStaleMask | kFaultRoboclawMask;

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
};

struct ControllerOutput {
  float wheel_rad_s[kWheelCount];    // after the common scaling, wheel 4*b+k
  int32_t speed_qpps[kRoboclawCount][kRoboclawChannelCount];
  float scale;                       // factor scale_to_limit applied (1 = none)
};

// Values derived from the parameter table (refreshed by configure()).
struct ControllerConfig {
  Geometry geom;
  PidGains gains[kHingeCount];
  float rate_max_rad_s = 0.09f;
  float dt_s = 0.066f;
  float settle_band_rad = 0.026f;
  uint16_t settle_cycles = 16;
  float handback_rad = 0.07f;
  uint8_t order[kHingeCount] = {0, 1, 2};
  bool simultaneous = false;
  bool move_correct = false;
  bool morph_moving = false;
  float path_step_rad = 0.035f;
  float theta_min_rad = 0.0f;
  float theta_max_rad = kPi;
  float v_max_m_s = 0.2f;
  float w_max_rad_s = 1.0f;
  float motor_max_rad_s = kNominalMotorMaxRadS;
  float wheel_cpr = static_cast<float>(kNominalWheelCpr);
  uint16_t boot_grace_cycles = 4;  // cycles after the probe for the first hinge readings
  WheelRoute route[kWheelCount];
  bool routes_ok = false;
};

// Fill `out` from the parameters; false when they cannot be used (the store's
// checks make that impossible; the controller then commands zero).
bool make_controller_config(const Params& params, ControllerConfig& out);

// Walks the path the controller will take from `start` to `target`, a few
// samples at a time, looking for self-collision. `straight`: a straight line in
// angle space (simultaneous mode, morph while moving); otherwise hinge by hinge
// in the configured order (paper mode).
class PathCheck {
 public:
  void start(const float start_rad[kHingeCount], const float target_rad[kHingeCount],
             const ControllerConfig& config, bool straight);
  // Check up to max_samples more samples. Returns kOk while running or when the
  // path is clear (see done()), kCollision when a sample collides.
  Status advance(const ControllerConfig& config, uint16_t max_samples);
  bool running() const { return running_; }
  void cancel() { running_ = false; }
  uint16_t samples_checked() const { return checked_; }
  const float* start_rad() const { return start_; }
  const float* target_rad() const { return target_; }

 private:
  bool next_sample(const ControllerConfig& config);  // false when the path is exhausted
  float start_[kHingeCount] = {0.0f, 0.0f, 0.0f};
  float target_[kHingeCount] = {0.0f, 0.0f, 0.0f};
  float sample_[kHingeCount] = {0.0f, 0.0f, 0.0f};
  uint16_t index_ = 0;   // simultaneous: sample number; paper: step within the hinge
  uint16_t count_ = 0;   // simultaneous: samples on the line
  uint8_t leg_ = 0;      // paper mode: position in the hinge order
  uint16_t checked_ = 0;
  bool straight_ = false;
  bool running_ = false;
};

class Controller {
 public:
  Controller();

  // Take the parameters in force (call again whenever they change).
  void configure(const Params& params);

  // Host commands. Refused (state unchanged) with: kBusy in BOOT or without a
  // hinge reading, kFaulted in FAULT/ESTOP, kNotFinite / kOutOfRange for bad
  // numbers, kCollision when the target shape itself collides. A clear target
  // starts RECONFIGURING with the path check; inline_samples of it run at once
  // (a collision found there is returned as kCollision and nothing changes), the
  // rest runs in background() and a collision found there ends in IDLE with a
  // kPathRefused event. Wheels stay at zero until the whole path is clear.
  // With morph_moving, a shape set while LOCOMOTING keeps the robot moving in its
  // present shape while the straight-line path is checked (same refusals; a
  // collision found between cycles is a kPathRefused event and nothing changes),
  // then morphs on the move and stays LOCOMOTING (docs/state_machine.md).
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

  RobotState state() const { return state_; }
  uint32_t faults() const { return faults_; }          // latched
  uint32_t live_faults() const { return live_faults_; } // as of the last cycle
  bool has_target() const { return has_target_; }
  const float* target_rad() const { return target_rad_; }
  const float* theta_rad() const { return theta_rad_; }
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
  // Morph while moving: path of a shape set while LOCOMOTING being checked /
  // hinges on their way to it.
  bool morph_pending() const { return morph_pending_; }
  bool morphing() const { return morphing_; }
  uint16_t path_samples_checked() const { return path_.samples_checked(); }
  // Hinge being moved in paper mode (0..2), kHingeCount when none / all.
  uint8_t active_hinge() const { return active_hinge_; }
  uint16_t settle_count(uint8_t hinge) const { return settle_[hinge]; }
  const ControllerConfig& config() const { return config_; }

  // Oldest unread event; false when none. Holds the last kEventQueue events.
  bool pop_event(EventRecord& out);

 private:
  static constexpr uint8_t kEventQueue = 4;

  Status command_allowed() const;
  void enter(RobotState next);
  void push_event(ControllerEvent event, uint32_t detail);
  void drop_targets();
  void update_faults(const ControllerInput& in);
  void update_settle(const float error_rad[kHingeCount]);
  bool all_settled() const;
  void reset_pids();
  void reconfigure_rates(const float error_rad[kHingeCount], float rate_rad_s[kHingeCount],
                         bool all_hinges);
  bool reconfiguration_twists_now(Twist2 twists[kBlockCount], bool all_hinges,
                                  const float error_rad[kHingeCount]);
  bool locomotion_twists_now(const float error_rad[kHingeCount], Twist2 twists[kBlockCount],
                             bool with_hinges);
  void locomote(const float error_rad[kHingeCount], ControllerOutput& out);
  void hand_back(uint8_t hinge, const float error_rad[kHingeCount], ControllerOutput& out);
  void stage_morph(const PathCheck& check);
  void begin_morph();
  void end_morph();
  uint8_t off_path_hinge() const;
  void morph_cycle(const float error_rad[kHingeCount], ControllerOutput& out);
  void drive(const Twist2 twists[kBlockCount], ControllerOutput& out);
  bool walk_chain_now();
  void zero(ControllerOutput& out);

  ControllerConfig config_;
  RobotState state_ = RobotState::kBoot;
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
  uint16_t settle_[kHingeCount] = {0, 0, 0};
  uint8_t active_hinge_ = kHingeCount;
  Pid pid_[kHingeCount];
  PathCheck path_;
  // Morph while moving: morph_pending_ while path_ checks the path of a shape set
  // while LOCOMOTING (target_rad_ is still the old shape); morphing_ from a clear
  // path until the new target settles. morph_start_rad_ is the start of the
  // checked straight line, the reference of the morph's hand-back rule.
  bool morph_pending_ = false;
  bool morphing_ = false;
  float morph_start_rad_[kHingeCount] = {0.0f, 0.0f, 0.0f};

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

  EventRecord events_[kEventQueue];
  uint8_t event_head_ = 0;
  uint8_t event_count_ = 0;
};

}  // namespace htetro
