// Morph while moving (morph_moving = 1): a shape set while LOCOMOTING is reached
// on the move, LKM + RKM of all hinges, without stopping; refusals leave the
// robot moving in its shape; the hand-back rule measures the distance from the
// checked straight line, not the intended error to the new target.
#include <doctest/doctest.h>

#include <math.h>

#include <vector>

#include "config.h"
#include "controller.h"
#include "support_controller.h"

using namespace htetro;

namespace {

constexpr float kDeg = kPi / 180.0f;
constexpr float kV = 0.04f;  // m/s, the twin test's speed

// The shared rig with morph_moving = 1.
struct MorphRig : test::ControllerRig {
  MorphRig(float t1_deg, float t2_deg, float t3_deg) : ControllerRig(t1_deg, t2_deg, t3_deg) {
    set(kMorphMoving, 1.0f);
  }
  // Boot, then move at kV straight ahead in the start shape.
  void moving() {
    cycle(false);
    REQUIRE(ctl.state() == RobotState::kIdle);
    REQUIRE(ctl.set_motion(kV, 0.0f, 0.0f) == Status::kOk);
    for (int i = 0; i < 3 && ctl.state() != RobotState::kLocomoting; ++i) cycle();
    REQUIRE(ctl.state() == RobotState::kLocomoting);
  }
};

// Wheel speeds of LKM(v, 0, 0) + RKM(rate) at the rig's measured shape.
void expected_wheels(const MorphRig& r, float v_m_s, float omega_rad_s, const float rate[kHingeCount],
                     float wheels[kWheelCount]) {
  const Geometry& g = r.ctl.config().geom;
  Twist2 loco[kBlockCount], fix[kBlockCount], sum[kBlockCount];
  REQUIRE(locomotion_twists(g, r.in.theta_rad, v_m_s, 0.0f, omega_rad_s, loco) == Status::kOk);
  REQUIRE(reconfiguration_twists(g, r.in.theta_rad, rate, fix) == Status::kOk);
  REQUIRE(add_twists(loco, fix, sum) == Status::kOk);
  REQUIRE(all_wheel_speeds(g, sum, wheels) == Status::kOk);
}

bool any_wheel_moving(const ControllerOutput& out) {
  for (uint8_t w = 0; w < kWheelCount; ++w) {
    if (out.wheel_rad_s[w] != 0.0f) return true;
  }
  return false;
}

}  // namespace

TEST_CASE("morph: auto by default, on under fast, off under paper (a shape while moving stops, reconfigures)") {
  Params p;
  CHECK(p.get_int(kMorphMoving) == 2);
  ControllerConfig c;
  REQUIRE(make_controller_config(p, c));
  CHECK(c.kind == ControllerKind::kFast);
  CHECK(c.morph_moving);
  CHECK(c.move_correct);
  REQUIRE(p.set(kController, 0.0f) == Status::kOk);
  REQUIRE(make_controller_config(p, c));
  CHECK_FALSE(c.morph_moving);
  CHECK_FALSE(c.move_correct);
  MorphRig r(0, 0, 0);
  REQUIRE(r.params.set(kMorphMoving, 0.0f) == Status::kOk);
  r.ctl.configure(r.params);
  r.moving();
  REQUIRE(r.shape_deg(35, 20, 90) == Status::kOk);
  CHECK(r.ctl.state() == RobotState::kReconfiguring);
  CHECK_FALSE(r.ctl.morphing());
}

TEST_CASE("morph: I -> [35,20,90] on the move, never stopping, then keeps moving") {
  MorphRig r(0, 0, 0);
  r.moving();
  r.events.clear();  // the Settled of the start shape
  REQUIRE(r.shape_deg(35, 20, 90) == Status::kOk);
  CHECK(r.ctl.state() == RobotState::kLocomoting);
  CHECK(r.ctl.morphing());
  const float target[3] = {35 * kDeg, 20 * kDeg, 90 * kDeg};
  int cycles = 0;
  for (; cycles < 2000 && r.ctl.morphing(); ++cycles) {
    r.cycle();
    REQUIRE(r.ctl.state() == RobotState::kLocomoting);  // the intended error never hands back
    REQUIRE(any_wheel_moving(r.out));
    CHECK(r.ctl.motion_v_m_s() == kV);
  }
  CHECK_FALSE(r.ctl.morphing());
  CHECK(r.count(ControllerEvent::kHandBack) == 0);
  CHECK(r.count(ControllerEvent::kSettled) == 1);
  for (uint8_t h = 0; h < kHingeCount; ++h) {
    CHECK(fabsf(r.in.theta_rad[h] - target[h]) <= r.ctl.config().settle_band_rad);
  }
  // 90 deg at 0.09 rad/s is 17.5 s, then t_T = 1 s: about 280 cycles.
  CHECK(cycles > 250);
  CHECK(cycles < 400);
  // Settled: plain locomotion (move_correct 0), no hinge rates, still moving.
  r.cycle();
  CHECK(r.ctl.state() == RobotState::kLocomoting);
  CHECK(any_wheel_moving(r.out));
  for (uint8_t h = 0; h < kHingeCount; ++h) CHECK(r.ctl.rate_cmd_rad_s()[h] == 0.0f);
}

TEST_CASE("morph: all hinges move at once on the straight line, capped at rate_max, LKM + RKM") {
  MorphRig r(0, 0, 0);
  r.moving();
  REQUIRE(r.shape_deg(35, 20, 90) == Status::kOk);
  r.cycle(false);
  const float* rate = r.ctl.rate_cmd_rad_s();
  const float rmax = r.ctl.config().rate_max_rad_s;
  CHECK(rate[2] == doctest::Approx(rmax));                  // the largest error: the cap
  CHECK(rate[0] == doctest::Approx(rmax * 35.0f / 90.0f));  // the others: their share
  CHECK(rate[1] == doctest::Approx(rmax * 20.0f / 90.0f));
  float expect[kWheelCount];
  expected_wheels(r, kV, 0.0f, rate, expect);
  CHECK(r.out.scale == 1.0f);
  for (uint8_t w = 0; w < kWheelCount; ++w) CHECK(r.out.wheel_rad_s[w] == doctest::Approx(expect[w]));
}

TEST_CASE("morph: a saturated morph scales all 16 wheels by one factor (shape kept)") {
  MorphRig r(45, 45, 180);
  r.cycle(false);
  REQUIRE(r.ctl.set_motion(0.2f, 0.0f, 0.8f) == Status::kOk);
  for (int i = 0; i < 3 && r.ctl.state() != RobotState::kLocomoting; ++i) r.cycle();
  REQUIRE(r.ctl.state() == RobotState::kLocomoting);
  REQUIRE(r.shape_deg(60, 30, 150) == Status::kOk);
  r.cycle(false);
  REQUIRE(r.ctl.morphing());
  REQUIRE(r.out.scale < 1.0f);
  float raw[kWheelCount];
  float rate_before_scale[kHingeCount];  // rate_cmd_rad_s() is what the scaled wheels give
  for (uint8_t h = 0; h < kHingeCount; ++h) rate_before_scale[h] = r.ctl.rate_cmd_rad_s()[h] / r.out.scale;
  expected_wheels(r, 0.2f, 0.8f, rate_before_scale, raw);
  float max_raw = 0.0f;
  for (uint8_t w = 0; w < kWheelCount; ++w) max_raw = fmaxf(max_raw, fabsf(raw[w]));
  REQUIRE(max_raw > r.ctl.config().motor_max_rad_s);
  CHECK(r.out.scale == doctest::Approx(r.ctl.config().motor_max_rad_s / max_raw));
  for (uint8_t w = 0; w < kWheelCount; ++w) {
    CHECK(r.out.wheel_rad_s[w] == doctest::Approx(raw[w] * r.out.scale));  // every ratio kept
  }
}

TEST_CASE("morph: a colliding target is refused and the robot keeps moving in its shape") {
  MorphRig r(0, 0, 0);
  r.moving();
  r.cycle(false);
  float before[kWheelCount];
  for (uint8_t w = 0; w < kWheelCount; ++w) before[w] = r.out.wheel_rad_s[w];
  CHECK(r.shape_deg(0, 180, 180) == Status::kCollision);  // blocks 1 and 4 overlap
  CHECK(r.ctl.state() == RobotState::kLocomoting);
  CHECK_FALSE(r.ctl.morphing());
  CHECK_FALSE(r.ctl.morph_pending());
  for (uint8_t h = 0; h < kHingeCount; ++h) CHECK(r.ctl.target_rad()[h] == 0.0f);
  r.cycle(false);
  for (uint8_t w = 0; w < kWheelCount; ++w) CHECK(r.out.wheel_rad_s[w] == before[w]);
}

TEST_CASE("morph: a colliding straight-line path is refused, inline or between cycles") {
  // From [45,45,180] to [90,180,90]: the target is clear, the straight line is not.
  SUBCASE("inside the command: nack, nothing changes") {
    MorphRig r(45, 45, 180);
    r.moving();
    CHECK(r.shape_deg(90, 180, 90) == Status::kCollision);
    CHECK(r.ctl.state() == RobotState::kLocomoting);
    CHECK_FALSE(r.ctl.morph_pending());
    CHECK(r.ctl.target_rad()[1] == doctest::Approx(45 * kDeg));
  }
  SUBCASE("between cycles: keeps moving in its shape meanwhile, then a ShapeRefused event") {
    MorphRig r(45, 45, 180);
    r.moving();
    r.cycle(false);
    float before[kWheelCount];
    for (uint8_t w = 0; w < kWheelCount; ++w) before[w] = r.out.wheel_rad_s[w];
    REQUIRE(r.shape_deg(90, 180, 90, 0) == Status::kOk);
    CHECK(r.ctl.morph_pending());
    for (int i = 0; i < 200 && r.ctl.checking_path(); ++i) {
      r.cycle(false);
      CHECK(r.ctl.state() == RobotState::kLocomoting);
      for (uint8_t w = 0; w < kWheelCount; ++w) CHECK(r.out.wheel_rad_s[w] == before[w]);
      r.ctl.background(1);
    }
    CHECK_FALSE(r.ctl.checking_path());
    CHECK_FALSE(r.ctl.morph_pending());
    CHECK_FALSE(r.ctl.morphing());
    r.cycle(false);
    CHECK(r.ctl.state() == RobotState::kLocomoting);
    CHECK(r.ctl.target_rad()[1] == doctest::Approx(45 * kDeg));
    REQUIRE(r.count(ControllerEvent::kPathRefused) == 1);
    CHECK(r.events.back().detail == static_cast<uint32_t>(Status::kCollision));
  }
}

TEST_CASE("morph: a clear path checked between cycles starts the morph when done") {
  MorphRig r(0, 0, 0);
  r.moving();
  REQUIRE(r.shape_deg(35, 20, 90, 0) == Status::kOk);
  CHECK(r.ctl.morph_pending());
  CHECK(r.ctl.target_rad()[2] == 0.0f);  // still the old shape
  r.cycle(false);
  for (uint8_t h = 0; h < kHingeCount; ++h) CHECK(r.ctl.rate_cmd_rad_s()[h] == 0.0f);
  while (r.ctl.background(10)) {
  }
  CHECK(r.ctl.morphing());
  CHECK(r.ctl.target_rad()[2] == doctest::Approx(90 * kDeg));
  r.cycle();
  CHECK(r.ctl.rate_cmd_rad_s()[2] > 0.0f);
}

TEST_CASE("morph: leaving the checked line hands back; the way on is checked again first") {
  MorphRig r(0, 0, 0);
  r.moving();
  REQUIRE(r.shape_deg(0, 0, 90) == Status::kOk);  // only hinge 3 moves on the line
  for (int i = 0; i < 20; ++i) r.cycle();
  REQUIRE(r.ctl.state() == RobotState::kLocomoting);
  // 3 deg off the line: inside the threshold, the morph goes on.
  r.in.theta_rad[0] += 3.0f * kDeg;
  r.cycle(false);
  CHECK(r.ctl.state() == RobotState::kLocomoting);
  CHECK(r.ctl.morphing());
  // 5 deg off: hand back to RECONFIGURING, wheels 0 while the new path is checked.
  r.in.theta_rad[0] += 2.0f * kDeg;
  r.cycle(false);
  CHECK(r.ctl.state() == RobotState::kReconfiguring);
  CHECK(r.count(ControllerEvent::kHandBack) == 1);
  CHECK(r.events.back().detail == 1u);
  CHECK(r.ctl.checking_path());
  CHECK_FALSE(any_wheel_moving(r.out));
  while (r.ctl.background(10)) {
  }
  // Then it settles at the target and resumes moving.
  for (int i = 0; i < 3000 && r.ctl.state() != RobotState::kLocomoting; ++i) r.cycle();
  CHECK(r.ctl.state() == RobotState::kLocomoting);
  CHECK(fabsf(r.in.theta_rad[2] - 90 * kDeg) <= r.ctl.config().settle_band_rad);
}

TEST_CASE("morph: set motion while morphing updates the motion, the morph goes on") {
  MorphRig r(0, 0, 0);
  r.moving();
  REQUIRE(r.shape_deg(35, 20, 90) == Status::kOk);
  for (int i = 0; i < 10; ++i) r.cycle();
  REQUIRE(r.ctl.set_motion(0.03f, 0.0f, 0.1f) == Status::kOk);
  r.cycle(false);
  CHECK(r.ctl.state() == RobotState::kLocomoting);
  CHECK(r.ctl.morphing());
  CHECK(r.ctl.motion_v_m_s() == 0.03f);
  float expect[kWheelCount];
  expected_wheels(r, 0.03f, 0.1f, r.ctl.rate_cmd_rad_s(), expect);
  for (uint8_t w = 0; w < kWheelCount; ++w) CHECK(r.out.wheel_rad_s[w] == doctest::Approx(expect[w]));
}

TEST_CASE("morph: a new shape during a morph re-aims from the measured shape") {
  MorphRig r(0, 0, 0);
  r.moving();
  REQUIRE(r.shape_deg(35, 20, 90) == Status::kOk);
  for (int i = 0; i < 50; ++i) r.cycle();
  REQUIRE(r.shape_deg(10, 10, 10) == Status::kOk);
  CHECK(r.ctl.morphing());
  CHECK(r.ctl.target_rad()[2] == doctest::Approx(10 * kDeg));
  for (int i = 0; i < 2000 && r.ctl.morphing(); ++i) {
    r.cycle();
    REQUIRE(r.ctl.state() == RobotState::kLocomoting);
  }
  CHECK(fabsf(r.in.theta_rad[2] - 10 * kDeg) <= r.ctl.config().settle_band_rad);
}

TEST_CASE("morph: stop, e-stop, a fault and zero motion end the morph as they end motion") {
  SUBCASE("zero motion: IDLE, the half-reached target dropped") {
    MorphRig r(0, 0, 0);
    r.moving();
    REQUIRE(r.shape_deg(35, 20, 90) == Status::kOk);
    for (int i = 0; i < 10; ++i) r.cycle();
    REQUIRE(r.ctl.set_motion(0.0f, 0.0f, 0.0f) == Status::kOk);
    CHECK(r.ctl.state() == RobotState::kIdle);
    CHECK_FALSE(r.ctl.morphing());
    CHECK_FALSE(r.ctl.has_target());
    r.cycle(false);
    CHECK_FALSE(any_wheel_moving(r.out));
  }
  SUBCASE("stop") {
    MorphRig r(0, 0, 0);
    r.moving();
    REQUIRE(r.shape_deg(35, 20, 90) == Status::kOk);
    r.cycle();
    REQUIRE(r.ctl.stop() == Status::kOk);
    r.cycle(false);
    CHECK(r.ctl.state() == RobotState::kIdle);
    CHECK_FALSE(r.ctl.morphing());
    CHECK_FALSE(any_wheel_moving(r.out));
  }
  SUBCASE("e-stop while the path is checked") {
    MorphRig r(0, 0, 0);
    r.moving();
    REQUIRE(r.shape_deg(35, 20, 90, 0) == Status::kOk);
    REQUIRE(r.ctl.estop() == Status::kOk);
    CHECK_FALSE(r.ctl.morph_pending());
    CHECK_FALSE(r.ctl.checking_path());
    r.cycle(false);
    CHECK(r.ctl.state() == RobotState::kEstop);
    CHECK_FALSE(any_wheel_moving(r.out));
  }
  SUBCASE("a Roboclaw lost") {
    MorphRig r(0, 0, 0);
    r.moving();
    REQUIRE(r.shape_deg(35, 20, 90) == Status::kOk);
    r.cycle();
    r.in.roboclaw_missing_mask = 4;
    r.cycle(false);
    CHECK(r.ctl.state() == RobotState::kFault);
    CHECK_FALSE(r.ctl.morphing());
    CHECK_FALSE(any_wheel_moving(r.out));
  }
}
