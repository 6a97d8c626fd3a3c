// One full kinematic evaluation of a control cycle, for instruction counting:
// LKM + RKM for the four blocks, their sum, and the BKM for all 16 wheels.
// bench/kinematics_callgrind.py runs this under callgrind and collects only
// inside evaluate_once(), so start-up and printing are not counted.
#include <stdio.h>

#include "kinematics.h"

using namespace htetro;

namespace {

// Inputs go through volatiles so the compiler cannot fold the evaluation.
volatile float g_theta_deg[3] = {35.0f, 20.0f, 90.0f};
volatile float g_rate_rad_s[3] = {0.09f, -0.05f, 0.02f};
volatile float g_v_m_s = 0.045f;
volatile float g_phi_rad = -0.785f;
volatile float g_omega_rad_s = 0.154f;

constexpr float kDegToRad = 3.14159265f / 180.0f;

}  // namespace

// Not inlined and with C linkage: callgrind's --toggle-collect names it.
extern "C" __attribute__((noinline)) Status evaluate_once(const Geometry& geom, const float theta_rad[3],
                                                          const float rates_rad_s[3], float v_m_s,
                                                          float phi_rad, float omega_rad_s,
                                                          float wheels_rad_s[kWheelCount]) {
  Twist2 locomotion[kBlockCount];
  Twist2 reconfiguration[kBlockCount];
  Status status = locomotion_twists(geom, theta_rad, v_m_s, phi_rad, omega_rad_s, locomotion);
  if (status == Status::kOk) status = reconfiguration_twists(geom, theta_rad, rates_rad_s, reconfiguration);
  if (status == Status::kOk) status = add_twists(locomotion, reconfiguration, locomotion);
  if (status == Status::kOk) status = all_wheel_speeds(geom, locomotion, wheels_rad_s);
  return status;
}

int main() {
  const Geometry geom;
  float theta_rad[3];
  float rates_rad_s[3];
  for (int j = 0; j < 3; ++j) {
    theta_rad[j] = g_theta_deg[j] * kDegToRad;
    rates_rad_s[j] = g_rate_rad_s[j];
  }
  float wheels_rad_s[kWheelCount];
  const Status status =
      evaluate_once(geom, theta_rad, rates_rad_s, g_v_m_s, g_phi_rad, g_omega_rad_s, wheels_rad_s);
  if (status != Status::kOk) return 1;
  // Printed so the result is used (and can be eyeballed).
  for (int k = 0; k < kWheelCount; ++k) printf("%s%.5f", k ? " " : "", static_cast<double>(wheels_rad_s[k]));
  printf("\n");
  return 0;
}
