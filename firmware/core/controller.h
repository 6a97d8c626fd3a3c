// The robot's controller: the state machine of docs/state_machine.md (one
// Phase per mode and morph phase, every transition through enter()), the
// selector between the reconfiguration and locomotion handlers, and the two
// strategies behind one parameter (`controller`):
//   - paper (paper_controller.h), the one of section 2.4 of the paper: a PID
//     per hinge -> theta_dot* -> RKM -> BKM, hinge by hinge or all at once;
//     locomotion: block 1 twist -> LKM -> BKM, optionally plus the RKM hinge
//     correction while moving ("reconfigure-while-moving");
//   - fast (fast_controller.h, the default): a reference moves along the
//     planned path at the wheels' limit and every hinge follows it by feedback.
// Past the paper in both: a shape set while LOCOMOTING is reached on the move
// (morph_moving, morph.h); every hinge held by its PID while another moves;
// all 16 wheel speeds scaled down together to the motor limit, then mapped to
// Roboclaw outputs (wheel_output.h). The move's world-frame trajectory is held
// by feedback on the pose estimate (trajectory_hold.h).
//
// The controller never touches a port: the Firmware passes it one
// ControllerInput per control cycle and sends the ControllerOutput. Host
// commands arrive through set_shape / set_motion / stop / estop / clear and are
// validated before any state changes.
#pragma once

#include <stdint.h>

#include "chain_cache.h"
#include "controller_types.h"
#include "disturbance_counter.h"
#include "event_queue.h"
#include "fast_controller.h"
#include "kinematics.h"
#include "paper_controller.h"
#include "params.h"
#include "path.h"
#include "protocol_gen.h"
#include "reference.h"
#include "status.h"
#include "trajectory_hold.h"
#include "wheel_limit.h"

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
  kMoveWaited = 5,    // a move began after waiting for the pose estimate; detail = cycles waited
};

struct EventRecord {
  ControllerEvent event;
  uint32_t detail;
};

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

// make_controller_config (config.h) fills ControllerConfig (controller_types.h) from the parameter table.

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

  // One control cycle on this cycle's input (read during the call only).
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
  const ChainPoses* chain_at(const float theta_rad[kHingeCount]) const { return chain_.at(theta_rad); }

  Phase phase() const { return phase_; }
  RobotState state() const { return state_of(phase_); }
  uint32_t faults() const { return faults_; }          // latched
  uint32_t live_faults() const { return live_faults_; } // as of the last cycle
  bool has_target() const { return has_target_; }
  const float* target_rad() const { return target_rad_; }
  const float* theta_rad() const { return theta_rad_; }
  // Hinge rates commanded last cycle, after the common wheel scaling.
  const float* rate_cmd_rad_s() const { return rate_cmd_rad_s_; }
  float motion_v_m_s() const { return motion_.active ? motion_.v_m_s : 0.0f; }
  float motion_phi_rad() const { return motion_.active ? motion_.phi_rad : 0.0f; }
  float motion_omega_rad_s() const { return motion_.active ? motion_.omega_rad_s : 0.0f; }
  // Block 1's commanded velocity in frame 1, (v cos phi, v sin phi), computed
  // once when the command came (trig costs ~1.8k cycles a call on the AVR).
  float motion_vx_m_s() const { return motion_.active ? motion_.vx_m_s : 0.0f; }
  float motion_vy_m_s() const { return motion_.active ? motion_.vy_m_s : 0.0f; }
  bool motion_pending() const { return motion_.active; }
  bool checking_path() const { return path_.running(); }
  bool morph_pending() const { return phase_ == Phase::kMorphChecking; }
  bool morphing() const { return phase_ == Phase::kMorphing; }
  uint16_t path_samples_checked() const { return path_.samples_checked(); }
  // The path being checked or executed (its plan: how many legs, through which corners).
  const PathCheck& path() const { return path_; }
  const Reference& reference() const { return fast_.reference(); }
  // The fast feedback's hinge angles: the reading refined by the wheels' rates.
  const float* estimate_rad() const { return fast_.estimate().angle_rad(); }
  // The motors' lag as estimated (or as set), and the disturbance counter's gain this cycle.
  const MotorLag& motor_lag() const { return counter_.lag(); }
  float disturbance_gain() const { return counter_.gain(config_.kdist); }
  // Hinge being moved in paper mode (0..2), kHingeCount when none / all.
  uint8_t active_hinge() const { return paper_.active_hinge(); }
  uint16_t settle_count(uint8_t hinge) const { return settle_[hinge]; }
  const ControllerConfig& config() const { return config_; }

  // A hinge encoder found to step by step_rad, not as enc_cpr says
  // (encoder_step.h); configure() forgets it.
  void set_measured_encoder_step(uint8_t hinge, float step_rad) {
    apply_measured_encoder_step(config_, hinge, step_rad);
  }

  // The pose estimate changed frame (a first external fix): the held
  // trajectory moves with it.
  void reframe_pose(const PoseCorrection& c) { hold_.reframe(c); }
  const TrajectoryHold& hold() const { return hold_; }

  // Oldest unread event; false when none. Holds the last kEventQueue events.
  bool pop_event(EventRecord& out) { return events_.pop(out); }

 private:
  static constexpr uint8_t kEventQueue = 4;
  // The locomotion command as the host gave it (block 1's twist).
  struct Motion {
    bool active = false;
    float v_m_s = 0.0f;
    float phi_rad = 0.0f;
    float omega_rad_s = 0.0f;
    float vx_m_s = 0.0f;  // v cos phi
    float vy_m_s = 0.0f;  // v sin phi
  };
  bool fast() const { return config_.kind == ControllerKind::kFast; }

  // ---- the state machine
  Status command_allowed() const;
  // The one place the phase changes, with what each transition starts
  // (restart: the present phase begins again, a new target while reconfiguring).
  void enter(Phase next, bool restart = false);
  void push_event(ControllerEvent event, uint32_t detail) { events_.push_overwrite(EventRecord{event, detail}); }
  void drop_targets();
  void observe(const ControllerInput& in);
  void update_faults(const ControllerInput& in);
  void update_settle(const float error_rad[kHingeCount]);
  bool all_settled() const;
  bool reached_target() const;
  void begin_reshaping();
  void prepare_new_leg();
  void reshape_from_here();
  PathMode path_mode(bool morph) const;
  void stage_morph(const PathCheck& check);
  void begin_morph();
  void hand_back(uint8_t hinge, const ControllerInput& in, const float error_rad[kHingeCount],
                 ControllerOutput& out);
  // ---- the handlers, for this cycle's input
  void reshape_cycle(const ControllerInput& in, const float error_rad[kHingeCount], ControllerOutput& out);
  void locomotion_cycle(const ControllerInput& in, const float error_rad[kHingeCount], ControllerOutput& out);
  void morph_cycle(const ControllerInput& in, const float error_rad[kHingeCount], ControllerOutput& out);
  void locomote(const ControllerInput& in, const float error_rad[kHingeCount], ControllerOutput& out);
  void fast_cycle(const ControllerInput& in, bool with_locomotion, ControllerOutput& out);
  bool paper_twists(const float error_rad[kHingeCount], Twist2 twists[kBlockCount], bool all_hinges);
  // The one place a locomotion command (V, phi, omega) becomes block twists.
  bool locomotion_command_twists(const ControllerInput& in, Twist2 twists[kBlockCount]);
  BodyCommand held_command(const ControllerInput& in, bool moving);
  bool holds_place(const ControllerInput& in) const;
  bool waits_for_pose(const ControllerInput& in) const;
  void drive(const Twist2 twists[kBlockCount], ControllerOutput& out);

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
  uint16_t settle_[kHingeCount] = {0, 0, 0};
  float rate_cmd_rad_s_[kHingeCount] = {0.0f, 0.0f, 0.0f};
  Motion motion_;
  uint16_t move_wait_cycles_ = 0;  // cycles the present move has waited for the pose estimate
  PathCheck path_;   // checked, then (RECONFIGURING, morph) executed
  TrajectoryHold hold_;

  HingePids pids_;   // both strategies' hinge feedback
  PaperController paper_;
  FastController fast_;
  DisturbanceCounter counter_;  // the motors' lag, learnt every cycle
  ChainCache chain_;
  // The angles prepare_chain() was last given since the last cycle (valid when
  // prepared_): a leg begun after it is prepared for again at them.
  float prepared_theta_rad_[kHingeCount] = {0.0f, 0.0f, 0.0f};
  bool prepared_ = false;

  EventQueue<EventRecord, kEventQueue> events_;
};

}  // namespace htetro
