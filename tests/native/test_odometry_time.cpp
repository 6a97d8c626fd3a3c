// Odometry's time step at the edges: a reset_pose stamped after the cycle's pass time.
#include <doctest/doctest.h>

#include "kinematics.h"
#include "odometry.h"

using namespace htetro;

TEST_CASE("odometry: a reset stamped after the next cycle's pass time integrates nothing, not 71 min") {
  // Issue 9 item 10: reset_pose runs inside the link's poll and stamps micros(), a little after the
  // pass time the control cycle then uses; now - last wrapped to ~4295 s and the pose flew off.
  const Geometry g;
  OdometryConfig c;
  c.wheel_radius_m = g.wheel_radius_m;
  c.wheel_distance_m = g.wheel_distance_m;
  c.counts_per_rev = 8256.0f;
  c.route[0] = WheelRoute{0, 0, 1};
  c.route[1] = WheelRoute{0, 1, 1};
  c.route[2] = WheelRoute{1, 0, 1};
  c.route[3] = WheelRoute{1, 1, 1};
  c.stale_after_us = 132000;
  Odometry odo;
  odo.configure(c);
  const Twist2 forward{0.05f, 0.0f, 0.0f};
  float rad_s[kWheelsPerBlock];
  REQUIRE(wheel_speeds(g, forward, rad_s) == Status::kOk);
  WheelSample s{};
  for (uint8_t w = 0; w < kWheelsPerBlock; ++w) {
    s.measured_qpps[w] = wheel_rad_s_to_qpps(rad_s[w], c.counts_per_rev, c.route[w].sign);
    s.age_us[w] = 1000;
    s.present[w] = true;
  }
  const uint32_t pass_us = 5000000;
  odo.update(s, pass_us - 66000);
  odo.reset(Pose2{1.0f, 2.0f, 0.0f}, pass_us + 150);  // stamped during the pass
  odo.update(s, pass_us);                              // the cycle of that pass
  CHECK(odo.pose().x_m == doctest::Approx(1.0f));
  CHECK(odo.pose().y_m == doctest::Approx(2.0f));
  odo.update(s, pass_us + 66000);  // the next cycle moves on by one period
  CHECK(odo.pose().x_m == doctest::Approx(1.0f + 0.05f * 0.066f).epsilon(1e-4));
  CHECK((odo.flags() & kOdomValid) != 0);
}
