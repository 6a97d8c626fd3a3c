// The path check's clearance (path.h): the shared vectors of tools/gen_path_vectors.py (the Python
// reference's rule, which the host's planner also reads through htetro.native), and the rule itself.
#include <doctest/doctest.h>

#include <math.h>

#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "config.h"
#include "path.h"
#include "support_random.h"
#include "support_vectors.h"

using namespace htetro;

namespace {

constexpr float kDeg = kPi / 180.0f;
constexpr const char* kVectorFile = "tests/vectors/path_clearance.json";

nlohmann::json header() { return test::vector_header(kVectorFile); }

std::vector<nlohmann::json> vectors(const char* kind) { return test::vectors_of_kind(kVectorFile, kind); }

void to_rad(const nlohmann::json& deg, float out[kHingeCount]) {
  const std::vector<double> d = deg;
  for (uint8_t h = 0; h < kHingeCount; ++h) out[h] = static_cast<float>(d[h]) * kDeg;
}

// The firmware's answer for a shape change: the corners, or empty when refused.
std::vector<int> firmware_plan(const float a[kHingeCount], const float b[kHingeCount], float clearance_m,
                               PathMode mode, bool* refused) {
  Params p;
  REQUIRE(p.set(kPathMarginM, clearance_m) == Status::kOk);
  ControllerConfig cfg;
  REQUIRE(make_controller_config(p, cfg));
  bool hit = false;
  REQUIRE(collides(cfg.geom, b, &hit) == Status::kOk);
  *refused = hit;
  if (hit) return {};
  PathCheck check;
  check.start(a, b, cfg.path, mode);
  const Status s = check.advance(cfg.geom, cfg.path, 60000);
  REQUIRE_FALSE(check.running());
  *refused = s == Status::kCollision;
  std::vector<int> corners;
  for (uint8_t l = 0; l < check.plan().legs && !*refused; ++l) corners.push_back(check.plan().corner[l]);
  return corners;
}

}  // namespace

TEST_CASE("path clearance: the table's default and the tolerance are the vectors'") {
  const nlohmann::json h = header();
  ParamInfo row;
  REQUIRE(param_info(kPathMarginM, row));
  CHECK(row.def == doctest::Approx(static_cast<double>(h["default_clearance_m"])));
  CHECK(row.min == 0.0f);
  CHECK(kCollisionTolerance_m == doctest::Approx(static_cast<double>(h["tolerance_m"])));
  Params p;
  CHECK(p.get(kPathStepRad) == doctest::Approx(static_cast<double>(h["path_step_rad"])));
}

TEST_CASE("path clearance: pair gaps are the reference's") {
  const Geometry geom;
  for (const nlohmann::json& v : vectors("gaps")) {
    CAPTURE(v.dump());
    float theta[kHingeCount];
    to_rad(v["theta_deg"], theta);
    float gaps[kCollisionPairs];
    REQUIRE(pair_gaps(geom, theta, gaps) == Status::kOk);
    const std::vector<double> want = v["gaps_m"];
    for (uint8_t k = 0; k < kCollisionPairs; ++k) CHECK(gaps[k] == doctest::Approx(want[k]).scale(1.0).epsilon(2e-6));
  }
}

TEST_CASE("path clearance: the firmware takes the reference's path, or refuses as it does") {
  int refused_count = 0, detours = 0;
  for (const nlohmann::json& v : vectors("plan")) {
    CAPTURE(v.dump());
    float a[kHingeCount], b[kHingeCount];
    to_rad(v["start_deg"], a);
    to_rad(v["target_deg"], b);
    const std::string mode_name = v["mode"];
    const PathMode mode = mode_name == "planned" ? PathMode::kPlanned
                          : mode_name == "straight" ? PathMode::kStraightOnly : PathMode::kHingeByHinge;
    if (mode == PathMode::kHingeByHinge) REQUIRE(v["order"] == nlohmann::json::array({0, 1, 2}));
    bool refused = false;
    const std::vector<int> corners =
        firmware_plan(a, b, static_cast<float>(static_cast<double>(v["clearance_m"])), mode, &refused);
    if (v["corners"].is_null()) {
      CHECK(refused);
      ++refused_count;
      continue;
    }
    REQUIRE_FALSE(refused);
    const std::vector<int> want = v["corners"];
    CHECK(corners == want);
    detours += mode == PathMode::kPlanned && want.size() > 1;
  }
  CHECK(refused_count > 0);  // the file holds refusals and detours, not only direct lines
  CHECK(detours > 0);
}

TEST_CASE("path clearance: every tetromino is reachable from I and from every other by the fast path") {
  // Every tetromino but I has blocks touching (O three pairs): the margin applies only to pairs that do
  // not touch where a leg starts or ends, so none of them is refused, at the default or a 5 cm margin.
  const float shapes[7][kHingeCount] = {{0, 0, 0}, {0, 0, 180}, {0, 90, 180}, {0, 180, 0},
                                        {90, 180, 90}, {180, 90, 180}, {180, 180, 90}};
  for (const float margin_m : {0.01f, 0.05f}) {
    for (const auto& from : shapes) {
      for (const auto& to : shapes) {
        float a[kHingeCount], b[kHingeCount];
        for (uint8_t h = 0; h < kHingeCount; ++h) {
          a[h] = from[h] * kDeg;
          b[h] = to[h] * kDeg;
        }
        CAPTURE(margin_m);
        CAPTURE(from[0]);
        CAPTURE(from[1]);
        CAPTURE(from[2]);
        CAPTURE(to[0]);
        CAPTURE(to[1]);
        CAPTURE(to[2]);
        bool refused = true;
        firmware_plan(a, b, margin_m, PathMode::kPlanned, &refused);
        CHECK_FALSE(refused);
      }
    }
  }
}

TEST_CASE("path clearance: a pair grazing mid-leg is refused, the same pair touching at the target is not") {
  const Geometry geom;
  // [90,180,90] (Z): pairs (1,4) and (2,4) touch. Taken as a path sample with no exemption it is too close
  // at any margin; exempting those pairs (they touch at this stop) leaves only overlap to refuse.
  const float z[kHingeCount] = {90 * kDeg, 180 * kDeg, 90 * kDeg};
  bool hit = false;
  REQUIRE(too_close(geom, z, 0.01f, 0, &hit) == Status::kOk);
  CHECK(hit);
  REQUIRE(too_close(geom, z, 0.01f, 0x6, &hit) == Status::kOk);
  CHECK_FALSE(hit);
  REQUIRE(too_close(geom, z, 0.0f, 0, &hit) == Status::kOk);  // margin 0: overlap only, as collides()
  CHECK_FALSE(hit);
  // A shape 1 deg short of Z on hinge 2: the pairs are 0.4-4 mm apart, under 1 cm, over 0.
  const float near_z[kHingeCount] = {90 * kDeg, 179 * kDeg, 90 * kDeg};
  float gaps[kCollisionPairs];
  REQUIRE(pair_gaps(geom, near_z, gaps) == Status::kOk);
  CHECK(gaps[2] > 0.0f);
  CHECK(gaps[2] < 0.01f);
  REQUIRE(too_close(geom, near_z, 0.01f, 0, &hit) == Status::kOk);
  CHECK(hit);
  REQUIRE(too_close(geom, near_z, gaps[2] * 0.5f, 0x1, &hit) == Status::kOk);
  CHECK_FALSE(hit);
}

TEST_CASE("path clearance: a margin of 0 checks what collides() checks, sample for sample") {
  const Geometry geom;
  Lcg rng{12345u};
  auto next = [&rng]() { return rng.uniform(0.0f, 1.0f); };
  int hits = 0;
  for (int i = 0; i < 20000; ++i) {
    const float theta[kHingeCount] = {next() * kPi, next() * kPi, next() * kPi};
    bool a = false, b = false;
    REQUIRE(collides(geom, theta, &a) == Status::kOk);
    REQUIRE(too_close(geom, theta, 0.0f, static_cast<uint8_t>(i & 7), &b) == Status::kOk);
    CHECK(a == b);
    hits += a;
  }
  CHECK(hits > 1000);
}
