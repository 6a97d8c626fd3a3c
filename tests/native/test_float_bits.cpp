// float_bits.h against the float operations each trick stands for. Exhaustive
// over every float for the one-argument tests would take minutes; instead every
// sign and exponent with a spread of mantissas (the edges of each binade, and a
// stride through it), the special values included, and for the two-argument
// ones every pair of a set that holds each kind of value.
#include <doctest/doctest.h>

#include <math.h>
#include <stdint.h>
#include <string.h>

#include <vector>

#include "float_bits.h"

using namespace htetro;

namespace {

float from(uint32_t bits) {
  float x;
  memcpy(&x, &bits, sizeof x);
  return x;
}

uint32_t bits(float x) {
  uint32_t b;
  memcpy(&b, &x, sizeof b);
  return b;
}

// Every sign and biased exponent (0..255) with mantissas at both ends of the
// binade, just inside them and a stride of 8191 through it: 2 x 256 x 1031 floats.
std::vector<float> spread() {
  std::vector<float> out;
  for (uint32_t sign = 0; sign < 2; ++sign) {
    for (uint32_t e = 0; e < 256; ++e) {
      for (uint32_t m : {0u, 1u, 2u, 0x400000u, 0x7FFFFDu, 0x7FFFFEu, 0x7FFFFFu}) {
        out.push_back(from(sign << 31 | e << 23 | m));
      }
      for (uint32_t m = 3; m < 0x7FFFFDu; m += 8191u) out.push_back(from(sign << 31 | e << 23 | m));
    }
  }
  return out;
}

// A smaller set for the pairs: each kind of value, both signs.
std::vector<float> kinds() {
  std::vector<float> out;
  for (uint32_t sign = 0; sign < 2; ++sign) {
    for (uint32_t e : {0u, 1u, 2u, 60u, 126u, 127u, 128u, 200u, 253u, 254u, 255u}) {
      for (uint32_t m : {0u, 1u, 0x3FFFFFu, 0x400000u, 0x7FFFFFu}) out.push_back(from(sign << 31 | e << 23 | m));
    }
  }
  return out;
}

}  // namespace

TEST_CASE("the one-argument float_bits tests agree with the float operations") {
  const std::vector<float> values = spread();
  REQUIRE(values.size() > 500000);
  for (float x : values) {
    CHECK(fbits::bits_of(x) == bits(x));
    CHECK(bits(fbits::from_bits(bits(x))) == bits(x));
    CHECK(fbits::is_nan(x) == (x != x));
    CHECK(fbits::is_finite(x) == (isfinite(x) != 0));
    CHECK(fbits::is_zero(x) == (x == 0.0f));
    CHECK(fbits::sign_set(x) == (signbit(x) != 0));
    CHECK(bits(fbits::abs_of(x)) == bits(fabsf(x)));
    CHECK(fbits::magnitude_bits(x) == bits(fabsf(x)));
    CHECK(fbits::positive(x) == (x > 0.0f));
    CHECK(fbits::negative(x) == (x < 0.0f));
  }
}

TEST_CASE("the order and clamps of float_bits agree with the float compares") {
  const std::vector<float> values = kinds();
  std::vector<float> limits;  // clamp_sym takes a limit >= 0, clamp_to lo <= hi (neither NaN)
  for (float x : values) {
    if (!fbits::is_nan(x) && x >= 0.0f) limits.push_back(x);
  }
  for (float a : values) {
    for (float b : values) {
      if (fbits::is_nan(a) || fbits::is_nan(b)) continue;  // order_key is for non-NaN values
      CHECK(fbits::less(a, b) == (a < b));
      CHECK(fbits::greater(a, b) == (a > b));
      CHECK((fbits::order_key(a) == fbits::order_key(b)) == (a == b));
    }
    for (float limit : limits) {
      const float want = a > limit ? limit : (a < -limit ? -limit : a);
      CHECK(bits(fbits::clamp_sym(a, limit)) == bits(want));
      for (float hi : limits) {
        const float lo = -limit;
        const float to = a < lo ? lo : (a > hi ? hi : a);
        CHECK(bits(fbits::clamp_to(a, lo, hi)) == bits(to));
      }
    }
  }
}

TEST_CASE("max_abs_finite is the largest magnitude of finite values") {
  const std::vector<float> values = spread();
  std::vector<float> finite;
  for (float x : values) {
    if (isfinite(x)) finite.push_back(x);
  }
  // Runs of 16 (the wheels) at every offset of a stride through the finite values.
  for (size_t start = 0; start + 16 <= finite.size(); start += 97) {
    float want = 0.0f;
    for (size_t k = 0; k < 16; ++k) want = fmaxf(want, fabsf(finite[start + k]));
    CHECK(bits(fbits::max_abs_finite(&finite[start], 16)) == bits(want));
  }
  CHECK(bits(fbits::max_abs_finite(nullptr, 0)) == 0u);
  const float minus_zero[2] = {-0.0f, -0.0f};
  CHECK(bits(fbits::max_abs_finite(minus_zero, 2)) == 0u);  // +0
}
