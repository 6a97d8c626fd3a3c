// HingeCheck (hinge_check.h): the encoders against the hinge rates the wheels measure, reshaping and
// locomoting. The twin runs it against the emulated robot (tests/python/test_pose_feedback.py).
#include <doctest/doctest.h>

#include <string.h>

#include <initializer_list>

#include "hinge_check.h"

using namespace htetro;

namespace {

constexpr float kDt = 0.066f;

// Runs `seconds` of cycles: hinge 0's encoder moves at enc_rate, the wheels say wheel_rate (rad/s;
// wheel_ramp_rad_s2 adds a rate growing with time, as a feedback chasing a reading that never comes).
struct Rig {
  HingeCheck check;
  float theta[kHingeCount] = {1.0f, 1.0f, 1.0f};
  float t = 0.0f;
  Rig() {
    HingeCheckConfig c;
    c.base_rad = 0.1f;
    check.configure(c);
  }
  // Seconds until hinge 0 is distrusted, or -1 when it never is.
  float run(float seconds, HingeMotion motion, float body_rad_s, float enc_rate, float wheel_rate,
            float wheel_ramp_rad_s2 = 0.0f) {
    const float end = t + seconds;
    float start = t;
    while (t < end) {
      const float rates[kHingeCount] = {wheel_rate + wheel_ramp_rad_s2 * (t - start), 0.0f, 0.0f};
      theta[0] += enc_rate * kDt;
      check.update(theta, 0x7, rates, 0x7, kDt, motion, body_rad_s);
      t += kDt;
      if (check.distrusted_mask() & 1u) return t - start;
    }
    return -1.0f;
  }
};

constexpr float kBody = 0.2f;  // V = 0.05 m/s over the 0.25 m block

}  // namespace

TEST_CASE("hinge check: reshaping, a stuck encoder is distrusted and a 5 % gain error is not") {
  Rig healthy;
  CHECK(healthy.run(20.0f, HingeMotion::kReshaping, 0.0f, 0.5f, 0.5f * 1.05f) < 0.0f);
  Rig stuck;
  const float after = stuck.run(20.0f, HingeMotion::kReshaping, 0.0f, 0.0f, 0.5f);
  CHECK(after > 0.0f);
  CHECK(after < 1.0f);  // 0.1 + 0.5 * travel: 0.2 rad of travel at 0.5 rad/s
  CHECK(stuck.check.distrusted_mask() == 0x1);
}

TEST_CASE("hinge check: locomoting, the hinge feedback's steady answer to the floor is no alarm") {
  // The floor pulls the moving chain; the feedback holds the hinge still (the encoder does not move)
  // by a steady hinge rate in the wheels, proportional to the speed: 0.06 rad/s at V 0.05 m/s (the
  // twin's worst plants show up to ~0.5 of the allowance: bench/hinge_check_bench.py).
  Rig r;
  CHECK(r.run(60.0f, HingeMotion::kLocomoting, kBody, 0.0f, 0.06f) < 0.0f);
  CHECK(r.check.disagreement_rad(0) < -0.25f);      // it is there, inside the allowance
  CHECK(r.check.allowance_rad(0) > 0.3f);
  // The same answer at a crawl would be a stuck encoder: the allowance follows the motion.
  Rig slow;
  CHECK(slow.run(60.0f, HingeMotion::kLocomoting, 0.02f, 0.0f, 0.06f) > 0.0f);
}

TEST_CASE("hinge check: locomoting, a stuck encoder's runaway feedback is distrusted") {
  // The encoder reads 1.5 deg off the target and never changes: the feedback drives the hinge at
  // kp * 0.026 rad and its integrator adds ki * 0.026 rad/s each second (fast_kp 7, fast_ki 1).
  Rig r;
  const float after = r.run(20.0f, HingeMotion::kLocomoting, kBody, 0.0f, 0.18f, 0.026f);
  CHECK(after > 0.0f);
  CHECK(after < 6.0f);
}

TEST_CASE("hinge check: locomoting, a morph's travel is allowed, a stuck encoder in a morph is not") {
  Rig morph;  // a shape changed on the move: both see 0.3 rad/s, the wheels 30 % more
  CHECK(morph.run(6.0f, HingeMotion::kLocomoting, kBody, 0.3f, 0.39f) < 0.0f);
  Rig stuck;  // the wheels turn the hinge at 0.3 rad/s toward the new shape, the reading stays
  const float after = stuck.run(6.0f, HingeMotion::kLocomoting, kBody, 0.0f, 0.3f);
  CHECK(after > 0.0f);
  CHECK(after < 1.0f);
  // An offset step under the jump check (enc_max_step 0.25 rad) counts as the encoder's own travel
  // while moving and is not named here (reshaping it is: a turn the wheels did not see).
  Rig step;
  step.run(2.0f, HingeMotion::kLocomoting, 0.05f, 0.0f, 0.0f);
  step.theta[0] += 0.15f;
  CHECK(step.run(0.2f, HingeMotion::kLocomoting, 0.05f, 0.0f, 0.0f) < 0.0f);
  Rig reshaping;
  reshaping.run(1.0f, HingeMotion::kReshaping, 0.0f, 0.0f, 0.0f);
  reshaping.theta[0] += 0.15f;
  CHECK(reshaping.run(1.5f, HingeMotion::kReshaping, 0.0f, 0.0f, 0.0f) > 0.0f);  // after its re-check
}

TEST_CASE("hinge check: nothing is compared at rest or without shape holding, and a new mode starts afresh") {
  Rig r;
  // Paper's move_correct off: the floor turns the unheld hinge, which the wheels do not see.
  CHECK(r.run(20.0f, HingeMotion::kRest, 0.0f, 0.05f, 0.0f) < 0.0f);
  CHECK(r.check.disagreement_rad(0) == 0.0f);
  // 0.08 rad built up reshaping does not carry into the move that follows.
  r.run(1.0f, HingeMotion::kReshaping, 0.0f, 0.03f, 0.11f);
  CHECK(r.check.disagreement_rad(0) < -0.05f);
  r.run(0.07f, HingeMotion::kLocomoting, kBody, 0.0f, 0.0f);
  CHECK(r.check.disagreement_rad(0) == 0.0f);
  CHECK(r.check.distrusted_mask() == 0);
}

TEST_CASE("hinge check: body_motion_rad_s is the plain formula bit for bit, power-of-two block or not") {
  // The nominal 0.25 m block is divided by as a product with its exact reciprocal.
  const auto plain = [](const Twist2& b, float size) {
    const float vx = b.vx_m_s < 0.0f ? -b.vx_m_s : b.vx_m_s;
    const float vy = b.vy_m_s < 0.0f ? -b.vy_m_s : b.vy_m_s;
    const float w = b.omega_rad_s < 0.0f ? -b.omega_rad_s : b.omega_rad_s;
    return (vx + vy) / size + kTurnReachBlocks * w;
  };
  uint32_t x = 88172645u;
  const auto next = [&x]() {
    x ^= x << 13;
    x ^= x >> 17;
    x ^= x << 5;
    return x;
  };
  const auto any_float = [&next]() {  // every exponent: tiny (subnormal results), huge, negative
    const uint32_t bits = next() & 0xFF7FFFFFu;  // no NaN or infinity
    float f;
    memcpy(&f, &bits, sizeof f);
    return f;
  };
  int differ = 0;
  int checked = 0;
  for (const float size : {0.25f, 0.5f, 0.125f, 1.0f, 0.0625f, 0.3f, 0.2f, 0.05f, 1e-30f, 3e38f}) {
    for (int i = 0; i < 20000; ++i) {
      const bool tiny = (i & 1) != 0;
      const Twist2 b = tiny ? Twist2{any_float(), any_float(), any_float()}
                            : Twist2{static_cast<float>(static_cast<int32_t>(next())) * 1e-10f,
                                     static_cast<float>(static_cast<int32_t>(next())) * 1e-10f,
                                     static_cast<float>(static_cast<int32_t>(next())) * 1e-9f};
      const float got = body_motion_rad_s(b, size);
      const float want = plain(b, size);
      ++checked;
      if (memcmp(&got, &want, sizeof got) != 0 && !(got == 0.0f && want == 0.0f)) ++differ;
    }
  }
  CHECK(checked == 200000);
  CHECK(differ == 0);
}

namespace {

// HingeCheck::update's disagreement as it was written with float compares, |x| by branches, 1u << j
// and the allowance always summed: the bit tests and the short cut must trip (tripped_mask(), a
// re-check follows) and keep the same values.
struct PlainCheck {
  float base = 0.1f, last[3] = {}, dis[3] = {}, travel[3] = {}, motion_rad = 0.0f;
  uint8_t have_last = 0, distrusted = 0, tripped = 0;
  HingeMotion motion = HingeMotion::kRest;
  static float mag(float v) { return v < 0.0f ? -v : v; }
  void update(const float theta[3], uint8_t ok, const float rate[3], uint8_t observed, float dt, HingeMotion m,
              float body) {
    if (!(base > 0.0f)) return;
    if (m != motion) {
      for (int j = 0; j < 3; ++j) dis[j] = travel[j] = 0.0f;
      motion_rad = 0.0f;
    }
    motion = m;
    const float keep = dt < 5.0f ? 1.0f - dt * (1.0f / 5.0f) : 0.0f;
    const bool loco = m == HingeMotion::kLocomoting;
    if (loco) motion_rad = keep * motion_rad + body * dt;
    const float share = loco ? 0.75f : 0.5f;
    const float travel_sum = 0.0f + travel[0] + travel[1] + travel[2];
    tripped = 0;
    for (uint8_t j = 0; j < 3; ++j) {
      const uint8_t bit = static_cast<uint8_t>(1u << j);
      if (m != HingeMotion::kRest && (ok & bit) && (observed & bit) && (have_last & bit)) {
        const float wheels = rate[j] * dt;
        const float enc = theta[j] - last[j];
        dis[j] = keep * dis[j] + enc - wheels;
        const float others = travel_sum - travel[j];
        travel[j] = keep * travel[j] + (loco ? mag(enc) : mag(wheels));
        const float allowed = base + (loco ? 0.3f * motion_rad : 0.25f * others);
        if (mag(dis[j]) > allowed + share * travel[j]) {
          distrusted = static_cast<uint8_t>(distrusted | bit);
          tripped = static_cast<uint8_t>(tripped | bit);
        }
      }
      if (ok & bit) {
        last[j] = theta[j];
        have_last = static_cast<uint8_t>(have_last | bit);
      } else {
        have_last = static_cast<uint8_t>(have_last & ~bit);
      }
    }
  }
};

}  // namespace

TEST_CASE("hinge check: update decides and keeps exactly what the plain float form does, over random runs") {
  uint32_t x = 1u;
  const auto next = [&x]() {
    x ^= x << 13;
    x ^= x >> 17;
    x ^= x << 5;
    return x;
  };
  const auto uniform = [&next](float lo, float hi) {
    return lo + (hi - lo) * static_cast<float>(next() >> 8) / 16777216.0f;
  };
  int alarms = 0;
  int differ = 0;
  for (int run = 0; run < 300; ++run) {
    HingeCheck check;
    // Stops far outside the angles drawn: the plain form knows none.
    check.configure(HingeCheckConfig{run % 7 == 0 ? 0.02f : 0.1f, 0.0174533f, -10.0f, 10.0f});
    PlainCheck plain;
    plain.base = run % 7 == 0 ? 0.02f : 0.1f;
    float theta[3] = {uniform(-2, 2), uniform(-2, 2), uniform(-2, 2)};
    const float stuck_rate = uniform(-0.3f, 0.3f);  // the wheels turn hinge 0, its encoder may not
    for (int k = 0; k < 400; ++k) {
      const HingeMotion m = static_cast<HingeMotion>((k / 60 + run) % 3);
      const float dt = (next() & 63u) == 0 ? uniform(0.0f, 7.0f) : uniform(0.05f, 0.08f);
      float rate[3];
      for (int j = 0; j < 3; ++j) {
        rate[j] = uniform(-0.1f, 0.1f);
        if (run % 2 == 0 || j != 0) theta[j] += rate[j] * dt * uniform(0.9f, 1.1f) + uniform(-0.002f, 0.002f);
      }
      rate[0] += run % 2 == 0 ? 0.0f : stuck_rate;
      const uint8_t ok = (next() & 15u) == 0 ? static_cast<uint8_t>(next() & 7u) : 7u;
      const uint8_t observed = (next() & 15u) == 0 ? static_cast<uint8_t>(next() & 7u) : 7u;
      const float body = uniform(0.0f, 1.0f);
      check.update(theta, ok, rate, observed, dt, m, body);
      plain.update(theta, ok, rate, observed, dt, m, body);
      if (check.tripped_mask() != plain.tripped) ++differ;
      for (uint8_t j = 0; j < 3; ++j) {
        const float a = check.disagreement_rad(j);
        if (memcmp(&a, &plain.dis[j], sizeof a) != 0) ++differ;
      }
      if (plain.tripped != 0) break;  // a re-check follows: what it decides is tested above
    }
    if (plain.distrusted != 0) ++alarms;
  }
  CHECK(differ == 0);
  CHECK(alarms > 30);   // the runs reach the alarm, both ways of deciding it are exercised
  CHECK(alarms < 300);
}

// ---- encoder trust (issue 22): jumps, frozen readings, the re-check before a latch ----

namespace {

// Three hinges; hinge j's encoder moves at enc[j], the wheels say wheel[j] (rad/s). Counts cycles.
struct Chain {
  HingeCheck check;
  float theta[kHingeCount] = {1.0f, 1.0f, 1.0f};
  float t = 0.0f;
  Chain() {
    HingeCheckConfig c;
    c.base_rad = 0.1f;
    check.configure(c);
  }
  // Runs until hinge `watch` is distrusted (returns the seconds) or `seconds` pass (-1).
  float run(float seconds, const float enc[3], const float wheel[3], uint8_t watch = 0, uint8_t jumped = 0,
            uint8_t encoder_ok = 0x7, HingeMotion motion = HingeMotion::kReshaping) {
    const float start = t;
    while (t < start + seconds) {
      for (int j = 0; j < 3; ++j) theta[j] += enc[j] * kDt;
      check.update(theta, encoder_ok, wheel, 0x7, kDt, motion, 0.0f, jumped);
      t += kDt;
      if (check.distrusted_mask() & (1u << watch)) return t - start;
    }
    return -1.0f;
  }
};

}  // namespace

TEST_CASE("hinge check: a frozen reading under a reshape is named within 0.5 s, after a slowed re-check") {
  Chain c;
  const float moving[3] = {0.2f, 0.0f, 0.0f};
  CHECK(c.run(2.0f, moving, moving) < 0.0f);  // healthy: the encoder follows the wheels
  const float frozen[3] = {0.0f, 0.0f, 0.0f};
  bool rechecked = false;
  float named = -1.0f;
  for (int k = 0; k < 30 && named < 0.0f; ++k) {
    named = c.run(kDt, frozen, moving);
    rechecked = rechecked || (c.check.rechecking_mask() & 1u) != 0;
    if (named >= 0.0f) named = static_cast<float>(k + 1) * kDt;
  }
  CHECK(rechecked);             // slowed and re-checked first
  CHECK(named > 0.0f);
  CHECK(named <= 0.5f);         // 0.2 rad/s: 0.046 rad of turn, then two cycles of re-check
  CHECK(c.check.distrusted_mask() == 0x1);
}

TEST_CASE("hinge check: a held hinge whose wheels show a share of its neighbours' turn is not frozen") {
  // The least squares knows no hinge friction: a stiff hinge 1 held while hinge 3 turns 1 rad/s shows
  // ~10 % of that in its wheels, its encoder rightly unchanged.
  Chain c;
  const float enc[3] = {0.0f, 0.0f, 1.0f};
  const float wheel[3] = {0.1f, 0.0f, 1.0f};
  CHECK(c.run(3.0f, enc, wheel) < 0.0f);
  CHECK(c.check.distrusted_mask() == 0);
}

TEST_CASE("hinge check: a hinge at its stop reads the same while the wheels push it: no alarm") {
  Chain c;
  HingeCheckConfig cfg;
  cfg.stop_low_rad = 0.0f;
  c.check.configure(cfg);
  c.theta[0] = 0.0f;
  const float enc[3] = {0.0f, 0.0f, 0.0f};
  const float pushing[3] = {-0.2f, 0.0f, 0.0f};
  CHECK(c.run(3.0f, enc, pushing) < 0.0f);
  const float away[3] = {0.2f, 0.0f, 0.0f};  // driven off the stop and not moving: frozen
  CHECK(c.run(1.0f, enc, away) > 0.0f);
}

TEST_CASE("hinge check: a disagreement whose encoder follows the wheels is re-checked and dropped") {
  // A stiff hinge: the wheels claim twice the turn the encoder sees (a disagreement of half the
  // travel plus), but the encoder does follow: the re-check ends without a latch and starts afresh.
  Chain c;
  const float enc[3] = {0.15f, 0.0f, 0.0f};
  const float wheel[3] = {0.4f, 0.0f, 0.0f};
  bool rechecked = false;
  for (int k = 0; k < 150; ++k) {
    c.run(kDt, enc, wheel);
    rechecked = rechecked || c.check.rechecking_mask() != 0;
  }
  CHECK(rechecked);
  CHECK(c.check.distrusted_mask() == 0);
}

TEST_CASE("hinge check: a jump the wheels did not see is distrusted; one they saw is trusted") {
  const float still[3] = {0.0f, 0.0f, 0.0f};
  SUBCASE("a slipped coupling: +30 deg, no turn by the wheels") {
    Chain c;
    c.run(1.0f, still, still, 0, 0, 0x7, HingeMotion::kRest);
    const float before = c.theta[0];
    c.theta[0] = before + 0.5236f;  // the reading the bus refused
    float refused[3] = {before, c.theta[1], c.theta[2]};
    c.check.update(refused, 0x6, still, 0x7, kDt, HingeMotion::kRest, 0.0f, 0x1);  // jump: refused
    CHECK(c.check.jumped_mask() == 0x1);
    CHECK(c.check.distrusted_mask() == 0);
    c.check.update(c.theta, 0x7, still, 0x7, kDt, HingeMotion::kRest, 0.0f, 0x0);  // accepted: 30 deg off
    CHECK(c.check.distrusted_mask() == 0x1);
    CHECK(c.check.jumped_mask() == 0);
    c.check.trust_all();  // recalibrated
    CHECK(c.check.distrusted_mask() == 0);
  }
  SUBCASE("a real turn while the readings were refused") {
    Chain c;
    c.run(1.0f, still, still, 0, 0, 0x7, HingeMotion::kRest);
    const float before = c.theta[0];
    const float turning[3] = {0.5236f / (3 * kDt), 0.0f, 0.0f};  // 30 deg in three cycles
    float held[3] = {before, c.theta[1], c.theta[2]};
    for (int k = 0; k < 2; ++k) c.check.update(held, 0x6, turning, 0x7, kDt, HingeMotion::kRest, 0.0f, 0x1);
    c.theta[0] = before + 0.5236f;
    c.check.update(c.theta, 0x7, turning, 0x7, kDt, HingeMotion::kRest, 0.0f, 0x0);
    CHECK(c.check.distrusted_mask() == 0);
    CHECK(c.check.jumped_mask() == 0);
  }
}
