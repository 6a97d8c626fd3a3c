// The kinematic core against the golden vectors of the Python reference
// (tests/vectors/kinematics_golden.json, made by tools/gen_kinematics_vectors.py)
// plus behaviour the controller relies on.
//
// Tolerance. Inputs in the file are float32 values, so the core and the
// reference start from the same numbers; the reference then computes in double.
// The core's float error is a few ulp of the largest magnitude involved:
// headings reach 3 pi (ulp 2.4e-7 rad) and are carried through three
// transforms with lever arms below 1 m, twists and wheel speeds are sums of
// terms no larger than the case's biggest output. So each case is compared
// norm-wise: |got - want| <= 2e-5 * (1 + max |want|), i.e. about 170 float
// epsilons of the case's scale. That leaves a wide margin for rounding yet is
// 1000x smaller than any modelling slip (a missing frame rotation, a wrong sign,
// a wrong lever arm all err by 1e-2 or more). QPPS and collision are exact.
#include <doctest/doctest.h>

#include <math.h>
#include <stdlib.h>

#include <fstream>
#include <string>
#include <vector>

#include "kinematics.h"

using namespace htetro;

namespace {

constexpr float kRelTol = 2e-5f;
constexpr float kSentinel = -12345.0f;

struct GoldenCase {
  int line = 0;
  std::string kind;
  std::vector<double> geom, in, out;
  int status = -1;
};

// The numbers of the JSON array that follows "key": on this line.
bool read_array(const std::string& line, const char* key, std::vector<double>* out) {
  const std::string tag = std::string("\"") + key + "\": [";
  size_t pos = line.find(tag);
  if (pos == std::string::npos) return false;
  const char* p = line.c_str() + pos + tag.size();
  out->clear();
  while (*p != ']' && *p != '\0') {
    char* end = nullptr;
    out->push_back(strtod(p, &end));  // strtod also reads NaN and Infinity
    if (end == p) return false;
    p = end;
    while (*p == ',' || *p == ' ') ++p;
  }
  return *p == ']';
}

std::vector<GoldenCase> load_golden() {
  std::ifstream file(HTETRO_SOURCE_DIR "/tests/vectors/kinematics_golden.json");
  std::vector<GoldenCase> cases;
  std::string line;
  int number = 0;
  while (std::getline(file, line)) {
    ++number;
    const size_t kind_at = line.find("{\"kind\": \"");
    if (kind_at == std::string::npos) continue;
    GoldenCase c;
    c.line = number;
    const size_t start = kind_at + 10;
    c.kind = line.substr(start, line.find('"', start) - start);
    const size_t status_at = line.find("\"status\": ");
    if (status_at != std::string::npos) c.status = atoi(line.c_str() + status_at + 10);
    const bool ok = read_array(line, "geom", &c.geom) && read_array(line, "in", &c.in) &&
                    read_array(line, "out", &c.out) && c.geom.size() == 6 && status_at != std::string::npos;
    REQUIRE_MESSAGE(ok, "unreadable golden line " << number);
    cases.push_back(c);
  }
  return cases;
}

Geometry geometry_of(const std::vector<double>& g) {
  Geometry geom;
  geom.block_size_m = static_cast<float>(g[0]);
  for (int j = 0; j < 3; ++j) geom.hinge_side[j] = static_cast<int8_t>(g[1 + j]);
  geom.wheel_radius_m = static_cast<float>(g[4]);
  geom.wheel_distance_m = static_cast<float>(g[5]);
  return geom;
}

void to_floats(const std::vector<double>& v, size_t from, size_t count, float* out) {
  for (size_t k = 0; k < count; ++k) out[k] = static_cast<float>(v[from + k]);
}

// Runs one golden case through the core: status, and the outputs flattened.
Status run_case(const GoldenCase& c, std::vector<double>* got) {
  const Geometry geom = geometry_of(c.geom);
  float in[17] = {};
  to_floats(c.in, 0, c.in.size() < 17 ? c.in.size() : 17, in);
  float out[17];
  for (float& x : out) x = kSentinel;
  Status status = Status::kOk;
  size_t n = 0;
  if (c.kind == "poses") {
    Pose2 p[4];
    status = block_poses(geom, in, p);
    for (int i = 0; i < 4 && status == Status::kOk; ++i) {
      out[n++] = p[i].x_m, out[n++] = p[i].y_m, out[n++] = p[i].heading_rad;
    }
  } else if (c.kind == "hinges") {
    float h[3][2];
    status = hinge_points(geom, in, h);
    for (int j = 0; j < 3 && status == Status::kOk; ++j) out[n++] = h[j][0], out[n++] = h[j][1];
  } else if (c.kind == "lkm" || c.kind == "rkm") {
    Twist2 t[4];
    status = c.kind == "lkm" ? locomotion_twists(geom, in, in[3], in[4], in[5], t)
                             : reconfiguration_twists(geom, in, in + 3, t);
    for (int i = 0; i < 4 && status == Status::kOk; ++i) {
      out[n++] = t[i].vx_m_s, out[n++] = t[i].vy_m_s, out[n++] = t[i].omega_rad_s;
    }
  } else if (c.kind == "bkm") {
    status = wheel_speeds(geom, Twist2{in[0], in[1], in[2]}, out);
    n = status == Status::kOk ? 4 : 0;
  } else if (c.kind == "collide") {
    bool hit = false;
    status = collides(geom, in, &hit);
    if (status == Status::kOk) out[n++] = hit ? 1.0f : 0.0f;
  } else if (c.kind == "qpps") {
    // Kept as an integer: a float could not hold INT32_MAX exactly.
    got->assign(1, wheel_rad_s_to_qpps(in[0], in[1], static_cast<int8_t>(in[2])));
    return status;
  } else if (c.kind == "scale") {
    const float factor = scale_to_limit(in, in[16]);
    for (int k = 0; k < 16; ++k) out[n++] = in[k];
    out[n++] = factor;
  } else {
    FAIL("unknown kind " << c.kind);
  }
  got->assign(out, out + n);
  return status;
}

double scale_of(const std::vector<double>& v) {
  double m = 0.0;
  for (double x : v) m = fabs(x) > m ? fabs(x) : m;
  return m;
}

// A block's twist (given in its own frame) expressed in frame 1.
Twist2 in_frame1(const Twist2& t, float heading_rad) {
  const float c = cosf(heading_rad), s = sinf(heading_rad);
  return Twist2{c * t.vx_m_s - s * t.vy_m_s, s * t.vx_m_s + c * t.vy_m_s, t.omega_rad_s};
}

const float kPiF = 3.14159265f;

}  // namespace

TEST_CASE("kinematics: the core matches every golden vector of the Python reference") {
  const std::vector<GoldenCase> cases = load_golden();
  REQUIRE(cases.size() > 300);
  int checked = 0;
  for (const GoldenCase& c : cases) {
    CAPTURE(c.line);
    CAPTURE(c.kind);
    std::vector<double> got;
    const Status status = run_case(c, &got);
    REQUIRE(static_cast<int>(status) == c.status);
    if (c.status != 0) {
      CHECK(got.empty());  // nothing was written on error
      ++checked;
      continue;
    }
    REQUIRE(got.size() == c.out.size());
    const bool exact = c.kind == "qpps" || c.kind == "collide";
    const double tol = exact ? 0.0 : kRelTol * (1.0 + scale_of(c.out));
    for (size_t k = 0; k < got.size(); ++k) {
      CAPTURE(k);
      CHECK(fabs(got[k] - c.out[k]) <= tol);
    }
    ++checked;
  }
  CHECK(checked == static_cast<int>(cases.size()));
}

TEST_CASE("kinematics: straight chain poses, hinges and the default geometry") {
  const Geometry geom;
  const float theta[3] = {0.0f, 0.0f, 0.0f};
  Pose2 p[4];
  REQUIRE(block_poses(geom, theta, p) == Status::kOk);
  for (int i = 0; i < 4; ++i) {
    CHECK(p[i].x_m == doctest::Approx(0.25 * i));
    CHECK(p[i].y_m == doctest::Approx(0.0));
  }
  float h[3][2];
  REQUIRE(hinge_points(geom, theta, h) == Status::kOk);
  CHECK(h[0][1] == doctest::Approx(-0.125));  // hinge 1 on side -1
  CHECK(h[1][1] == doctest::Approx(0.125));
}

TEST_CASE("kinematics: LKM is continuous as omega goes through zero") {
  const Geometry geom;
  const float theta[3] = {0.6f, 1.9f, 0.3f};
  Twist2 zero[4], tiny_pos[4], tiny_neg[4];
  REQUIRE(locomotion_twists(geom, theta, 0.1f, 0.4f, 0.0f, zero) == Status::kOk);
  REQUIRE(locomotion_twists(geom, theta, 0.1f, 0.4f, 1e-7f, tiny_pos) == Status::kOk);
  REQUIRE(locomotion_twists(geom, theta, 0.1f, 0.4f, -1e-7f, tiny_neg) == Status::kOk);
  for (int i = 0; i < 4; ++i) {
    CHECK(fabsf(tiny_pos[i].vx_m_s - zero[i].vx_m_s) < 1e-6f);
    CHECK(fabsf(tiny_neg[i].vy_m_s - zero[i].vy_m_s) < 1e-6f);
    // At omega = 0 every block moves like block 1 in frame 1 (eq. 8).
    Pose2 p[4];
    REQUIRE(block_poses(geom, theta, p) == Status::kOk);
    const Twist2 w = in_frame1(zero[i], p[i].heading_rad);
    CHECK(w.vx_m_s == doctest::Approx(0.1f * cosf(0.4f)).epsilon(1e-5));
    CHECK(w.vy_m_s == doctest::Approx(0.1f * sinf(0.4f)).epsilon(1e-5));
  }
}

TEST_CASE("kinematics: RKM keeps block 1 and the blocks before the moving hinge still") {
  const Geometry geom;
  const float theta[3] = {0.5f, 1.0f, 1.5f};
  const float rates[3] = {0.0f, 0.09f, 0.0f};
  Twist2 t[4];
  REQUIRE(reconfiguration_twists(geom, theta, rates, t) == Status::kOk);
  for (int i = 0; i < 2; ++i) {
    CHECK(t[i].vx_m_s == 0.0f);
    CHECK(t[i].vy_m_s == 0.0f);
    CHECK(t[i].omega_rad_s == 0.0f);
  }
  CHECK(t[2].omega_rad_s == doctest::Approx(0.09));  // s2 = +1
  CHECK(t[3].omega_rad_s == doctest::Approx(0.09));
  const float rates1[3] = {0.09f, 0.0f, 0.0f};
  REQUIRE(reconfiguration_twists(geom, theta, rates1, t) == Status::kOk);
  CHECK(t[1].omega_rad_s == doctest::Approx(-0.09));  // s1 = -1: blocks turn at -theta1_dot
}

TEST_CASE("kinematics: BKM signs of eq. 7 and a pure spin") {
  const Geometry geom;
  float w[4];
  REQUIRE(wheel_speeds(geom, Twist2{0.0f, 0.0f, 1.0f}, w) == Status::kOk);
  for (float x : w) CHECK(x == doctest::Approx(-0.095 / 0.028));  // positive speed turns clockwise
  REQUIRE(wheel_speeds(geom, Twist2{0.1f, 0.0f, 0.0f}, w) == Status::kOk);
  CHECK(w[0] == 0.0f);
  CHECK(w[1] == doctest::Approx(0.1 / 0.028));
  CHECK(w[3] == doctest::Approx(-0.1 / 0.028));
  Twist2 all[4] = {{0.1f, 0.0f, 0.0f}, {0.0f, 0.1f, 0.0f}, {0.0f, 0.0f, 0.5f}, {0.1f, -0.1f, 0.2f}};
  float sixteen[16];
  REQUIRE(all_wheel_speeds(geom, all, sixteen) == Status::kOk);
  REQUIRE(wheel_speeds(geom, all[3], w) == Status::kOk);
  for (int k = 0; k < 4; ++k) CHECK(sixteen[12 + k] == w[k]);
}

TEST_CASE("kinematics: scale_to_limit keeps ratios and stops on garbage") {
  float w[16];
  for (int k = 0; k < 16; ++k) w[k] = static_cast<float>(k - 8);  // peak |-8|
  const float factor = scale_to_limit(w, 4.0f);
  CHECK(factor == doctest::Approx(0.5));
  CHECK(w[0] == doctest::Approx(-4.0));
  CHECK(w[15] == doctest::Approx(3.5));
  float under[16];
  for (float& x : under) x = 1.0f;
  CHECK(scale_to_limit(under, 4.0f) == 1.0f);
  CHECK(under[3] == 1.0f);
  under[5] = NAN;
  CHECK(scale_to_limit(under, 4.0f) == 0.0f);
  for (float x : under) CHECK(x == 0.0f);
  for (float& x : under) x = 1.0f;
  CHECK(scale_to_limit(under, INFINITY) == 0.0f);
  CHECK(under[0] == 0.0f);
}

TEST_CASE("kinematics: QPPS conversion rounds, signs and saturates") {
  CHECK(wheel_rad_s_to_qpps(2.0f * kPiF, 8256.0f, 1) == 8256);
  CHECK(wheel_rad_s_to_qpps(2.0f * kPiF, 8256.0f, -1) == -8256);
  CHECK(wheel_rad_s_to_qpps(-5.86f, 8256.0f, 1) == -7700);
  CHECK(wheel_rad_s_to_qpps(1e12f, 8256.0f, 1) == INT32_MAX);
  CHECK(wheel_rad_s_to_qpps(1e12f, 8256.0f, -1) == INT32_MIN);
  CHECK(wheel_rad_s_to_qpps(NAN, 8256.0f, 1) == 0);
  CHECK(wheel_rad_s_to_qpps(1.0f, 8256.0f, 0) == 0);
  CHECK(wheel_rad_s_to_qpps(1.0f, -8256.0f, 1) == 0);
}

TEST_CASE("kinematics: collision of tetrominoes, the paper's shapes and folded shapes") {
  const Geometry geom;
  const float deg = kPiF / 180.0f;
  const float free_shapes[10][3] = {{0, 0, 0},     {0, 0, 180},   {0, 90, 180},  {0, 180, 0},
                                    {90, 180, 90}, {180, 90, 180}, {180, 180, 90}, {35, 20, 90},
                                    {45, 45, 180}, {80, 22, 64}};
  for (const auto& s : free_shapes) {
    const float theta[3] = {s[0] * deg, s[1] * deg, s[2] * deg};
    bool hit = true;
    REQUIRE(collides(geom, theta, &hit) == Status::kOk);
    CHECK_MESSAGE(!hit, s[0] << "," << s[1] << "," << s[2]);
  }
  const float folded[3] = {0.0f, kPiF, kPiF};  // block 4 lands on block 2
  bool hit = false;
  REQUIRE(collides(geom, folded, &hit) == Status::kOk);
  CHECK(hit);
}

TEST_CASE("kinematics: bad input is an error and leaves outputs untouched") {
  Geometry geom;
  const float good[3] = {0.5f, 0.5f, 0.5f};
  const float nan_theta[3] = {0.5f, NAN, 0.5f};
  const float high[3] = {0.5f, 0.5f, 3.2f};
  const float at_pi[3] = {kPiF, 0.0f, kPiF};
  Pose2 p[4] = {};
  p[2].x_m = kSentinel;
  CHECK(block_poses(geom, nan_theta, p) == Status::kNotFinite);
  CHECK(block_poses(geom, high, p) == Status::kOutOfRange);
  CHECK(p[2].x_m == kSentinel);
  CHECK(block_poses(geom, at_pi, p) == Status::kOk);  // float(pi) is inside the tolerance
  Twist2 t[4];
  t[1].vx_m_s = kSentinel;
  CHECK(locomotion_twists(geom, good, 0.1f, INFINITY, 0.0f, t) == Status::kNotFinite);
  CHECK(t[1].vx_m_s == kSentinel);
  geom.hinge_side[1] = 0;
  CHECK(check_geometry(geom) == Status::kOutOfRange);
  bool hit = true;
  CHECK(collides(geom, good, &hit) == Status::kOutOfRange);
  CHECK(hit);
  geom = Geometry();
  geom.wheel_radius_m = NAN;
  float w[4] = {kSentinel, kSentinel, kSentinel, kSentinel};
  CHECK(wheel_speeds(geom, Twist2{0.1f, 0.0f, 0.0f}, w) == Status::kNotFinite);
  CHECK(w[0] == kSentinel);
  geom = Geometry();
  t[1].vx_m_s = kSentinel;
  CHECK(locomotion_twists(geom, good, 3e38f, 0.0f, 3e38f, t) == Status::kOutOfRange);  // overflows
  CHECK(t[1].vx_m_s == kSentinel);
  CHECK(wheel_speeds(geom, Twist2{3e38f, 0.0f, -3e38f}, w) == Status::kOutOfRange);
  CHECK(w[0] == kSentinel);
  Twist2 a[4] = {}, b[4] = {};
  b[2].omega_rad_s = INFINITY;
  CHECK(add_twists(a, b, t) == Status::kNotFinite);
  CHECK(t[1].vx_m_s == kSentinel);
}
