// Wheel odometry of the chain, and the fusion of an external pose.
//
// Each control cycle the Roboclaws' measured speeds (command 79) of all 16
// wheels give each block's twist in its own frame by the least-squares inverse
// of the BKM (docs/model.md, eq. 7). With the rows of eq. 7
//   w1 = ( vy - L w)/r,  w2 = ( vx - L w)/r,  w3 = (-vy - L w)/r,  w4 = (-vx - L w)/r
// M^T M is diag(2, 2, 4 L^2), so the least-squares twist is
//   vx = r (w2 - w4) / 2,  vy = r (w1 - w3) / 2,  w = -r (w1 + w2 + w3 + w4) / (4 L).
// The four block twists then go into the least squares over the chain
// (chain_odometry.h): block 1's twist and the three hinge rates that fit all
// 16 wheels best. Block 1's twist is integrated into its pose over the
// measured time since the last cycle, with the heading taken at the middle of
// the step (second-order accurate on an arc, one sinf/cosf pair a cycle); the
// hinge rates go to the encoder cross-check (hinge_check.h).
//
// Block 1 is the reference: the pose is block 1's. A cycle whose block-1
// readings are stale (older than stale_after_us, or its controller missing) is
// not integrated: the pose holds and the gap flag is raised, because motion
// during that cycle is lost. Another block with a stale, missing or not-driven
// wheel is left out of the fit for that cycle. A wheel map that does not drive
// all four of block 1's wheels (code 0) makes odometry invalid: with one wheel
// unknown block 1's twist cannot be told apart from slip.
//
// External pose (fuse() in odometry.cpp): kPoseHistory past poses are kept
// with their times, and the present one. A pose measured at time t (a localisation
// system's, arriving late) is compared with the estimate interpolated at t and
// blended in with the gain of a scalar Kalman filter per axis: the estimate's
// variance grows with the distance moved (odometry drift), shrinks with every
// fix, so a robot standing still averages its fixes and a moving one follows
// them. The correction (a rotation about the estimate at t plus a shift) is
// applied to the whole history and the present pose: the motion since t is
// kept, only its start moves. The first fix (none for kExternalHoldUs) is
// taken whole: it sets the frame.
#pragma once

#include <stdint.h>

#include "chain_odometry.h"
#include "kinematics.h"
#include "params.h"
#include "status.h"

namespace htetro {

// Bits of Odometry::flags() (telemetry odom_flags, protocol enum OdomFlag).
constexpr uint8_t kOdomValid = 1u << 0;  // the pose tracks the robot (last cycle integrated)
constexpr uint8_t kOdomGap = 1u << 1;    // a cycle was skipped while tracking (since the last reset): motion may be lost
constexpr uint8_t kOdomUnmapped = 1u << 2;  // a block-1 wheel is not driven (wheel map 0): never valid
constexpr uint8_t kOdomExternal = 1u << 3;  // an external pose was fused within kExternalHoldUs
constexpr uint8_t kOdomRejected = 1u << 4;  // the last external pose was refused (too old, or past the gate)

// Poses kept for late external fixes: one every kHistoryEvery integrated
// cycles, the present pose as the newest point (>= 396 ms back at 66 ms).
// Linear between points 198 ms apart: exact on a line, 0.03 mm off on the
// paper's turn (v w dt^2 / 8); SRAM is what is short on the Mega.
constexpr uint8_t kPoseHistory = 3;
constexpr uint8_t kHistoryEvery = 3;
constexpr uint32_t kExternalHoldUs = 2000000;  // an external fix counts as recent this long

// No default member values on purpose: on the AVR an initialised struct is
// copied from an image in SRAM (.rodata lives there), for nothing; the
// firmware fills every field from the parameter table.
struct OdometryConfig {
  Geometry geom;                          // block size, hinge sides, r, L
  float counts_per_rev;                   // wheel encoder counts per wheel revolution
  WheelRoute route[kWheelCount];          // the wheel map, block-major (wheel 4 b + k)
  uint32_t stale_after_us;                // older readings leave the wheel's block out
  float sensor_var_m2;                    // variance of an external pose's x and y (each)
  float sensor_var_rad2;                  // ... and of its heading
  float drift_var_m2_per_m;               // growth of the estimate's position variance per metre moved
  float drift_var_rad2_per_m;             // ... and of its heading variance (a turn counts its arc at the block size)
  float turn_lever_m;                     // that block size
  float gate_m;                           // an external pose farther than this is refused
  float gate_rad;                         // ... or turned by more than this
};

// One cycle's readings of the 16 wheels as the Roboclaw bus holds them.
struct WheelSample {
  int32_t measured_qpps[kWheelCount];  // in the wiring's sense, as read
  uint32_t age_us[kWheelCount];        // since that reading; 0xFFFFFFFF = none yet
  bool present[kWheelCount];           // the wheel's controller answers (not missing)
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

// sinf and cosf of one angle for about the cost of one of them on the AVR (the other by a square
// root), within a few ulp of the pair. Any float: beyond 5 pi / 4 in magnitude both come from the library.
struct SinCos {
  float sin;
  float cos;
};
SinCos sin_cos(float angle_rad);

// `pose` moved by `twist` (in the body frame) for dt_s, heading at mid-step.
Pose2 integrate_pose(const Pose2& pose, const Twist2& twist, float dt_s);

// A change of the pose estimate by an external fix: p -> pivot_after +
// R(turn) (p - pivot_before), heading + turn. `reframe` is set for a first fix
// (taken whole): the estimate changed frame, not the robot its place.
struct PoseCorrection {
  float pivot_before_x_m, pivot_before_y_m;
  float pivot_after_x_m, pivot_after_y_m;
  float turn_rad;
  bool fused;     // a correction was made (not set when refused or gated)
  bool reframe;
};

Pose2 apply_correction(const PoseCorrection& c, const Pose2& pose);

// What one cycle's wheel readings say before anything is integrated: block 1's
// twist and the hinge rates of the chain fit (Odometry::fit()).
struct WheelFit {
  ChainTwist chain;
  bool integrated;  // block 1's wheels were usable: the pose can be integrated
};

class Odometry {
 public:
  // New geometry, counts or routes; the pose is kept. Until the first call odometry is invalid.
  void configure(const OdometryConfig& config);
  // Set the pose at now_us; the next update integrates from then. Clears the
  // gap flag, the history and the external fix (the next fix is taken whole).
  void reset(const Pose2& pose, uint32_t now_us);
  // One control cycle at now_us with the latest readings, at the hinge angles theta_rad:
  // fit() then integrate().
  void update(const WheelSample& sample, const float theta_rad[kHingeCount], uint32_t now_us);
  // The wheels' part of update(): the usable blocks, their twists and the chain
  // fit (the costly part, ~25k AVR cycles). It depends on the readings, the
  // angles and the factor in hand only, so a caller holding all three still may
  // make it before the cycle that integrates it (the Firmware does, once the
  // buses are done).
  void fit(const WheelSample& sample, const float theta_rad[kHingeCount], WheelFit* out);
  // The time part of update(): the fit integrated over the time since the last
  // cycle, the pose's history and variance. Returns that time (s; +0 for none: the
  // first cycle, or a reset stamped after now_us), skipped cycle or not.
  float integrate(const WheelFit& fit, uint32_t now_us);
  // Fuse a pose measured at time_us (see the header comment). kBusy before the
  // first integrated cycle, kNotFinite, kOutOfRange when older than the history
  // or later than now_us; kOk when fused or refused by the gate (flag Rejected).
  Status fuse(const Pose2& measured, uint32_t time_us, uint32_t now_us, PoseCorrection* applied);

  const Pose2& pose() const { return pose_; }
  // The estimate's heading variance: the sensor's after a first fix, shrinking
  // with each fix, growing with the way moved (0 before any fix, at rest).
  float variance_rad2() const { return var_rad2_; }
  uint8_t flags() const;
  bool valid() const { return integrated_; }  // flags()'s kOdomValid, without the other flags' work
  uint32_t skipped_cycles() const { return skipped_cycles_; }
  // The last integrated cycle's hinge rates from the chain fit (for the encoder
  // cross-check); bit j of hinges_observed(): hinge j's rate was measured.
  const float* hinge_rate_rad_s() const { return hinge_rate_rad_s_; }
  uint8_t hinges_observed() const { return integrated_ ? hinges_observed_ : 0; }
  // The chain fit's factor for the present shape is due (refresh() outside the control cycle).
  bool refresh_pending() const { return solver_.refresh_pending(); }
  void refresh(const Geometry& geom, const float theta_rad[kHingeCount], const ChainPoses* walked = nullptr) {
    solver_.refresh(geom, theta_rad, walked);
  }
  bool chain_fresh() const { return integrated_; }
  // Time of the last integrated cycle (the pose refers to it).
  uint32_t pose_time_us() const { return last_us_; }

 private:
  uint8_t usable_blocks(const WheelSample& sample) const;
  void remember(uint32_t now_us);
  bool pose_at(uint32_t time_us, Pose2* out) const;
  void correct(const PoseCorrection& c);

  // From the configuration, ready for update(): the inverse BKM's factors per
  // count (r / 2 and -r / (4 L), times 2 pi / counts), each wheel's wiring sign.
  BkmInverse per_count_{0.0f, 0.0f};
  uint16_t reversed_ = 0;       // bit w: wheel w's wiring sign is -1
  ChainTwistSolver solver_;
  float hinge_rate_rad_s_[kHingeCount] = {0.0f, 0.0f, 0.0f};
  uint8_t hinges_observed_ = 0;
  uint32_t stale_after_us_ = 0;
  uint8_t driven_blocks_ = 0;   // bit b: all four wheels of block b are driven
  bool mapped_ = false;         // configured, and all four block-1 wheels are driven
  float sensor_var_m2_ = 0.0f;
  float sensor_var_rad2_ = 0.0f;
  float drift_var_m2_per_m_ = 0.0f;
  float drift_var_rad2_per_m_ = 0.0f;
  float turn_lever_m_ = 0.0f;
  float var_m2_ = 0.0f;         // the estimate's variance, x and y each
  float var_rad2_ = 0.0f;       // ... and heading
  float turn_bias_rad_per_m_ = 0.0f;  // turn the floor adds that the wheels miss, learnt from the fixes
  float way_since_fix_m_ = 0.0f;
  float gate_m_ = 0.0f;
  float gate_rad_ = 0.0f;
  Pose2 pose_{0.0f, 0.0f, 0.0f};
  uint32_t last_us_ = 0;        // time the pose refers to
  bool timed_ = false;          // last_us_ is set (after the first update or a reset)
  bool integrated_ = false;     // the last update integrated
  bool tracking_ = false;       // a reset or a first integration happened: a skip now loses motion
  bool gap_ = false;
  uint32_t skipped_cycles_ = 0;
  // Ring of the last poses with their times (history_count_ of them, newest at history_head_ - 1).
  Pose2 history_[kPoseHistory] = {};
  uint32_t history_us_[kPoseHistory] = {};
  uint8_t history_head_ = 0;
  uint8_t history_count_ = 0;
  uint8_t history_skip_ = 0;    // integrated cycles since the last remembered one
  bool external_ = false;       // a fix was fused (at last_fix_us_)
  bool rejected_ = false;       // the last fix was refused
  uint32_t last_fix_us_ = 0;
};

}  // namespace htetro
