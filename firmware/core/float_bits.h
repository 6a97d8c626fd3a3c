// Tests, |x| and order of floats read from their bits (IEEE 754 binary32, as
// on both targets): a few instructions on the AVR, where a float compare is a
// library call (~45 cycles) and the control cycle makes dozens of them. The one
// place these tricks live (tests/native/test_float_bits.cpp checks each against
// the float operation it stands for); the code uses them only where the AVR
// bench shows the cycle needs them.
#pragma once

#include <stdint.h>
#include <string.h>

namespace htetro {
namespace fbits {

static_assert(sizeof(float) == sizeof(uint32_t), "binary32 float expected");

inline uint32_t bits_of(float x) {
  uint32_t bits;
  memcpy(&bits, &x, sizeof bits);
  return bits;
}

inline float from_bits(uint32_t bits) {
  float x;
  memcpy(&x, &bits, sizeof x);
  return x;
}

inline uint32_t magnitude_bits(float x) { return bits_of(x) & 0x7FFFFFFFu; }  // |x|'s bits
inline bool is_zero(float x) { return (bits_of(x) << 1) == 0; }         // +-0
inline bool sign_set(float x) { return (bits_of(x) >> 31) != 0; }      // negatives and -0
inline bool is_nan(float x) { return (bits_of(x) & 0x7FFFFFFFu) > 0x7F800000u; }
inline bool is_finite(float x) { return (bits_of(x) & 0x7F800000u) != 0x7F800000u; }  // not inf, not NaN
inline float abs_of(float x) { return from_bits(bits_of(x) & 0x7FFFFFFFu); }

// Non-NaN floats in the order of their values, as integers (-0 and +0 alike):
// the sign-magnitude bits made two's complement.
inline int32_t order_key(float x) {
  const int32_t b = static_cast<int32_t>(bits_of(x));
  return b < 0 ? INT32_MIN - b : b;
}
// a < b and a > b for non-NaN a and b.
inline bool less(float a, float b) { return order_key(a) < order_key(b); }
inline bool greater(float a, float b) { return order_key(a) > order_key(b); }

// v > limit ? limit : (v < -limit ? -limit : v) for a limit >= 0, exactly
// (a NaN v comes back as it is, as from the float compares).
inline float clamp_sym(float v, float limit) {
  if (is_nan(v)) return v;
  const int32_t key = order_key(v);
  const int32_t top = order_key(limit);
  return key > top ? limit : (key < -top ? -limit : v);
}

// x > 0 and x < 0, false for NaN and +-0.
inline bool positive(float x) { return static_cast<int32_t>(bits_of(x)) > 0 && !is_nan(x); }
inline bool negative(float x) { return sign_set(x) && !is_zero(x) && !is_nan(x); }

// v < lo ? lo : (v > hi ? hi : v) for non-NaN lo <= hi, exactly (a NaN v
// comes back as it is, as from the float compares).
inline float clamp_to(float v, float lo, float hi) {
  if (is_nan(v)) return v;
  const int32_t key = order_key(v);
  return key < order_key(lo) ? lo : (key > order_key(hi) ? hi : v);
}

// The largest magnitude of n finite values (finite floats without their sign
// bit order as their unsigned integers); +0 for n = 0.
inline float max_abs_finite(const float* v, uint8_t n) {
  uint32_t largest_bits = 0;
  for (uint8_t k = 0; k < n; ++k) {
    const uint32_t bits = bits_of(v[k]) & 0x7FFFFFFFu;
    if (bits > largest_bits) largest_bits = bits;
  }
  return from_bits(largest_bits);
}

}  // namespace fbits
}  // namespace htetro
