// The simulated board's UART model: 10-bit pacing, the board's ring sizes, TX idle,
// overruns, and what a reset keeps. The Python twin's timing rests on these.
#include <doctest/doctest.h>

#include "sim_board.h"

using htetro::PortId;
using htetro::ResetCause;
using htetro::sim::SimBoard;
using htetro::sim::SimPort;

namespace {
constexpr uint64_t kByteNs115200 = 86806;  // 10 bits at 115200 baud, rounded
}

TEST_CASE("TX bytes finish one byte time apart and the peer sees them only once on the wire") {
  SimBoard board;
  SimPort& port = board.sim_port(1);
  port.begin(115200);
  CHECK(port.byte_time_ns() == kByteNs115200);
  const uint8_t msg[3] = {0x80, 0x25, 0x00};
  CHECK(port.write(msg, 3) == 3);
  CHECK_FALSE(port.tx_idle());
  uint8_t data[8];
  uint64_t t[8];
  CHECK(port.take_tx(data, t, 8) == 0);  // nothing has left the wire at t = 0
  board.set_now_ns(2 * kByteNs115200);
  REQUIRE(port.take_tx(data, t, 8) == 2);
  CHECK(t[0] == kByteNs115200);
  CHECK(t[1] == 2 * kByteNs115200);
  CHECK(data[1] == 0x25);
  CHECK_FALSE(port.tx_idle());
  board.set_now_ns(3 * kByteNs115200);
  CHECK(port.tx_idle());
  CHECK(port.take_tx(data, t, 8) == 1);
}

TEST_CASE("the TX rings are the board's (host 256, Roboclaw 64, encoders 32) behind UDR and the shifter") {
  // Issue 9: the twin had 64-byte rings on every port, the board 256/64/32.
  struct Case {
    uint8_t port;
    size_t ring;
  };
  for (const Case c : {Case{0, 256}, Case{1, 64}, Case{2, 32}}) {
    CAPTURE(c.port);
    SimBoard board;
    SimPort& port = board.sim_port(c.port);
    port.begin(250000);
    uint8_t block[400] = {};
    CHECK(port.tx_free() == c.ring - 1);  // one slot stays empty
    CHECK(port.write(block, 400) == c.ring - 1);
    CHECK(port.tx_free() == 2);  // two of them went on into the UDR buffer and the shift register
    CHECK(port.write(block, 400) == 2);
    CHECK(port.tx_free() == 0);
    CHECK(port.write(block, 1) == 0);
    board.set_now_ns(port.byte_time_ns());  // the first byte is out: one more moves up
    CHECK(port.tx_free() == 1);
  }
}

TEST_CASE("RX bytes arrive paced from their start time; a full ring drops and counts") {
  SimBoard board;
  SimPort& port = board.sim_port(2);
  const uint8_t two[2] = {1, 2};
  CHECK_FALSE(port.queue_rx(two, 2, 0));  // UART not enabled yet: lost, as on the board
  port.begin(38400);
  const uint64_t byte_ns = port.byte_time_ns();
  REQUIRE(port.queue_rx(two, 2, 1000));
  CHECK(port.next_rx_ns() == 1000 + byte_ns);
  board.set_now_ns(1000 + byte_ns);
  port.deliver_rx();
  CHECK(port.available() == 1);
  CHECK(port.read() == 1);
  CHECK(port.read() == -1);
  // bytes queued while the line is busy follow the previous ones
  REQUIRE(port.queue_rx(two, 1, 0));
  CHECK(port.next_rx_ns() == 1000 + 2 * byte_ns);
  uint8_t many[80] = {};
  REQUIRE(port.queue_rx(many, 80, board.now_ns()));
  board.set_now_ns(board.now_ns() + 100 * byte_ns);
  port.deliver_rx();
  CHECK(port.available() == 31);  // the encoder port's 32-byte ring
  CHECK(port.rx_overruns() == 82 - 31);  // 82 bytes pending, 31 fit
}

TEST_CASE("the RX rings hold what the board's do: 255, 63 and 31 bytes") {
  for (const size_t ring : {size_t{256}, size_t{64}, size_t{32}}) {
    CAPTURE(ring);
    SimBoard board;
    SimPort& port = board.sim_port(ring == 256 ? 0 : (ring == 64 ? 1 : 2));
    port.begin(250000);
    uint8_t many[300] = {};
    REQUIRE(port.queue_rx(many, 300, 0));
    board.set_now_ns(400 * port.byte_time_ns());
    port.deliver_rx();
    CHECK(port.available() == ring - 1);
    CHECK(port.rx_overruns() == 300 - (ring - 1));
  }
}

TEST_CASE("a reset disables the UARTs and keeps the EEPROM") {
  SimBoard board;
  board.sim_eeprom().update(10, 0x42);
  CHECK(board.sim_eeprom().writes() == 1);
  board.sim_eeprom().update(10, 0x42);  // same value: no wear
  CHECK(board.sim_eeprom().writes() == 1);
  CHECK(board.eeprom().read(11) == 0xFF);
  SimPort& port = board.sim_port(0);
  port.begin(250000);
  const uint8_t b[4] = {1, 2, 3, 4};
  port.write(b, 4);
  board.set_now_ns(port.byte_time_ns());
  board.hardware_reset(ResetCause::kWatchdog);
  CHECK(board.reset_cause() == ResetCause::kWatchdog);
  CHECK(port.baud() == 0);
  uint8_t data[8];
  uint64_t t[8];
  CHECK(port.take_tx(data, t, 8) == 1);  // the finished byte stays, the rest never left
  CHECK(port.tx_idle());
  CHECK(board.eeprom().read(10) == 0x42);
}

TEST_CASE("the watchdog expires when the main loop stops feeding it for the board's 250 ms") {
  CHECK(htetro::sim::kWatchdogTimeoutNs == 250000000u);  // WDTO_250MS, as board_avr.cpp arms it
  SimBoard board;
  board.feed_watchdog();
  board.set_now_ns(htetro::sim::kWatchdogTimeoutNs);
  CHECK_FALSE(board.watchdog_expired());
  board.set_now_ns(htetro::sim::kWatchdogTimeoutNs + 1);
  CHECK(board.watchdog_expired());
  board.feed_watchdog();
  CHECK_FALSE(board.watchdog_expired());
  CHECK(board.micros() == static_cast<uint32_t>((htetro::sim::kWatchdogTimeoutNs + 1) / 1000));
}
