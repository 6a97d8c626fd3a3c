// The hinge PID: sign, rate cap, anti-windup, derivative on measurement.
#include <doctest/doctest.h>

#include <math.h>
#include <stdint.h>

#include <cmath>

#include "pid.h"
#include "support_random.h"

using namespace htetro;

namespace {
constexpr float kDt = 0.066f;
constexpr float kCap = 0.09f;
}  // namespace

TEST_CASE("pid: output has the sign of the error and is kp * e when small") {
  Pid pid;
  const PidGains g{0.6f, 0.0f, 0.0f};
  CHECK(pid.update(0.1f, 0.0f, kDt, g, kCap) == doctest::Approx(0.06f));
  pid.reset();
  CHECK(pid.update(-0.1f, 0.0f, kDt, g, kCap) == doctest::Approx(-0.06f));
}

TEST_CASE("pid: output is capped at the rate parameter") {
  Pid pid;
  const PidGains g{5.0f, 1.0f, 0.0f};
  for (int i = 0; i < 10; ++i) {
    CHECK(pid.update(1.0f, 0.0f, kDt, g, kCap) == doctest::Approx(kCap));
  }
  pid.reset();
  CHECK(pid.update(-1.0f, 0.0f, kDt, g, kCap) == doctest::Approx(-kCap));
}

TEST_CASE("pid: no windup: after a long saturation the output reverses at once") {
  const PidGains g{0.6f, 0.5f, 0.0f};
  Pid pid;
  for (int i = 0; i < 1000; ++i) pid.update(1.0f, 0.0f, kDt, g, kCap);  // 66 s saturated
  CHECK(fabsf(pid.integral_rad_s()) <= kCap + 1e-6f);
  // The error flips: an unbounded integrator (0.5 * 66 = 33 rad/s) would keep the
  // output at +cap for minutes; this one turns within a few cycles.
  int cycles_to_reverse = -1;
  for (int i = 0; i < 20; ++i) {
    if (pid.update(-0.2f, 1.2f, kDt, g, kCap) < 0.0f) {
      cycles_to_reverse = i;
      break;
    }
  }
  CHECK(cycles_to_reverse >= 0);
  CHECK(cycles_to_reverse <= 5);
}

TEST_CASE("pid: derivative on measurement: a target step gives no kick") {
  const PidGains g{0.0f, 0.0f, 1.0f};
  Pid pid;
  CHECK(pid.update(0.0f, 0.5f, kDt, g, kCap) == doctest::Approx(0.0f));
  // Error jumps (new target), measurement unchanged: no derivative output.
  CHECK(pid.update(0.3f, 0.5f, kDt, g, kCap) == doctest::Approx(0.0f));
  // Measurement rises at 0.033 rad/s: the derivative opposes it.
  CHECK(pid.update(0.3f, 0.5f + 0.033f * kDt, kDt, g, kCap) == doctest::Approx(-0.033f));
}

TEST_CASE("pid: integral action removes a steady bias of the plant") {
  // Ideal hinge that drifts back at 0.01 rad/s (e.g. a slipping wheel).
  const PidGains g{0.6f, 0.2f, 0.0f};
  Pid pid;
  float theta = 0.0f;
  const float target = 0.3f;
  for (int i = 0; i < 3000; ++i) {
    const float u = pid.update(target - theta, theta, kDt, g, kCap);
    theta += (u - 0.01f) * kDt;
  }
  CHECK(theta == doctest::Approx(target).epsilon(0.002));
  CHECK(pid.integral_rad_s() == doctest::Approx(0.01f).epsilon(0.01));
}

TEST_CASE("pid: bad dt or inputs give zero and reset") {
  const PidGains g{0.6f, 0.5f, 0.0f};
  Pid pid;
  pid.update(0.1f, 0.0f, kDt, g, kCap);
  CHECK(pid.update(0.1f, 0.0f, 0.0f, g, kCap) == 0.0f);
  CHECK(pid.integral_rad_s() == 0.0f);
  CHECK(pid.update(NAN, 0.0f, kDt, g, kCap) == 0.0f);
  CHECK(pid.update(0.1f, 0.0f, kDt, g, 0.0f) == 0.0f);
}

namespace {
// The update as it was written with float compares, for the bit-test version to match.
struct FloatComparePid {
  float integral = 0.0f, prev = 0.0f, output = 0.0f;
  bool has_prev = false;
  static float clamp(float v, float lo, float hi) { return v < lo ? lo : (v > hi ? hi : v); }
  float update(float e, float m, float dt, const PidGains& g, float cap) {
    if (!std::isfinite(e) || !std::isfinite(m) || !std::isfinite(dt) || dt <= 0.0f || !std::isfinite(cap) ||
        cap <= 0.0f) {
      *this = FloatComparePid{};
      return 0.0f;
    }
    const float p = g.kp * e;
    const float d = has_prev && g.kd != 0.0f ? -g.kd * (m - prev) / dt : 0.0f;
    prev = m;
    has_prev = true;
    const float step = g.ki * e * dt;
    const float unsat = p + integral + d;
    const bool high = unsat >= cap && step > 0.0f;
    const bool low = unsat <= -cap && step < 0.0f;
    if (!high && !low) integral = clamp(integral + step, -cap, cap);
    output = clamp(p + integral + d, -cap, cap);
    return output;
  }
};
}  // namespace

TEST_CASE("pid: the bit tests decide as the float compares did") {
  Lcg rng{777u};
  auto uniform = [&rng](float lo, float hi) { return rng.uniform(lo, hi); };
  for (int run = 0; run < 200; ++run) {
    const PidGains g{uniform(0.0f, 10.0f), uniform(0.0f, 5.0f), run % 3 == 0 ? uniform(0.0f, 1.0f) : 0.0f};
    Pid pid;
    FloatComparePid ref;
    for (int n = 0; n < 100; ++n) {
      const float cap = n % 17 == 0 ? -1.0f : uniform(0.05f, 2.0f);  // a bad cap resets both
      const float e = n % 23 == 0 ? 0.0f : uniform(-1.5f, 1.5f);
      const float m = uniform(0.0f, 3.1f);
      const float got = pid.update(e, m, 0.066f, g, cap);
      const float want = ref.update(e, m, 0.066f, g, cap);
      CHECK(got == want);  // == takes -0 for +0 (no addition of a zero D term)
      CHECK(pid.integral_rad_s() == ref.integral);
    }
  }
}
