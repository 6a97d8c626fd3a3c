// Odometry's time step at the edges: a reset_pose stamped after the cycle's pass time.
#include <doctest/doctest.h>

#include <cmath>
#include <limits>
#include <random>
#include <vector>

#include "kinematics.h"
#include "odometry.h"

using namespace htetro;

TEST_CASE("odometry: a reset stamped after the next cycle's pass time integrates nothing, not 71 min") {
  // Issue 9 item 10: reset_pose runs inside the link's poll and stamps micros(), a little after the
  // pass time the control cycle then uses; now - last wrapped to ~4295 s and the pose flew off.
  const Geometry g;
  OdometryConfig c{};
  c.geom = g;
  c.counts_per_rev = 8256.0f;
  for (uint8_t w = 0; w < kWheelCount; ++w) {
    c.route[w] = WheelRoute{static_cast<uint8_t>(w / 2), static_cast<uint8_t>(w % 2), 1};
  }
  c.stale_after_us = 132000;
  Odometry odo;
  odo.configure(c);
  const Twist2 forward{0.05f, 0.0f, 0.0f};
  float rad_s[kWheelsPerBlock];
  REQUIRE(wheel_speeds(g, forward, rad_s) == Status::kOk);
  WheelSample s{};
  for (uint8_t w = 0; w < kWheelCount; ++w) {  // blocks 2..4 read still: left out of no fit
    s.measured_qpps[w] = w < kWheelsPerBlock ? wheel_rad_s_to_qpps(rad_s[w], c.counts_per_rev, c.route[w].sign) : 0;
    s.age_us[w] = 1000;
    s.present[w] = w < kWheelsPerBlock;  // only block 1 answers: its own wheels give the twist
  }
  const float theta[kHingeCount] = {0.0f, 0.0f, 0.0f};
  const uint32_t pass_us = 5000000;
  odo.update(s, theta, pass_us - 66000);
  odo.reset(Pose2{1.0f, 2.0f, 0.0f}, pass_us + 150);  // stamped during the pass
  odo.update(s, theta, pass_us);                              // the cycle of that pass
  CHECK(odo.pose().x_m == doctest::Approx(1.0f));
  CHECK(odo.pose().y_m == doctest::Approx(2.0f));
  odo.update(s, theta, pass_us + 66000);  // the next cycle moves on by one period
  CHECK(odo.pose().x_m == doctest::Approx(1.0f + 0.05f * 0.066f).epsilon(1e-4));
  CHECK((odo.flags() & kOdomValid) != 0);
}

TEST_CASE("odometry: any finite heading wraps into [-pi, pi), up to the largest float") {
  // Issue 9 item 12: x - 2 pi floor((x + pi) / 2 pi) in float32 fails from about 1e7 rad on.
  const float pi = 3.14159265f;
  std::vector<float> headings = {1e7f, -1e7f, 12345678.9f, 1e9f, -3e20f, 1e30f, 3.4e38f, -3.4e38f,
                                 std::numeric_limits<float>::max(), -std::numeric_limits<float>::max(),
                                 16777217.0f, -pi, pi, 7.0f, -7.0f, 100.0f};
  std::mt19937 rng(7);
  std::uniform_real_distribution<float> exponent(0.0f, 38.0f);
  for (int i = 0; i < 2000; ++i) {
    const float x = std::pow(10.0f, exponent(rng));
    headings.push_back(i % 2 ? x : -x);
  }
  for (const float h : headings) {
    INFO("heading " << h);
    const float w = wrap_angle_rad(h);
    CHECK(w >= -pi);
    CHECK(w < pi);
    if (std::fabs(h) < 1000.0f) {
      // Where float32 still resolves the angle, the wrap is the same angle (compared mod 2 pi: at
      // the boundary -pi and +pi are one angle).
      const double two_pi = 2.0 * 3.14159265358979323846;
      CHECK(std::fabs(std::remainder(static_cast<double>(w) - static_cast<double>(h), two_pi)) < 1e-4);
    }
  }
  Odometry odo;
  odo.reset(Pose2{0.0f, 0.0f, 1e30f}, 0);
  CHECK(std::fabs(odo.pose().heading_rad) <= pi);
}
