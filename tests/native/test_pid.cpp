// The hinge PID: sign, rate cap, anti-windup, derivative on measurement.
#include <doctest/doctest.h>

#include <math.h>

#include "pid.h"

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
