// The hinge estimate between the encoder's steps (hinge_estimate.h), on a hinge whose truth is known:
// the encoder reads the centre of the 2 deg cell the truth is in, the wheels measure a rate.
#include <doctest/doctest.h>

#include <math.h>

#include "hinge_estimate.h"

using namespace htetro;

namespace {

constexpr float kDeg = kPi / 180.0f;
constexpr float kStep = 2.0f * kDeg;  // a coarse encoder (enc_cpr 180)
constexpr float kDt = 0.066f;

float reading_of(float truth_rad) { return roundf(truth_rad / kStep) * kStep; }

struct Hinge {
  HingeEstimateConfig config{kStep};
  HingeEstimate estimate;
  float truth[kHingeCount] = {10 * kDeg, 31 * kDeg, 90 * kDeg};
  float reading[kHingeCount] = {};
  float previous[kHingeCount] = {};
  Hinge() {
    for (uint8_t h = 0; h < kHingeCount; ++h) reading[h] = previous[h] = reading_of(truth[h]);
  }
  // The truth moves by (measured + unseen) dt; the wheels report `measured`.
  void step(const float measured[kHingeCount], const float unseen[kHingeCount], uint8_t mask = 0x7) {
    for (uint8_t h = 0; h < kHingeCount; ++h) {
      truth[h] += (measured[h] + unseen[h]) * kDt;
      previous[h] = reading[h];
      reading[h] = reading_of(truth[h]);
    }
    estimate.update(config, reading, previous, measured, mask, kDt);
  }
};

}  // namespace

TEST_CASE("hinge estimate: without a measured rate it is the reading") {
  Hinge g;
  const float rate[kHingeCount] = {0.05f, -0.05f, 0.02f};
  const float none[kHingeCount] = {0, 0, 0};
  for (int i = 0; i < 20; ++i) {
    g.step(rate, none, 0x5);  // hinge 2's block left out of the chain fit
    CHECK(g.estimate.angle_rad()[1] == g.reading[1]);
    CHECK_FALSE(g.estimate.known(1));
    CHECK(g.estimate.ahead_rad(1, rate[1], kDt) == g.reading[1]);
  }
  CHECK(g.estimate.known(0));
}

TEST_CASE("hinge estimate: between steps it follows the wheels, inside the cell the encoder reads") {
  Hinge g;
  const float none[kHingeCount] = {0, 0, 0};
  float worst_reading = 0.0f;
  float worst_estimate = 0.0f;
  for (int i = 0; i < 600; ++i) {
    // A hinge swinging a few degrees and back at up to 3 deg/s, measured exactly.
    const float rate[kHingeCount] = {3 * kDeg * sinf(0.05f * i), -2 * kDeg * cosf(0.03f * i), 0.0f};
    g.step(rate, none);
    for (uint8_t h = 0; h < kHingeCount; ++h) {
      CHECK(fabsf(g.estimate.angle_rad()[h] - g.reading[h]) <= 0.5f * kStep + 1e-6f);
      if (i > 60) {  // each hinge has crossed an edge: its place was known there
        worst_reading = fmaxf(worst_reading, fabsf(g.reading[h] - g.truth[h]));
        worst_estimate = fmaxf(worst_estimate, fabsf(g.estimate.angle_rad()[h] - g.truth[h]));
      }
    }
  }
  CHECK(worst_reading > 0.9f * kDeg);     // the reading is up to half a step off
  CHECK(worst_estimate < 0.25f * kDeg);   // the estimate a small part of it
}

TEST_CASE("hinge estimate: a drift the wheels do not see shows at the cell's edges, never past them") {
  // The floor pulls the hinges at 0.5 deg/s while the wheels report nothing (a gain error under
  // locomotion): the estimate stands while the hinge creeps, never leaves the cell the encoder reads,
  // and is put at the edge the hinge crossed when it crosses.
  Hinge g;
  const float zero[kHingeCount] = {0, 0, 0};
  const float pull[kHingeCount] = {0.5f * kDeg, -0.5f * kDeg, 0.0f};
  int crossings = 0;
  for (int i = 0; i < 900; ++i) {  // 60 s
    g.step(zero, pull);
    for (uint8_t h = 0; h < kHingeCount; ++h) {
      CHECK(fabsf(g.estimate.angle_rad()[h] - g.reading[h]) <= 0.5f * kStep + 1e-6f);
    }
    if (i > 0 && g.reading[0] != g.previous[0]) {
      ++crossings;
      CHECK(fabsf(g.estimate.angle_rad()[0] - g.truth[0]) < 0.05f * kDeg);  // at a crossing: to the edge
    }
  }
  CHECK(crossings >= 14);  // 30 deg in 2 deg steps
}

TEST_CASE("hinge estimate: a crossing puts the estimate at the new cell's edge, not deep inside it") {
  Hinge g;
  // The wheels say the hinge stands; it creeps over the edge at 11 deg (cell 10 deg ends at 11).
  g.truth[0] = 10.99f * kDeg;
  g.reading[0] = g.previous[0] = reading_of(g.truth[0]);
  const float zero[kHingeCount] = {0, 0, 0};
  const float creep[kHingeCount] = {0.2f * kDeg, 0, 0};
  g.step(zero, zero);  // known from here on, at the reading (10 deg)
  g.step(zero, creep);
  REQUIRE(g.reading[0] == doctest::Approx(12 * kDeg));
  CHECK(g.estimate.angle_rad()[0] == doctest::Approx(11 * kDeg).epsilon(1e-4));
}
