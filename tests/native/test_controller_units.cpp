// The controller's small units on their own: the chain cache gives what a fresh
// evaluation gives whatever was asked before, and the morph's off-path measure.
#include <doctest/doctest.h>

#include <math.h>
#include <string.h>

#include "chain_cache.h"
#include "config.h"
#include "kinematics.h"
#include "morph.h"
#include "path.h"
#include "reference.h"

using namespace htetro;

namespace {

constexpr float kDeg = kPi / 180.0f;

ControllerConfig default_config() {
  Params params;
  ControllerConfig config;
  REQUIRE(make_controller_config(params, config));
  return config;
}

void fresh_unit_wheels(const ControllerConfig& config, const float theta_rad[kHingeCount],
                       const float dir[kHingeCount], float out_rad_s[kWheelCount]) {
  ChainPoses chain{};
  REQUIRE(chain_poses(config.geom, theta_rad, &chain) == Status::kOk);
  REQUIRE(chain_wheel_speeds(config.geom, config.wheel_factors, chain, dir, nullptr, out_rad_s) == Status::kOk);
}

}  // namespace

TEST_CASE("the chain cache's unit wheels are made again when the chain or the direction changes") {
  const ControllerConfig config = default_config();
  const float a_rad[kHingeCount] = {80 * kDeg, 22 * kDeg, 64 * kDeg};
  const float b_rad[kHingeCount] = {35 * kDeg, 20 * kDeg, 90 * kDeg};
  const float dir1[kHingeCount] = {1.0f, -0.5f, 0.25f};
  const float dir2[kHingeCount] = {-0.2f, 1.0f, 0.0f};
  ChainCache cache;
  float want[kWheelCount];
  // Each step asks after a different one: a stale answer would be the one before.
  const struct {
    const float* at;
    const float* dir;
  } steps[] = {{a_rad, dir1}, {a_rad, dir2}, {b_rad, dir2}, {b_rad, dir1}, {a_rad, dir1}};
  for (const auto& step : steps) {
    REQUIRE(cache.walk(config.geom, step.at));
    CHECK(cache.at(step.at) == &cache.poses());
    CHECK(cache.at(step.at == a_rad ? b_rad : a_rad) == nullptr);
    const UnitWheels* unit = cache.unit_wheels(config, step.dir);
    REQUIRE(unit != nullptr);
    fresh_unit_wheels(config, step.at, step.dir, want);
    CHECK(memcmp(unit->rad_s, want, sizeof want) == 0);
    float largest = 0.0f;
    for (float w : want) largest = fmaxf(largest, fabsf(w));
    CHECK(unit->largest_rad_s == largest);
    CHECK(unit->unloaded_rad_s == doctest::Approx(config.wheel_limit_rad_s / largest));
  }
  cache.invalidate();
  CHECK(cache.at(a_rad) == nullptr);
}

TEST_CASE("a morph hands back at the first hinge farther than the band from its checked leg") {
  const float start_rad[kHingeCount] = {80 * kDeg, 22 * kDeg, 64 * kDeg};
  const float target_rad[kHingeCount] = {35 * kDeg, 20 * kDeg, 90 * kDeg};
  PathConfig path_config;
  PathCheck path;
  path.start(start_rad, target_rad, path_config, PathMode::kStraightOnly);
  Reference ref;
  ref.start(path);
  const float band = 4 * kDeg;
  float on_line[kHingeCount];
  for (uint8_t h = 0; h < kHingeCount; ++h) on_line[h] = start_rad[h] + 0.3f * (target_rad[h] - start_rad[h]);
  CHECK(off_path_hinge(ref, on_line, band) == kHingeCount);
  CHECK(off_path_hinge(ref, start_rad, band) == kHingeCount);
  CHECK(off_path_hinge(ref, target_rad, band) == kHingeCount);
  float off[kHingeCount] = {on_line[0], on_line[1] + 6 * kDeg, on_line[2] - 6 * kDeg};
  CHECK(off_path_hinge(ref, off, band) == 1);  // hinge 0 stays within it (~3 deg), hinge 1 is past it
  // Past the target along the line: measured from the segment's end, not the line.
  float beyond[kHingeCount];
  for (uint8_t h = 0; h < kHingeCount; ++h) beyond[h] = target_rad[h] + 0.3f * (target_rad[h] - start_rad[h]);
  CHECK(off_path_hinge(ref, beyond, band) == 0);  // hinge 1 moved 45 deg: 13.5 deg past
}
