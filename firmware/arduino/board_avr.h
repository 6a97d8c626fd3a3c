// htetro::Board for the Arduino Mega 2560: the three UARTs (Serial = host over USB,
// Serial1 = Roboclaw bus, Serial2 = hinge encoder bus), the EEPROM, the watchdog,
// the reset cause and the painted-stack high-water mark.
#pragma once

#include <stdint.h>

#include "hal.h"

namespace htetro {
namespace avr {

class AvrEeprom final : public Eeprom {
 public:
  uint16_t size() const override;
  uint8_t read(uint16_t addr) const override;
  // Waits (feeding the watchdog) for the previous write, ~3.4 ms per changed byte.
  void update(uint16_t addr, uint8_t value) override;
};

class AvrBoard final : public Board {
 public:
  AvrBoard();
  BytePort& port(PortId id) override;
  Eeprom& eeprom() override { return eeprom_; }
  uint32_t micros() override;
  void feed_watchdog() override;
  ResetCause reset_cause() const override { return cause_; }
  void reboot() override;
  uint16_t stack_unused_bytes() override;

  // Arms the watchdog (~250 ms). Called by main() once setup is over; from then on
  // only the main loop (Firmware::poll via feed_watchdog) keeps the board alive.
  void start_watchdog();

 private:
  AvrEeprom eeprom_;
  ResetCause cause_;
};

}  // namespace avr
}  // namespace htetro
