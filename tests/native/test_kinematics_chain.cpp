// The walked-chain forms of the kinematics (what the controller calls once per
// cycle) give the very same bits as the forms that take the angles (what the
// golden vectors pin), and the integer rounding of wheel_rad_s_to_qpps equals
// the float definition it replaced, ties and saturation included.
#include <doctest/doctest.h>

#include <math.h>
#include <stdint.h>
#include <string.h>

#include <initializer_list>

#include "kinematics.h"
#include "kinematics_internal.h"
#include "support_random.h"

using namespace htetro;

namespace {

bool same_bits(const Twist2 a[kBlockCount], const Twist2 b[kBlockCount]) {
  return memcmp(a, b, sizeof(Twist2) * kBlockCount) == 0;
}

// The definition as it was written in float: sign * rate * cpr / (2 pi),
// truncated, then the remainder decides (exact below 2^24), saturated.
int32_t qpps_by_float(float rate_rad_s, float counts_per_rev, int8_t sign) {
  if ((sign != 1 && sign != -1) || !isfinite(rate_rad_s) || !(isfinite(counts_per_rev) && counts_per_rev > 0.0f)) {
    return 0;
  }
  const float qpps = static_cast<float>(sign) * rate_rad_s * counts_per_rev / (2.0f * 3.14159265358979f);
  const float edge = 2147483648.0f;
  if (!isfinite(qpps) || qpps >= edge) return qpps < 0.0f ? INT32_MIN : INT32_MAX;
  if (qpps <= -edge) return INT32_MIN;
  int32_t count = static_cast<int32_t>(qpps);
  const float remainder = qpps - static_cast<float>(count);
  if (remainder >= 0.5f) ++count;
  if (remainder <= -0.5f) --count;
  return count;
}

}  // namespace

TEST_CASE("kinematics: LKM, RKM and collision on a walked chain equal the forms on the angles") {
  const Geometry geom;
  Lcg rng;
  for (int n = 0; n < 2000; ++n) {
    const float theta[kHingeCount] = {rng.uniform(0.0f, 3.14159f), rng.uniform(0.0f, 3.14159f),
                                      rng.uniform(0.0f, 3.14159f)};
    ChainPoses chain;
    REQUIRE(chain_poses(geom, theta, &chain) == Status::kOk);
    Pose2 poses[kBlockCount];
    REQUIRE(block_poses(geom, theta, poses) == Status::kOk);
    CHECK(memcmp(poses, chain.pose, sizeof poses) == 0);

    const float v = rng.uniform(-0.2f, 0.2f);
    const float phi = rng.uniform(-4.0f, 4.0f);
    const float w = rng.uniform(-1.0f, 1.0f);
    Twist2 by_angles[kBlockCount];
    Twist2 by_chain[kBlockCount];
    REQUIRE(locomotion_twists(geom, theta, v, phi, w, by_angles) == Status::kOk);
    REQUIRE(locomotion_twists(geom, chain, v * cosf(phi), v * sinf(phi), w, by_chain) == Status::kOk);
    CHECK(same_bits(by_angles, by_chain));

    const float rate[kHingeCount] = {rng.uniform(-0.1f, 0.1f), rng.uniform(-0.1f, 0.1f), rng.uniform(-0.1f, 0.1f)};
    REQUIRE(reconfiguration_twists(geom, theta, rate, by_angles) == Status::kOk);
    REQUIRE(reconfiguration_twists(geom, chain, rate, by_chain) == Status::kOk);
    CHECK(same_bits(by_angles, by_chain));

    bool hit_angles = false;
    bool hit_chain = true;
    REQUIRE(collides(geom, theta, &hit_angles) == Status::kOk);
    REQUIRE(collides(geom, chain, &hit_chain) == Status::kOk);
    CHECK(hit_angles == hit_chain);
  }
}

TEST_CASE("kinematics: the chain forms refuse bad input and leave the output alone") {
  Geometry geom;
  const float theta[kHingeCount] = {0.5f, 0.6f, 0.7f};
  ChainPoses chain;
  REQUIRE(chain_poses(geom, theta, &chain) == Status::kOk);
  const float bad_theta[kHingeCount] = {0.5f, NAN, 0.7f};
  ChainPoses untouched = chain;
  CHECK(chain_poses(geom, bad_theta, &untouched) == Status::kNotFinite);
  CHECK(memcmp(&untouched, &chain, sizeof chain) == 0);
  Twist2 out[kBlockCount] = {};
  const Twist2 zero[kBlockCount] = {};
  CHECK(locomotion_twists(geom, chain, INFINITY, 0.0f, 0.0f, out) == Status::kNotFinite);
  const float bad_rate[kHingeCount] = {0.0f, NAN, 0.0f};
  CHECK(reconfiguration_twists(geom, chain, bad_rate, out) == Status::kNotFinite);
  CHECK(locomotion_twists(geom, chain, 3.0e38f, 3.0e38f, 3.0e38f, out) == Status::kOutOfRange);
  CHECK(same_bits(out, zero));
  geom.block_size_m = -1.0f;
  bool hit = false;
  CHECK(collides(geom, chain, &hit) == Status::kOutOfRange);
}

TEST_CASE("kinematics: all_wheel_speeds equals wheel_speeds block by block") {
  const Geometry geom;
  Lcg rng;
  for (int n = 0; n < 500; ++n) {
    Twist2 t[kBlockCount];
    for (Twist2& b : t) b = Twist2{rng.uniform(-0.3f, 0.3f), rng.uniform(-0.3f, 0.3f), rng.uniform(-1.0f, 1.0f)};
    float all[kWheelCount];
    REQUIRE(all_wheel_speeds(geom, t, all) == Status::kOk);
    for (uint8_t i = 0; i < kBlockCount; ++i) {
      float one[kWheelsPerBlock];
      REQUIRE(wheel_speeds(geom, t[i], one) == Status::kOk);
      CHECK(memcmp(one, &all[i * kWheelsPerBlock], sizeof one) == 0);
    }
  }
}

// Equal as floats (== takes -0 for +0: the fused pass skips additions of zeros).
bool same_wheels(const float a[kWheelCount], const float b[kWheelCount]) {
  for (uint8_t k = 0; k < kWheelCount; ++k) {
    if (!(a[k] == b[k])) return false;
  }
  return true;
}

// Equal to rounding: the motion's and the hinges' velocities are summed before
// one rotation (the golden vectors' tolerance, 2e-5 of the case's scale).
bool near_wheels(const float a[kWheelCount], const float b[kWheelCount]) {
  float scale = 1.0f;
  for (uint8_t k = 0; k < kWheelCount; ++k) scale = fmaxf(scale, fabsf(b[k]));
  for (uint8_t k = 0; k < kWheelCount; ++k) {
    if (!(fabsf(a[k] - b[k]) <= 2e-5f * scale)) return false;
  }
  return true;
}

TEST_CASE("kinematics: chain_wheel_speeds equals the BKM of the LKM plus the RKM (the RKM alone float for float)") {
  Geometry geom;
  Lcg rng;
  for (int n = 0; n < 2000; ++n) {
    geom.hinge_side[n % kHingeCount] = static_cast<int8_t>(n % 7 < 3 ? -1 : 1);
    WheelFactors factors{};
    REQUIRE(wheel_factors(geom, &factors) == Status::kOk);
    const float theta[kHingeCount] = {rng.uniform(0.0f, 3.14159f), rng.uniform(0.0f, 3.14159f),
                                      rng.uniform(0.0f, 3.14159f)};
    ChainPoses chain;
    REQUIRE(chain_poses(geom, theta, &chain) == Status::kOk);
    const float rate[kHingeCount] = {rng.uniform(-2.0f, 2.0f), rng.uniform(-2.0f, 2.0f), rng.uniform(-2.0f, 2.0f)};
    const Twist2 motion{rng.uniform(-0.2f, 0.2f), rng.uniform(-0.2f, 0.2f), rng.uniform(-1.0f, 1.0f)};

    Twist2 rkm[kBlockCount];
    Twist2 lkm[kBlockCount];
    Twist2 sum[kBlockCount];
    float want[kWheelCount];
    float got[kWheelCount];
    REQUIRE(reconfiguration_twists(geom, chain, rate, rkm) == Status::kOk);
    REQUIRE(all_wheel_speeds(geom, rkm, want) == Status::kOk);
    REQUIRE(chain_wheel_speeds(geom, factors, chain, rate, nullptr, got) == Status::kOk);
    CHECK(same_wheels(got, want));

    REQUIRE(locomotion_twists(geom, chain, motion.vx_m_s, motion.vy_m_s, motion.omega_rad_s, lkm) == Status::kOk);
    REQUIRE(add_twists(lkm, rkm, sum) == Status::kOk);
    REQUIRE(all_wheel_speeds(geom, sum, want) == Status::kOk);
    REQUIRE(chain_wheel_speeds(geom, factors, chain, rate, &motion, got) == Status::kOk);
    CHECK(near_wheels(got, want));
  }
}

TEST_CASE("kinematics: chain_wheel_speeds refuses bad input and leaves the wheels alone") {
  Geometry geom;
  WheelFactors factors{};
  REQUIRE(wheel_factors(geom, &factors) == Status::kOk);
  const float theta[kHingeCount] = {0.5f, 0.6f, 0.7f};
  ChainPoses chain;
  REQUIRE(chain_poses(geom, theta, &chain) == Status::kOk);
  float out[kWheelCount];
  for (float& w : out) w = 7.0f;
  const float bad_rate[kHingeCount] = {0.0f, NAN, 0.0f};
  const float rate[kHingeCount] = {0.1f, 0.2f, 0.3f};
  const Twist2 bad_motion{0.0f, INFINITY, 0.0f};
  const Twist2 huge_motion{3.0e38f, 3.0e38f, 3.0e38f};
  CHECK(chain_wheel_speeds(geom, factors, chain, bad_rate, nullptr, out) == Status::kNotFinite);
  CHECK(chain_wheel_speeds(geom, factors, chain, rate, &bad_motion, out) == Status::kNotFinite);
  CHECK(chain_wheel_speeds(geom, factors, chain, rate, &huge_motion, out) == Status::kOutOfRange);
  for (float w : out) CHECK(w == 7.0f);
  geom.wheel_radius_m = 0.0f;
  CHECK(wheel_factors(geom, &factors) == Status::kOutOfRange);
  CHECK(chain_wheel_speeds(geom, factors, chain, rate, nullptr, out) == Status::kOutOfRange);
}

TEST_CASE("kinematics: wheel_rad_s_to_qpps rounds exactly as the float definition") {
  Lcg rng;
  const int8_t signs[2] = {1, -1};
  uint32_t mismatches = 0;
  for (int n = 0; n < 200000; ++n) {
    const float rate = rng.uniform(-12.0f, 12.0f);
    const int8_t sign = signs[n & 1];
    if (wheel_rad_s_to_qpps(rate, 8256.0f, sign) != qpps_by_float(rate, 8256.0f, sign)) ++mismatches;
  }
  CHECK(mismatches == 0);
  // Exact halves (cpr = 2 pi makes qpps == rate), tiny, huge and saturating values.
  const float cpr_2pi = 2.0f * 3.14159265358979f;
  const float special[] = {0.0f, -0.0f, 0.49999997f, 0.5f, 1.5f, 2.5f, -0.5f, -2.5f, 1.0e-30f, 8388607.5f,
                           8388608.0f, 16777217.0f, 1.0e9f, 2147483520.0f, 2147483648.0f, 3.0e38f,
                           INFINITY, -INFINITY, -2147483648.0f, -1.0e12f};
  for (const float r : special) {
    for (const int8_t s : signs) {
      CAPTURE(r);
      CAPTURE(s);
      CHECK(wheel_rad_s_to_qpps(r, cpr_2pi, s) == qpps_by_float(r, cpr_2pi, s));
      CHECK(wheel_rad_s_to_qpps(r, 8256.0f, s) == qpps_by_float(r, 8256.0f, s));
    }
  }
  CHECK(wheel_rad_s_to_qpps(NAN, 8256.0f, 1) == 0);
  CHECK(wheel_rad_s_to_qpps(1.0f, 8256.0f, 0) == 0);
  CHECK(wheel_rad_s_to_qpps(1.0f, -1.0f, 1) == 0);
}

namespace {
// round_half_away_i32's definition in double (exact for every float magnitude: m + 1/2 needs at
// most 25 significant bits), saturated at int32's ends; inf and NaN saturate.
int32_t round_half_away_by_double(float magnitude, bool negative) {
  const double m = static_cast<double>(magnitude);
  if (!(m < 2147483648.0)) return negative ? INT32_MIN : INT32_MAX;
  const int32_t r = static_cast<int32_t>(floor(m + 0.5));
  return negative ? -r : r;
}
}  // namespace

TEST_CASE("kinematics: round_half_away_i32 is floor(m + 1/2) saturated, bit pattern by bit pattern") {
  // Every exponent (zero, subnormals, inf and NaN included) with mantissas at both ends, at the
  // half-unit bits and at random, both signs; then the edges by value.
  Lcg rng{20261215u};
  uint32_t mismatches = 0;
  uint32_t cases = 0;
  for (uint32_t exponent = 0; exponent < 256; ++exponent) {
    for (uint32_t n = 0; n < 4096; ++n) {
      uint32_t mantissa = rng.next() >> 9;
      if (n < 24) mantissa = 1u << n;                 // a single bit: the units and half-units
      if (n >= 24 && n < 48) mantissa = (1u << (n - 24)) - 1u;  // the bits below one
      if (n == 48) mantissa = 0x7FFFFFu;
      const uint32_t bits = (exponent << 23) | (mantissa & 0x7FFFFFu);
      float magnitude;
      memcpy(&magnitude, &bits, sizeof magnitude);
      for (const bool negative : {false, true}) {
        ++cases;
        if (kin::round_half_away_i32(magnitude, negative) != round_half_away_by_double(magnitude, negative)) {
          ++mismatches;
        }
      }
    }
  }
  CHECK(cases == 256u * 4096u * 2u);
  CHECK(mismatches == 0);
  const float edges[] = {0.0f, 1.0e-45f, 1.17549435e-38f, 0.25f, 0.49999997f, 0.5f, 0.50000006f, 1.0f, 1.5f,
                         2.5f, 3.49999976f, 3.5f, 4095.5f, 7700.4995f, 7700.5f, 8388607.0f, 8388607.5f,
                         8388608.0f, 8388609.0f, 16777215.0f, 16777216.0f, 16777218.0f, 1.0e9f,
                         2147483520.0f, 2147483648.0f, 3.4028235e38f, INFINITY, NAN};
  for (const float m : edges) {
    for (const bool negative : {false, true}) {
      CAPTURE(m);
      CAPTURE(negative);
      CHECK(kin::round_half_away_i32(m, negative) == round_half_away_by_double(m, negative));
    }
  }
  CHECK(kin::round_half_away_i32(2.5f, false) == 3);  // halves away from zero
  CHECK(kin::round_half_away_i32(2.5f, true) == -3);
  CHECK(kin::round_half_away_i32(0.49999997f, false) == 0);
  CHECK(kin::round_half_away_i32(2147483520.0f, false) == 2147483520);  // the largest float below 2^31
  CHECK(kin::round_half_away_i32(2147483648.0f, true) == INT32_MIN);
  CHECK(kin::round_half_away_i32(INFINITY, false) == INT32_MAX);
}

namespace {

// Penetration depth of two squares by the plain SAT in double (no shortcuts).
double sat_depth(const Pose2& a, const Pose2& b, double side_m) {
  const double ha[2] = {a.heading_rad, a.heading_rad + M_PI / 2};
  const double hb[2] = {b.heading_rad, b.heading_rad + M_PI / 2};
  const double axes[4] = {ha[0], ha[1], hb[0], hb[1]};
  double depth = 1e9;
  for (const double ang : axes) {
    const double nx = cos(ang), ny = sin(ang);
    auto shadow = [&](const Pose2& p) {
      return 0.5 * side_m * (fabs(cos(p.heading_rad) * nx + sin(p.heading_rad) * ny) +
                             fabs(-sin(p.heading_rad) * nx + cos(p.heading_rad) * ny));
    };
    const double d = fabs((b.x_m - a.x_m) * nx + (b.y_m - a.y_m) * ny);
    const double o = shadow(a) + shadow(b) - d;
    if (o < depth) depth = o;
  }
  return depth;
}

}  // namespace

TEST_CASE("collision: the centre-distance shortcuts agree with the plain SAT") {
  const Geometry geom;
  Lcg rng;
  int hits = 0;
  int compared = 0;
  for (int n = 0; n < 20000; ++n) {
    const float theta[kHingeCount] = {rng.uniform(0.0f, 3.14159f), rng.uniform(0.0f, 3.14159f),
                                      rng.uniform(0.0f, 3.14159f)};
    Pose2 p[kBlockCount];
    REQUIRE(block_poses(geom, theta, p) == Status::kOk);
    const uint8_t pairs[3][2] = {{0, 2}, {0, 3}, {1, 3}};
    double worst = -1e9;
    for (const auto& pr : pairs) {
      const double d = sat_depth(p[pr[0]], p[pr[1]], geom.block_size_m);
      if (d > worst) worst = d;
    }
    if (fabs(worst - kCollisionTolerance_m) < 1e-6) continue;  // float rounding may decide either way
    bool hit = false;
    REQUIRE(collides(geom, theta, &hit) == Status::kOk);
    CAPTURE(n);
    CHECK(hit == (worst > kCollisionTolerance_m));
    hits += hit ? 1 : 0;
    ++compared;
  }
  CHECK(hits > 1000);              // both answers well represented
  CHECK(compared - hits > 1000);
}

TEST_CASE("kinematics: wheels_rad_s_to_qpps_per_rad is the per-wheel conversion, wheel by wheel") {
  Lcg rng;
  for (int n = 0; n < 500; ++n) {
    float rate[kWheelCount];
    int8_t sign[kWheelCount];
    for (uint8_t k = 0; k < kWheelCount; ++k) {
      rate[k] = rng.uniform(-8.0f, 8.0f);
      sign[k] = static_cast<int8_t>(k % 5 == 0 ? 0 : (k % 3 == 0 ? -1 : 1));
    }
    rate[n % kWheelCount] = n % 7 == 0 ? NAN : (n % 11 == 0 ? 3.0e38f : rate[n % kWheelCount]);
    const float counts_per_rad = n % 50 == 0 ? -1.0f : rng.uniform(10.0f, 5000.0f);
    int32_t all[kWheelCount];
    wheels_rad_s_to_qpps_per_rad(rate, counts_per_rad, sign, all);
    for (uint8_t k = 0; k < kWheelCount; ++k) {
      CHECK(all[k] == wheel_rad_s_to_qpps_per_rad(rate[k], counts_per_rad, sign[k]));
    }
  }
}
