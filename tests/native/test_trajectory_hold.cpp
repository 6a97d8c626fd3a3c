// The trajectory hold's reference: where a move's V, phi, omega take block 1
// from the pose the move began at.
#include <doctest/doctest.h>

#include <cmath>

#include "odometry.h"
#include "trajectory_hold.h"

using namespace htetro;

namespace {

constexpr float kDt_s = 0.066f;

// The reference's way in the plain form: integrate_pose's midpoint rule, one
// sinf/cosf pair a step, in double so float rounding does not hide a drift.
struct PlainReference {
  double x_m, y_m, heading_rad;
  void step(const BodyCommand& m, double dt_s) {
    const double mid = heading_rad + 0.5 * m.omega_rad_s * dt_s;
    x_m += (std::cos(mid) * m.vx_m_s - std::sin(mid) * m.vy_m_s) * dt_s;
    y_m += (std::sin(mid) * m.vx_m_s + std::cos(mid) * m.vy_m_s) * dt_s;
    heading_rad += m.omega_rad_s * dt_s;
  }
};

double wrapped_difference_rad(double a, double b) {
  return std::remainder(a - b, 2.0 * M_PI);
}

}  // namespace

TEST_CASE("trajectory hold: a turning move's reference follows the midpoint rule over a long turn") {
  const HoldConfig config = make_hold_config(1.0f, 1.0f, 0.05f, 0.2f, kDt_s);
  const Pose2 start{0.3f, -0.2f, 2.9f};
  struct Case { BodyCommand motion; int steps; };
  // A slow arc for ten minutes, a fast spin with a sideways drift, a turn the other way.
  const Case cases[] = {{{0.045f, -0.03f, 0.1f}, 9000}, {{0.0f, 0.05f, 1.5f}, 3000}, {{0.1f, 0.0f, -0.4f}, 3000}};
  for (const Case& c : cases) {
    TrajectoryHold hold;
    PlainReference plain{start.x_m, start.y_m, start.heading_rad};
    double worst_m = 0.0;
    for (int i = 0; i < c.steps; ++i) {
      // Open loop (no pose): only the reference moves, and the command is the motion itself.
      const BodyCommand out = hold.command(config, c.motion, start, false, kDt_s);
      CHECK(out.vx_m_s == c.motion.vx_m_s);
      plain.step(c.motion, kDt_s);
      const Pose2& ref = hold.reference();
      worst_m = std::fmax(worst_m, std::hypot(ref.x_m - plain.x_m, ref.y_m - plain.y_m));
      REQUIRE(std::fabs(wrapped_difference_rad(ref.heading_rad, plain.heading_rad)) < 1e-3);
    }
    // A float reference of metres-sized coordinates rounds at ~1e-7 m a step;
    // the way itself is tens of metres.
    CHECK(worst_m < 2e-3);
  }
}

TEST_CASE("trajectory hold: a turn whose rate changes on the move turns at each new rate") {
  // The half step's rotation is kept from cycle to cycle while the rate stays: one hold through
  // rates that change (and change back, and stop) must still follow the midpoint rule.
  const HoldConfig config = make_hold_config(1.0f, 1.0f, 0.05f, 0.2f, kDt_s);
  const Pose2 start{0.3f, -0.2f, 2.9f};
  const BodyCommand motions[] = {{0.045f, -0.03f, 0.1f}, {0.0f, 0.05f, 1.5f}, {0.045f, -0.03f, 0.1f},
                                 {0.1f, 0.0f, -0.4f}, {0.06f, 0.02f, 0.0f}, {0.1f, 0.0f, 0.4f}};
  TrajectoryHold hold;
  PlainReference plain{start.x_m, start.y_m, start.heading_rad};
  double worst_m = 0.0;
  for (int i = 0; i < 3000; ++i) {
    const BodyCommand& m = motions[(i / 50) % 6];
    hold.command(config, m, start, false, kDt_s);
    plain.step(m, kDt_s);
    const Pose2& ref = hold.reference();
    worst_m = std::fmax(worst_m, std::hypot(ref.x_m - plain.x_m, ref.y_m - plain.y_m));
    REQUIRE(std::fabs(wrapped_difference_rad(ref.heading_rad, plain.heading_rad)) < 1e-3);
  }
  CHECK(worst_m < 1e-4);
}
