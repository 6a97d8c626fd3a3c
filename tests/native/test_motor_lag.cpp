// The motors' lag estimated online (motor_lag.h) and what it switches in the fast controller (the
// disturbance counter, fast_kdist): hinge rates that follow their commands through a known lag, with
// speed noise, a missing hinge and no excitation.
#include <doctest/doctest.h>

#include <math.h>
#include <stdint.h>

#include "motor_lag.h"
#include "support_controller.h"
#include "support_random.h"

using namespace htetro;

namespace {

constexpr float kDt = 0.066f;
constexpr int kFitCycles = MotorLag::kBlockCycles;

MotorLagConfig config_for(float engage_s, float start_tau_s = 0.05f, bool estimate = true) {
  MotorLagConfig c;
  c.estimate = estimate;
  c.rho_start = expf(-kDt / start_tau_s);
  c.rho_engage = expf(-kDt / engage_s);
  c.engage_per_rho = 1.0f / (expf(-kDt / (1.25f * engage_s)) - c.rho_engage);
  return c;
}

// Three hinges whose measured rates follow the commands with persistence `rho` per cycle, plus speed
// noise (a fixed linear congruential stream, uniform in +-noise) and a gain on the command (a motor
// that reaches 7 % more than asked). Commands: a square wave per hinge (reshaping back and forth).
struct LaggedHinges {
  float rho;
  float noise_rad_s;
  float gain = 1.0f;
  float cmd[kHingeCount] = {0.0f, 0.0f, 0.0f};
  float rate[kHingeCount] = {0.0f, 0.0f, 0.0f};
  Lcg rng{12345u};
  int n = 0;
  float uniform() { return rng.uniform(-1.0f, 1.0f); }
  void step() {
    for (uint8_t h = 0; h < kHingeCount; ++h) {
      rate[h] += (1.0f - rho) * (gain * cmd[h] - rate[h]) + noise_rad_s * uniform();
      cmd[h] = ((n / (5 + 2 * h)) % 2 == 0 ? 0.2f : -0.15f);  // the next command
    }
    ++n;
  }
};

float run(MotorLag& lag, const MotorLagConfig& c, LaggedHinges& plant, int cycles, uint8_t mask = 0x7) {
  for (int i = 0; i < cycles; ++i) {
    const float sent[kHingeCount] = {plant.cmd[0], plant.cmd[1], plant.cmd[2]};
    plant.step();
    // sent: last cycle's command; plant.rate: what the wheels measured over that cycle
    lag.update(c, sent, plant.rate, mask);
  }
  return lag.persistence();
}

}  // namespace

TEST_CASE("motor lag: the estimate finds the persistence of quick and slow motors, through noise and gain") {
  const MotorLagConfig c = config_for(0.19f);
  for (const float rho : {0.55f, 0.8f}) {
    for (const float noise : {0.0f, 0.03f}) {
      for (const float gain : {1.0f, 1.07f}) {
        CAPTURE(rho);
        CAPTURE(noise);
        CAPTURE(gain);
        MotorLag lag;
        lag.reset(c);
        CHECK(lag.persistence() == doctest::Approx(expf(-kDt / 0.05f)));  // from motor_tau_s
        CHECK(lag.fits() == 0);
        LaggedHinges plant{rho, noise, gain};
        const float est = run(lag, c, plant, 20 * kFitCycles);
        CHECK(lag.fits() == 20);
        // A gain error moves the fit a little (the rate settles at gain * cmd): 1 - (1 - rho) * gain.
        CHECK(fabsf(est - (1.0f - (1.0f - rho) * gain)) < 0.03f);
        // Quick motors keep the counter off, slow ones get it.
        CHECK(lag.engagement() == (rho < 0.6f ? 0.0f : 1.0f));
      }
    }
  }
}

TEST_CASE("motor lag: a hinge not measured is left out, no excitation keeps the estimate, reset starts again") {
  const MotorLagConfig c = config_for(0.19f);
  MotorLag lag;
  lag.reset(c);
  LaggedHinges plant{0.8f, 0.0f};
  // Only hinge 2 measured (the others' blocks stale): its data alone still find the lag.
  CHECK(fabsf(run(lag, c, plant, 10 * kFitCycles, 0x2) - 0.8f) < 0.01f);
  const float before = lag.persistence();
  const uint16_t fits = lag.fits();
  // At rest (nothing commanded, nothing measured), or not driving (mask 0): no fit, nothing changes.
  const float zero[kHingeCount] = {0.0f, 0.0f, 0.0f};
  for (int i = 0; i < 4 * kFitCycles; ++i) lag.update(c, plant.cmd, plant.rate, 0);
  for (int i = 0; i < 4 * kFitCycles; ++i) lag.update(c, zero, zero, 0x7);
  CHECK(lag.persistence() == before);
  CHECK(lag.fits() == fits);
  // Rates that run away from their commands (a wheel spinning free, say) stay bounded.
  float wild[kHingeCount] = {0.0f, 0.0f, 0.0f};
  for (int i = 0; i < 8 * kFitCycles; ++i) {
    for (uint8_t h = 0; h < kHingeCount; ++h) wild[h] = (i % 2 ? -1.0f : 1.0f) * 0.5f;
    lag.update(c, zero, wild, 0x7);
  }
  CHECK(lag.persistence() >= 0.0f);
  CHECK(lag.persistence() <= 0.95f);
  lag.reset(c);
  CHECK(lag.persistence() == doctest::Approx(expf(-kDt / 0.05f)));
  CHECK(lag.fits() == 0);
  // Not estimating (motor_lag_est 0): the lag stays as motor_tau_s sets it, whatever the data.
  const MotorLagConfig fixed = config_for(0.19f, 0.3f, false);
  lag.reset(fixed);
  LaggedHinges quick{0.5f, 0.0f};
  CHECK(run(lag, fixed, quick, 10 * kFitCycles) == doctest::Approx(expf(-kDt / 0.3f)));
  CHECK(lag.engagement() == 1.0f);
}

TEST_CASE("fast: the disturbance counter engages by default only on motors the estimate finds slow") {
  // The rig's hinges follow the commands at once, so the wheels' rates are fed as a motor with
  // persistence rho would give them (chain odometry's measurement): the counter must come in for
  // slow motors (0.8 per cycle, ~0.3 s) and stay out for quick ones (0.5, ~0.1 s), with defaults.
  for (const float rho : {0.5f, 0.8f}) {
    CAPTURE(rho);
    test::ControllerRig r(20, 20, 90, ControllerKind::kFast);
    r.set(kSettleMs, 60000.0f);  // still settling (holding) through the cycles below
    r.cycle(false);
    REQUIRE(r.ctl.state() == RobotState::kIdle);
    REQUIRE(r.shape_deg(24, 16, 94) == Status::kOk);
    r.in.hinge_rate_mask = 0x7;
    float rate[kHingeCount] = {0.0f, 0.0f, 0.0f};
    for (int i = 0; i < 12 * kFitCycles; ++i) {
      const float* cmd = r.ctl.rate_cmd_rad_s();
      for (uint8_t h = 0; h < kHingeCount; ++h) {
        rate[h] += (1.0f - rho) * (cmd[h] - rate[h]);
        r.in.hinge_rate_rad_s[h] = rate[h];
      }
      // Every 40 cycles the hinges are knocked back 3 deg: the feedback has something to do.
      if (i % 40 == 0) {
        for (uint8_t h = 0; h < kHingeCount; ++h) r.in.theta_rad[h] -= 3.0f * kPi / 180.0f;
      }
      r.cycle(true);
    }
    CHECK(r.ctl.motor_lag().fits() > 0);
    CHECK(fabsf(r.ctl.motor_lag().persistence() - rho) < 0.05f);
    if (rho < 0.6f) {
      CHECK(r.ctl.disturbance_gain() == 0.0f);
    } else {
      CHECK(r.ctl.motor_lag().engagement() == 1.0f);
      const float p = r.ctl.motor_lag().persistence();
      CHECK(r.ctl.disturbance_gain() == doctest::Approx(1.5f * p * p));  // fast_kdist's default 1.5
    }
  }
}
