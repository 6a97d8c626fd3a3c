// The controller: handlers against the kinematics, the selector's transitions
// (table-driven), path refusal, common scaling, FAULT/ESTOP/host timeout.
#include <doctest/doctest.h>

#include <math.h>

#include <functional>
#include <vector>

#include "controller.h"
#include "support_controller.h"

using namespace htetro;

namespace {

constexpr float kDeg = kPi / 180.0f;

// The shared rig plus what only these tests ask of it.
struct Rig : test::ControllerRig {
  using ControllerRig::ControllerRig;

  void boot() {
    cycle(false);
    REQUIRE(ctl.state() == RobotState::kIdle);
  }
  // Runs cycles until the state is `s` (true) or max_cycles pass (false).
  bool run_until(RobotState s, int max_cycles) {
    for (int i = 0; i < max_cycles; ++i) {
      if (ctl.state() == s) return true;
      cycle();
    }
    return ctl.state() == s;
  }
  bool all_zero() const {
    for (uint8_t w = 0; w < kWheelCount; ++w) {
      if (out.wheel_rad_s[w] != 0.0f) return false;
    }
    for (uint8_t c = 0; c < kRoboclawCount; ++c) {
      if (out.speed_qpps[c][0] != 0 || out.speed_qpps[c][1] != 0) return false;
    }
    return true;
  }
};

}  // namespace

TEST_CASE("controller: BOOT waits for the probe and the encoders, then IDLE") {
  Rig r;
  r.in.roboclaw_ready = false;
  r.cycle(false);
  CHECK(r.ctl.state() == RobotState::kBoot);
  CHECK(r.all_zero());
  r.in.roboclaw_ready = true;
  r.cycle(false);
  CHECK(r.ctl.state() == RobotState::kIdle);
}

TEST_CASE("controller: BOOT with a silent encoder ends in FAULT after the grace cycles") {
  Rig r;
  r.in.hinge_invalid_mask = 0x2;
  for (int i = 0; i < r.ctl.config().boot_grace_cycles; ++i) {
    r.cycle(false);
    CHECK(r.ctl.state() == RobotState::kBoot);
  }
  r.cycle(false);
  CHECK(r.ctl.state() == RobotState::kFault);
  CHECK((r.ctl.faults() & fault_mask(proto::FaultBit::kHinge2Stale)) != 0);
  CHECK(r.all_zero());
}

TEST_CASE("controller: an e-stop during start-up clears back to BOOT, not IDLE") {
  Rig r;
  r.in.roboclaw_ready = false;
  r.cycle(false);
  CHECK(r.ctl.estop() == Status::kOk);
  CHECK(r.ctl.clear() == Status::kOk);
  CHECK(r.ctl.state() == RobotState::kBoot);
  r.in.roboclaw_ready = true;
  r.cycle(false);
  CHECK(r.ctl.state() == RobotState::kIdle);
}

TEST_CASE("controller: a hand-back threshold below the settle band is raised to the band") {
  Rig r;
  r.set(kHandbackRad, 0.005f);
  CHECK(r.ctl.config().handback_rad == doctest::Approx(r.ctl.config().settle_band_rad));
}

TEST_CASE("controller: reconfiguration wheel speeds are the RKM+BKM of the PID rate") {
  Rig r(10, 20, 30);
  r.boot();
  REQUIRE(r.shape_deg(35, 20, 90) == Status::kOk);
  CHECK(r.ctl.state() == RobotState::kReconfiguring);
  r.cycle(false);
  // Paper mode: only hinge 1 moves first, at the capped rate (error 25 deg).
  const float* rate = r.ctl.rate_cmd_rad_s();
  CHECK(rate[0] == doctest::Approx(0.09f));
  CHECK(rate[1] == 0.0f);
  CHECK(rate[2] == 0.0f);
  CHECK(r.ctl.active_hinge() == 0);

  Twist2 tw[kBlockCount];
  REQUIRE(reconfiguration_twists(r.ctl.config().geom, r.in.theta_rad, rate, tw) == Status::kOk);
  float expect[kWheelCount];
  REQUIRE(all_wheel_speeds(r.ctl.config().geom, tw, expect) == Status::kOk);
  for (uint8_t w = 0; w < kWheelCount; ++w) {
    CAPTURE(static_cast<int>(w));
    CHECK(r.out.wheel_rad_s[w] == doctest::Approx(expect[w]));
    const WheelRoute& route = r.ctl.config().route[w];
    CHECK(r.out.speed_qpps[route.controller][route.channel] ==
          wheel_rad_s_to_qpps(expect[w], 8256.0f, route.sign));
  }
  // Block 1 stands still: its four wheels are at zero; the others are not.
  for (uint8_t k = 0; k < 4; ++k) CHECK(r.out.wheel_rad_s[k] == doctest::Approx(0.0f));
  CHECK(fabsf(r.out.wheel_rad_s[4]) + fabsf(r.out.wheel_rad_s[8]) + fabsf(r.out.wheel_rad_s[12]) > 0.1f);
  CHECK(r.out.scale == 1.0f);
}

TEST_CASE("controller: paper mode moves the hinges one at a time in the order parameter") {
  for (float order : {123.0f, 321.0f, 213.0f}) {
    CAPTURE(order);
    Rig r(10, 20, 30);
    r.set(kHingeOrder, order);
    uint8_t seq[3];
    REQUIRE(decode_hinge_order(order, seq));
    r.boot();
    REQUIRE(r.shape_deg(20, 30, 40) == Status::kOk);
    std::vector<uint8_t> moved;  // hinges in the order they first moved
    int cycles = 0;
    while (r.ctl.state() == RobotState::kReconfiguring && cycles < 5000) {
      r.cycle();
      ++cycles;
      // The others are held by their PIDs: on this ideal plant a held hinge's
      // rate is its residual error inside the band times kp, far below the cap.
      int driven = 0;
      for (uint8_t h = 0; h < kHingeCount; ++h) {
        if (fabsf(r.ctl.rate_cmd_rad_s()[h]) > 0.5f * r.ctl.config().rate_max_rad_s) {
          ++driven;
          if (moved.empty() || moved.back() != h) moved.push_back(h);
        }
      }
      CHECK(driven <= 1);
    }
    CHECK(r.ctl.state() == RobotState::kIdle);
    CHECK(r.saw(ControllerEvent::kSettled));
    REQUIRE(moved.size() == 3);
    for (int k = 0; k < 3; ++k) CHECK(moved[k] == seq[k]);
    for (uint8_t h = 0; h < kHingeCount; ++h) {
      CHECK(fabsf(r.in.theta_rad[h] - r.ctl.target_rad()[h]) <= r.ctl.config().settle_band_rad);
    }
    // 10 deg each at <= 0.09 rad/s: at least 3 * 1.94 s, plus t_T per hinge.
    CHECK(cycles * 0.066f > 3 * (10 * kDeg / 0.09f));
  }
}

TEST_CASE("controller: simultaneous mode moves all hinges on a straight line") {
  Rig r(10, 20, 30);
  r.set(kSimultaneous, 1.0f);
  r.boot();
  REQUIRE(r.shape_deg(40, 35, 40) == Status::kOk);  // errors 30, 15, 10 deg
  r.cycle();
  const float* rate = r.ctl.rate_cmd_rad_s();
  CHECK(rate[0] == doctest::Approx(0.09f));
  CHECK(rate[1] == doctest::Approx(0.045f));
  CHECK(rate[2] == doctest::Approx(0.03f));
  CHECK(r.run_until(RobotState::kIdle, 5000));
}

TEST_CASE("controller: targets that collide, or out of range, or not finite, are refused") {
  Rig r(0, 0, 0);
  r.boot();
  CHECK(r.shape_deg(0, 180, 180) == Status::kCollision);  // blocks 1 and 4 overlap
  CHECK(r.shape_deg(0, 0, 181) == Status::kOutOfRange);
  CHECK(r.shape_deg(-1, 0, 0) == Status::kOutOfRange);
  const float bad[3] = {0.0f, NAN, 0.0f};
  CHECK(r.ctl.set_shape(bad, 100) == Status::kNotFinite);
  CHECK(r.ctl.state() == RobotState::kIdle);
  CHECK_FALSE(r.ctl.has_target());
  r.cycle();
  CHECK(r.all_zero());
}

TEST_CASE("controller: a target whose path collides is refused before anything moves") {
  // From S (0, 90, 180) to (20, 100, 0): the target is clear, but hinge 2 moving
  // while hinge 3 is still folded at 180 deg drives block 4 into block 2.
  SUBCASE("found inside the command") {
    Rig r(0, 90, 180);
    r.boot();
    CHECK(r.shape_deg(20, 100, 0) == Status::kCollision);
    CHECK(r.ctl.state() == RobotState::kIdle);
    r.cycle();
    CHECK(r.all_zero());
  }
  SUBCASE("found between cycles: IDLE with an event, wheels never moved") {
    Rig r(0, 90, 180);
    r.boot();
    REQUIRE(r.shape_deg(20, 100, 0, 2) == Status::kOk);  // only 2 samples inline
    CHECK(r.ctl.state() == RobotState::kReconfiguring);
    CHECK(r.ctl.checking_path());
    for (int i = 0; i < 20 && r.ctl.checking_path(); ++i) {
      r.cycle();
      CHECK(r.all_zero());
      r.ctl.background(1);
    }
    CHECK(r.ctl.state() == RobotState::kIdle);
    CHECK(r.saw(ControllerEvent::kPathRefused) == false);  // not yet popped
    EventRecord e;
    REQUIRE(r.ctl.pop_event(e));
    CHECK(e.event == ControllerEvent::kPathRefused);
    CHECK(e.detail == static_cast<uint32_t>(Status::kCollision));
  }
  SUBCASE("another hinge order, or the straight line, is clear") {
    Rig r(0, 90, 180);
    r.set(kHingeOrder, 321.0f);
    r.boot();
    CHECK(r.shape_deg(20, 100, 0) == Status::kOk);
    Rig s(0, 90, 180);
    s.set(kSimultaneous, 1.0f);
    s.boot();
    CHECK(s.shape_deg(20, 100, 0) == Status::kOk);
  }
}

TEST_CASE("controller: wheel speeds over the motor limit are scaled together") {
  Rig r(45, 45, 180);
  r.boot();
  // 0.2 m/s with a turn: outer wheels need more than 5.86 rad/s.
  REQUIRE(r.ctl.set_motion(0.2f, 0.3f, 0.8f) == Status::kOk);
  CHECK(r.run_until(RobotState::kLocomoting, 3));
  r.cycle(false);
  REQUIRE(r.ctl.state() == RobotState::kLocomoting);
  Twist2 tw[kBlockCount];
  REQUIRE(locomotion_twists(r.ctl.config().geom, r.in.theta_rad, 0.2f, 0.3f, 0.8f, tw) == Status::kOk);
  float raw[kWheelCount];
  REQUIRE(all_wheel_speeds(r.ctl.config().geom, tw, raw) == Status::kOk);
  float max_raw = 0.0f, max_out = 0.0f;
  for (uint8_t w = 0; w < kWheelCount; ++w) {
    max_raw = fmaxf(max_raw, fabsf(raw[w]));
    max_out = fmaxf(max_out, fabsf(r.out.wheel_rad_s[w]));
  }
  REQUIRE(max_raw > 5.86f);
  CHECK(max_out == doctest::Approx(5.86f));
  CHECK(r.out.scale == doctest::Approx(5.86f / max_raw));
  for (uint8_t w = 0; w < kWheelCount; ++w) {
    CHECK(r.out.wheel_rad_s[w] == doctest::Approx(raw[w] * r.out.scale));  // every ratio kept
  }
}

TEST_CASE("controller: FAULT zeroes every wheel and clear waits for the cause to go") {
  Rig r(10, 20, 30);
  r.boot();
  REQUIRE(r.shape_deg(35, 20, 90) == Status::kOk);
  r.cycle();
  REQUIRE_FALSE(r.all_zero());
  r.in.hinge_invalid_mask = 0x4;  // hinge 3 went stale
  r.cycle();
  CHECK(r.ctl.state() == RobotState::kFault);
  CHECK(r.all_zero());
  CHECK((r.ctl.faults() & fault_mask(proto::FaultBit::kHinge3Stale)) != 0);
  CHECK_FALSE(r.ctl.has_target());  // nothing resumes by itself after a clear
  CHECK(r.shape_deg(35, 20, 90) == Status::kFaulted);
  CHECK(r.ctl.set_motion(0.1f, 0, 0) == Status::kFaulted);
  CHECK(r.ctl.clear() == Status::kFaulted);
  CHECK(r.ctl.state() == RobotState::kFault);
  r.in.hinge_invalid_mask = 0;
  for (int i = 0; i < 5; ++i) {
    r.cycle();
    CHECK(r.ctl.state() == RobotState::kFault);  // latched
    CHECK(r.all_zero());
  }
  CHECK(r.ctl.clear() == Status::kOk);
  CHECK(r.ctl.state() == RobotState::kIdle);
  CHECK(r.ctl.faults() == 0);
}

TEST_CASE("controller: transient faults (jump, overruns) clear at once; a missing Roboclaw persists") {
  Rig r;
  r.boot();
  r.in.hinge_jump_mask = 0x1;
  r.cycle();
  CHECK(r.ctl.state() == RobotState::kFault);
  CHECK((r.ctl.faults() & fault_mask(proto::FaultBit::kHinge1Implausible)) != 0);
  CHECK(r.ctl.clear() == Status::kOk);
  r.in.hinge_jump_mask = 0;
  r.in.roboclaw_missing_mask = 0x10;
  r.cycle();
  CHECK(r.ctl.state() == RobotState::kFault);
  CHECK((r.ctl.faults() & fault_mask(proto::FaultBit::kRoboclaw84Missing)) != 0);
  CHECK(r.ctl.clear() == Status::kFaulted);
  r.in.roboclaw_missing_mask = 0;
  r.in.overrun_fault = true;
  r.cycle();
  CHECK((r.ctl.faults() & kFaultOverrun) != 0);
  r.in.overrun_fault = false;
  r.cycle();
  CHECK(r.ctl.clear() == Status::kOk);
}

TEST_CASE("controller: ESTOP zeroes every wheel from any state and holds until cleared") {
  Rig r(45, 45, 180);
  r.boot();
  REQUIRE(r.ctl.set_motion(0.05f, 0, 0) == Status::kOk);
  REQUIRE(r.run_until(RobotState::kLocomoting, 3));
  r.cycle();
  REQUIRE_FALSE(r.all_zero());
  CHECK(r.ctl.estop() == Status::kOk);
  for (int i = 0; i < 5; ++i) {
    r.cycle();
    CHECK(r.ctl.state() == RobotState::kEstop);
    CHECK(r.all_zero());
  }
  CHECK(r.ctl.set_motion(0.05f, 0, 0) == Status::kFaulted);
  // A clear with a live persistent fault turns the e-stop into a FAULT.
  r.in.hinge_invalid_mask = 0x1;
  r.cycle();
  CHECK(r.ctl.clear() == Status::kFaulted);
  CHECK(r.ctl.state() == RobotState::kFault);
  r.in.hinge_invalid_mask = 0;
  r.cycle();
  CHECK(r.ctl.clear() == Status::kOk);
  CHECK(r.ctl.state() == RobotState::kIdle);
}

TEST_CASE("controller: host timeout stops motion (FAULT, zero wheels); idle ignores it") {
  Rig r(45, 45, 180);
  r.boot();
  r.in.host_timeout = true;
  r.cycle();
  CHECK(r.ctl.state() == RobotState::kIdle);  // no host needed to stand still
  r.in.host_timeout = false;
  REQUIRE(r.ctl.set_motion(0.05f, 0, 0.1f) == Status::kOk);
  REQUIRE(r.run_until(RobotState::kLocomoting, 3));
  r.cycle();
  REQUIRE_FALSE(r.all_zero());
  r.in.host_timeout = true;
  r.cycle();
  CHECK(r.ctl.state() == RobotState::kFault);
  CHECK((r.ctl.faults() & kFaultHostTimeout) != 0);
  CHECK(r.all_zero());
  CHECK(r.saw(ControllerEvent::kHostTimeout));
  r.in.host_timeout = false;  // the host is back (its clear is a valid frame)
  r.cycle();
  CHECK(r.ctl.clear() == Status::kOk);
  CHECK_FALSE(r.ctl.motion_pending());
}

TEST_CASE("controller: move_correct superposes the hinge correction on locomotion") {
  Rig r(45, 45, 180);
  r.set(kMoveCorrect, 1.0f);
  r.boot();
  REQUIRE(r.shape_deg(45, 45, 180) == Status::kOk);
  REQUIRE(r.run_until(RobotState::kIdle, 200));
  REQUIRE(r.ctl.set_motion(0.05f, 0.0f, 0.0f) == Status::kOk);
  REQUIRE(r.run_until(RobotState::kLocomoting, 3));
  r.in.theta_rad[1] += 2.0f * kDeg;  // a disturbance inside the hand-back threshold
  r.cycle(false);
  CHECK(r.ctl.state() == RobotState::kLocomoting);
  const float* rate = r.ctl.rate_cmd_rad_s();
  CHECK(rate[1] < 0.0f);  // pulls hinge 2 back
  Twist2 loco[kBlockCount], fix[kBlockCount], sum[kBlockCount];
  REQUIRE(locomotion_twists(r.ctl.config().geom, r.in.theta_rad, 0.05f, 0.0f, 0.0f, loco) == Status::kOk);
  REQUIRE(reconfiguration_twists(r.ctl.config().geom, r.in.theta_rad, rate, fix) == Status::kOk);
  REQUIRE(add_twists(loco, fix, sum) == Status::kOk);
  float expect[kWheelCount];
  REQUIRE(all_wheel_speeds(r.ctl.config().geom, sum, expect) == Status::kOk);
  for (uint8_t w = 0; w < kWheelCount; ++w) CHECK(r.out.wheel_rad_s[w] == doctest::Approx(expect[w]));
}

// ---------------------------------------------------------------- selector table

namespace {

struct SelectorRow {
  const char* name;
  std::function<void(Rig&)> arrange;  // bring the rig into the starting state
  std::function<Status(Rig&)> act;    // the stimulus
  Status status;                      // what the stimulus returns
  RobotState after;                   // state after the stimulus and one cycle
};

Status no_command(Rig&) { return Status::kOk; }

void idle(Rig& r) { r.boot(); }
void locomoting(Rig& r) {
  r.boot();
  REQUIRE(r.ctl.set_motion(0.05f, 0.0f, 0.0f) == Status::kOk);
  REQUIRE(r.run_until(RobotState::kLocomoting, 3));
}
void reconfiguring(Rig& r) {
  r.boot();
  REQUIRE(r.shape_deg(50, 45, 180) == Status::kOk);
  r.cycle(false);
}
// morph_moving = 1, moving in the rig's shape / and morphing to [60,30,150].
void locomoting_morph(Rig& r) {
  r.set(kMorphMoving, 1.0f);
  locomoting(r);
}
void morphing(Rig& r) {
  locomoting_morph(r);
  REQUIRE(r.shape_deg(60, 30, 150) == Status::kOk);
  r.cycle();
  REQUIRE(r.ctl.morphing());
}
void faulted(Rig& r) {
  r.boot();
  r.in.hinge_jump_mask = 1;
  r.cycle(false);
  r.in.hinge_jump_mask = 0;
  REQUIRE(r.ctl.state() == RobotState::kFault);
}

}  // namespace

TEST_CASE("controller: selector and state transitions (table)") {
  const SelectorRow rows[] = {
      {"BOOT refuses a shape", [](Rig&) {},
       [](Rig& r) { return r.shape_deg(45, 45, 180); }, Status::kBusy, RobotState::kIdle},
      {"IDLE + shape -> RECONFIGURING", idle,
       [](Rig& r) { return r.shape_deg(50, 45, 180); }, Status::kOk, RobotState::kReconfiguring},
      {"IDLE + motion, shape held -> LOCOMOTING", idle,
       [](Rig& r) { return r.ctl.set_motion(0.05f, 0, 0); }, Status::kOk, RobotState::kLocomoting},
      {"IDLE + motion out of range refused", idle,
       [](Rig& r) { return r.ctl.set_motion(0.5f, 0, 0); }, Status::kOutOfRange, RobotState::kIdle},
      {"IDLE + stop stays IDLE", idle, [](Rig& r) { return r.ctl.stop(); }, Status::kOk, RobotState::kIdle},
      {"RECONFIGURING + stop -> IDLE", reconfiguring,
       [](Rig& r) { return r.ctl.stop(); }, Status::kOk, RobotState::kIdle},
      {"RECONFIGURING + motion keeps reconfiguring first", reconfiguring,
       [](Rig& r) { return r.ctl.set_motion(0.05f, 0, 0); }, Status::kOk, RobotState::kReconfiguring},
      {"LOCOMOTING, error inside threshold stays", locomoting,
       [](Rig& r) { r.in.theta_rad[2] += 3.0f * kDeg; return Status::kOk; }, Status::kOk,
       RobotState::kLocomoting},
      {"LOCOMOTING, error past threshold hands back", locomoting,
       [](Rig& r) { r.in.theta_rad[2] += 5.0f * kDeg; return Status::kOk; }, Status::kOk,
       RobotState::kReconfiguring},
      {"LOCOMOTING + zero motion -> IDLE", locomoting,
       [](Rig& r) { return r.ctl.set_motion(0, 0, 0); }, Status::kOk, RobotState::kIdle},
      {"LOCOMOTING + new shape -> RECONFIGURING", locomoting,
       [](Rig& r) { return r.shape_deg(50, 45, 180); }, Status::kOk, RobotState::kReconfiguring},
      {"morph_moving: LOCOMOTING + new shape stays LOCOMOTING (morphs)", locomoting_morph,
       [](Rig& r) { return r.shape_deg(60, 30, 150); }, Status::kOk, RobotState::kLocomoting},
      {"morph_moving: LOCOMOTING + colliding shape refused, keeps moving", locomoting_morph,
       [](Rig& r) { return r.shape_deg(0, 180, 180); }, Status::kCollision, RobotState::kLocomoting},
      {"morph_moving: IDLE + shape -> RECONFIGURING as ever", [](Rig& r) { r.set(kMorphMoving, 1.0f); r.boot(); },
       [](Rig& r) { return r.shape_deg(50, 45, 180); }, Status::kOk, RobotState::kReconfiguring},
      {"morphing, error to the new target past threshold stays", morphing, no_command, Status::kOk,
       RobotState::kLocomoting},
      {"morphing + motion stays LOCOMOTING", morphing, [](Rig& r) { return r.ctl.set_motion(0.03f, 0, 0); },
       Status::kOk, RobotState::kLocomoting},
      {"morphing + zero motion -> IDLE", morphing, [](Rig& r) { return r.ctl.set_motion(0, 0, 0); },
       Status::kOk, RobotState::kIdle},
      {"morphing + stop -> IDLE", morphing, [](Rig& r) { return r.ctl.stop(); }, Status::kOk,
       RobotState::kIdle},
      {"morphing + estop -> ESTOP", morphing, [](Rig& r) { return r.ctl.estop(); }, Status::kOk,
       RobotState::kEstop},
      {"morphing + Roboclaw lost -> FAULT", morphing,
       [](Rig& r) { r.in.roboclaw_missing_mask = 1; return Status::kOk; }, Status::kOk, RobotState::kFault},
      {"morphing, off the checked line past threshold hands back", morphing,
       [](Rig& r) { r.in.theta_rad[1] += 8.0f * kDeg; return Status::kOk; }, Status::kOk,
       RobotState::kReconfiguring},
      {"LOCOMOTING + stop -> IDLE", locomoting, [](Rig& r) { return r.ctl.stop(); }, Status::kOk,
       RobotState::kIdle},
      {"LOCOMOTING + Roboclaw lost -> FAULT", locomoting,
       [](Rig& r) { r.in.roboclaw_missing_mask = 1; return Status::kOk; }, Status::kOk, RobotState::kFault},
      {"any + estop -> ESTOP", reconfiguring, [](Rig& r) { return r.ctl.estop(); }, Status::kOk,
       RobotState::kEstop},
      {"FAULT refuses motion", faulted, [](Rig& r) { return r.ctl.set_motion(0.05f, 0, 0); },
       Status::kFaulted, RobotState::kFault},
      {"FAULT + clear (cause gone) -> IDLE", faulted, [](Rig& r) { return r.ctl.clear(); }, Status::kOk,
       RobotState::kIdle},
      {"FAULT stays without a clear", faulted, no_command, Status::kOk, RobotState::kFault},
  };
  for (const SelectorRow& row : rows) {
    CAPTURE(row.name);
    Rig r(45, 45, 180);
    row.arrange(r);
    CHECK(row.act(r) == row.status);
    r.cycle(false);
    CHECK(r.ctl.state() == row.after);
    const bool still = row.after == RobotState::kIdle || row.after == RobotState::kFault ||
                       row.after == RobotState::kEstop || row.after == RobotState::kBoot;
    if (still) CHECK(r.all_zero());
  }
}

TEST_CASE("controller: after a hand-back it settles and resumes moving") {
  Rig r(45, 45, 180);
  r.boot();
  REQUIRE(r.ctl.set_motion(0.05f, 0.0f, 0.0f) == Status::kOk);
  REQUIRE(r.run_until(RobotState::kLocomoting, 3));
  r.in.theta_rad[0] += 6.0f * kDeg;
  r.cycle();
  CHECK(r.ctl.state() == RobotState::kReconfiguring);
  CHECK(r.saw(ControllerEvent::kHandBack));
  CHECK(r.ctl.rate_cmd_rad_s()[0] < 0.0f);
  CHECK(r.run_until(RobotState::kLocomoting, 500));
  CHECK(fabsf(r.in.theta_rad[0] - 45.0f * kDeg) <= r.ctl.config().settle_band_rad);
}
