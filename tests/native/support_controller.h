// The controller test rig shared by the controller and morph-while-moving tests: a
// Controller with its parameters and an ideal hinge plant (each cycle the hinges move
// by the commanded rate times dt, what perfect wheels would do), and the events it
// raised.
#pragma once

#include <doctest/doctest.h>

#include <stdint.h>

#include <vector>

#include "controller.h"

namespace htetro {
namespace test {

struct ControllerRig {
  static constexpr float kRigDeg = kPi / 180.0f;

  Params params;
  Controller ctl;
  ControllerInput in;
  ControllerOutput out{};
  std::vector<EventRecord> events;

  // The paper's controller unless asked: most of the state machine's rows are
  // the paper's; the fast controller's own tests pass kFast.
  explicit ControllerRig(float t1_deg = 0, float t2_deg = 0, float t3_deg = 0,
                         ControllerKind kind = ControllerKind::kPaper) {
    in.theta_rad[0] = t1_deg * kRigDeg;
    in.theta_rad[1] = t2_deg * kRigDeg;
    in.theta_rad[2] = t3_deg * kRigDeg;
    REQUIRE(params.set(kController, static_cast<float>(kind)) == Status::kOk);
    ctl.configure(params);
  }
  void set(ParamId id, float v) {
    REQUIRE(params.set(id, v) == Status::kOk);
    ctl.configure(params);
  }
  void cycle(bool move_plant = true) {
    ctl.cycle(in, out);
    if (move_plant) {
      for (uint8_t h = 0; h < kHingeCount; ++h) in.theta_rad[h] += ctl.rate_cmd_rad_s()[h] * ctl.config().dt_s;
    }
    EventRecord e;
    while (ctl.pop_event(e)) events.push_back(e);
  }
  Status shape_deg(float a, float b, float c, uint16_t inline_samples = 2000) {
    const float t[3] = {a * kRigDeg, b * kRigDeg, c * kRigDeg};
    return ctl.set_shape(t, inline_samples);
  }
  bool saw(ControllerEvent e) const { return count(e) > 0; }
  int count(ControllerEvent ev) const {
    int n = 0;
    for (const EventRecord& r : events) n += r.event == ev ? 1 : 0;
    return n;
  }
};

}  // namespace test
}  // namespace htetro
