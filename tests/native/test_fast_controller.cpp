// The fast controller against the independent Python reference (tests/vectors/controller_fast.json,
// made by tools/gen_controller_vectors.py from htetro.reference), not against the C++ kinematics it
// calls itself; and its behaviour on the ideal hinge plant of the shared rig: the wheels' limit, all
// hinges arriving together, hinges held, anti-windup, planned paths, the parameter checks.
#include <doctest/doctest.h>

#include <math.h>
#include <string.h>

#include <cmath>

#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "config.h"
#include "controller.h"
#include "support_controller.h"
#include "support_random.h"
#include "support_vectors.h"

using namespace htetro;

namespace {

constexpr float kDeg = kPi / 180.0f;
constexpr const char* kVectorFile = "tests/vectors/controller_fast.json";

struct FastRig : test::ControllerRig {
  FastRig(float a = 0, float b = 0, float c = 0) : ControllerRig(a, b, c, ControllerKind::kFast) {}
  void boot() {
    cycle(false);
    REQUIRE(ctl.state() == RobotState::kIdle);
  }
  float max_wheel() const {
    float m = 0.0f;
    for (uint8_t w = 0; w < kWheelCount; ++w) m = fmaxf(m, fabsf(out.wheel_rad_s[w]));
    return m;
  }
};

std::vector<nlohmann::json> vectors(const char* kind) { return test::vectors_of_kind(kVectorFile, kind); }

}  // namespace

TEST_CASE("fast: the first cycle's 16 wheels are the reference's unit direction at the motor limit") {
  for (const nlohmann::json& v : vectors("wheel_limit")) {
    const std::vector<double> start = v["start_deg"], target = v["target_deg"], wheels = v["wheels_rad_s"];
    CAPTURE(v.dump());
    FastRig r(static_cast<float>(start[0]), static_cast<float>(start[1]), static_cast<float>(start[2]));
    r.set(kFastKp, 0.0f);  // feed-forward only: the wheels are the path speed's alone
    r.set(kFastKi, 0.0f);
    r.set(kMotorAccelRadS2, 1000.0f);  // an acceleration that does not bind in one cycle
    r.boot();
    REQUIRE(r.shape_deg(static_cast<float>(target[0]), static_cast<float>(target[1]),
                        static_cast<float>(target[2])) == Status::kOk);
    REQUIRE(r.ctl.path().plan().legs == 1);  // the direct line
    r.cycle(false);
    CHECK(r.out.scale == 1.0f);
    CHECK(r.max_wheel() == doctest::Approx(static_cast<double>(v["limit_rad_s"])).epsilon(1e-4));
    for (uint8_t w = 0; w < kWheelCount; ++w) {
      CHECK(r.out.wheel_rad_s[w] == doctest::Approx(wheels[w]).epsilon(1e-3).scale(1.0));
    }
  }
}

TEST_CASE("fast: the planned path is the reference's first clear candidate") {
  for (const nlohmann::json& v : vectors("plan")) {
    CAPTURE(v.dump());
    const std::vector<double> start = v["start_deg"], target = v["target_deg"];
    float a[kHingeCount], b[kHingeCount];
    for (uint8_t h = 0; h < kHingeCount; ++h) {
      a[h] = static_cast<float>(start[h]) * kDeg;
      b[h] = static_cast<float>(target[h]) * kDeg;
    }
    ControllerConfig cfg;
    Params p;
    REQUIRE(make_controller_config(p, cfg));
    PathCheck check;
    check.start(a, b, cfg.path, PathMode::kPlanned);
    const Status s = check.advance(cfg.geom, cfg.path, 60000);
    CHECK_FALSE(check.running());
    if (v["corners"].is_null()) {
      CHECK(s == Status::kCollision);
      continue;
    }
    REQUIRE(s == Status::kOk);
    const std::vector<int> corners = v["corners"];
    REQUIRE(check.plan().legs == corners.size());
    for (size_t l = 0; l < corners.size(); ++l) CHECK(check.plan().corner[l] == corners[l]);
  }
}

TEST_CASE("fast: a detour is executed leg by leg, through its corner, never off the checked path") {
  // [90,165,60] -> [60,90,165]: the straight line collides; hinge 2 first ([90,90,60]), then the rest.
  FastRig r(90, 165, 60);
  r.set(kTrackLagS, 0.0f);  // the rig's plant has no delay
  r.boot();
  REQUIRE(r.shape_deg(60, 90, 165) == Status::kOk);
  REQUIRE(r.ctl.path().plan().legs == 2);
  bool at_corner = false;
  for (int i = 0; i < 600 && r.ctl.state() == RobotState::kReconfiguring; ++i) {
    r.cycle();
    bool hit = true;
    REQUIRE(collides(r.ctl.config().geom, r.in.theta_rad, &hit) == Status::kOk);
    REQUIRE_FALSE(hit);
    at_corner = at_corner || (fabsf(r.in.theta_rad[1] - 90 * kDeg) < 0.5f * kDeg &&
                              fabsf(r.in.theta_rad[2] - 60 * kDeg) < 0.5f * kDeg);
  }
  CHECK(at_corner);
  CHECK(r.ctl.state() == RobotState::kIdle);
  CHECK(r.saw(ControllerEvent::kSettled));
  CHECK_FALSE(r.saw(ControllerEvent::kPathRefused));
}

TEST_CASE("fast: every wheel stays at or under the limit, and the move uses it; the hinges arrive together") {
  FastRig r(0, 0, 0);
  r.set(kTrackLagS, 0.0f);
  r.boot();
  REQUIRE(r.shape_deg(35, 20, 90) == Status::kOk);
  const float start[3] = {0, 0, 0};
  const float target[3] = {35 * kDeg, 20 * kDeg, 90 * kDeg};
  const float limit = r.ctl.config().motor_max_rad_s;
  float busiest = 0.0f;
  float worst_spread = 0.0f;
  int cycles = 0;
  for (; cycles < 600 && r.ctl.state() == RobotState::kReconfiguring; ++cycles) {
    r.cycle();
    CHECK(r.max_wheel() <= limit * 1.0001f);
    busiest = fmaxf(busiest, r.max_wheel());
    // Progress of each hinge along its share of the move: on the straight line they are equal.
    float prog[3];
    for (uint8_t h = 0; h < kHingeCount; ++h) prog[h] = (r.in.theta_rad[h] - start[h]) / (target[h] - start[h]);
    worst_spread = fmaxf(worst_spread, fmaxf(fabsf(prog[0] - prog[2]), fabsf(prog[1] - prog[2])));
  }
  CHECK(busiest >= limit * (1.0f - r.ctl.config().wheel_margin) * 0.999f);
  CHECK(worst_spread < 0.02f);
  CHECK(r.ctl.state() == RobotState::kIdle);
  // 1.74 s is the bound at the full motor limit; the margin and the ramps cost some, t_T (1 s) more.
  CHECK(cycles * 0.066f < 1.74f * 1.3f + 1.0f + 0.2f);
}

namespace {

// The way the fast reference has left of I -> [35,20,90] after `cycles` cycles (its one leg is 90
// deg of hinge 3), on the rig's plant with the hinges making only `efficiency` of the commanded rate
// (slip, friction); the fastest wheel seen, in `busiest`.
float reference_left_rad(float efficiency, int cycles, float& busiest) {
  FastRig r(0, 0, 0);
  r.set(kTrackLagS, 0.0f);  // the rig's plant has no delay
  r.boot();
  REQUIRE(r.shape_deg(35, 20, 90) == Status::kOk);
  busiest = 0.0f;
  for (int i = 0; i < cycles; ++i) {
    r.ctl.cycle(r.in, r.out);
    for (uint8_t h = 0; h < kHingeCount; ++h) {
      r.in.theta_rad[h] += efficiency * r.ctl.rate_cmd_rad_s()[h] * r.ctl.config().dt_s;
    }
    busiest = fmaxf(busiest, r.max_wheel());
  }
  REQUIRE_FALSE(r.ctl.reference().done());
  return r.ctl.reference().remaining_rad();
}

}  // namespace

TEST_CASE("fast: hinges behind the reference do not slow it; their catching up rides on the wheels' margin") {
  // A plant that makes 95 % of the commanded rate leaves the hinges behind the reference all along,
  // and the feedback asks for the rest. Charged to the path speed, that slowed the reference by as
  // much (after 25 cycles 21.9 deg of the 90 left instead of 17.9 on a lossless plant); within the
  // 8 % margin it runs as on a lossless plant (18.1 deg left: its shape, so its wheels, lag a little).
  float lossless_busiest = 0.0f;
  float lossy_busiest = 0.0f;
  const float lossless = reference_left_rad(1.0f, 25, lossless_busiest);
  const float lossy = reference_left_rad(0.95f, 25, lossy_busiest);
  CHECK(lossy <= lossless + 0.3f * kDeg);
  FastRig r;
  const float limit = r.ctl.config().motor_max_rad_s;
  CHECK(lossless_busiest <= limit * (1.0f - r.ctl.config().wheel_margin) * 1.0001f);
  CHECK(lossy_busiest > limit * (1.0f - r.ctl.config().wheel_margin) * 1.02f);  // the margin in use
  CHECK(lossy_busiest <= limit * 1.0001f);                                      // and never past it
}

TEST_CASE("fast: a hinge pushed off while the others move is pulled back (held all the time)") {
  FastRig r(20, 20, 0);
  r.set(kTrackLagS, 0.0f);
  r.boot();
  REQUIRE(r.shape_deg(20, 20, 90) == Status::kOk);  // only hinge 3 has to move
  for (int i = 0; i < 5; ++i) r.cycle();
  r.in.theta_rad[0] += 6 * kDeg;  // a knock on hinge 1
  r.cycle();
  CHECK(r.ctl.rate_cmd_rad_s()[0] < -0.1f);  // driven back at once
  for (int i = 0; i < 200 && r.ctl.state() == RobotState::kReconfiguring; ++i) r.cycle();
  CHECK(fabsf(r.in.theta_rad[0] - 20 * kDeg) <= r.ctl.config().settle_band_rad);
  CHECK(r.ctl.state() == RobotState::kIdle);
}

TEST_CASE("fast: reshaping with hold_reshape, block 1 is held where the reconfiguration began") {
  // The RKM keeps block 1 still only as far as the wheels do what they are told; asked to (a fine
  // pose sensor), the cycle adds the LKM of the trajectory hold's correction with a zero command.
  const float cases[3][2] = {{0.0f, 1.0f}, {1.0f, 0.0f}, {1.0f, 1.0f}};  // hold_reshape, hold_kp
  for (const auto& c : cases) {
    const float hold_kp = c[0] > 0.0f ? c[1] : 0.0f;  // held only with both
    CAPTURE(c[0]);
    CAPTURE(c[1]);
    FastRig r(20, 20, 0);
    r.set(kHoldReshape, c[0]);
    r.set(kHoldKp, c[1]);
    r.in.pose = Pose2{0.5f, -0.2f, 0.3f};
    r.in.pose_valid = true;
    r.boot();
    REQUIRE(r.shape_deg(20, 20, 90) == Status::kOk);
    r.cycle();  // the hold takes the pose the reconfiguration begins at
    r.in.pose.x_m += 0.01f * cosf(0.3f);  // block 1 pushed 1 cm along its own x
    r.in.pose.y_m += 0.01f * sinf(0.3f);
    r.cycle();
    REQUIRE(r.ctl.state() == RobotState::kReconfiguring);
    const Geometry& g = r.ctl.config().geom;
    const Twist2 block1 = block_twist_from_wheels(g.wheel_radius_m, g.wheel_distance_m, &r.out.wheel_rad_s[0]);
    if (hold_kp > 0.0f) {
      CHECK(block1.vx_m_s < -0.5f * hold_kp * 0.01f);  // back towards where it began
      CHECK(fabsf(block1.vy_m_s) < 1e-4f);
      CHECK(fabsf(block1.omega_rad_s) < 1e-3f);
    } else {
      CHECK(fabsf(block1.vx_m_s) < 1e-5f);  // the RKM alone: block 1 still
    }
  }
}

TEST_CASE("fast: fast_kdist counters a hinge rate the wheels measured but the commands did not give") {
  // Holding a shape, the wheels report hinge 1 turning at 0.05 rad/s (a motor's speed noise, say) while
  // its encoder still reads the target. The D term damps it either way; fast_kdist adds the counter to
  // the disturbance: the measured rate against the rate the commands give through the motor lag, here
  // set (motor_lag_est 0, motor_tau_s 0.3 s: slow enough for the whole counter).
  const float kdist = 1.0f;
  const float tau_s = 0.3f;
  float cmd[2] = {0.0f, 0.0f};
  for (int on = 0; on < 2; ++on) {
    FastRig r(20, 20, 90);
    r.set(kFastKdist, on ? kdist : 0.0f);
    r.set(kMotorLagEst, 0.0f);
    r.set(kMotorTauS, tau_s);
    r.set(kSettleMs, 5000.0f);  // still settling after the cycles below
    r.boot();
    REQUIRE(r.shape_deg(20, 20, 90) == Status::kOk);
    r.in.hinge_rate_mask = 0x7;  // the chain odometry measures every hinge (0 so far)
    for (int i = 0; i < 10; ++i) r.cycle(false);
    REQUIRE(r.ctl.state() == RobotState::kReconfiguring);  // settling: the reference at rest
    r.in.hinge_rate_rad_s[0] = 0.05f;
    r.cycle(false);
    cmd[on] = r.ctl.rate_cmd_rad_s()[0];
    CHECK(r.out.scale == 1.0f);  // not at the wheels' limit: the rates are the feedback's
    const float rho = expf(-0.066f / tau_s);
    CHECK(r.ctl.motor_lag().engagement() == 1.0f);
    CHECK(r.ctl.disturbance_gain() == doctest::Approx(on ? kdist * rho * rho : 0.0f));
  }
  CHECK(cmd[0] < 0.0f);  // the D term alone
  const float gain = kdist * expf(-2.0f * 0.066f / tau_s);
  CHECK(fabsf(cmd[1] - cmd[0] + gain * 0.05f) < 0.02f * gain * 0.05f);
}

TEST_CASE("paper: a waiting hinge knocked off its place is held back while another moves") {
  test::ControllerRig r(0, 0, 0);
  r.cycle(false);
  REQUIRE(r.shape_deg(10, 10, 10) == Status::kOk);
  for (int i = 0; i < 3; ++i) r.cycle();
  REQUIRE(r.ctl.active_hinge() == 0);
  r.in.theta_rad[2] += 4 * kDeg;  // hinge 3 waits its turn at 0 deg
  r.cycle();
  CHECK(r.ctl.rate_cmd_rad_s()[2] < 0.0f);
  for (int i = 0; i < 25; ++i) r.cycle();
  CHECK(r.ctl.active_hinge() == 0);  // hinge 1 still on its way (10 deg at 0.09 rad/s: 29 cycles)
  CHECK(fabsf(r.in.theta_rad[2]) < 1.0f * kDeg);
}

TEST_CASE("paper: a started hinge keeps its target when an earlier one leaves the band again") {
  // The harsh plant's stall (slip, 2 deg encoders): hinge 1 drifted out of the band while hinge 3 was
  // on its way, and hinge 3 was sent back to where it started, again and again.
  test::ControllerRig r(0, 0, 0);
  r.cycle(false);
  REQUIRE(r.shape_deg(10, 10, 10) == Status::kOk);
  for (int i = 0; i < 400 && r.ctl.active_hinge() != 2; ++i) r.cycle();
  REQUIRE(r.ctl.active_hinge() == 2);
  for (int i = 0; i < 10; ++i) r.cycle();
  REQUIRE(r.in.theta_rad[2] > 2 * kDeg);  // hinge 3 on its way
  r.in.theta_rad[0] += 3 * kDeg;          // hinge 1 knocked out of the band
  r.cycle();
  CHECK(r.ctl.active_hinge() == 0);
  CHECK(r.ctl.rate_cmd_rad_s()[0] < 0.0f);  // hinge 1 back to its target
  CHECK(r.ctl.rate_cmd_rad_s()[2] > 0.0f);  // hinge 3 still towards its target, not back to 0
  for (int i = 0; i < 400 && r.ctl.state() == RobotState::kReconfiguring; ++i) r.cycle();
  CHECK(r.ctl.state() == RobotState::kIdle);
  CHECK(fabsf(r.in.theta_rad[2] - 10 * kDeg) <= r.ctl.config().settle_band_rad);
}

TEST_CASE("pid: a cycle the wheels' scaling cut integrates nothing that pushed further") {
  Pid pid;
  const PidGains g{1.0f, 2.0f, 0.0f};
  pid.update(0.5f, 0.0f, 0.1f, g, 10.0f);
  const float after_one = pid.integral_rad_s();
  CHECK(after_one == doctest::Approx(0.1f));
  pid.update(0.5f, 0.0f, 0.1f, g, 10.0f);
  pid.achieved(0.5f);  // the wheels gave half of it: the step is undone
  CHECK(pid.integral_rad_s() == doctest::Approx(after_one));
  CHECK(pid.last_output_rad_s() == doctest::Approx(0.5f * (0.5f + 0.2f)));
  pid.update(0.5f, 0.0f, 0.1f, g, 10.0f);
  pid.achieved(1.0f);  // not cut: kept
  CHECK(pid.integral_rad_s() == doctest::Approx(after_one + 0.1f));
}

TEST_CASE("fast: under saturation the integrators never wind up (no overshoot past the band)") {
  FastRig r(0, 0, 0);
  r.set(kTrackLagS, 0.0f);
  r.set(kFastKi, 5.0f);
  r.set(kWheelMargin, 0.0f);  // the feedback has no room: every correction is scaled
  r.boot();
  REQUIRE(r.shape_deg(90, 90, 90) == Status::kOk);
  float overshoot = 0.0f;
  for (int i = 0; i < 600 && r.ctl.state() == RobotState::kReconfiguring; ++i) {
    r.cycle();
    for (uint8_t h = 0; h < kHingeCount; ++h) overshoot = fmaxf(overshoot, r.in.theta_rad[h] - 90 * kDeg);
  }
  CHECK(r.ctl.state() == RobotState::kIdle);
  CHECK(overshoot < r.ctl.config().settle_band_rad);
}

TEST_CASE("fast: moving and morphing share the wheels: never above the limit, never stopping") {
  FastRig r(0, 0, 0);
  r.boot();
  REQUIRE(r.ctl.set_motion(0.15f, 0.0f, 0.0f) == Status::kOk);
  for (int i = 0; i < 30 && r.ctl.state() != RobotState::kLocomoting; ++i) r.cycle();
  REQUIRE(r.ctl.state() == RobotState::kLocomoting);
  REQUIRE(r.shape_deg(35, 20, 90) == Status::kOk);
  for (int i = 0; i < 3 && !r.ctl.morphing(); ++i) r.cycle();
  REQUIRE(r.ctl.morphing());
  for (int i = 0; i < 1500 && r.ctl.morphing(); ++i) {
    r.cycle();
    CHECK(r.max_wheel() <= r.ctl.config().motor_max_rad_s * 1.0001f);
    CHECK(r.ctl.state() == RobotState::kLocomoting);
    CHECK(r.out.scale > 0.5f);  // the hinges take what the locomotion leaves
  }
  CHECK_FALSE(r.ctl.morphing());
  CHECK(r.count(ControllerEvent::kHandBack) == 0);
}

TEST_CASE("params: the settle band is never below the hinge encoder step") {
  Params p;
  CHECK(p.set(kEncCpr, 180.0f) == Status::kOutOfRange);  // 2 deg step > 1.49 deg band
  CHECK(p.conflict(kEncCpr, 180.0f) == kSettleBandRad);
  CHECK(p.set(kSettleBandRad, 0.01f) == Status::kOutOfRange);  // < 1 deg
  CHECK(p.conflict(kSettleBandRad, 0.01f) == kEncCpr);
  CHECK(p.set(kSettleBandRad, 2.0f * kPi / 360.0f) == Status::kOk);  // exactly one step
  REQUIRE(p.set(kSettleBandRad, 0.035f) == Status::kOk);  // widen first, then the coarse encoder
  CHECK(p.set(kEncCpr, 180.0f) == Status::kOk);
}

TEST_CASE("fast: a chain walked before the cycle (prepare_chain) changes no bit of the cycle's output") {
  // Two controllers on the same plant: one walks the chain inside each cycle, the other has it
  // prepared between cycles (as the Firmware does once the encoders have delivered).
  FastRig inside(10, 20, 30);
  FastRig prepared(10, 20, 30);
  inside.boot();
  prepared.boot();
  REQUIRE(inside.shape_deg(35, 20, 90) == Status::kOk);
  REQUIRE(prepared.shape_deg(35, 20, 90) == Status::kOk);
  for (int n = 0; n < 40; ++n) {
    prepared.ctl.prepare_chain(prepared.in.theta_rad);
    inside.cycle();
    prepared.cycle();
    CHECK(memcmp(inside.out.wheel_rad_s, prepared.out.wheel_rad_s, sizeof inside.out.wheel_rad_s) == 0);
    CHECK(memcmp(inside.out.speed_qpps, prepared.out.speed_qpps, sizeof inside.out.speed_qpps) == 0);
  }
  const float other[3] = {0.1f, 0.2f, 0.3f};
  CHECK(prepared.ctl.chain_at(other) == nullptr);  // only the very angles walked
  const float bad[3] = {0.1f, NAN, 0.3f};
  prepared.ctl.prepare_chain(bad);
  CHECK(prepared.ctl.chain_at(bad) == nullptr);    // no chain for angles the walk refuses
  prepared.cycle();                                 // the cycle walks its own angles again
  inside.cycle();
  CHECK(memcmp(inside.out.wheel_rad_s, prepared.out.wheel_rad_s, sizeof inside.out.wheel_rad_s) == 0);
}

TEST_CASE("fast: a leg begun between cycles after prepare_chain (a shape, a morph) changes no bit of the output") {
  // The Firmware prepares the chain once the encoders have delivered; a shape command or a
  // morph's path check done after that begins a leg, and the controller prepares again for it.
  FastRig inside(10, 20, 30);
  FastRig prepared(10, 20, 30);
  inside.boot();
  prepared.boot();
  auto both = [&](int cycles) {
    for (int n = 0; n < cycles; ++n) {
      prepared.ctl.prepare_chain(prepared.in.theta_rad);
      inside.cycle();
      prepared.cycle();
      CHECK(memcmp(inside.out.wheel_rad_s, prepared.out.wheel_rad_s, sizeof inside.out.wheel_rad_s) == 0);
      CHECK(memcmp(inside.out.speed_qpps, prepared.out.speed_qpps, sizeof inside.out.speed_qpps) == 0);
    }
  };
  prepared.ctl.prepare_chain(prepared.in.theta_rad);
  REQUIRE(inside.shape_deg(35, 20, 90) == Status::kOk);  // from rest: the leg begins in set_shape
  REQUIRE(prepared.shape_deg(35, 20, 90) == Status::kOk);
  inside.cycle();
  prepared.cycle();
  CHECK(memcmp(inside.out.wheel_rad_s, prepared.out.wheel_rad_s, sizeof inside.out.wheel_rad_s) == 0);
  both(80);
  REQUIRE(inside.ctl.state() == RobotState::kIdle);
  REQUIRE(inside.ctl.set_motion(0.03f, 0.5f, 0.1f) == Status::kOk);
  REQUIRE(prepared.ctl.set_motion(0.03f, 0.5f, 0.1f) == Status::kOk);
  both(10);
  REQUIRE(inside.ctl.state() == RobotState::kLocomoting);
  prepared.ctl.prepare_chain(prepared.in.theta_rad);
  REQUIRE(inside.shape_deg(60, 30, 70, 0) == Status::kOk);  // a morph checked in background()
  REQUIRE(prepared.shape_deg(60, 30, 70, 0) == Status::kOk);
  while (inside.ctl.background(50)) {
  }
  while (prepared.ctl.background(50)) {
  }
  REQUIRE(prepared.ctl.morphing());
  inside.cycle();
  prepared.cycle();
  CHECK(memcmp(inside.out.wheel_rad_s, prepared.out.wheel_rad_s, sizeof inside.out.wheel_rad_s) == 0);
  both(20);
}

namespace {
// The plain scan the key ranking replaced: every wheel's exact test, in order.
float plain_wheel_limited_speed(const float a[kWheelCount], const float b[kWheelCount], float limit, float largest) {
  float best_room = limit;
  float best_b = largest;
  for (uint8_t k = 0; k < kWheelCount; ++k) {
    if (b[k] == 0.0f) continue;
    const bool forward = !std::signbit(b[k]);
    const float mag = forward ? b[k] : -b[k];
    float room = forward ? limit - a[k] : limit + a[k];
    if (std::signbit(room)) room = 0.0f;
    if (room * best_b < best_room * mag) {
      best_room = room;
      best_b = mag;
    }
  }
  return best_b > 0.0f ? best_room / best_b : 0.0f;
}
}  // namespace

TEST_CASE("fast: the path-speed bound ranks the wheels by their floats' bits yet picks what the plain scan picks") {
  Lcg rng{12345u};
  auto uniform = [&rng](float lo, float hi) { return rng.uniform(lo, hi); };
  const float limit = 5.4f;
  for (int n = 0; n < 20000; ++n) {
    float a[kWheelCount];
    float b[kWheelCount];
    float largest = 0.0f;
    for (uint8_t k = 0; k < kWheelCount; ++k) {
      // Wheels near the limit, past it, near-ties, zeros in b: the cases the ranking must not miss.
      a[k] = n % 4 == 0 ? uniform(-1.2f, 1.2f) * limit : uniform(-0.5f, 0.5f);
      b[k] = (k + n) % 9 == 0 ? 0.0f : uniform(-3.0f, 3.0f);
      if (n % 5 == 0 && k > 0) b[k] = b[k - 1] * (1.0f + 1e-7f * static_cast<float>(k));
      largest = fmaxf(largest, fabsf(b[k]));
    }
    if (!(largest > 0.0f)) continue;
    const float want = plain_wheel_limited_speed(a, b, limit, largest);
    const float got = wheel_limited_speed(a, b, limit, largest);
    CHECK(memcmp(&got, &want, sizeof got) == 0);
  }
}

TEST_CASE("fast: the disturbance counter waits after a new twist until the wheels have followed it") {
  // Slow motors set (motor_lag_est 0, motor_tau_s 0.3 s: persistence 0.80 a cycle): after set_motion the
  // wheels' acceleration reads as hinge motion, so the counter stays off until 5 % of the twist's step
  // is left (0.8^k < 0.05: 14 cycles), then comes in.
  FastRig r(20, 20, 90);
  r.set(kMotorLagEst, 0.0f);
  r.set(kMotorTauS, 0.3f);
  r.set(kSettleMs, 100.0f);
  r.boot();
  REQUIRE(r.shape_deg(20, 20, 90) == Status::kOk);
  r.in.hinge_rate_mask = 0x7;
  for (int i = 0; i < 40 && r.ctl.state() != RobotState::kIdle; ++i) r.cycle(false);
  REQUIRE(r.ctl.state() == RobotState::kIdle);
  REQUIRE(r.ctl.set_motion(0.05f, 0.0f, 0.0f) == Status::kOk);
  int off = 0;
  for (int i = 0; i < 30; ++i) {
    r.cycle(false);
    if (r.ctl.disturbance_gain() == 0.0f) ++off;
  }
  REQUIRE(r.ctl.state() == RobotState::kLocomoting);
  const float rho = expf(-0.066f / 0.3f);
  CHECK(off == static_cast<int>(ceilf(logf(0.05f) / logf(rho))));
  CHECK(r.ctl.disturbance_gain() == doctest::Approx(1.5f * rho * rho));
}

TEST_CASE("fast: moving on a coarse encoder, the integrator works on the encoder's reading, not on the estimate") {
  // Moving, the wheels say hinge 1 rises (0.02 rad/s) while its 2 deg encoder reads 20 deg cycle after
  // cycle: the estimate (hinge_estimate.h) climbs to the top of the reading's cell, 21 deg, which is the
  // target, and stays there. What the wheels miss (a gain error, the floor) shows only in the reading,
  // whose cells the hinges' wander dithers while moving: the integrator must see the 1 deg still missing
  // there, so the command keeps growing. It stays on the estimate at rest (settling) and on the 1 deg
  // encoder, where the estimate is the finer signal.
  struct Case {
    bool moving;
    float cpr;
    bool on_reading;
  };
  for (const Case k : {Case{true, 180.0f, true}, Case{false, 180.0f, false}, Case{true, 360.0f, false}}) {
    CAPTURE(k.moving);
    CAPTURE(k.cpr);
    const float half_deg = 180.0f / k.cpr;  // half the encoder's step
    FastRig r(20, 20, 90);
    r.set(kSettleBandRad, 2.0f * kPi / 180.0f);  // never below the encoder's step
    r.set(kEncCpr, k.cpr);
    r.set(kFastKdist, 0.0f);  // no counter: the D term's share stays constant
    r.set(kSettleMs, k.moving ? 100.0f : 60000.0f);
    r.boot();
    REQUIRE(r.shape_deg(20.0f + half_deg, 20, 90) == Status::kOk);
    r.in.hinge_rate_mask = 0x7;
    for (int i = 0; i < 10; ++i) r.cycle(false);  // the reference's short leg ends: holding
    if (k.moving) {
      REQUIRE(r.ctl.set_motion(0.02f, 0.0f, 0.0f) == Status::kOk);
      for (int i = 0; i < 40 && r.ctl.state() != RobotState::kLocomoting; ++i) r.cycle(false);
      REQUIRE(r.ctl.state() == RobotState::kLocomoting);
    } else {
      REQUIRE(r.ctl.state() == RobotState::kReconfiguring);
    }
    r.in.hinge_rate_rad_s[0] = 0.02f;
    for (int i = 0; i < 20; ++i) r.cycle(false);  // 20 x 0.02 x 66 ms = 1.5 deg: at the cell's top
    REQUIRE(r.ctl.estimate_rad()[0] == doctest::Approx((20.0f + half_deg) * kPi / 180.0f));  // the cell's top
    const float early = r.ctl.rate_cmd_rad_s()[0];
    for (int i = 0; i < 30; ++i) r.cycle(false);
    const float growth = r.ctl.rate_cmd_rad_s()[0] - early;
    // 30 cycles of ki (1/s^2) x half a step x 66 ms on the reading; about nothing on the estimate
    const float on_reading = 30 * 1.0f * half_deg * kPi / 180.0f * 0.066f;
    if (k.on_reading) {
      CHECK(growth > 0.9f * on_reading);
      CHECK(growth < 1.1f * on_reading);
    } else {
      CHECK(fabsf(growth) < 0.2f * on_reading);
    }
  }
}
