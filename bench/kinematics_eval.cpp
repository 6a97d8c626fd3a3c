// One full kinematic evaluation of a control cycle, for instruction counting:
// LKM + RKM for the four blocks, their sum, and the BKM for all 16 wheels.
// bench/kinematics_callgrind.py runs this under callgrind and collects only
// inside evaluate_once(), so start-up and printing are not counted.
//
// Built for the ATmega2560 (the same script, with --avr), it instead times
// evaluate_once() in CPU cycles with Timer1 and writes "cycles N\n" byte by
// byte to GPIOR0, which the script's libsimavr run watches.
#include <stdint.h>

#include "kinematics.h"

#ifdef __AVR__
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/sleep.h>

#else
#include <stdio.h>
#endif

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

#ifdef __AVR__
namespace {

volatile uint16_t g_timer_overflows = 0;

void console_text(const char* text) {
  while (*text != '\0') GPIOR0 = static_cast<uint8_t>(*text++);
}

void console_u32(uint32_t value) {
  char digits[11];
  uint8_t n = 0;
  do {
    digits[n++] = static_cast<char>('0' + value % 10u);
    value /= 10u;
  } while (value != 0u);
  while (n > 0) GPIOR0 = static_cast<uint8_t>(digits[--n]);
}

// Timer1 at the CPU clock, overflows counted: a 32-bit cycle stamp.
uint32_t cycles_now() {
  const uint8_t sreg = SREG;
  cli();
  uint16_t high = g_timer_overflows;
  const uint16_t low = TCNT1;
  if ((TIFR1 & _BV(TOV1)) != 0 && low < 0x8000u) ++high;  // overflow not yet serviced
  SREG = sreg;
  return (static_cast<uint32_t>(high) << 16) | low;
}

}  // namespace

ISR(TIMER1_OVF_vect) { ++g_timer_overflows; }
#endif

int main() {
  const Geometry geom;
  float theta_rad[3];
  float rates_rad_s[3];
  for (int j = 0; j < 3; ++j) {
    theta_rad[j] = g_theta_deg[j] * kDegToRad;
    rates_rad_s[j] = g_rate_rad_s[j];
  }
  float wheels_rad_s[kWheelCount];
#ifdef __AVR__
  TCCR1A = 0;
  TCCR1B = _BV(CS10);  // no prescaler: one count per CPU cycle
  TIMSK1 = _BV(TOIE1);
  sei();
  const uint32_t t0 = cycles_now();
  const uint32_t t1 = cycles_now();  // the cost of taking a stamp, subtracted below
  const Status status =
      evaluate_once(geom, theta_rad, rates_rad_s, g_v_m_s, g_phi_rad, g_omega_rad_s, wheels_rad_s);
  const uint32_t t2 = cycles_now();
  console_text(status == Status::kOk ? "cycles " : "error ");
  console_u32((t2 - t1) - (t1 - t0));
  console_text("\n");
  cli();
  sleep_cpu();  // simavr ends the run: sleeping with interrupts off
  return 0;
#else
  const Status status =
      evaluate_once(geom, theta_rad, rates_rad_s, g_v_m_s, g_phi_rad, g_omega_rad_s, wheels_rad_s);
  if (status != Status::kOk) return 1;
  // Printed so the result is used (and can be eyeballed).
  for (int k = 0; k < kWheelCount; ++k) printf("%s%.5f", k ? " " : "", static_cast<double>(wheels_rad_s[k]));
  printf("\n");
  return 0;
#endif
}
