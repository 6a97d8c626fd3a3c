// Wheel odometry of block 1, the robot's reference frame.
//
// Each control cycle the Roboclaws' measured speeds (command 79) of block 1's
// four wheels give block 1's twist in its own frame by the least-squares
// inverse of the BKM (docs/model.md, eq. 7). With the rows of eq. 7
//   w1 = ( vy - L w)/r,  w2 = ( vx - L w)/r,  w3 = (-vy - L w)/r,  w4 = (-vx - L w)/r
// M^T M is diag(2, 2, 4 L^2), so the least-squares twist is
//   vx = r (w2 - w4) / 2,  vy = r (w1 - w3) / 2,  w = -r (w1 + w2 + w3 + w4) / (4 L);
// with four wheels and three unknowns the one left-over combination
// (w1 - w2 + w3 - w4, wheel slip or a bad reading) is averaged out, not used.
// The twist is integrated into block 1's pose in the odometry frame over the
// measured time since the last cycle, with the heading taken at the middle of
// the step (second-order accurate on an arc, one sinf/cosf pair a cycle).
//
// Block 1 is the reference in every mode: locomotion moves it as the chain's
// reference, reconfiguration keeps it still (so its wheels read ~0 and the pose
// holds), and its wheels are the ones the firmware always drives.
//
// A cycle whose readings are stale (any of the four older than stale_after_us,
// or its controller missing) is not integrated: the pose holds and the gap flag
// is raised, because motion during that cycle is lost. A wheel map that does
// not drive all four of block 1's wheels (code 0) makes odometry invalid: with
// one wheel unknown the twist cannot be told apart from wheel slip.
#pragma once

#include <stdint.h>

#include "kinematics.h"
#include "params.h"

namespace htetro {

// Bits of Odometry::flags() (telemetry odom_flags, protocol enum OdomFlag).
constexpr uint8_t kOdomValid = 1u << 0;  // the pose tracks the robot (last cycle integrated)
constexpr uint8_t kOdomGap = 1u << 1;    // a cycle was skipped while tracking (since the last reset): motion may be lost
constexpr uint8_t kOdomUnmapped = 1u << 2;  // a block-1 wheel is not driven (wheel map 0): never valid

// No default member values on purpose: on the AVR an initialised struct is
// copied from an image in SRAM (.rodata lives there), 35 bytes for nothing;
// the firmware fills every field from the parameter table.
struct OdometryConfig {
  float wheel_radius_m;                   // r
  float wheel_distance_m;                 // L: block centre to wheel centre
  float counts_per_rev;                   // wheel encoder counts per wheel revolution
  WheelRoute route[kWheelsPerBlock];      // block 1's wheels 1..4 (wheel map)
  uint32_t stale_after_us;                // older readings skip the cycle
};

// One cycle's readings of block 1's four wheels as the Roboclaw bus holds them.
struct WheelSample {
  int32_t measured_qpps[kWheelsPerBlock];  // in the wiring's sense, as read
  uint32_t age_us[kWheelsPerBlock];        // since that reading; 0xFFFFFFFF = none yet
  bool present[kWheelsPerBlock];           // the wheel's controller answers (not missing)
};

// Measured QPPS in the wiring's sense -> wheel rad/s in the model's sense
// (the wiring sign taken back out). sign 0 (not driven) gives 0.
float wheel_qpps_to_rad_s(int32_t speed_qpps, float counts_per_rev, int8_t sign);

// Inverse BKM: block twist in the block's own frame from its four wheel speeds.
Twist2 block_twist_from_wheels(float wheel_radius_m, float wheel_distance_m,
                               const float wheel_rad_s[kWheelsPerBlock]);

// The same with its two factors worked out once (a float division is ~500
// cycles on the AVR; the control cycle should not pay for it every time).
struct BkmInverse {
  float half_radius_m;    // r / 2
  float omega_per_rad_s;  // -r / (4 L)
};
BkmInverse make_bkm_inverse(float wheel_radius_m, float wheel_distance_m);
Twist2 block_twist_from_wheels(const BkmInverse& inv, const float wheel_rad_s[kWheelsPerBlock]);

// The angle in [-pi, pi).
float wrap_angle_rad(float angle_rad);

// `pose` moved by `twist` (in the body frame) for dt_s, heading at mid-step.
Pose2 integrate_pose(const Pose2& pose, const Twist2& twist, float dt_s);

class Odometry {
 public:
  // New geometry, counts or routes; the pose is kept. Until the first call odometry is invalid.
  void configure(const OdometryConfig& config);
  // Set the pose at now_us; the next update integrates from then. Clears the gap flag.
  void reset(const Pose2& pose, uint32_t now_us);
  // One control cycle at now_us with the latest readings.
  void update(const WheelSample& sample, uint32_t now_us);

  const Pose2& pose() const { return pose_; }
  uint8_t flags() const;
  bool valid() const { return (flags() & kOdomValid) != 0; }
  uint32_t skipped_cycles() const { return skipped_cycles_; }

 private:
  bool fresh(const WheelSample& sample) const;

  // From the configuration, ready for update(): wiring sign * 2 pi / counts per wheel.
  float rad_s_per_qpps_[kWheelsPerBlock] = {};
  BkmInverse inverse_{0.0f, 0.0f};
  uint32_t stale_after_us_ = 0;
  bool mapped_ = false;         // configured, and all four block-1 wheels are driven
  Pose2 pose_{0.0f, 0.0f, 0.0f};
  uint32_t last_us_ = 0;        // time the pose refers to
  bool timed_ = false;          // last_us_ is set (after the first update or a reset)
  bool integrated_ = false;     // the last update integrated
  bool tracking_ = false;       // a reset or a first integration happened: a skip now loses motion
  bool gap_ = false;
  uint32_t skipped_cycles_ = 0;
};

}  // namespace htetro
