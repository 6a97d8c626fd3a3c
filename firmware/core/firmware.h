// The whole firmware as one object: parameters, the three buses, the host link,
// the controller and the fixed-period control loop. The Arduino layer makes one
// static instance and calls setup() once, then poll() forever; the native
// simulator makes one per simulated robot. Nothing in here blocks.
#pragma once

#include <stdint.h>

#include "app.h"
#include "hal.h"

namespace htetro {

// Loop timing figures reported in telemetry.
struct LoopStats {
  uint32_t exec_last_us = 0;   // execution time of the last control cycle
  uint32_t exec_max_us = 0;    // worst execution time since boot (or last clear)
  uint32_t overruns = 0;       // cycles that started a full period late or more
  uint32_t cycles = 0;         // control cycles run since boot
};

class Firmware : public App {
 public:
  Firmware();

  // Once after reset: read the reset cause, load parameters (defaults when the
  // EEPROM is blank/corrupt, reported), begin the ports at the parameter bauds,
  // start the Roboclaw probe and the host link.
  void setup(Board& board);

  // One pass of the main loop: service the ports, run a control cycle when its
  // period is due, feed the watchdog.
  void poll();

  // Introspection for tests and the simulator (definitions in firmware.cpp).
  uint8_t state() const;                 // a ControllerState value
  const LoopStats& loop_stats() const { return loop_; }

  // App (called by the link) is implemented in firmware.cpp.

 private:
  Board* board_ = nullptr;
  LoopStats loop_;
  uint32_t next_tick_us_ = 0;
};

}  // namespace htetro
