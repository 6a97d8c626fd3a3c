// Block-1 wheel odometry: the inverse BKM against the forward BKM, the pose
// integration against closed forms, and the stale/missing/unmapped handling.
#include <doctest/doctest.h>

#include <math.h>
#include <string.h>

#include <vector>

#include "kinematics.h"
#include "odometry.h"

using namespace htetro;

namespace {

constexpr uint32_t kCycleUs = 66000;
constexpr float kCpr = 8256.0f;

// A shape that is not straight, so every block's twist differs from block 1's.
const float kTheta[kHingeCount] = {0.6f, 0.3f, 1.2f};

// The model's nominal robot with the default wheel map (wheel 4 b + k on
// controller 2 b + k / 2, channel k % 2).
OdometryConfig nominal() {
  OdometryConfig c;
  c.geom = Geometry{};
  c.counts_per_rev = kCpr;
  for (uint8_t w = 0; w < kWheelCount; ++w) {
    c.route[w] = WheelRoute{static_cast<uint8_t>(w / 2), static_cast<uint8_t>(w % 2), 1};
  }
  c.stale_after_us = 2 * kCycleUs;
  c.sensor_var_m2 = 1e-4f;
  c.sensor_var_rad2 = 3e-4f;
  c.drift_var_m2_per_m = 1.6e-3f;
  c.drift_var_rad2_per_m = 4.9e-3f;
  c.turn_lever_m = 0.25f;
  c.gate_m = 0.5f;
  c.gate_rad = 0.5f;
  return c;
}

// Readings of the 16 wheels as the Roboclaws would report them for block 1's
// twist plus hinge rates at the shape theta: LKM + RKM, forward BKM, to QPPS
// in each wheel's wiring sense, each wheel's floor gain applied (1 = none).
WheelSample sample_for(const OdometryConfig& cfg, const Twist2& twist, const float theta[kHingeCount] = kTheta,
                       const float rates[kHingeCount] = nullptr, const float* gain = nullptr) {
  const float zero[kHingeCount] = {0.0f, 0.0f, 0.0f};
  Twist2 loco[kBlockCount];
  Twist2 reco[kBlockCount];
  ChainPoses chain;
  REQUIRE(chain_poses(cfg.geom, theta, &chain) == Status::kOk);
  REQUIRE(locomotion_twists(cfg.geom, chain, twist.vx_m_s, twist.vy_m_s, twist.omega_rad_s, loco) == Status::kOk);
  REQUIRE(reconfiguration_twists(cfg.geom, chain, rates != nullptr ? rates : zero, reco) == Status::kOk);
  REQUIRE(add_twists(loco, reco, loco) == Status::kOk);
  float rad_s[kWheelCount];
  REQUIRE(all_wheel_speeds(cfg.geom, loco, rad_s) == Status::kOk);
  WheelSample s{};
  for (uint8_t w = 0; w < kWheelCount; ++w) {
    const float g = gain != nullptr ? gain[w] : 1.0f;
    s.measured_qpps[w] = wheel_rad_s_to_qpps(rad_s[w] * g, cfg.counts_per_rev, cfg.route[w].sign);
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
    odo.update(s, kTheta, t);
    if (odo.refresh_pending()) odo.refresh(cfg.geom, kTheta);  // as the firmware does between cycles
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
  // The other blocks' QPPS rounding (long lever arms) moves the fit by < 0.1 mm.
  CHECK(fabsf(odo.pose().x_m - 0.3f) < 1e-4f);
  CHECK(fabsf(odo.pose().y_m - 0.4f) < 1e-4f);
}

TEST_CASE("odometry: the step uses the measured time, not the nominal period") {
  OdometryConfig cfg = nominal();
  Odometry odo;
  odo.configure(cfg);
  odo.reset(Pose2{0.0f, 0.0f, 0.0f}, 0);
  const WheelSample s = sample_for(cfg, Twist2{0.1f, 0.0f, 0.0f});
  odo.update(s, kTheta, 100000);  // 100 ms: a late cycle
  odo.update(s, kTheta, 150000);  // 50 ms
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
  odo.update(stale, kTheta, now);
  CHECK(odo.pose().x_m == before.x_m);
  CHECK_FALSE(odo.valid());
  CHECK((odo.flags() & kOdomGap) != 0);
  CHECK(odo.skipped_cycles() == 1);

  WheelSample missing = sample_for(cfg, t);
  missing.present[0] = false;
  now += kCycleUs;
  odo.update(missing, kTheta, now);
  CHECK(odo.pose().x_m == before.x_m);
  CHECK(odo.skipped_cycles() == 2);

  WheelSample never = sample_for(cfg, t);
  never.age_us[1] = 0xFFFFFFFFu;
  now += kCycleUs;
  odo.update(never, kTheta, now);
  CHECK(odo.pose().x_m == before.x_m);

  // Fresh again: one cycle's motion is integrated (over the last interval only), the gap stays.
  now += kCycleUs;
  odo.update(sample_for(cfg, t), kTheta, now);
  CHECK(odo.valid());
  CHECK((odo.flags() & kOdomGap) != 0);
  CHECK(odo.pose().x_m == doctest::Approx(before.x_m + 0.1f * kCycleUs * 1e-6f).epsilon(1e-3));
  // An age exactly at the limit is still fresh.
  WheelSample edge = sample_for(cfg, t);
  edge.age_us[2] = cfg.stale_after_us;
  now += kCycleUs;
  odo.update(edge, kTheta, now);
  CHECK(odo.valid());
}

TEST_CASE("odometry: no reading yet at boot is not a gap") {
  OdometryConfig cfg = nominal();
  Odometry odo;
  odo.configure(cfg);
  WheelSample none{};
  for (uint8_t w = 0; w < kWheelCount; ++w) none.age_us[w] = 0xFFFFFFFFu;
  odo.update(none, kTheta, 1000);
  odo.update(none, kTheta, 67000);
  CHECK_FALSE(odo.valid());
  CHECK(odo.flags() == 0);
  odo.update(sample_for(cfg, Twist2{0.0f, 0.0f, 0.0f}), kTheta, 133000);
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
  odo.update(stale, kTheta, kCycleUs);
  REQUIRE((odo.flags() & kOdomGap) != 0);
  odo.reset(Pose2{2.0f, 3.0f, 7.0f}, 2 * kCycleUs);
  CHECK((odo.flags() & kOdomGap) == 0);
  CHECK(odo.pose().x_m == 2.0f);
  CHECK(odo.pose().y_m == 3.0f);
  CHECK(odo.pose().heading_rad == doctest::Approx(7.0 - 2 * M_PI));
  // The next step integrates from the reset time: 66 ms at 0.1 m/s.
  odo.update(sample_for(cfg, Twist2{0.1f, 0.0f, 0.0f}), kTheta, 3 * kCycleUs);
  CHECK(odo.pose().x_m == doctest::Approx(2.0 + 0.1 * cos(7.0) * 0.066).epsilon(1e-4));
  CHECK(wrap_angle_rad(100.0f) == doctest::Approx(100.0 - 32 * M_PI).epsilon(1e-4));
  CHECK(wrap_angle_rad(-kPi) == -kPi);
}

TEST_CASE("odometry: an unconfigured odometry is never valid") {
  Odometry odo;
  WheelSample s{};
  odo.update(s, kTheta, 1000);
  odo.update(s, kTheta, 67000);
  CHECK_FALSE(odo.valid());
  CHECK(odo.pose().x_m == 0.0f);
}

TEST_CASE("chain odometry: the 16-wheel fit recovers block 1's twist and the three hinge rates") {
  const OdometryConfig cfg = nominal();
  ChainTwistSolver solver;
  solver.configure(cfg.geom);
  for (int i = 0; i < 200; ++i) {
    // A spread of shapes (kept inside the hinge range), twists and hinge rates.
    const float theta[kHingeCount] = {1.5f + 1.4f * sinf(0.7f * i), 1.5f + 1.4f * sinf(1.3f * i + 1.0f),
                                      1.5f + 1.4f * sinf(2.1f * i + 2.0f)};
    const Twist2 t{0.1f * sinf(0.37f * i), 0.1f * cosf(1.13f * i), 0.5f * sinf(2.71f * i + 1.0f)};
    const float rates[kHingeCount] = {0.3f * sinf(0.9f * i), 0.3f * cosf(1.7f * i), 0.3f * sinf(2.3f * i + 0.5f)};
    ChainPoses chain;
    REQUIRE(chain_poses(cfg.geom, theta, &chain) == Status::kOk);
    Twist2 loco[kBlockCount];
    Twist2 reco[kBlockCount];
    REQUIRE(locomotion_twists(cfg.geom, chain, t.vx_m_s, t.vy_m_s, t.omega_rad_s, loco) == Status::kOk);
    REQUIRE(reconfiguration_twists(cfg.geom, chain, rates, reco) == Status::kOk);
    REQUIRE(add_twists(loco, reco, loco) == Status::kOk);
    // Every subset of blocks that keeps block 1 and one block of redundancy gives the
    // same answer (blocks 1 and 4 alone fit hinge rates exactly, poorly conditioned
    // in some shapes: the ridge then shows).
    const uint8_t masks[3] = {0xF, 0xD, 0xB};
    for (uint8_t mask : masks) {
      ChainTwist out{};
      INFO("case " << i << " mask " << int(mask));
      CHECK_FALSE(solver.solve(theta, loco, mask, &out));  // no factor for this shape yet
      CHECK(solver.refresh_pending());
      solver.refresh(cfg.geom, theta);
      REQUIRE(solver.solve(theta, loco, mask, &out));
      CHECK(out.observed_mask == 0x7);
      CHECK(out.block1.vx_m_s == doctest::Approx(t.vx_m_s).epsilon(1e-3).scale(1.0));
      CHECK(out.block1.vy_m_s == doctest::Approx(t.vy_m_s).epsilon(1e-3).scale(1.0));
      CHECK(out.block1.omega_rad_s == doctest::Approx(t.omega_rad_s).epsilon(1e-3).scale(1.0));
      for (uint8_t j = 0; j < kHingeCount; ++j) {
        CHECK(out.hinge_rate_rad_s[j] == doctest::Approx(rates[j]).epsilon(1e-3).scale(1.0));
      }
    }
  }
}

TEST_CASE("chain odometry: without block 4 hinge 3 is not observed; without block 1 there is no fit") {
  const OdometryConfig cfg = nominal();
  ChainTwistSolver solver;
  solver.configure(cfg.geom);
  Twist2 twists[kBlockCount] = {};
  ChainTwist out{};
  REQUIRE(solver.prepare(cfg.geom, kTheta, 0x7));
  REQUIRE(solver.solve(kTheta, twists, 0x7, &out));
  CHECK(out.observed_mask == 0x3);
  CHECK_FALSE(solver.solve(kTheta, twists, 0xE, &out));
  const float bad[kHingeCount] = {0.1f, -1.0f, 0.2f};
  CHECK_FALSE(solver.prepare(cfg.geom, bad, 0xF));
  // A factor a little off the shape read still serves; past the limit it does not.
  REQUIRE(solver.prepare(cfg.geom, kTheta, 0xF));
  const float near[kHingeCount] = {kTheta[0] + 0.1f, kTheta[1], kTheta[2]};
  const float far[kHingeCount] = {kTheta[0] + 0.3f, kTheta[1], kTheta[2]};
  CHECK(solver.solve(near, twists, 0xF, &out));
  CHECK(solver.refresh_pending());
  CHECK_FALSE(solver.solve(far, twists, 0xF, &out));
}

namespace {

// The 16-wheel least squares done the long way, in double: the wheel speeds of
// each unit unknown (block 1's vx, vy, omega; each hinge rate) through the
// model's own LKM + RKM + BKM are the columns of A; solve A^T A x = A^T w.
void brute_force_fit(const Geometry& g, const float theta[kHingeCount], const float wheel_rad_s[kWheelCount],
                     uint8_t usable_mask, double x[6]) {
  double a[kWheelCount][6];
  ChainPoses chain;
  REQUIRE(chain_poses(g, theta, &chain) == Status::kOk);
  for (int k = 0; k < 6; ++k) {
    const float unit[6] = {k == 0 ? 1.0f : 0.0f, k == 1 ? 1.0f : 0.0f, k == 2 ? 1.0f : 0.0f,
                           k == 3 ? 1.0f : 0.0f, k == 4 ? 1.0f : 0.0f, k == 5 ? 1.0f : 0.0f};
    Twist2 loco[kBlockCount];
    Twist2 reco[kBlockCount];
    REQUIRE(locomotion_twists(g, chain, unit[0], unit[1], unit[2], loco) == Status::kOk);
    REQUIRE(reconfiguration_twists(g, chain, &unit[3], reco) == Status::kOk);
    REQUIRE(add_twists(loco, reco, loco) == Status::kOk);
    float col[kWheelCount];
    REQUIRE(all_wheel_speeds(g, loco, col) == Status::kOk);
    for (int w = 0; w < kWheelCount; ++w) a[w][k] = col[w];
  }
  double n[6][7] = {};
  for (int w = 0; w < kWheelCount; ++w) {
    if ((usable_mask & (1u << (w / kWheelsPerBlock))) == 0) continue;
    for (int r = 0; r < 6; ++r) {
      for (int c = 0; c < 6; ++c) n[r][c] += a[w][r] * a[w][c];
      n[r][6] += a[w][r] * wheel_rad_s[w];
    }
  }
  for (int c = 0; c < 6; ++c) {  // Gauss-Jordan, the matrix is positive definite
    for (int r = 0; r < 6; ++r) {
      if (r == c) continue;
      const double f = n[r][c] / n[c][c];
      for (int k = c; k < 7; ++k) n[r][k] -= f * n[c][k];
    }
  }
  for (int k = 0; k < 6; ++k) x[k] = n[k][6] / n[k][k];
}

}  // namespace

TEST_CASE("odometry: the chain fit is the least squares over all 16 wheels, e.g. with a wheel stalled") {
  // A stalled wheel (reads 0 while the others drive a straight line) or one 10 %
  // fast: the fit must be the 16-wheel least squares of the model, which the
  // plant's own motion also minimises, not block 1's four wheels nor the command.
  const OdometryConfig cfg = nominal();
  ChainTwistSolver solver;
  solver.configure(cfg.geom);
  const Twist2 t{0.045f, -0.02f, 0.1f};
  const float gains[3] = {0.0f, 1.1f, 1.0f};
  const uint8_t masks[2] = {0xF, 0xB};
  for (float g : gains) {
    for (uint8_t bad = 0; bad < kWheelCount; bad = static_cast<uint8_t>(bad + 5)) {
      for (uint8_t mask : masks) {
        float gain[kWheelCount];
        for (uint8_t w = 0; w < kWheelCount; ++w) gain[w] = w == bad ? g : 1.0f;
        const WheelSample s = sample_for(cfg, t, kTheta, nullptr, gain);
        float rad_s[kWheelCount];
        Twist2 blocks[kBlockCount];
        for (uint8_t w = 0; w < kWheelCount; ++w) rad_s[w] = wheel_qpps_to_rad_s(s.measured_qpps[w], kCpr, 1);
        for (uint8_t b = 0; b < kBlockCount; ++b) {
          blocks[b] = block_twist_from_wheels(cfg.geom.wheel_radius_m, cfg.geom.wheel_distance_m,
                                              &rad_s[b * kWheelsPerBlock]);
        }
        ChainTwist fit{};
        REQUIRE(solver.prepare(cfg.geom, kTheta, mask));
        REQUIRE(solver.solve(kTheta, blocks, mask, &fit));
        double want[6];
        brute_force_fit(cfg.geom, kTheta, rad_s, mask, want);
        INFO("gain " << g << " on wheel " << int(bad) << ", blocks " << int(mask));
        CHECK(fit.block1.vx_m_s == doctest::Approx(want[0]).scale(1.0).epsilon(1e-4));
        CHECK(fit.block1.vy_m_s == doctest::Approx(want[1]).scale(1.0).epsilon(1e-4));
        CHECK(fit.block1.omega_rad_s == doctest::Approx(want[2]).scale(1.0).epsilon(1e-4));
        for (uint8_t j = 0; j < kHingeCount; ++j) {
          CHECK(fit.hinge_rate_rad_s[j] == doctest::Approx(want[3 + j]).scale(1.0).epsilon(1e-4));
        }
        if (g != 1.0f && bad < kWheelsPerBlock) {
          // A bad block-1 wheel: block 1's own four wheels say something else.
          const float off = fabsf(blocks[0].vx_m_s - fit.block1.vx_m_s) + fabsf(blocks[0].vy_m_s - fit.block1.vy_m_s);
          CHECK(off > 2e-4f);
        }
      }
    }
  }
}

TEST_CASE("odometry: a fit made before the cycle and integrated at it is update(), bit for bit") {
  // The Firmware fits the readings once both buses are done and integrates the fit at the tick.
  const OdometryConfig cfg = nominal();
  Odometry at_once;
  Odometry split;
  at_once.configure(cfg);
  split.configure(cfg);
  const float rates[kHingeCount] = {0.2f, -0.1f, 0.3f};
  const WheelSample s = sample_for(cfg, Twist2{0.05f, -0.02f, 0.3f}, kTheta, rates);
  uint32_t t = 1000;
  for (int i = 0; i < 30; ++i) {
    WheelFit fit;
    split.fit(s, kTheta, &fit);  // between cycles
    t += kCycleUs;
    split.integrate(fit, t);     // at the tick
    at_once.update(s, kTheta, t);
    CHECK(memcmp(&split.pose(), &at_once.pose(), sizeof(Pose2)) == 0);
    CHECK(memcmp(split.hinge_rate_rad_s(), at_once.hinge_rate_rad_s(), 3 * sizeof(float)) == 0);
    CHECK(split.flags() == at_once.flags());
    CHECK(split.hinges_observed() == at_once.hinges_observed());
    if (at_once.refresh_pending()) at_once.refresh(cfg.geom, kTheta);
    if (split.refresh_pending()) split.refresh(cfg.geom, kTheta);
  }
  CHECK(at_once.hinges_observed() == 0x7);  // the fit ran (not only block 1's own twist)
  WheelSample stale = s;
  for (uint8_t w = 0; w < 4; ++w) stale.age_us[w] = 3 * kCycleUs;  // block 1 stale
  WheelFit fit;
  split.fit(stale, kTheta, &fit);
  CHECK_FALSE(fit.integrated);
  split.integrate(fit, t + kCycleUs);
  CHECK_FALSE(split.valid());
  CHECK((split.flags() & kOdomGap) != 0);
}

TEST_CASE("odometry: sin_cos is within 2e-7 of the true sine and cosine for every kind of angle") {
  // The pose step's pair (a polynomial within pi/4 of a multiple of pi/2, the other by a square root)
  // against the double-precision functions, and against the float library's pair it replaces.
  std::vector<float> angles = {0.0f, -0.0f, kPi, -kPi, 0.5f * kPi, -0.5f * kPi, 0.25f * kPi, -0.25f * kPi,
                               0.75f * kPi, -0.75f * kPi, 1.25f * kPi, -1.25f * kPi, 1e-30f, -1e-8f, 100.0f,
                               -1234.5f, 1e-40f};
  for (const float edge : {0.25f * kPi, 0.5f * kPi, 0.75f * kPi, kPi, 1.25f * kPi}) {
    float up = edge, down = edge;
    for (int k = 0; k < 4; ++k) {  // the region boundaries, a few ulp either side
      up = nextafterf(up, 10.0f);
      down = nextafterf(down, 0.0f);
      for (const float a : {up, down, -up, -down}) angles.push_back(a);
    }
  }
  uint32_t x = 2463534242u;
  for (int i = 0; i < 400000; ++i) {
    x ^= x << 13;
    x ^= x >> 17;
    x ^= x << 5;
    angles.push_back(-5.0f + 10.0f * static_cast<float>(x >> 8) / 16777216.0f);
  }
  int far = 0;
  int far_from_library = 0;
  double worst = 0.0;
  for (const float a : angles) {
    const SinCos sc = sin_cos(a);
    const double es = fabs(sc.sin - sin(static_cast<double>(a)));
    const double ec = fabs(sc.cos - cos(static_cast<double>(a)));
    worst = fmax(worst, fmax(es, ec));
    if (es > 2e-7 || ec > 2e-7) ++far;
    if (fabsf(sc.sin - sinf(a)) > 2.5e-7f || fabsf(sc.cos - cosf(a)) > 2.5e-7f) ++far_from_library;
  }
  CAPTURE(worst);
  CHECK(far == 0);
  CHECK(far_from_library == 0);
  CHECK(sin_cos(0.0f).cos == 1.0f);
  CHECK(sin_cos(0.0f).sin == 0.0f);
  const SinCos bad = sin_cos(NAN);
  CHECK(isnan(bad.sin));
  CHECK(isnan(bad.cos));
}

TEST_CASE("odometry: wrap_angle_rad's range test at its edges") {
  CHECK(wrap_angle_rad(-kPi) == -kPi);
  CHECK(wrap_angle_rad(kPi) == -kPi);
  CHECK(wrap_angle_rad(nextafterf(kPi, 0.0f)) == nextafterf(kPi, 0.0f));
  CHECK(wrap_angle_rad(nextafterf(-kPi, 0.0f)) == nextafterf(-kPi, 0.0f));
  const float below = nextafterf(-kPi, -10.0f);
  CHECK(wrap_angle_rad(below) == doctest::Approx(below + 2 * M_PI).epsilon(1e-6));
  CHECK(wrap_angle_rad(below) < kPi);
  CHECK(wrap_angle_rad(-0.0f) == 0.0f);
  CHECK(isnan(wrap_angle_rad(NAN)));
  CHECK(wrap_angle_rad(INFINITY) != wrap_angle_rad(INFINITY));  // fmodf(inf) is NaN, as before
}
