// The planner's candidate order (path.h): shortest first by path_length(), the direct line always
// first, a candidate with a leg that does not move skipped. PathCheck works the lengths out from
// the hinge sets its legs move; this pins that it tries the candidates exactly in the order the
// plain corner-by-corner path_length() gives, on shapes where detours are needed.
#include <doctest/doctest.h>

#include <math.h>

#include <algorithm>
#include <random>
#include <vector>

#include "config.h"
#include "constants.h"
#include "controller.h"
#include "params.h"
#include "path.h"

using namespace htetro;

namespace {

// The 13 candidates as path.h lists them: the direct line, the six corners, the six orders.
std::vector<PathPlan> all_candidates() {
  std::vector<PathPlan> out(1);
  for (uint8_t corner = 1; corner <= 6; ++corner) {
    PathPlan p;
    p.legs = 2;
    p.corner[0] = corner;
    p.corner[1] = kCornerTarget;
    out.push_back(p);
  }
  const uint8_t orders[6][3] = {{0, 1, 2}, {0, 2, 1}, {1, 0, 2}, {1, 2, 0}, {2, 0, 1}, {2, 1, 0}};
  for (const auto& o : orders) {
    PathPlan p;
    p.legs = 3;
    p.corner[0] = static_cast<uint8_t>(1u << o[0]);
    p.corner[1] = static_cast<uint8_t>((1u << o[0]) | (1u << o[1]));
    p.corner[2] = kCornerTarget;
    out.push_back(p);
  }
  return out;
}

// The order the planner must follow, from the reference definition: every leg moves (but the
// direct line), then by path_length, ties in list order.
std::vector<PathPlan> expected_order(const float a[3], const float b[3]) {
  std::vector<PathPlan> all = all_candidates();
  std::vector<PathPlan> kept;
  for (size_t k = 0; k < all.size(); ++k) {
    bool moves = true;
    float from[3];
    float to[3];
    path_corner(a, b, kCornerStart, from);
    for (uint8_t l = 0; l < all[k].legs && k != 0; ++l) {
      path_corner(a, b, all[k].corner[l], to);
      float m = 0.0f;
      for (int h = 0; h < 3; ++h) m = fmaxf(m, fabsf(to[h] - from[h]));
      moves = moves && m > 0.0f;
      for (int h = 0; h < 3; ++h) from[h] = to[h];
    }
    if (moves) kept.push_back(all[k]);
  }
  std::stable_sort(kept.begin(), kept.end(), [&](const PathPlan& x, const PathPlan& y) {
    return path_length(a, b, x) < path_length(a, b, y);
  });
  return kept;
}

bool same_plan(const PathPlan& x, const PathPlan& y) {
  if (x.legs != y.legs) return false;
  for (uint8_t l = 0; l < x.legs; ++l) {
    if (x.corner[l] != y.corner[l]) return false;
  }
  return true;
}

}  // namespace

TEST_CASE("path: candidates are tried shortest first, as path_length() orders them") {
  ControllerConfig cfg;
  Params p;
  REQUIRE(make_controller_config(p, cfg));
  std::mt19937 rng(20261215);
  // 15 deg steps inside the hinge window
  const float step = 15.0f * kPi / 180.0f;
  std::uniform_int_distribution<int> grid(static_cast<int>(ceilf(cfg.theta_min_rad / step)),
                                          static_cast<int>(floorf(cfg.theta_max_rad / step)));
  int detours = 0;
  int refused = 0;
  int checked = 0;
  for (int trial = 0; trial < 200000 && detours < 40; ++trial) {
    float a[3];
    float b[3];
    for (int h = 0; h < 3; ++h) {
      a[h] = static_cast<float>(grid(rng)) * step;
      b[h] = static_cast<float>(grid(rng)) * step;
    }
    bool hit_a = true;
    bool hit_b = true;
    if (collides(cfg.geom, a, &hit_a) != Status::kOk || hit_a) continue;
    if (collides(cfg.geom, b, &hit_b) != Status::kOk || hit_b) continue;
    PathCheck check;
    check.start(a, b, cfg.path, PathMode::kPlanned);
    const std::vector<PathPlan> order = expected_order(a, b);
    REQUIRE(!order.empty());
    CHECK(same_plan(check.plan(), order[0]));  // the direct line, set up at once
    const Status s = check.advance(cfg.geom, cfg.path, 60000);
    REQUIRE_FALSE(check.running());
    ++checked;
    if (s != Status::kOk) {
      ++refused;
      continue;
    }
    REQUIRE(check.candidates_tried() >= 1);
    REQUIRE(check.candidates_tried() <= order.size());
    CHECK(same_plan(check.plan(), order[check.candidates_tried() - 1u]));
    if (check.candidates_tried() > 1) ++detours;
  }
  MESSAGE("pairs checked " << checked << ", detours " << detours << ", refused " << refused);
  CHECK(detours >= 5);  // the test saw the planner go past the direct line
}
