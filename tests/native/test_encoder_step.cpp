// The encoder step monitor: a coarse encoder's readings found as such, a fine
// one's at once, the wrap of the revolution, and a reset for new counts.
#include <doctest/doctest.h>

#include "encoder_step.h"
#include "hinge_estimate.h"

using namespace htetro;

TEST_CASE("a 2 deg encoder read as a 360-count one is found after enough changes, once") {
  EncoderStepMonitor m;
  m.reset(360);
  uint32_t counts = 100;
  m.observe(1, counts);
  for (uint8_t k = 0; k < EncoderStepMonitor::kChangesToDecide; ++k) {
    CHECK(m.step_counts(1) == 0);  // undecided
    CHECK(m.take_new_mismatches() == 0);
    counts += (k % 3 == 0) ? 4u : 2u;  // changes of 2 and 4 counts: a step of 2
    m.observe(1, counts);
    m.observe(1, counts);              // the same reading again changes nothing
  }
  CHECK(m.step_counts(1) == 2);
  CHECK(m.take_new_mismatches() == 0x2);
  CHECK(m.take_new_mismatches() == 0);  // reported once
  CHECK(m.step_counts(0) == 0);         // the others never moved
}

TEST_CASE("one change of a single count settles an encoder as told") {
  EncoderStepMonitor m;
  m.reset(360);
  m.observe(0, 10);
  m.observe(0, 12);
  m.observe(0, 13);
  CHECK(m.step_counts(0) == 1);
  for (uint32_t c = 15; c < 60; c += 2) m.observe(0, c);  // even steps later do not undo it
  CHECK(m.step_counts(0) == 1);
  CHECK(m.take_new_mismatches() == 0);
}

TEST_CASE("the change across the revolution's end is the short one") {
  EncoderStepMonitor m;
  m.reset(360);
  const uint32_t readings[] = {356, 358, 0, 2, 358, 354, 0, 4, 6, 2};  // a 2-count step through 0
  for (uint32_t c : readings) m.observe(2, c);
  CHECK(m.step_counts(2) == 2);
  m.reset(720);  // counts of another size: start again
  CHECK(m.step_counts(2) == 0);
  m.observe(2, 700);  // out of range for 360 no longer
  m.observe(2, 703);
  CHECK(m.step_counts(2) == 0);
}

TEST_CASE("readings outside the revolution are not counted") {
  EncoderStepMonitor m;
  m.reset(360);
  m.observe(0, 10);
  m.observe(0, 400);
  m.observe(0, 11);
  CHECK(m.step_counts(0) == 1);  // 10 -> 11: the 400 was ignored
}

TEST_CASE("the estimate of a hinge with a measured step stays in that step's cell") {
  constexpr float kDeg = kPi / 180.0f;
  HingeEstimateConfig config{1.0f * kDeg};
  config.measured_step_rad[0] = 2.0f * kDeg;  // hinge 0's readings step by 2 deg
  HingeEstimate estimate;
  const float reading[kHingeCount] = {40 * kDeg, 40 * kDeg, 40 * kDeg};
  const float rate[kHingeCount] = {0.2f, 0.2f, 0.2f};  // the wheels say the hinges move on
  for (int k = 0; k < 20; ++k) estimate.update(config, reading, reading, rate, 0x7, 0.066f);
  // The reading has not changed: the hinge is still in its cell, at its far edge by now.
  CHECK(estimate.angle_rad()[0] == doctest::Approx(41 * kDeg));
  CHECK(estimate.angle_rad()[1] == doctest::Approx(40.5f * kDeg));
}
