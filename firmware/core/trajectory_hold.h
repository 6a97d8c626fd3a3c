// Holding a move's world-frame trajectory by feedback on position and heading.
//
// A move (V, phi, omega) asks block 1 to follow, from the pose at which the
// move began, the path its constant body twist defines. Odometry with a gain
// error, slip or a drifting heading leaves that path (quadratically in time
// for a heading error); an external pose fused into the estimate shows it. The
// hold keeps the reference pose of the move, advanced each locomotion cycle
// by the commanded twist, and turns the command into
//   body velocity = R(e_h) (v_b + kp e_ref + i_ref),   turn rate = omega + kh e_h + i_h,
// where e_ref is the position error (reference minus estimate) in the
// reference's frame, e_h the heading error, R(e_h) rotates from the
// reference's frame into the estimate's (R(h_est)^T R(h_ref)), and i_ref, i_h
// integrate the errors at kp^2/4, kh^2/4 (critically damped PI): the floor's
// steady pull (wheel gain errors turn a chain by a degree a second) leaves no
// standing error. The position correction is capped at v_max, the turn
// correction at v_max / lever (the block size), each integral at its cap: the
// wheels' scaling (drive()) must not eat the commanded motion.
//
// The reference pauses while the controller is not locomoting (a hand-back to
// reconfiguration keeps it), restarts from the estimate for a move begun from
// rest, and chains on for a move changed on the move (a planner's segments do
// not each restart from wherever the robot drifted). A reframe of the estimate
// (a first external fix) moves the reference with it.
#pragma once

#include <stdint.h>

#include "kinematics.h"
#include "odometry.h"

namespace htetro {

struct HoldConfig {
  float kp_per_s;        // position gain; 0 turns the hold off (commands pass through)
  float kh_per_s;        // heading gain
  float v_max_m_s;       // cap on the position correction
  float turn_max_rad_s;  // cap on the turn correction (v_max / the block size)
  // The integrators' gains per control period (k^2 / 4 dt, make_hold_config()):
  // worked out once, not with four products every cycle.
  float int_gain_per_cycle;
  float turn_int_gain_per_cycle;
  float v_max2_m2_s2;  // v_max_m_s squared, the cap on the correction's square
};

// The hold's configuration for a control period of dt_s.
HoldConfig make_hold_config(float kp_per_s, float kh_per_s, float v_max_m_s, float turn_max_rad_s, float dt_s);

struct BodyCommand {
  float vx_m_s;       // block 1's velocity in its own frame
  float vy_m_s;
  float omega_rad_s;
};

class TrajectoryHold {
 public:
  // The move is over (stop, a fault, a move begun from rest): the next
  // locomotion cycle starts the reference afresh from the estimate. Not called
  // for a move changed on the move, which chains on from the reference.
  void cancel() { active_ = false; }
  // The estimate changed frame: carry the reference along.
  void reframe(const PoseCorrection& c);
  // One locomotion cycle of dt_s (the period `config` was made for): the
  // command for the motion (vx, vy, omega in block 1's frame) at the estimate
  // `pose` (`pose_ok` false: open loop, the reference still advances).
  BodyCommand command(const HoldConfig& config, const BodyCommand& motion, const Pose2& pose, bool pose_ok,
                      float dt_s);

  bool active() const { return active_; }
  const Pose2& reference() const { return ref_; }

 private:
  void turn_reference_to(float heading_rad);
  void advance_turning(const BodyCommand& motion, float dt_s);

  bool active_ = false;
  Pose2 ref_{0.0f, 0.0f, 0.0f};
  float int_x_m_s_ = 0.0f;      // integral terms, reference frame
  float int_y_m_s_ = 0.0f;
  float int_turn_rad_s_ = 0.0f;
  float ref_cos_ = 1.0f;   // of ref_.heading_rad, kept: a straight move needs no trig a cycle
  float ref_sin_ = 0.0f;
  // The rotation by half a turning step, made for half_step_rad_ (its bits;
  // 0 is never asked for: a turn has a rate).
  float half_step_rad_ = 0.0f;
  float half_c_ = 1.0f;
  float half_s_ = 0.0f;
};

}  // namespace htetro
