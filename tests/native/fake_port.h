// Scripted BytePort test double with a fake clock, for the bus drivers' tests.
//
// Time only moves when the test says so (FakeClock::advance). Bytes the test injects
// arrive one byte time apart at the port's baud rate and become readable once the
// clock has passed their arrival; bytes beyond the RX capacity are lost and counted
// as overruns, like a real UART ring buffer. Written bytes are logged with the time
// of the write() call and drain at the baud rate, so tx_free()/tx_idle() behave. A
// responder callback sees every write() (the drivers write whole frames in one call)
// and can answer by injecting bytes: that is how the tests emulate devices.
#pragma once

#include <stddef.h>
#include <stdint.h>

#include <deque>
#include <functional>
#include <vector>

#include "hal.h"

namespace htetro {
namespace test {

struct FakeClock {
  uint32_t now_us = 0;
  void advance(uint32_t us) { now_us += us; }
};

struct Written {
  uint32_t at_us;                // clock when write() was called
  std::vector<uint8_t> bytes;    // the bytes of that call
};

class FakePort final : public BytePort {
 public:
  using Responder = std::function<void(FakePort&, const std::vector<uint8_t>& frame)>;

  FakePort(FakeClock& clock, uint32_t baud, size_t rx_capacity = 64, size_t tx_capacity = 64)
      : clock_(clock), baud_(baud), rx_capacity_(rx_capacity), tx_capacity_(tx_capacity) {}

  // Wire time of one 8N1 character, rounded up.
  uint32_t byte_time_us() const { return (10u * 1000000u + baud_ - 1u) / baud_; }

  // Bytes that start arriving at start_us (default: now), one byte time apart.
  void inject(const std::vector<uint8_t>& bytes, uint32_t start_us) {
    uint32_t t = start_us;
    for (uint8_t b : bytes) {
      t += byte_time_us();  // a byte is readable once its stop bit is in
      pending_.push_back({t, b});
    }
  }
  void inject_now(const std::vector<uint8_t>& bytes) { inject(bytes, clock_.now_us); }
  // Time the last written byte leaves the wire.
  uint32_t tx_end_us() const { return tx_end_us_; }

  void set_responder(Responder r) { responder_ = std::move(r); }
  const std::vector<Written>& log() const { return log_; }
  void clear_log() { log_.clear(); }
  std::vector<uint8_t> all_written() const {
    std::vector<uint8_t> out;
    for (const Written& w : log_) out.insert(out.end(), w.bytes.begin(), w.bytes.end());
    return out;
  }

  // BytePort
  void begin(uint32_t baud) override { baud_ = baud; }
  size_t available() const override {
    settle();
    return rx_.size();
  }
  int read() override {
    settle();
    if (rx_.empty()) return -1;
    const uint8_t b = rx_.front();
    rx_.pop_front();
    return b;
  }
  size_t write(const uint8_t* data, size_t len) override {
    const size_t n = len < tx_free() ? len : tx_free();
    const uint32_t start = tx_idle() ? clock_.now_us : tx_end_us_;
    tx_end_us_ = start + static_cast<uint32_t>(n) * byte_time_us();
    in_flight_ += n;
    Written w{clock_.now_us, std::vector<uint8_t>(data, data + n)};
    log_.push_back(w);
    if (responder_) responder_(*this, w.bytes);
    return n;
  }
  size_t tx_free() const override {
    drain();
    return tx_capacity_ - in_flight_;
  }
  bool tx_idle() const override { return static_cast<int32_t>(clock_.now_us - tx_end_us_) >= 0; }
  uint32_t rx_overruns() const override {
    settle();
    return overruns_;
  }

 private:
  struct Timed {
    uint32_t at_us;
    uint8_t byte;
  };
  // Moves every byte that has arrived by now into the RX ring.
  void settle() const {
    while (!pending_.empty() && static_cast<int32_t>(clock_.now_us - pending_.front().at_us) >= 0) {
      if (rx_.size() < rx_capacity_) {
        rx_.push_back(pending_.front().byte);
      } else {
        ++overruns_;
      }
      pending_.pop_front();
    }
  }
  void drain() const {
    if (tx_idle()) {
      in_flight_ = 0;
      return;
    }
    const uint32_t left_us = tx_end_us_ - clock_.now_us;
    const size_t left = (left_us + byte_time_us() - 1) / byte_time_us();
    if (left < in_flight_) in_flight_ = left;
  }

  FakeClock& clock_;
  uint32_t baud_;
  size_t rx_capacity_;
  size_t tx_capacity_;
  mutable std::deque<Timed> pending_;
  mutable std::deque<uint8_t> rx_;
  mutable uint32_t overruns_ = 0;
  mutable size_t in_flight_ = 0;
  uint32_t tx_end_us_ = 0;
  std::vector<Written> log_;
  Responder responder_;
};

// Advances the clock in steps of step_us, calling poll(now) each step, until done()
// or max_us elapsed. Returns true if done() became true.
template <typename Poll, typename Done>
bool run_until(FakeClock& clock, Poll poll, Done done, uint32_t max_us, uint32_t step_us = 100) {
  const uint32_t end = clock.now_us + max_us;
  while (static_cast<int32_t>(clock.now_us - end) < 0) {
    poll(clock.now_us);
    if (done()) return true;
    clock.advance(step_us);
  }
  poll(clock.now_us);
  return done();
}

}  // namespace test
}  // namespace htetro
