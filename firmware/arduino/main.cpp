// Entry point on the Mega: the Arduino core's init() (timer 0 for micros(), sei()),
// one board, one firmware, and the main loop. Replaces the core's main.cpp so that
// no HardwareSerial object or serialEventRun() is linked in.
#include <Arduino.h>

#include "board_avr.h"
#include "firmware.h"

namespace {
htetro::avr::AvrBoard board;
htetro::Firmware firmware;
}  // namespace

int main() {
  init();
  firmware.setup(board);
  board.start_watchdog();
  for (;;) firmware.poll();
}
