// What the controller reports about a reconfiguration: the Settled event's duration.
#include <doctest/doctest.h>

#include "support_controller.h"

using namespace htetro;

namespace {

// Cycles until the controller leaves RECONFIGURING; the Settled detail of that run.
int run_to_settled(test::ControllerRig& r, uint32_t* settled_cycles) {
  int cycles = 0;
  const size_t first_new = r.events.size();
  while (r.ctl.state() == RobotState::kReconfiguring && cycles < 20000) {
    r.cycle();
    ++cycles;
  }
  *settled_cycles = 0;
  for (size_t i = first_new; i < r.events.size(); ++i) {
    if (r.events[i].event == ControllerEvent::kSettled) *settled_cycles = r.events[i].detail;
  }
  return cycles;
}

}  // namespace

TEST_CASE("controller: Settled reports the cycles since the last target, also after a re-target") {
  // Issue 9 item 8: set_shape while RECONFIGURING re-entered the same state, enter() returned early,
  // and the Settled duration still counted from the first target.
  for (bool simultaneous : {false, true}) {
    CAPTURE(simultaneous);
    test::ControllerRig r(10, 20, 30);
    r.set(kSimultaneous, simultaneous ? 1.0f : 0.0f);
    r.cycle(false);
    REQUIRE(r.ctl.state() == RobotState::kIdle);
    uint32_t settled = 0;
    REQUIRE(r.shape_deg(20, 30, 40) == Status::kOk);
    const int straight = run_to_settled(r, &settled);
    CHECK(settled == static_cast<uint32_t>(straight));  // a plain run: the count is its length

    REQUIRE(r.shape_deg(10, 20, 30) == Status::kOk);
    for (int i = 0; i < 20; ++i) r.cycle();
    REQUIRE(r.ctl.state() == RobotState::kReconfiguring);
    REQUIRE(r.shape_deg(15, 25, 35) == Status::kOk);  // re-target half-way
    const int after = run_to_settled(r, &settled);
    REQUIRE(r.ctl.state() == RobotState::kIdle);
    CHECK(settled == static_cast<uint32_t>(after));
  }
}
