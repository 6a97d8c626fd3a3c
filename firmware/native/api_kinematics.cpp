// C API over the kinematic core for Python (ctypes) and other hosts.
//
// Geometry travels as float geom[6] = {a_m, s1, s2, s3, r_m, L_m}; a null
// pointer means the defaults of htetro::Geometry. Hinge sides must be exactly
// -1 or +1. Every function returns the htetro::Status code (0 = ok) and leaves
// its outputs untouched on error. Arrays are row-major:
//   pose out[12]  = 4 x (x_m, y_m, heading_rad)     hinges out[6] = 3 x (x_m, y_m)
//   twists [12]   = 4 x (vx_m_s, vy_m_s, omega_rad_s) in each block's own frame
//   wheels out[4] per block, out[16] for all blocks (4*block + wheel)
#include <stdint.h>

#include "kinematics.h"
#include "path.h"

using htetro::Geometry;
using htetro::Pose2;
using htetro::Status;
using htetro::Twist2;
using htetro::kBlockCount;
using htetro::kHingeCount;

namespace {

constexpr uint8_t kGeomFloats = 6;

uint8_t code(Status status) { return static_cast<uint8_t>(status); }

// Unpacks geom[6]; kOutOfRange when a side is not exactly +-1 (it would be
// truncated silently by a cast), otherwise the core's own geometry check.
Status unpack_geometry(const float* geom, Geometry* out) {
  Geometry g;
  if (geom != nullptr) {
    g.block_size_m = geom[0];
    for (uint8_t j = 0; j < kHingeCount; ++j) {
      const float side = geom[1 + j];
      if (side != 1.0f && side != -1.0f) return Status::kOutOfRange;
      g.hinge_side[j] = side > 0.0f ? 1 : -1;
    }
    g.wheel_radius_m = geom[4];
    g.wheel_distance_m = geom[5];
  }
  *out = g;
  return htetro::check_geometry(g);
}

void pack_twists(const Twist2 twists[kBlockCount], float* out) {
  for (uint8_t i = 0; i < kBlockCount; ++i) {
    out[3 * i + 0] = twists[i].vx_m_s;
    out[3 * i + 1] = twists[i].vy_m_s;
    out[3 * i + 2] = twists[i].omega_rad_s;
  }
}

}  // namespace

extern "C" {

uint32_t htk_geometry_floats(void) { return kGeomFloats; }

uint8_t htk_check_geometry(const float* geom) {
  Geometry g;
  return code(unpack_geometry(geom, &g));
}

uint8_t htk_block_poses(const float* geom, const float theta_rad[3], float out[12]) {
  Geometry g;
  Status status = unpack_geometry(geom, &g);
  Pose2 poses[kBlockCount];
  if (status == Status::kOk) status = htetro::block_poses(g, theta_rad, poses);
  if (status != Status::kOk) return code(status);
  for (uint8_t i = 0; i < kBlockCount; ++i) {
    out[3 * i + 0] = poses[i].x_m;
    out[3 * i + 1] = poses[i].y_m;
    out[3 * i + 2] = poses[i].heading_rad;
  }
  return code(status);
}

uint8_t htk_hinge_points(const float* geom, const float theta_rad[3], float out[6]) {
  Geometry g;
  Status status = unpack_geometry(geom, &g);
  float xy_m[kHingeCount][2];
  if (status == Status::kOk) status = htetro::hinge_points(g, theta_rad, xy_m);
  if (status != Status::kOk) return code(status);
  for (uint8_t j = 0; j < kHingeCount; ++j) {
    out[2 * j + 0] = xy_m[j][0];
    out[2 * j + 1] = xy_m[j][1];
  }
  return code(status);
}

uint8_t htk_locomotion_twists(const float* geom, const float theta_rad[3], float v_m_s, float phi_rad,
                              float omega_rad_s, float out[12]) {
  Geometry g;
  Status status = unpack_geometry(geom, &g);
  Twist2 twists[kBlockCount];
  if (status == Status::kOk) {
    status = htetro::locomotion_twists(g, theta_rad, v_m_s, phi_rad, omega_rad_s, twists);
  }
  if (status == Status::kOk) pack_twists(twists, out);
  return code(status);
}

uint8_t htk_reconfiguration_twists(const float* geom, const float theta_rad[3],
                                   const float theta_rate_rad_s[3], float out[12]) {
  Geometry g;
  Status status = unpack_geometry(geom, &g);
  Twist2 twists[kBlockCount];
  if (status == Status::kOk) status = htetro::reconfiguration_twists(g, theta_rad, theta_rate_rad_s, twists);
  if (status == Status::kOk) pack_twists(twists, out);
  return code(status);
}

uint8_t htk_wheel_speeds(const float* geom, const float twist[3], float out_rad_s[4]) {
  Geometry g;
  Status status = unpack_geometry(geom, &g);
  if (status == Status::kOk) status = htetro::wheel_speeds(g, Twist2{twist[0], twist[1], twist[2]}, out_rad_s);
  return code(status);
}

uint8_t htk_all_wheel_speeds(const float* geom, const float twists[12], float out_rad_s[16]) {
  Geometry g;
  Status status = unpack_geometry(geom, &g);
  Twist2 t[kBlockCount];
  for (uint8_t i = 0; i < kBlockCount; ++i) t[i] = Twist2{twists[3 * i], twists[3 * i + 1], twists[3 * i + 2]};
  if (status == Status::kOk) status = htetro::all_wheel_speeds(g, t, out_rad_s);
  return code(status);
}

float htk_scale_to_limit(float wheel_rad_s[16], float limit_rad_s) {
  return htetro::scale_to_limit(wheel_rad_s, limit_rad_s);
}

int32_t htk_wheel_rad_s_to_qpps(float rate_rad_s, float counts_per_rev, int8_t sign) {
  return htetro::wheel_rad_s_to_qpps(rate_rad_s, counts_per_rev, sign);
}

uint8_t htk_collides(const float* geom, const float theta_rad[3], uint8_t* out) {
  Geometry g;
  Status status = unpack_geometry(geom, &g);
  bool hit = false;
  if (status == Status::kOk) status = htetro::collides(g, theta_rad, &hit);
  if (status == Status::kOk) *out = hit ? 1u : 0u;
  return code(status);
}

// The firmware's path check (path.h) from start to target, run to the end:
// mode 0 the paper's hinge-by-hinge path in order[3] (0-based hinges), 1 the
// straight line only, 2 planned (the fast controller's thirteen candidates).
// corners_out[3] and *legs_out: the chosen path (path.h's corners). A shape
// change the firmware refuses (a colliding target, no clear candidate) returns
// kCollision, outputs untouched.
uint8_t htk_plan_path(const float* geom, const float start_rad[3], const float target_rad[3], float step_rad,
                      float clearance_m, uint8_t mode, const uint8_t order[3], uint8_t corners_out[3],
                      uint8_t* legs_out) {
  Geometry g;
  const Status status = unpack_geometry(geom, &g);
  if (status != Status::kOk) return code(status);
  if (!(step_rad > 0.0f) || !(clearance_m >= 0.0f) || step_rad > 1.0e30f || clearance_m > 1.0e30f || mode > 2) {
    return code(Status::kOutOfRange);
  }
  htetro::PathConfig config;
  config.step_rad = step_rad;
  config.clearance_m = clearance_m;
  uint8_t seen = 0;
  for (uint8_t h = 0; h < kHingeCount; ++h) {
    if (order[h] >= kHingeCount) return code(Status::kOutOfRange);
    config.order[h] = order[h];
    seen = static_cast<uint8_t>(seen | (1u << order[h]));
  }
  if (seen != 0x7) return code(Status::kOutOfRange);
  bool hit = false;  // the start only has to be a valid shape; a colliding target is refused (set_shape)
  Status s = htetro::collides(g, start_rad, &hit);
  if (s == Status::kOk) s = htetro::collides(g, target_rad, &hit);
  if (s != Status::kOk) return code(s);
  if (hit) return code(Status::kCollision);
  htetro::PathCheck check;
  check.start(start_rad, target_rad, config, static_cast<htetro::PathMode>(mode));
  while (check.running()) {
    if (check.advance(g, config, 1000) != Status::kOk) return code(Status::kCollision);
  }
  for (uint8_t l = 0; l < htetro::kPathMaxLegs; ++l) corners_out[l] = check.plan().corner[l];
  *legs_out = check.plan().legs;
  return code(Status::kOk);
}

uint8_t htk_pair_gaps(const float* geom, const float theta_rad[3], float out_m[3]) {
  Geometry g;
  Status status = unpack_geometry(geom, &g);
  float gaps[htetro::kCollisionPairs];
  if (status == Status::kOk) status = htetro::pair_gaps(g, theta_rad, gaps);
  if (status == Status::kOk) {
    for (uint8_t k = 0; k < htetro::kCollisionPairs; ++k) out_m[k] = gaps[k];
  }
  return code(status);
}

}  // extern "C"
