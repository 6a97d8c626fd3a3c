// The simulated Mega 2560 that the native digital twin runs the firmware core on.
//
// Time is simulated (nanoseconds, integer so runs are exactly repeatable). Each UART
// behaves like the firmware's own USART driver on the Mega (firmware/arduino/uart.h) with
// the board's ring sizes (firmware/core/board_limits.h: host 256/256, Roboclaw 64/64,
// encoders 32/32 bytes): an RX ring that holds size - 1 bytes and drops bytes when full, a
// TX ring of size - 1 bytes behind the UDR buffer and the shift register, and every byte
// taking 10 bit times on the wire (8N1) in both directions. The watchdog period is the
// board's too (250 ms). The peer (the Python world) sees a TX byte only once its stop bit
// has left the wire.
//
// This file is outside the portable core: heap and the standard library are fine here.
#pragma once

#include <stddef.h>
#include <stdint.h>

#include <deque>
#include <vector>

#include "board_limits.h"
#include "hal.h"

namespace htetro {
namespace sim {

constexpr uint64_t kNsPerUs = 1000u;
constexpr uint64_t kNsPerS = 1000000000u;
constexpr uint32_t kBitsPerByte = 10u;     // start + 8 data + stop
constexpr uint16_t kEepromBytes = board::kEepromBytes;
// A main loop that stops feeding the watchdog this long is hung.
constexpr uint64_t kWatchdogTimeoutNs = static_cast<uint64_t>(board::kWatchdogTimeoutMs) * 1000u * kNsPerUs;

struct TimedByte {
  uint64_t time_ns;  // RX: when the stop bit arrives; TX: when the stop bit has left
  uint8_t value;
};

class SimPort final : public BytePort {
 public:
  // Ring sizes as the board allocates them; each ring holds one byte less (one slot stays empty).
  SimPort(const uint64_t& now_ns, size_t rx_ring_bytes, size_t tx_ring_bytes)
      : now_ns_(now_ns), rx_capacity_(rx_ring_bytes - 1), tx_capacity_(tx_ring_bytes - 1) {}

  // BytePort, used by the firmware.
  void begin(uint32_t baud) override;
  size_t available() const override { return rx_.size(); }
  int read() override;
  size_t write(const uint8_t* data, size_t len) override;
  size_t tx_free() const override;
  bool tx_idle() const override { return tx_last_done_ns_ <= now_ns_; }
  uint32_t rx_overruns() const override { return rx_overruns_; }

  // Peer side, used by the simulator.
  uint32_t baud() const { return baud_; }
  uint64_t byte_time_ns() const;
  // Queues bytes that arrive one after another from start_ns on; returns false when the UART
  // is not enabled (no begin() yet), in which case the bytes are lost as on the board.
  bool queue_rx(const uint8_t* data, size_t len, uint64_t start_ns);
  // Moves bytes whose stop bit has arrived by now into the RX ring.
  void deliver_rx();
  // Earliest future time at which a queued RX byte arrives (UINT64_MAX if none).
  uint64_t next_rx_ns() const { return pending_rx_.empty() ? UINT64_MAX : pending_rx_.front().time_ns; }
  // Wire-finished TX bytes not yet handed to the peer.
  size_t take_tx(uint8_t* data, uint64_t* done_ns, size_t max);
  bool tx_ready() const { return !tx_.empty() && tx_.front().time_ns <= now_ns_; }
  bool tx_busy() const { return tx_last_done_ns_ > now_ns_; }
  uint64_t tx_last_done_ns() const { return tx_last_done_ns_; }
  // A reset of the MCU: the UART is disabled, its rings are lost, a byte in flight is cut off.
  void hardware_reset();

 private:
  size_t unfinished_tx() const;  // written bytes whose stop bit has not left yet

  const uint64_t& now_ns_;
  size_t rx_capacity_;  // bytes the RX ring holds
  size_t tx_capacity_;  // bytes the TX ring holds (the USART holds two more)
  uint32_t baud_ = 0;
  std::deque<uint8_t> rx_;             // what the firmware can read()
  std::deque<TimedByte> pending_rx_;   // still on the wire towards the firmware
  uint64_t rx_line_free_ns_ = 0;       // when the RX line has finished its last queued byte
  std::deque<TimedByte> tx_;           // written by the firmware, finishing at time_ns
  uint64_t tx_last_done_ns_ = 0;
  uint32_t rx_overruns_ = 0;
};

class SimEeprom final : public Eeprom {
 public:
  SimEeprom() : cells_(kEepromBytes, 0xFFu) {}
  uint16_t size() const override { return kEepromBytes; }
  uint8_t read(uint16_t addr) const override { return addr < kEepromBytes ? cells_[addr] : 0xFFu; }
  void update(uint16_t addr, uint8_t value) override;
  uint32_t writes() const { return writes_; }
  std::vector<uint8_t>& cells() { return cells_; }
  const std::vector<uint8_t>& cells() const { return cells_; }

 private:
  std::vector<uint8_t> cells_;  // erased cells read 0xFF
  uint32_t writes_ = 0;         // wear counter: writes that changed a cell
};

class SimBoard final : public Board {
 public:
  SimBoard();
  BytePort& port(PortId id) override { return *ports_[static_cast<uint8_t>(id) % kPortCount]; }
  Eeprom& eeprom() override { return eeprom_; }
  uint32_t micros() override { return static_cast<uint32_t>(now_ns_ / kNsPerUs); }
  void feed_watchdog() override { last_feed_ns_ = now_ns_; }
  ResetCause reset_cause() const override { return reset_cause_; }
  void reboot() override { reboot_requested_ = true; }

  SimPort& sim_port(uint8_t index) { return *ports_[index]; }
  const SimPort& sim_port(uint8_t index) const { return *ports_[index]; }
  SimEeprom& sim_eeprom() { return eeprom_; }
  const SimEeprom& sim_eeprom() const { return eeprom_; }

  uint64_t now_ns() const { return now_ns_; }
  void set_now_ns(uint64_t t_ns) { now_ns_ = t_ns; }
  bool watchdog_expired() const { return now_ns_ - last_feed_ns_ > kWatchdogTimeoutNs; }
  bool take_reboot_request() {
    const bool requested = reboot_requested_;
    reboot_requested_ = false;
    return requested;
  }
  // Every peripheral back to its power-up state except the EEPROM and the clock.
  void hardware_reset(ResetCause cause);

 private:
  uint64_t now_ns_ = 0;
  SimPort host_;
  SimPort roboclaw_;
  SimPort encoder_;
  SimPort* ports_[kPortCount];
  SimEeprom eeprom_;
  uint64_t last_feed_ns_ = 0;
  ResetCause reset_cause_ = ResetCause::kPowerOn;
  bool reboot_requested_ = false;
};

}  // namespace sim
}  // namespace htetro
