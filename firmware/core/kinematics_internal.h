// Helpers shared by kinematics.cpp and collision.cpp; not part of the API.
#pragma once

#include <math.h>
#include <stdint.h>

#include "kinematics.h"

namespace htetro {
namespace kin {

struct Vec2 {
  float x;
  float y;
};

// A rotation kept as its cosine and sine: each heading's trigonometry is
// computed once per chain walk (sinf/cosf dominate the cost on the AVR).
struct Rotation {
  float c;
  float s;
};

// The public ChainPoses is the walked chain; these read it as the vector types.
using Chain = ChainPoses;
inline Rotation turn_of(const Chain& chain, uint8_t block) {
  return Rotation{chain.cos_heading[block], chain.sin_heading[block]};
}
inline Vec2 hinge_of(const Chain& chain, uint8_t hinge) {
  return Vec2{chain.hinge_x_m[hinge], chain.hinge_y_m[hinge]};
}

// avr-libc maps sinf/cosf/fabsf onto the double functions (double is 32 bits
// there), which -Wdouble-promotion flags in float expressions; these casts
// keep one spelling that is float on both compilers.
inline float sin_f(float x) { return static_cast<float>(sinf(x)); }
inline float cos_f(float x) { return static_cast<float>(cosf(x)); }
inline float abs_f(float x) { return static_cast<float>(fabsf(x)); }

// side * x for a hinge side of +-1: a negation, bit for bit the product, where
// the int-to-float conversion and the multiply are two library calls on the AVR.
inline float with_side(int8_t side, float x) { return side < 0 ? -x : x; }

bool is_finite(float x);
bool sign_bit(float x);  // set for negative numbers and -0
bool all_finite(const float* values, uint8_t count);
Status check_theta(const float theta_rad[kHingeCount]);
Status check_shape(const Geometry& geom, const float theta_rad[kHingeCount]);
Rotation rotation_of(float angle_rad);
// A finite or infinite magnitude >= 0 rounded half away from zero, the sign
// applied, saturated to int32: integer work on the float's bits.
int32_t round_half_away_i32(float magnitude, bool negative);
Vec2 rotate(Rotation r, Vec2 v);          // R v
Vec2 rotate_back(Rotation r, Vec2 v);     // R^T v
// For an already checked shape.
void walk_chain(const Geometry& geom, const float theta_rad[kHingeCount], Chain* chain);

}  // namespace kin
}  // namespace htetro
