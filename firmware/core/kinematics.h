// Kinematics of the hTetro chain: geometry (block frames, hinge points), the
// locomotion model (LKM), the reconfiguration model (RKM), the block wheel
// model (BKM), wheel-speed scaling and QPPS conversion, and self-collision.
//
// Conventions (docs/model.md):
//   - Frame i sits at the centre of block i, X along the chain when straight.
//     Block 1 is the reference; poses are in frame 1.
//   - Hinge i is at p_i = (a/2, s_i a/2) in frame i and q_i = (-a/2, s_i a/2)
//     in frame i+1; frame i+1 is frame i rotated by s_i * theta_i.
//   - Headings psi_i = sum_{k<i} s_k theta_k are NOT wrapped to (-pi, pi]:
//     they stay continuous in theta, which is what differentiation needs.
//   - Twists (vx, vy, omega) are in each block's OWN frame, as the BKM wants.
//
// Every function checks its inputs first. On bad input (NaN, infinity, an angle
// outside [0, pi], a bad geometry) it returns an error Status and leaves the
// outputs untouched, so a caller never drives wheels from garbage. Finite
// inputs so large that a result overflows float give kOutOfRange.
#pragma once

#include <stdint.h>

#include "constants.h"
#include "status.h"

namespace htetro {

// Hinge angles may exceed [0, pi] by this much and still count as in range:
// float(pi) itself is 8.7e-8 above pi, and an encoder reading of exactly 180
// deg converted in float lands a few ulp either side.
constexpr float kThetaTolerance_rad = 1.0e-5f;

// Two blocks whose interiors overlap by no more than this (penetration depth
// along the best separating axis) are "touching", not colliding. Shapes such
// as O put blocks exactly edge to edge; float rounding of their poses is about
// 1e-7 m, so 0.1 mm separates "touching" from real overlap with a wide margin
// and is far below anything the mechanism can resolve (1 deg encoders).
constexpr float kCollisionTolerance_m = 1.0e-4f;
// The non-adjacent block pairs: (1,3), (1,4), (2,4), bit k of a pair mask.
constexpr uint8_t kCollisionPairs = 3;

// Physical constants of the model. Defaults are the robot's nominal values (constants.h,
// as the parameter table's); the firmware fills this from its parameter table.
struct Geometry {
  float block_size_m = kNominalBlockSizeM;  // a: side of a square block
  int8_t hinge_side[kHingeCount] = {kNominalHinge1Side, kNominalHinge2Side, kNominalHinge3Side};  // s_i
  float wheel_radius_m = kNominalWheelRadiusM;      // r
  float wheel_distance_m = kNominalWheelDistanceM;  // L: block centre to wheel centre
};

struct Pose2 {
  float x_m;
  float y_m;
  float heading_rad;
};

struct Twist2 {
  float vx_m_s;
  float vy_m_s;
  float omega_rad_s;
};

// kOk when the geometry is usable: a, r, L finite and > 0, sides +-1.
Status check_geometry(const Geometry& geom);

// One shape's block poses, the cosine and sine of each block heading and the
// hinge points, all in frame 1. The chain walk is where the trigonometry is
// (six sinf/cosf, ~11k of ~20k cycles on the AVR): a control cycle walks it
// once with chain_poses() and hands the result to the LKM, the RKM and the
// collision check below, instead of each walking it again from the angles.
struct ChainPoses {
  Pose2 pose[kBlockCount];
  float cos_heading[kBlockCount];
  float sin_heading[kBlockCount];
  float hinge_x_m[kHingeCount];
  float hinge_y_m[kHingeCount];
};

// Checks the geometry and the angles like every function here; *out is
// untouched on error.
Status chain_poses(const Geometry& geom, const float theta_rad[kHingeCount], ChainPoses* out);

// Poses of the four block centres in frame 1 (out[0] is always (0, 0, 0)).
Status block_poses(const Geometry& geom, const float theta_rad[kHingeCount], Pose2 out[kBlockCount]);

// The three hinge points in frame 1, out_xy_m[j] = {x, y} of hinge j+1.
Status hinge_points(const Geometry& geom, const float theta_rad[kHingeCount],
                    float out_xy_m[kHingeCount][2]);

// LKM. Block 1's twist in frame 1 as speed v_m_s (may be negative) along
// direction phi_rad, and turn rate omega_rad_s. The chain moves as one rigid
// body: v_ci = v1 + omega z x (c_i - c_1), rotated into frame i. One formula
// for every omega (no division by omega, continuous through 0).
Status locomotion_twists(const Geometry& geom, const float theta_rad[kHingeCount], float v_m_s,
                         float phi_rad, float omega_rad_s, Twist2 out[kBlockCount]);

// The LKM on a walked chain, block 1's velocity given in frame 1 as
// (v cos phi, v sin phi): a caller that keeps the direction's cosine and sine
// from the motion command spares two more trig calls a cycle. Same numbers,
// bit for bit, as the form above.
Status locomotion_twists(const Geometry& geom, const ChainPoses& chain, float v1x_m_s, float v1y_m_s,
                         float omega_rad_s, Twist2 out[kBlockCount]);

// RKM. Hinge rates -> block twists with block 1 still. Hinge j turns blocks
// j+1..4 about h_j at s_j * theta_rate_j; the contributions of all three
// hinges add (one non-zero rate is the paper's one-hinge-at-a-time mode).
Status reconfiguration_twists(const Geometry& geom, const float theta_rad[kHingeCount],
                              const float theta_rate_rad_s[kHingeCount], Twist2 out[kBlockCount]);

// The RKM on a walked chain (same numbers as the form above).
Status reconfiguration_twists(const Geometry& geom, const ChainPoses& chain,
                              const float theta_rate_rad_s[kHingeCount], Twist2 out[kBlockCount]);

// out[i] = a[i] + b[i] for the four blocks: superposes a locomotion and a
// reconfiguration twist set (twists of a serial chain add). out may alias a/b.
Status add_twists(const Twist2 a[kBlockCount], const Twist2 b[kBlockCount], Twist2 out[kBlockCount]);

// BKM (eq. 7): one block's twist in its own frame -> its four wheel speeds.
// Positive wheel speed turns the block clockwise (see the model description).
Status wheel_speeds(const Geometry& geom, const Twist2& twist, float out_rad_s[kWheelsPerBlock]);

// BKM for all blocks: out_rad_s[4*i + k] is wheel k+1 of block i+1.
Status all_wheel_speeds(const Geometry& geom, const Twist2 twists[kBlockCount],
                        float out_rad_s[kWheelCount]);

// The BKM's two factors, 1 / r and L / r, worked out once for a geometry (a
// float division is ~500 cycles on the AVR): the same floats all_wheel_speeds()
// uses. kOk only for a geometry check_geometry() accepts; *out untouched otherwise.
struct WheelFactors {
  float inv_r_per_m;       // 1 / r
  float spin_rad_per_rad;  // L / r: wheel rad/s per block rad/s of turn
};
Status wheel_factors(const Geometry& geom, WheelFactors* out);

// The 16 wheel speeds of a walked chain whose hinges turn at rate_rad_s and,
// when motion is not null, whose block 1 moves with that twist (in frame 1,
// as locomotion_twists() takes it): the RKM, the LKM and the BKM in one pass,
// with no block twists built, checked and copied on the way, and each block's
// two velocities summed before its one rotation. The same numbers as
// all_wheel_speeds(add_twists(locomotion_twists(...), reconfiguration_twists(...)))
// up to float rounding (bit for bit for the RKM alone). Non-finite rates or
// motion give kNotFinite, a result that overflows kOutOfRange; out is untouched
// on error.
Status chain_wheel_speeds(const Geometry& geom, const WheelFactors& factors, const ChainPoses& chain,
                          const float rate_rad_s[kHingeCount], const Twist2* motion,
                          float out_rad_s[kWheelCount]);

// When any |wheel| exceeds limit_rad_s, scale all 16 by one common factor so
// the largest sits exactly at the limit (the shape is kept, only slower).
// Returns the factor applied: 1 when none exceeds it. A non-finite wheel speed
// or a limit that is not finite and > 0 zeroes all 16 and returns 0 (stop).
float scale_to_limit(float wheel_rad_s[kWheelCount], float limit_rad_s);

// Wheel rad/s -> Roboclaw QPPS: rate * counts_per_rev / (2 pi), times the
// motor's wiring sign, rounded to nearest and saturated to int32. A sign other
// than +-1, or a non-finite/non-positive input, gives 0 (the safe command).
int32_t wheel_rad_s_to_qpps(float rate_rad_s, float counts_per_rev, int8_t sign);
// The same with the scale given per radian (counts_per_rev / (2 pi), worked out
// once): no float division per wheel (~500 cycles on the AVR, 16 a cycle). The
// product may differ from the per-revolution form by the last bit of the float.
int32_t wheel_rad_s_to_qpps_per_rad(float rate_rad_s, float counts_per_rad, int8_t sign);
// All 16 at once, the scale checked once: out_qpps[k] is
// wheel_rad_s_to_qpps_per_rad(rate_rad_s[k], counts_per_rad, sign[k]).
void wheels_rad_s_to_qpps_per_rad(const float rate_rad_s[kWheelCount], float counts_per_rad,
                                  const int8_t sign[kWheelCount], int32_t out_qpps[kWheelCount]);

// *out = true when blocks (1,3), (1,4) or (2,4) overlap by more than
// kCollisionTolerance_m. Adjacent blocks share a hinge and cannot overlap.
Status collides(const Geometry& geom, const float theta_rad[kHingeCount], bool* out);

// The same test on a walked chain.
Status collides(const Geometry& geom, const ChainPoses& chain, bool* out);

// Gap (m) of the pairs (1,3), (1,4), (2,4) on the best of their four edge
// normals: 0 touching, negative an overlap (minus its depth). A lower bound of
// the pairs' distance (collision.cpp).
Status pair_gaps(const Geometry& geom, const float theta_rad[kHingeCount], float out_m[kCollisionPairs]);

// *out = true when a pair overlaps (as collides()) or a pair whose bit is not
// set in exempt_mask has a gap under clearance_m (less the same tolerance).
Status too_close(const Geometry& geom, const float theta_rad[kHingeCount], float clearance_m, uint8_t exempt_mask,
                 bool* out);

}  // namespace htetro
