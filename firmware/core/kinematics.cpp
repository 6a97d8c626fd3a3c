// Geometry, LKM, RKM and BKM of the hTetro chain (see kinematics.h). Self-
// collision lives in collision.cpp; the chain walk is shared through
// kinematics_internal.h.
#include "kinematics.h"

#include <string.h>

#include "float_bits.h"
#include "kinematics_internal.h"

namespace htetro {
namespace kin {

bool is_finite(float x) { return fbits::is_finite(x); }

bool sign_bit(float x) { return fbits::sign_set(x); }

bool all_finite(const float* values, uint8_t count) {
  for (uint8_t k = 0; k < count; ++k) {
    if (!is_finite(values[k])) return false;
  }
  return true;
}

int32_t round_half_away_i32(float magnitude, bool negative) {
  // magnitude = mantissa * 2^(biased - 150), the hidden bit in the mantissa.
  constexpr uint32_t kMantissaMask = 0x007FFFFFu;
  constexpr uint32_t kHiddenBit = 0x00800000u;
  constexpr uint8_t kHalfExponent = 126;   // 2^-1: below it (zero, subnormals) rounds to 0
  constexpr uint8_t kUnitExponent = 150;   // 2^23: an integer already
  constexpr uint8_t kInt32Exponent = 158;  // 2^31 and up (inf included) is past int32
  const uint32_t bits = fbits::bits_of(magnitude);
  // The biased exponent from the two top bytes (the sign bit is clear): byte
  // moves and one shift each, where a 23-bit shift of the word is a loop of
  // single-bit steps on the AVR (~120 cycles, 16 conversions a cycle).
  const uint8_t biased = static_cast<uint8_t>((static_cast<uint8_t>(bits >> 24) << 1) |
                                              (static_cast<uint8_t>(bits >> 16) >> 7));
  if (biased >= kInt32Exponent) return negative ? INT32_MIN : INT32_MAX;
  if (biased < kHalfExponent) return 0;
  const uint32_t mantissa = (bits & kMantissaMask) | kHiddenBit;
  uint32_t count;
  if (biased >= kUnitExponent) {
    count = mantissa << static_cast<uint8_t>(biased - kUnitExponent);  // by 0..7: below 2^31
  } else {
    // floor(m + 0.5), exact: keep one bit below the units, add it, drop it.
    uint8_t shift = static_cast<uint8_t>(kUnitExponent - 1 - biased);  // 0..23
    uint32_t kept = mantissa;
    // Whole bytes first: a constant 8/16-bit shift is register moves, a
    // variable one a loop of single-bit steps.
    if (shift >= 16) {
      kept >>= 16;
      shift = static_cast<uint8_t>(shift - 16);
    }
    if (shift >= 8) {
      kept >>= 8;
      shift = static_cast<uint8_t>(shift - 8);
    }
    count = ((kept >> shift) + 1u) >> 1;
  }
  const int32_t rounded = static_cast<int32_t>(count);
  return negative ? -rounded : rounded;
}

Status check_theta(const float theta_rad[kHingeCount]) {
  if (!all_finite(theta_rad, kHingeCount)) return Status::kNotFinite;
  for (uint8_t j = 0; j < kHingeCount; ++j) {
    if (theta_rad[j] < -kThetaTolerance_rad || theta_rad[j] > kPi + kThetaTolerance_rad) {
      return Status::kOutOfRange;
    }
  }
  return Status::kOk;
}

Status check_shape(const Geometry& geom, const float theta_rad[kHingeCount]) {
  const Status geom_status = check_geometry(geom);
  if (geom_status != Status::kOk) return geom_status;
  return check_theta(theta_rad);
}

Rotation rotation_of(float angle_rad) { return Rotation{cos_f(angle_rad), sin_f(angle_rad)}; }

Vec2 rotate(Rotation r, Vec2 v) { return Vec2{r.c * v.x - r.s * v.y, r.s * v.x + r.c * v.y}; }

Vec2 rotate_back(Rotation r, Vec2 v) { return Vec2{r.c * v.x + r.s * v.y, -r.s * v.x + r.c * v.y}; }

void walk_chain(const Geometry& geom, const float theta_rad[kHingeCount], Chain* chain) {
  const float half_m = 0.5f * geom.block_size_m;
  chain->pose[0] = Pose2{0.0f, 0.0f, 0.0f};
  chain->cos_heading[0] = 1.0f;
  chain->sin_heading[0] = 0.0f;
  // The hinge offsets (a/2, s a/2) and (-a/2, s a/2) turned by (c, s) are sums
  // of the two products c a/2 and s a/2 (exactly the same floats as the full
  // rotation: only signs differ), worked out once a frame and used for both
  // of its hinge points: two products a hinge instead of eight.
  float half_c_m = half_m;  // frame 1: c = 1, s = 0
  float half_s_m = 0.0f;
  for (uint8_t j = 0; j < kHingeCount; ++j) {
    const Pose2& here = chain->pose[j];
    const bool left = geom.hinge_side[j] < 0;
    // Hinge j at p_j = (a/2, s a/2) in frame j, expressed in frame 1.
    const Vec2 p = left ? Vec2{half_c_m + half_s_m, half_s_m - half_c_m}
                        : Vec2{half_c_m - half_s_m, half_s_m + half_c_m};
    const Vec2 hinge{here.x_m + p.x, here.y_m + p.y};
    chain->hinge_x_m[j] = hinge.x;
    chain->hinge_y_m[j] = hinge.y;
    // Frame j+1 turns by s_j theta_j and has the hinge at q_j = (-a/2, s a/2).
    // The heading is summed (not wrapped) and its rotation computed afresh
    // rather than composed, so rounding does not build up along the chain.
    const float heading_rad = here.heading_rad + with_side(geom.hinge_side[j], theta_rad[j]);
    const Rotation turn = rotation_of(heading_rad);
    chain->cos_heading[j + 1] = turn.c;
    chain->sin_heading[j + 1] = turn.s;
    half_c_m = turn.c * half_m;
    half_s_m = turn.s * half_m;
    const Vec2 q = left ? Vec2{-half_c_m + half_s_m, -half_s_m - half_c_m}
                        : Vec2{-half_c_m - half_s_m, -half_s_m + half_c_m};
    chain->pose[j + 1] = Pose2{hinge.x - q.x, hinge.y - q.y, heading_rad};
  }
}

}  // namespace kin

using kin::Chain;
using kin::Vec2;

namespace {

// x > 0 for a finite x (float_bits.h: a float compare is a library call on the AVR).
bool positive_finite(float x) { return fbits::is_finite(x) && fbits::positive(x); }

// Finite inputs can still overflow (a huge speed times a lever arm); such a
// result is refused as out of range instead of handing inf to the wheels. On
// success the twists are copied out, so out is untouched on error.
Status publish(const Twist2 twists[kBlockCount], Twist2 out[kBlockCount]) {
  for (uint8_t i = 0; i < kBlockCount; ++i) {
    const float parts[3] = {twists[i].vx_m_s, twists[i].vy_m_s, twists[i].omega_rad_s};
    if (!kin::all_finite(parts, 3)) return Status::kOutOfRange;
  }
  for (uint8_t i = 0; i < kBlockCount; ++i) out[i] = twists[i];
  return Status::kOk;
}

// A velocity given in frame 1 and a turn rate, as a twist in the frame of a
// block with rotation r: the rotation R(heading)^T.
Twist2 to_own_frame(kin::Rotation r, Vec2 v_frame1_m_s, float omega_rad_s) {
  const Vec2 v = kin::rotate_back(r, v_frame1_m_s);
  return Twist2{v.x, v.y, omega_rad_s};
}

// BKM (eq. 7) for a checked geometry given as 1/r and L.
Status block_wheels(float inv_r_per_m, float spin_rad_per_rad, const Twist2& twist,
                    float out_rad_s[kWheelsPerBlock]) {
  const float parts[3] = {twist.vx_m_s, twist.vy_m_s, twist.omega_rad_s};
  if (!kin::all_finite(parts, 3)) return Status::kNotFinite;
  // Eq. 7: wheels at (-L,0), (0,L), (L,0), (0,-L) driving +Y, +X, -Y, -X. Each
  // term is scaled by 1/r before the sums (spin_rad_per_rad = L / r): three
  // products a block instead of five.
  const float vx_rad_s = twist.vx_m_s * inv_r_per_m;
  const float vy_rad_s = twist.vy_m_s * inv_r_per_m;
  const float spin_rad_s = twist.omega_rad_s * spin_rad_per_rad;
  const float wheels_rad_s[kWheelsPerBlock] = {vy_rad_s - spin_rad_s, vx_rad_s - spin_rad_s,
                                               -vy_rad_s - spin_rad_s, -vx_rad_s - spin_rad_s};
  if (!kin::all_finite(wheels_rad_s, kWheelsPerBlock)) return Status::kOutOfRange;  // overflow
  for (uint8_t k = 0; k < kWheelsPerBlock; ++k) out_rad_s[k] = wheels_rad_s[k];
  return Status::kOk;
}

// Velocity of a point at offset r from a centre of rotation turning at omega:
// omega z x r.
Vec2 cross_z(float omega_rad_s, float rx_m, float ry_m) {
  return Vec2{-omega_rad_s * ry_m, omega_rad_s * rx_m};
}

}  // namespace

Status check_geometry(const Geometry& geom) {
  if (!kin::is_finite(geom.block_size_m) || !kin::is_finite(geom.wheel_radius_m) ||
      !kin::is_finite(geom.wheel_distance_m)) {
    return Status::kNotFinite;
  }
  if (!positive_finite(geom.block_size_m) || !positive_finite(geom.wheel_radius_m) ||
      !positive_finite(geom.wheel_distance_m)) {
    return Status::kOutOfRange;
  }
  for (uint8_t j = 0; j < kHingeCount; ++j) {
    if (geom.hinge_side[j] != 1 && geom.hinge_side[j] != -1) return Status::kOutOfRange;
  }
  return Status::kOk;
}

Status chain_poses(const Geometry& geom, const float theta_rad[kHingeCount], ChainPoses* out) {
  const Status status = kin::check_shape(geom, theta_rad);
  if (status != Status::kOk) return status;
  kin::walk_chain(geom, theta_rad, out);
  return Status::kOk;
}

Status block_poses(const Geometry& geom, const float theta_rad[kHingeCount], Pose2 out[kBlockCount]) {
  const Status status = kin::check_shape(geom, theta_rad);
  if (status != Status::kOk) return status;
  Chain chain;
  kin::walk_chain(geom, theta_rad, &chain);
  for (uint8_t i = 0; i < kBlockCount; ++i) out[i] = chain.pose[i];
  return Status::kOk;
}

Status hinge_points(const Geometry& geom, const float theta_rad[kHingeCount],
                    float out_xy_m[kHingeCount][2]) {
  const Status status = kin::check_shape(geom, theta_rad);
  if (status != Status::kOk) return status;
  Chain chain;
  kin::walk_chain(geom, theta_rad, &chain);
  for (uint8_t j = 0; j < kHingeCount; ++j) {
    out_xy_m[j][0] = chain.hinge_x_m[j];
    out_xy_m[j][1] = chain.hinge_y_m[j];
  }
  return Status::kOk;
}

Status locomotion_twists(const Geometry& geom, const float theta_rad[kHingeCount], float v_m_s,
                         float phi_rad, float omega_rad_s, Twist2 out[kBlockCount]) {
  const Status status = kin::check_shape(geom, theta_rad);
  if (status != Status::kOk) return status;
  const float motion[3] = {v_m_s, phi_rad, omega_rad_s};
  if (!kin::all_finite(motion, 3)) return Status::kNotFinite;
  Chain chain;
  kin::walk_chain(geom, theta_rad, &chain);
  const Vec2 v1 = kin::rotate(kin::rotation_of(phi_rad), Vec2{v_m_s, 0.0f});
  return locomotion_twists(geom, chain, v1.x, v1.y, omega_rad_s, out);
}

Status locomotion_twists(const Geometry& geom, const ChainPoses& chain, float v1x_m_s, float v1y_m_s,
                         float omega_rad_s, Twist2 out[kBlockCount]) {
  const Status status = check_geometry(geom);
  if (status != Status::kOk) return status;
  const float motion[3] = {v1x_m_s, v1y_m_s, omega_rad_s};
  if (!kin::all_finite(motion, 3)) return Status::kNotFinite;
  Twist2 twists[kBlockCount];
  // c_1 is the origin of frame 1, so c_i - c_1 is c_i itself, and block 1's
  // twist is the motion itself (no lever arm, no turn: eight float operations
  // on zeros and ones saved).
  twists[0] = Twist2{v1x_m_s, v1y_m_s, omega_rad_s};
  for (uint8_t i = 1; i < kBlockCount; ++i) {
    const Pose2& c = chain.pose[i];
    const Vec2 spin = cross_z(omega_rad_s, c.x_m, c.y_m);
    twists[i] = to_own_frame(kin::turn_of(chain, i), Vec2{v1x_m_s + spin.x, v1y_m_s + spin.y}, omega_rad_s);
  }
  return publish(twists, out);
}

Status reconfiguration_twists(const Geometry& geom, const float theta_rad[kHingeCount],
                              const float theta_rate_rad_s[kHingeCount], Twist2 out[kBlockCount]) {
  const Status status = kin::check_shape(geom, theta_rad);
  if (status != Status::kOk) return status;
  if (!kin::all_finite(theta_rate_rad_s, kHingeCount)) return Status::kNotFinite;
  Chain chain;
  kin::walk_chain(geom, theta_rad, &chain);
  return reconfiguration_twists(geom, chain, theta_rate_rad_s, out);
}

namespace {

// The RKM's running sums along the chain from block 1 (the comment in
// reconfiguration_twists() has why): W, the turn rate the hinges so far give,
// and H, their hinge points weighted by their rates. step() takes hinge j's
// rate into both and gives block j + 1's centre velocity in frame 1 that the
// hinges 0..j carry it with, z x (W c - H). The RKM starts W at 0; the
// one-pass wheels start it at the motion's own turn rate.
struct HingeSweep {
  float turn_rad_s;
  Vec2 moment;  // H
  Vec2 step(const Geometry& geom, const ChainPoses& chain, uint8_t j, float rate_rad_s) {
    const float w_rad_s = kin::with_side(geom.hinge_side[j], rate_rad_s);
    turn_rad_s += w_rad_s;
    moment.x += w_rad_s * chain.hinge_x_m[j];
    moment.y += w_rad_s * chain.hinge_y_m[j];
    const Pose2& c = chain.pose[j + 1];
    const float rx_m_rad_s = turn_rad_s * c.x_m - moment.x;  // z x r = (-r_y, r_x)
    const float ry_m_rad_s = turn_rad_s * c.y_m - moment.y;
    return Vec2{-ry_m_rad_s, rx_m_rad_s};
  }
};

}  // namespace

Status reconfiguration_twists(const Geometry& geom, const ChainPoses& chain,
                              const float theta_rate_rad_s[kHingeCount], Twist2 out[kBlockCount]) {
  const Status status = check_geometry(geom);
  if (status != Status::kOk) return status;
  if (!kin::all_finite(theta_rate_rad_s, kHingeCount)) return Status::kNotFinite;
  Twist2 twists[kBlockCount];
  // Block i (0-based) is carried by hinges 0..i-1; each turns it about its
  // present hinge point h_j at w_j = s_j * rate_j. Block 0 gets no term: it
  // stays still. The sum over the hinges, v_i = sum_j w_j z x (c_i - h_j), is
  // z x (W_i c_i - H_i) with the running sums W_i = sum_j w_j and
  // H_i = sum_j w_j h_j: two products a hinge and two a block instead of two
  // differences and two products for every (block, hinge) pair (27 float
  // operations instead of 42, ~1.8k AVR cycles a call).
  twists[0] = Twist2{0.0f, 0.0f, 0.0f};
  HingeSweep sweep{0.0f, Vec2{0.0f, 0.0f}};
  for (uint8_t i = 1; i < kBlockCount; ++i) {
    const uint8_t j = static_cast<uint8_t>(i - 1);
    const Vec2 v = sweep.step(geom, chain, j, theta_rate_rad_s[j]);
    twists[i] = to_own_frame(kin::turn_of(chain, i), v, sweep.turn_rad_s);
  }
  return publish(twists, out);
}

Status add_twists(const Twist2 a[kBlockCount], const Twist2 b[kBlockCount], Twist2 out[kBlockCount]) {
  Twist2 sum[kBlockCount];
  for (uint8_t i = 0; i < kBlockCount; ++i) {
    sum[i] = Twist2{a[i].vx_m_s + b[i].vx_m_s, a[i].vy_m_s + b[i].vy_m_s,
                    a[i].omega_rad_s + b[i].omega_rad_s};
    const float parts[3] = {sum[i].vx_m_s, sum[i].vy_m_s, sum[i].omega_rad_s};
    if (!kin::all_finite(parts, 3)) return Status::kNotFinite;
  }
  for (uint8_t i = 0; i < kBlockCount; ++i) out[i] = sum[i];
  return Status::kOk;
}

Status wheel_speeds(const Geometry& geom, const Twist2& twist, float out_rad_s[kWheelsPerBlock]) {
  const Status status = check_geometry(geom);
  if (status != Status::kOk) return status;
  const float inv_r_per_m = 1.0f / geom.wheel_radius_m;
  return block_wheels(inv_r_per_m, geom.wheel_distance_m * inv_r_per_m, twist, out_rad_s);
}

Status all_wheel_speeds(const Geometry& geom, const Twist2 twists[kBlockCount],
                        float out_rad_s[kWheelCount]) {
  // One geometry check and one division (~440 cycles on the AVR) for all four blocks.
  const Status status = check_geometry(geom);
  if (status != Status::kOk) return status;
  const float inv_r_per_m = 1.0f / geom.wheel_radius_m;
  const float spin_rad_per_rad = geom.wheel_distance_m * inv_r_per_m;
  float wheels_rad_s[kWheelCount];
  for (uint8_t i = 0; i < kBlockCount; ++i) {
    const Status s = block_wheels(inv_r_per_m, spin_rad_per_rad, twists[i], &wheels_rad_s[i * kWheelsPerBlock]);
    if (s != Status::kOk) return s;
  }
  for (uint8_t k = 0; k < kWheelCount; ++k) out_rad_s[k] = wheels_rad_s[k];
  return Status::kOk;
}

Status wheel_factors(const Geometry& geom, WheelFactors* out) {
  const Status status = check_geometry(geom);
  if (status != Status::kOk) return status;
  const float inv_r_per_m = 1.0f / geom.wheel_radius_m;
  *out = WheelFactors{inv_r_per_m, geom.wheel_distance_m * inv_r_per_m};
  return Status::kOk;
}

namespace {

// chain_wheel_speeds()'s pass for checked inputs, into `wheels_rad_s` (not
// finite after an overflow). A function of its own, not inlined: the 16
// wheels' buffer stays in the caller's frame, so the pass's own locals are
// within the AVR's short frame displacements (with the buffer in the same
// frame each of them took an extra pointer adjustment: ~1.3k cycles a call).
__attribute__((noinline)) void chain_wheel_pass(const Geometry& geom, const WheelFactors& factors,
                                                const ChainPoses& chain, const float rate_rad_s[kHingeCount],
                                                const Twist2* motion, float wheels_rad_s[kWheelCount]) {
  const float inv_r = factors.inv_r_per_m;
  const float spin_per = factors.spin_rad_per_rad;
  // Block i turns with the motion's rate plus the hinges' carrying it, W_i, and
  // moves, in frame 1, as v1 + z x ((w1 + W_i) c_i - H_i), H_i the hinge
  // points weighted by their rates (the LKM's lever arm and the RKM's in one
  // product, docs/model.md superposition): one rotation into the block's frame
  // instead of one for each model and a sum of the twists.
  const float v1x_m_s = motion != nullptr ? motion->vx_m_s : 0.0f;
  const float v1y_m_s = motion != nullptr ? motion->vy_m_s : 0.0f;
  HingeSweep sweep{motion != nullptr ? motion->omega_rad_s : 0.0f, Vec2{0.0f, 0.0f}};
  for (uint8_t i = 0; i < kBlockCount; ++i) {
    float vx_m_s = v1x_m_s;  // block 1: the motion itself
    float vy_m_s = v1y_m_s;
    if (i > 0) {
      const Vec2 carried = sweep.step(geom, chain, static_cast<uint8_t>(i - 1), rate_rad_s[i - 1]);
      const Vec2 frame1 = motion != nullptr ? Vec2{v1x_m_s + carried.x, v1y_m_s + carried.y} : carried;
      const Vec2 v = kin::rotate_back(kin::turn_of(chain, i), frame1);
      vx_m_s = v.x;
      vy_m_s = v.y;
    } else if (motion == nullptr) {
      for (uint8_t k = 0; k < kWheelsPerBlock; ++k) wheels_rad_s[k] = 0.0f;  // block 1 stays still
      continue;
    }
    const float vx_rad_s = vx_m_s * inv_r;
    const float vy_rad_s = vy_m_s * inv_r;
    const float spin_rad_s = sweep.turn_rad_s * spin_per;
    float* w = &wheels_rad_s[i * kWheelsPerBlock];
    w[0] = vy_rad_s - spin_rad_s;
    w[1] = vx_rad_s - spin_rad_s;
    w[2] = -vy_rad_s - spin_rad_s;
    w[3] = -vx_rad_s - spin_rad_s;
  }
}

}  // namespace

Status chain_wheel_speeds(const Geometry& geom, const WheelFactors& factors, const ChainPoses& chain,
                          const float rate_rad_s[kHingeCount], const Twist2* motion,
                          float out_rad_s[kWheelCount]) {
  const Status status = check_geometry(geom);
  if (status != Status::kOk) return status;
  if (!kin::all_finite(rate_rad_s, kHingeCount)) return Status::kNotFinite;
  if (motion != nullptr) {
    const float parts[3] = {motion->vx_m_s, motion->vy_m_s, motion->omega_rad_s};
    if (!kin::all_finite(parts, 3)) return Status::kNotFinite;
  }
  float wheels_rad_s[kWheelCount];
  chain_wheel_pass(geom, factors, chain, rate_rad_s, motion, wheels_rad_s);
  if (!kin::all_finite(wheels_rad_s, kWheelCount)) return Status::kOutOfRange;  // overflow
  for (uint8_t k = 0; k < kWheelCount; ++k) out_rad_s[k] = wheels_rad_s[k];
  return Status::kOk;
}

float scale_to_limit(float wheel_rad_s[kWheelCount], float limit_rad_s) {
  if (!positive_finite(limit_rad_s) || !kin::all_finite(wheel_rad_s, kWheelCount)) {
    // Garbage in: stop every wheel rather than scale NaN or trust a bad limit.
    for (uint8_t k = 0; k < kWheelCount; ++k) wheel_rad_s[k] = 0.0f;
    return 0.0f;
  }
  const float largest_rad_s = fbits::max_abs_finite(wheel_rad_s, kWheelCount);
  if (largest_rad_s <= limit_rad_s) return 1.0f;
  const float factor = limit_rad_s / largest_rad_s;
  for (uint8_t k = 0; k < kWheelCount; ++k) {
    // The clamp only absorbs the last-ulp rounding of the product.
    const float scaled = wheel_rad_s[k] * factor;
    wheel_rad_s[k] = scaled > limit_rad_s ? limit_rad_s : (scaled < -limit_rad_s ? -limit_rad_s : scaled);
  }
  return factor;
}

int32_t wheel_rad_s_to_qpps(float rate_rad_s, float counts_per_rev, int8_t sign) {
  if ((sign != 1 && sign != -1) || !kin::is_finite(rate_rad_s) || !positive_finite(counts_per_rev)) {
    return 0;
  }
  // IEEE rounding is symmetric, so |sign * rate * cpr / (2 pi)| is |rate| * cpr
  // / (2 pi) bit for bit: work on the magnitude and put the sign back at the
  // end. The rounding and saturation below are integer work on the float's
  // bits (each float compare or conversion is a library call on the AVR; this
  // cuts the cost, ~1500 -> ~950 cycles, 16 of them a cycle).
  const float magnitude = kin::abs_f(rate_rad_s) * counts_per_rev / kTwoPi;
  const bool negative = kin::sign_bit(rate_rad_s) != (sign < 0);  // -0 gives magnitude 0 anyway
  return kin::round_half_away_i32(magnitude, negative);
}

int32_t wheel_rad_s_to_qpps_per_rad(float rate_rad_s, float counts_per_rad, int8_t sign) {
  if ((sign != 1 && sign != -1) || !kin::is_finite(rate_rad_s) || !positive_finite(counts_per_rad)) {
    return 0;
  }
  const float magnitude = kin::abs_f(rate_rad_s) * counts_per_rad;
  const bool negative = kin::sign_bit(rate_rad_s) != (sign < 0);
  return kin::round_half_away_i32(magnitude, negative);
}

void wheels_rad_s_to_qpps_per_rad(const float rate_rad_s[kWheelCount], float counts_per_rad,
                                  const int8_t sign[kWheelCount], int32_t out_qpps[kWheelCount]) {
  const bool usable = positive_finite(counts_per_rad);
  for (uint8_t k = 0; k < kWheelCount; ++k) {
    const float rate = rate_rad_s[k];
    const int8_t s = sign[k];
    if (!usable || (s != 1 && s != -1) || !kin::is_finite(rate)) {
      out_qpps[k] = 0;
      continue;
    }
    const bool negative = kin::sign_bit(rate) != (s < 0);
    out_qpps[k] = kin::round_half_away_i32(kin::abs_f(rate) * counts_per_rad, negative);
  }
}

}  // namespace htetro
