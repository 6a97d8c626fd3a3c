// Block-1 wheel odometry: the inverse BKM against the forward BKM, the pose
// integration against closed forms, and the stale/missing/unmapped handling.
#include <doctest/doctest.h>

#include <math.h>

#include "kinematics.h"
#include "odometry.h"

using namespace htetro;

namespace {

constexpr uint32_t kCycleUs = 66000;
constexpr float kCpr = 8256.0f;

// The model's nominal robot with the default wheel map of block 1 (controllers 0 and 1).
OdometryConfig nominal() {
  const Geometry g;
  OdometryConfig c;
  c.wheel_radius_m = g.wheel_radius_m;
  c.wheel_distance_m = g.wheel_distance_m;
  c.counts_per_rev = kCpr;
  c.route[0] = WheelRoute{0, 0, 1};
  c.route[1] = WheelRoute{0, 1, 1};
  c.route[2] = WheelRoute{1, 0, 1};
  c.route[3] = WheelRoute{1, 1, 1};
  c.stale_after_us = 2 * kCycleUs;
  return c;
}

Geometry geometry_of(const OdometryConfig& c) {
  Geometry g;
  g.wheel_radius_m = c.wheel_radius_m;
  g.wheel_distance_m = c.wheel_distance_m;
  return g;
}

// Readings of block 1's wheels for a body twist, as a Roboclaw would report
// them: through the forward BKM, to QPPS, in each wheel's wiring sense.
WheelSample sample_for(const OdometryConfig& cfg, const Twist2& twist) {
  float rad_s[kWheelsPerBlock];
  REQUIRE(wheel_speeds(geometry_of(cfg), twist, rad_s) == Status::kOk);
  WheelSample s{};
  for (uint8_t w = 0; w < kWheelsPerBlock; ++w) {
    s.measured_qpps[w] = wheel_rad_s_to_qpps(rad_s[w], cfg.counts_per_rev, cfg.route[w].sign);
    s.age_us[w] = kCycleUs / 2;
    s.present[w] = true;
  }
  return s;
}

// Drive `odo` for n cycles of kCycleUs from t0 with a constant twist; returns the end time.
uint32_t drive(Odometry& odo, const OdometryConfig& cfg, const Twist2& twist, int n, uint32_t t0) {
  const WheelSample s = sample_for(cfg, twist);
  uint32_t t = t0;
  for (int i = 0; i < n; ++i) {
    t += kCycleUs;
    odo.update(s, t);
  }
  return t;
}

float angle_diff(float a, float b) { return wrap_angle_rad(a - b); }

}  // namespace

TEST_CASE("odometry: the inverse BKM recovers the twist the forward BKM produced") {
  Geometry g;
  for (int i = 0; i < 500; ++i) {
    // A deterministic spread over speeds up to 0.3 m/s and turn rates up to 1.5 rad/s.
    const Twist2 t{0.3f * sinf(0.37f * i), 0.3f * cosf(1.13f * i + 0.2f), 1.5f * sinf(2.71f * i + 1.0f)};
    float rad_s[kWheelsPerBlock];
    REQUIRE(wheel_speeds(g, t, rad_s) == Status::kOk);
    const Twist2 back = block_twist_from_wheels(g.wheel_radius_m, g.wheel_distance_m, rad_s);
    CHECK(back.vx_m_s == doctest::Approx(t.vx_m_s).epsilon(1e-5).scale(1.0));
    CHECK(back.vy_m_s == doctest::Approx(t.vy_m_s).epsilon(1e-5).scale(1.0));
    CHECK(back.omega_rad_s == doctest::Approx(t.omega_rad_s).epsilon(1e-5).scale(1.0));
  }
}

TEST_CASE("odometry: the inverse is the closed form of the model's layout") {
  const float w[kWheelsPerBlock] = {1.0f, 2.0f, -3.0f, 0.5f};
  const Twist2 t = block_twist_from_wheels(0.03f, 0.1f, w);
  CHECK(t.vx_m_s == doctest::Approx(0.03 * (2.0 - 0.5) / 2));
  CHECK(t.vy_m_s == doctest::Approx(0.03 * (1.0 + 3.0) / 2));
  CHECK(t.omega_rad_s == doctest::Approx(-0.03 * 0.5 / (4 * 0.1)));
  // The slip combination w1 - w2 + w3 - w4 is not a twist: it leaves the estimate alone.
  const float slip[kWheelsPerBlock] = {1.0f, -1.0f, 1.0f, -1.0f};
  const Twist2 z = block_twist_from_wheels(0.03f, 0.1f, slip);
  CHECK(z.vx_m_s == 0.0f);
  CHECK(z.vy_m_s == 0.0f);
  CHECK(z.omega_rad_s == 0.0f);
}

TEST_CASE("odometry: QPPS to rad/s takes the wiring sign out") {
  CHECK(wheel_qpps_to_rad_s(8256, kCpr, 1) == doctest::Approx(2.0 * M_PI));
  CHECK(wheel_qpps_to_rad_s(8256, kCpr, -1) == doctest::Approx(-2.0 * M_PI));
  CHECK(wheel_qpps_to_rad_s(8256, kCpr, 0) == 0.0f);
  // Round trip through the command conversion, whatever the sign.
  const int8_t signs[2] = {1, -1};
  for (int8_t sign : signs) {
    const int32_t q = wheel_rad_s_to_qpps(3.1f, kCpr, sign);
    CHECK(wheel_qpps_to_rad_s(q, kCpr, sign) == doctest::Approx(3.1).epsilon(1e-3));
  }
}

TEST_CASE("odometry: a straight line lands where v * t says, in the pose's heading") {
  OdometryConfig cfg = nominal();
  cfg.route[1].sign = -1;  // a reversed motor must not change the result
  cfg.route[2].sign = -1;
  Odometry odo;
  odo.configure(cfg);
  odo.reset(Pose2{1.0f, -2.0f, 0.5f}, 0);
  const float v = 0.045f, phi = -kPi / 4;
  const Twist2 t{v * cosf(phi), v * sinf(phi), 0.0f};
  drive(odo, cfg, t, 152, 0);  // 10.032 s
  const float d = v * 152 * kCycleUs * 1e-6f;
  // QPPS rounding: half a count per second of 8256 per turn is 1e-5 m/s at most.
  CHECK(fabsf(odo.pose().x_m - (1.0f + d * cosf(0.5f + phi))) < 5e-4f);
  CHECK(fabsf(odo.pose().y_m - (-2.0f + d * sinf(0.5f + phi))) < 5e-4f);
  CHECK(fabsf(angle_diff(odo.pose().heading_rad, 0.5f)) < 1e-3f);
  CHECK(odo.valid());
  CHECK((odo.flags() & kOdomGap) == 0);
}

TEST_CASE("odometry: a turn follows the circle of radius v / omega") {
  OdometryConfig cfg = nominal();
  Odometry odo;
  odo.configure(cfg);
  odo.reset(Pose2{0.0f, 0.0f, 0.0f}, 1000);
  const float v = 0.1f, w = 0.4f;  // forward along x, turning left: centre at (0, v / w)
  drive(odo, cfg, Twist2{v, 0.0f, w}, 100, 1000);
  const float T = 100 * kCycleUs * 1e-6f;
  const float R = v / w;
  CHECK(fabsf(odo.pose().x_m - R * sinf(w * T)) < 2e-3f);
  CHECK(fabsf(odo.pose().y_m - R * (1.0f - cosf(w * T))) < 2e-3f);
  CHECK(fabsf(angle_diff(odo.pose().heading_rad, w * T)) < 2e-3f);
}

TEST_CASE("odometry: turning in place past a half turn wraps the heading, the centre stays") {
  OdometryConfig cfg = nominal();
  Odometry odo;
  odo.configure(cfg);
  odo.reset(Pose2{0.3f, 0.4f, 3.0f}, 0);
  drive(odo, cfg, Twist2{0.0f, 0.0f, 0.154f}, 152, 0);
  const float want = 3.0f + 0.154f * 152 * kCycleUs * 1e-6f;
  CHECK(odo.pose().heading_rad >= -kPi);
  CHECK(odo.pose().heading_rad < kPi);
  CHECK(fabsf(angle_diff(odo.pose().heading_rad, want)) < 2e-3f);
  CHECK(odo.pose().x_m == doctest::Approx(0.3));
  CHECK(odo.pose().y_m == doctest::Approx(0.4));
}

TEST_CASE("odometry: the step uses the measured time, not the nominal period") {
  OdometryConfig cfg = nominal();
  Odometry odo;
  odo.configure(cfg);
  odo.reset(Pose2{0.0f, 0.0f, 0.0f}, 0);
  const WheelSample s = sample_for(cfg, Twist2{0.1f, 0.0f, 0.0f});
  odo.update(s, 100000);  // 100 ms: a late cycle
  odo.update(s, 150000);  // 50 ms
  CHECK(odo.pose().x_m == doctest::Approx(0.015).epsilon(1e-3));
}

TEST_CASE("odometry: stale or missing readings hold the pose and raise the gap flag") {
  OdometryConfig cfg = nominal();
  Odometry odo;
  odo.configure(cfg);
  odo.reset(Pose2{0.0f, 0.0f, 0.0f}, 0);
  const Twist2 t{0.1f, 0.0f, 0.0f};
  uint32_t now = drive(odo, cfg, t, 10, 0);
  const Pose2 before = odo.pose();
  CHECK(before.x_m > 0.05f);

  WheelSample stale = sample_for(cfg, t);
  stale.age_us[3] = cfg.stale_after_us + 1;
  now += kCycleUs;
  odo.update(stale, now);
  CHECK(odo.pose().x_m == before.x_m);
  CHECK_FALSE(odo.valid());
  CHECK((odo.flags() & kOdomGap) != 0);
  CHECK(odo.skipped_cycles() == 1);

  WheelSample missing = sample_for(cfg, t);
  missing.present[0] = false;
  now += kCycleUs;
  odo.update(missing, now);
  CHECK(odo.pose().x_m == before.x_m);
  CHECK(odo.skipped_cycles() == 2);

  WheelSample never = sample_for(cfg, t);
  never.age_us[1] = 0xFFFFFFFFu;
  now += kCycleUs;
  odo.update(never, now);
  CHECK(odo.pose().x_m == before.x_m);

  // Fresh again: one cycle's motion is integrated (over the last interval only), the gap stays.
  now += kCycleUs;
  odo.update(sample_for(cfg, t), now);
  CHECK(odo.valid());
  CHECK((odo.flags() & kOdomGap) != 0);
  CHECK(odo.pose().x_m == doctest::Approx(before.x_m + 0.1f * kCycleUs * 1e-6f).epsilon(1e-3));
  // An age exactly at the limit is still fresh.
  WheelSample edge = sample_for(cfg, t);
  edge.age_us[2] = cfg.stale_after_us;
  now += kCycleUs;
  odo.update(edge, now);
  CHECK(odo.valid());
}

TEST_CASE("odometry: no reading yet at boot is not a gap") {
  OdometryConfig cfg = nominal();
  Odometry odo;
  odo.configure(cfg);
  WheelSample none{};
  for (uint8_t w = 0; w < kWheelsPerBlock; ++w) none.age_us[w] = 0xFFFFFFFFu;
  odo.update(none, 1000);
  odo.update(none, 67000);
  CHECK_FALSE(odo.valid());
  CHECK(odo.flags() == 0);
  odo.update(sample_for(cfg, Twist2{0.0f, 0.0f, 0.0f}), 133000);
  CHECK(odo.flags() == kOdomValid);
}

TEST_CASE("odometry: a block-1 wheel that is not driven makes odometry invalid") {
  OdometryConfig cfg = nominal();
  cfg.route[2].sign = 0;
  Odometry odo;
  odo.configure(cfg);
  odo.reset(Pose2{0.0f, 0.0f, 0.0f}, 0);
  drive(odo, cfg, Twist2{0.1f, 0.0f, 0.0f}, 5, 0);
  CHECK_FALSE(odo.valid());
  CHECK((odo.flags() & kOdomUnmapped) != 0);
  CHECK(odo.pose().x_m == 0.0f);
  cfg.route[2].sign = 1;
  odo.configure(cfg);
  drive(odo, cfg, Twist2{0.1f, 0.0f, 0.0f}, 5, 5 * kCycleUs);
  CHECK(odo.valid());
  CHECK(odo.pose().x_m > 0.0f);
}

TEST_CASE("odometry: reset sets the pose, wraps the heading and clears the gap") {
  OdometryConfig cfg = nominal();
  Odometry odo;
  odo.configure(cfg);
  odo.reset(Pose2{0.0f, 0.0f, 0.0f}, 0);
  WheelSample stale = sample_for(cfg, Twist2{0.1f, 0.0f, 0.0f});
  stale.present[1] = false;
  odo.update(stale, kCycleUs);
  REQUIRE((odo.flags() & kOdomGap) != 0);
  odo.reset(Pose2{2.0f, 3.0f, 7.0f}, 2 * kCycleUs);
  CHECK((odo.flags() & kOdomGap) == 0);
  CHECK(odo.pose().x_m == 2.0f);
  CHECK(odo.pose().y_m == 3.0f);
  CHECK(odo.pose().heading_rad == doctest::Approx(7.0 - 2 * M_PI));
  // The next step integrates from the reset time: 66 ms at 0.1 m/s.
  odo.update(sample_for(cfg, Twist2{0.1f, 0.0f, 0.0f}), 3 * kCycleUs);
  CHECK(odo.pose().x_m == doctest::Approx(2.0 + 0.1 * cos(7.0) * 0.066).epsilon(1e-4));
  CHECK(wrap_angle_rad(100.0f) == doctest::Approx(100.0 - 32 * M_PI).epsilon(1e-4));
  CHECK(wrap_angle_rad(-kPi) == -kPi);
}

TEST_CASE("odometry: an unconfigured odometry is never valid") {
  Odometry odo;
  WheelSample s{};
  odo.update(s, 1000);
  odo.update(s, 67000);
  CHECK_FALSE(odo.valid());
  CHECK(odo.pose().x_m == 0.0f);
}
