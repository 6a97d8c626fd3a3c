// Helpers shared by kinematics.cpp and collision.cpp; not part of the API.
#pragma once

#include <math.h>
#include <stdint.h>

#include "kinematics.h"

namespace htetro {
namespace kin {

constexpr float kPi = 3.14159265358979f;

struct Vec2 {
  float x;
  float y;
};

// Block poses and hinge points in frame 1, for an already checked shape.
struct Chain {
  Pose2 pose[kBlockCount];
  Vec2 hinge[kHingeCount];
};

// avr-libc maps sinf/cosf/fabsf onto the double functions (double is 32 bits
// there), which -Wdouble-promotion flags in float expressions; these casts
// keep one spelling that is float on both compilers.
inline float sin_f(float x) { return static_cast<float>(sinf(x)); }
inline float cos_f(float x) { return static_cast<float>(cosf(x)); }
inline float abs_f(float x) { return static_cast<float>(fabsf(x)); }

bool is_finite(float x);
bool all_finite(const float* values, uint8_t count);
Status check_theta(const float theta_rad[kHingeCount]);
Status check_shape(const Geometry& geom, const float theta_rad[kHingeCount]);
Vec2 rotate(float angle_rad, Vec2 v);
void walk_chain(const Geometry& geom, const float theta_rad[kHingeCount], Chain* chain);

}  // namespace kin
}  // namespace htetro
