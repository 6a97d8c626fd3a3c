// Board-level test doubles shared by the firmware and parameter tests: a RAM EEPROM
// that counts real writes, and a Board of three FakePorts on one fake clock.
#pragma once

#include <stdint.h>

#include <vector>

#include "fake_port.h"
#include "hal.h"

namespace htetro {
namespace test {

// RAM EEPROM, erased (0xFF) at start, that counts real writes (update() of an
// unchanged byte is free, as on the chip).
class RamEeprom final : public Eeprom {
 public:
  explicit RamEeprom(uint16_t size = 4096) : bytes_(size, 0xFF) {}
  uint16_t size() const override { return static_cast<uint16_t>(bytes_.size()); }
  uint8_t read(uint16_t addr) const override { return bytes_.at(addr); }
  void update(uint16_t addr, uint8_t value) override {
    if (bytes_.at(addr) != value) {
      bytes_[addr] = value;
      ++writes;
    }
  }
  std::vector<uint8_t> bytes_;
  uint32_t writes = 0;
};

// The three UARTs at the default baud rates (host 250000, Roboclaw 115200, encoders
// 38400) on a hand-driven clock, a RAM EEPROM, a counted watchdog and a scripted reset
// cause. Tests attach device emulators to rc and enc (FakePort::set_responder).
class ThreePortBoard : public Board {
 public:
  ThreePortBoard()
      : host(clock, 250000, 256, 256), rc(clock, 115200, 64, 64), enc(clock, 38400, 64, 64) {}
  BytePort& port(PortId id) override {
    switch (id) {
      case PortId::kHost: return host;
      case PortId::kRoboclaw: return rc;
      default: return enc;
    }
  }
  Eeprom& eeprom() override { return rom; }
  uint32_t micros() override { return clock.now_us; }
  void feed_watchdog() override { ++feeds; }
  ResetCause reset_cause() const override { return cause; }
  void reboot() override {}

  FakeClock clock;
  FakePort host, rc, enc;
  RamEeprom rom;
  ResetCause cause = ResetCause::kPowerOn;
  uint32_t feeds = 0;
};

}  // namespace test
}  // namespace htetro
