// The main loop's promise to the control tick: nothing the host sends, and no
// path-check sample, starts within the guard before a tick, so a cycle is never
// delayed by a command (set_shape runs collides(), ~2 ms on the Mega) or a
// sample. A fake board with a hand-driven clock; the buses stay silent (the
// link answers every command whatever the robot's state).
#include <doctest/doctest.h>

#include <memory>
#include <vector>

#include "fake_port.h"
#include "firmware.h"
#include "support_board.h"
#include "test_link_support.h"

using namespace htetro;
using namespace htetro::test;
using linktest::Bytes;

namespace {

class BlankEeprom final : public Eeprom {
 public:
  uint16_t size() const override { return 4096; }
  uint8_t read(uint16_t) const override { return 0xFF; }
  void update(uint16_t, uint8_t) override {}
};

// The shared three-port board with an EEPROM that stays blank: every setup loads defaults.
class QuietBoard final : public ThreePortBoard {
 public:
  Eeprom& eeprom() override { return blank; }
  BlankEeprom blank;
};

constexpr uint32_t kPeriodUs = 66000;  // loop_period_ms default
constexpr uint32_t kPassUs = 50;

// Passes of the main loop, kPassUs apart, until the clock reaches until_us.
void run_to(Firmware& fw, QuietBoard& b, uint32_t until_us) {
  while (static_cast<int32_t>(b.clock.now_us - until_us) < 0) {
    fw.poll();
    b.clock.advance(kPassUs);
  }
}

// When (by the fake clock) the firmware wrote the ack of sequence number seq; 0 if never.
uint32_t ack_time_us(const FakePort& host, uint8_t seq) {
  Bytes wire;
  for (const Written& w : host.log()) {
    wire.insert(wire.end(), w.bytes.begin(), w.bytes.end());
    for (const linktest::Frame& f : linktest::frames_in(wire)) {
      proto::Ack a;
      if (linktest::as(f, &a) && a.re_seq == seq) return w.at_us;
    }
  }
  return 0;
}

}  // namespace

TEST_CASE("firmware timing: a command that arrives just before the tick waits until the cycle has run") {
  auto b = std::make_unique<QuietBoard>();
  auto fw = std::make_unique<Firmware>();
  fw->setup(*b);                        // first tick at 66 ms
  const uint32_t tick_us = 4 * kPeriodUs;  // the fourth tick
  run_to(*fw, *b, tick_us - 2000);      // 2 ms before it: inside the guard
  REQUIRE(fw->loop_stats().cycles == 3);
  b->host.inject_now(linktest::frame_of(7, proto::HostHeartbeat{}));
  run_to(*fw, *b, tick_us - kPassUs);
  CHECK(ack_time_us(b->host, 7) == 0);  // read by no pass before the tick
  run_to(*fw, *b, tick_us + 5000);
  CHECK(fw->loop_stats().cycles == 4);
  const uint32_t acked = ack_time_us(b->host, 7);
  CHECK(acked >= tick_us);              // answered by the first pass after the cycle
  CHECK(acked < tick_us + 1000);
}

TEST_CASE("firmware timing: a command with time to spare before the tick is answered at once") {
  auto b = std::make_unique<QuietBoard>();
  auto fw = std::make_unique<Firmware>();
  fw->setup(*b);
  const uint32_t tick_us = 4 * kPeriodUs;
  run_to(*fw, *b, tick_us - 20000);
  b->host.inject_now(linktest::frame_of(9, proto::HostHeartbeat{}));
  run_to(*fw, *b, tick_us - 15000);
  const uint32_t acked = ack_time_us(b->host, 9);
  CHECK(acked != 0);
  CHECK(acked < tick_us - 15000);
}
