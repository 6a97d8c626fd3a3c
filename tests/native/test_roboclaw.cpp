// RoboclawBus against byte-level emulated controllers (packet serial as documented:
// writes acked with 0xFF, reads answered with data + CRC-16/XMODEM, bad packets
// ignored) and against the public vectors of docs/hardware.md.
#include <doctest/doctest.h>

#include <random>
#include <vector>

#include "crc.h"
#include "fake_port.h"
#include "roboclaw.h"
#include "support_roboclaw_wire.h"

using namespace htetro;
using namespace htetro::test;

namespace {

using Bytes = std::vector<uint8_t>;

enum class Fault { kNone, kSilent, kWrongAck, kBadCrc, kPartial, kExtraBytes, kGarbage };

struct EmulatedRoboclaw {
  bool present = true;
  Fault fault = Fault::kNone;
  int32_t m1_qpps = 0, m2_qpps = 0;        // last commanded
  int32_t meas1_qpps = 0, meas2_qpps = 0;  // what command 79 reports
  uint8_t serial_timeout = 0xEE;           // unset marker
  int speed_commands = 0;
  int reads = 0;
  int versions = 0;
  // health, as commands 90, 24, 49 and 82 report it
  uint32_t status = 0;
  uint16_t battery_dv = 74;
  int16_t current_ma10[2] = {10, -20};
  uint16_t temp_dc = 251;
  int health_reads[4] = {0, 0, 0, 0};  // 90, 24, 49, 82
};

// Eight controllers on one bus; answers after latency_us.
struct EmulatedBus {
  EmulatedRoboclaw units[8];
  uint32_t latency_us = 300;
  std::mt19937 rng{1234};

  void attach(FakePort& port) {
    port.set_responder([this](FakePort& p, const Bytes& f) { on_frame(p, f); });
  }

  void on_frame(FakePort& port, const Bytes& f) {
    if (f.size() < 2 || f[0] < 0x80 || f[0] > 0x87) return;
    EmulatedRoboclaw& u = units[f[0] - 0x80];
    if (!u.present) return;
    Bytes reply;
    const uint8_t cmd = f[1];
    if (cmd == 37 && f.size() == 12 && xmodem_ok(f)) {
      u.m1_qpps = be32(&f[2]);
      u.m2_qpps = be32(&f[6]);
      ++u.speed_commands;
      reply.push_back(0xFF);
    } else if (cmd == 14 && f.size() == 5 && xmodem_ok(f)) {
      u.serial_timeout = f[2];
      reply.push_back(0xFF);
    } else if (cmd == 79 && f.size() == 2) {
      ++u.reads;
      reply = {f[0], f[1]};
      put_be32(reply, u.meas1_qpps);
      put_be32(reply, u.meas2_qpps);
      put_xmodem(reply);
      reply.erase(reply.begin(), reply.begin() + 2);
    } else if (cmd == 21 && f.size() == 2) {
      ++u.versions;
      const char text[] = "USB Roboclaw 2x7a v4.1.34\n";
      reply = {f[0], f[1]};
      reply.insert(reply.end(), text, text + sizeof text);  // includes the NUL
      put_xmodem(reply);
      reply.erase(reply.begin(), reply.begin() + 2);
    } else if ((cmd == 90 || cmd == 24 || cmd == 49 || cmd == 82) && f.size() == 2) {
      reply = {f[0], f[1]};
      if (cmd == 90) {
        ++u.health_reads[0];
        put_be32(reply, static_cast<int32_t>(u.status));
      } else if (cmd == 24) {
        ++u.health_reads[1];
        put_be16(reply, u.battery_dv);
      } else if (cmd == 49) {
        ++u.health_reads[2];
        put_be16(reply, static_cast<uint16_t>(u.current_ma10[0]));
        put_be16(reply, static_cast<uint16_t>(u.current_ma10[1]));
      } else {
        ++u.health_reads[3];
        put_be16(reply, u.temp_dc);
      }
      put_xmodem(reply);
      reply.erase(reply.begin(), reply.begin() + 2);
    } else {
      return;  // a bad packet gets no answer
    }
    switch (u.fault) {
      case Fault::kNone: break;
      case Fault::kSilent: return;
      case Fault::kWrongAck:
        if (reply.size() == 1) reply[0] = 0xFE;
        break;
      case Fault::kBadCrc: reply.back() ^= 0x01; break;
      case Fault::kPartial: reply.resize(reply.size() / 2); break;
      case Fault::kExtraBytes: reply.push_back(0x55); reply.push_back(0xAA); break;
      case Fault::kGarbage: {
        const size_t n = rng() % 14;
        reply.assign(n, 0);
        for (auto& b : reply) b = static_cast<uint8_t>(rng());
        break;
      }
    }
    const uint32_t request_end = port.tx_end_us();
    port.inject(reply, request_end + latency_us);
  }
};

struct Rig {
  FakeClock clock;
  FakePort port{clock, 115200};
  EmulatedBus bus;
  RoboclawConfig config;
  RoboclawBus driver;

  explicit Rig(uint8_t count = 8, uint32_t baud = 115200) : port(clock, baud) {
    config.count = count;
    config.baud = baud;
    clock.now_us = 1000;
    bus.attach(port);
  }
  void begin() { driver.begin(port, config); }
  bool run(uint32_t max_us) {
    return run_until(clock, [this](uint32_t now) { driver.poll(now); }, [this] { return driver.cycle_done(); },
                     max_us);
  }
  void probe() {
    begin();
    driver.start_probe(clock.now_us);
    REQUIRE(run(2000000));
  }
  bool cycle(uint32_t max_us = 66000) {
    if (!driver.start_cycle(clock.now_us)) return false;
    return run(max_us);
  }
};

std::vector<Bytes> frames_with_cmd(const FakePort& port, uint8_t cmd) {
  std::vector<Bytes> out;
  for (const Written& w : port.log()) {
    if (w.bytes.size() >= 2 && w.bytes[1] == cmd) out.push_back(w.bytes);
  }
  return out;
}

}  // namespace

TEST_CASE("SpeedM1M2(1000, -1000) at 0x80 is the documented packet") {
  Rig rig(1);
  rig.probe();
  rig.port.clear_log();
  rig.driver.set_speed(0, 0, 1000);
  rig.driver.set_speed(0, 1, -1000);
  REQUIRE(rig.cycle());
  const auto speeds = frames_with_cmd(rig.port, 37);
  REQUIRE(speeds.size() == 1);
  CHECK(speeds[0] == Bytes{0x80, 0x25, 0x00, 0x00, 0x03, 0xE8, 0xFF, 0xFF, 0xFC, 0x18, 0x82, 0x90});
  CHECK(rig.bus.units[0].m1_qpps == 1000);
  CHECK(rig.bus.units[0].m2_qpps == -1000);
}

TEST_CASE("the probe reads every version and sets the serial timeout: SetTimeout(1.0 s) vector") {
  Rig rig;
  rig.config.serial_timeout_100ms = 10;
  rig.probe();
  CHECK(rig.driver.probed_mask() == 0xFF);
  CHECK(rig.driver.missing_mask() == 0);
  for (const auto& u : rig.bus.units) {
    CHECK(u.versions == 1);
    CHECK(u.serial_timeout == 10);
  }
  const auto timeouts = frames_with_cmd(rig.port, 14);
  REQUIRE(timeouts.size() == 8);
  CHECK(timeouts[0] == Bytes{0x80, 0x0E, 0x0A, 0xB9, 0x1F});
  // Every version request is the bare addr, cmd pair (no CRC on reads).
  const auto versions = frames_with_cmd(rig.port, 21);
  REQUIRE(versions.size() == 8);
  CHECK(versions[7] == Bytes{0x87, 0x15});
}

TEST_CASE("cycles cannot start before the probe has finished") {
  Rig rig;
  rig.begin();
  CHECK_FALSE(rig.driver.start_cycle(rig.clock.now_us));
  rig.driver.start_probe(rig.clock.now_us);
  CHECK_FALSE(rig.driver.start_cycle(rig.clock.now_us));
  REQUIRE(rig.run(2000000));
  CHECK(rig.driver.start_cycle(rig.clock.now_us));
}

TEST_CASE("a cycle at 115200 commands all eight and reads all eight back within the budget") {
  Rig rig;
  rig.probe();
  for (uint8_t c = 0; c < 8; ++c) {
    rig.bus.units[c].meas1_qpps = 100 * c + 1;
    rig.bus.units[c].meas2_qpps = -(100 * c + 2);
    rig.driver.set_speed(c, 0, 1000 + c);
    rig.driver.set_speed(c, 1, -2000 - c);
  }
  const uint32_t t0 = rig.clock.now_us;
  REQUIRE(rig.cycle());
  CHECK(rig.clock.now_us - t0 < rig.config.cycle_budget_us);
  for (uint8_t c = 0; c < 8; ++c) {
    CHECK(rig.bus.units[c].m1_qpps == 1000 + c);
    CHECK(rig.bus.units[c].m2_qpps == -2000 - c);
    CHECK(rig.driver.measured_qpps(c, 0) == 100 * c + 1);
    CHECK(rig.driver.measured_qpps(c, 1) == -(100 * c + 2));
    CHECK(rig.driver.measurement_age_us(c, rig.clock.now_us) < 66000u);
  }
  CHECK(rig.driver.stats().timeouts == 0);
  CHECK(rig.driver.stats().crc_errors == 0);
  CHECK(rig.driver.roboclaw_stats().skipped_reads == 0);
}

TEST_CASE("only 0xFF is an ack: a wrong ack byte fails, is retried, then marks the controller missing") {
  Rig rig;
  rig.config.retries = 2;
  rig.config.fault_after_failures = 3;
  rig.probe();
  rig.bus.units[2].fault = Fault::kWrongAck;
  REQUIRE(rig.cycle());
  CHECK(rig.driver.roboclaw_stats().bad_acks == 3);   // first try + 2 retries
  CHECK(rig.driver.roboclaw_stats().retries == 2);
  CHECK(rig.driver.missing_mask() == (1u << 2));
  CHECK(rig.driver.unacked_mask() == (1u << 2));
  CHECK(rig.driver.failures(2) == 3);
  CHECK(rig.bus.units[2].reads == 0);  // no reads of a controller gone missing
  CHECK(rig.driver.failures(1) == 0);
}

TEST_CASE("a silent controller times out, is retried only after a 10 ms gap, and becomes missing") {
  Rig rig;
  rig.config.reply_timeout_us = 2000;  // three tries and their gaps fit the 50 ms budget
  rig.probe();
  rig.bus.units[5].present = false;
  rig.port.clear_log();
  REQUIRE(rig.cycle(200000));
  CHECK(rig.driver.missing_mask() == (1u << 5));
  CHECK(rig.driver.stats().timeouts == 3);
  // Every request that follows a failed exchange starts >= 10 ms after the failure,
  // i.e. >= reply deadline + gap after the failing request.
  const auto& log = rig.port.log();
  for (size_t i = 1; i < log.size(); ++i) {
    if (log[i - 1].bytes[0] == 0x85 && log[i - 1].bytes[1] == 37) {
      CHECK(log[i].at_us - log[i - 1].at_us >= rig.config.reply_timeout_us + rig.config.retry_gap_us);
    }
  }
  // The other seven still got their speeds.
  for (uint8_t c = 0; c < 8; ++c) {
    if (c != 5) CHECK(rig.bus.units[c].speed_commands == 1);
  }
  // While missing it is still commanded each cycle, but without retries or reads.
  rig.port.clear_log();
  REQUIRE(rig.cycle(200000));
  int to_5 = 0;
  for (const Written& w : rig.port.log()) to_5 += (w.bytes[0] == 0x85);
  CHECK(to_5 == 1);
}

TEST_CASE("four dead controllers never starve the four live ones, and each dead one is retried in turn") {
  Rig rig;
  rig.config.reply_timeout_us = 10000;
  rig.probe();
  for (uint8_t c = 0; c < 4; ++c) rig.bus.units[c].present = false;
  for (int i = 0; i < 6; ++i) REQUIRE(rig.cycle(200000));  // until all four are missing
  REQUIRE(rig.driver.missing_mask() == 0x0F);
  for (auto& u : rig.bus.units) u.speed_commands = 0;
  rig.port.clear_log();
  for (int i = 0; i < 8; ++i) {
    const uint32_t t0 = rig.clock.now_us;
    REQUIRE(rig.cycle(66000));
    CHECK(rig.clock.now_us - t0 <= rig.config.cycle_budget_us);
    rig.clock.now_us = t0 + 66000;  // the next tick
  }
  for (uint8_t c = 4; c < 8; ++c) CHECK(rig.bus.units[c].speed_commands == 8);
  int attempts[4] = {0, 0, 0, 0};
  for (const Written& w : rig.port.log()) {
    if (w.bytes[0] < 0x84 && w.bytes[1] == 37) ++attempts[w.bytes[0] - 0x80];
  }
  for (int a : attempts) CHECK(a == 2);
}

TEST_CASE("a controller that answers again is cleared and given its serial timeout again") {
  Rig rig;
  rig.config.serial_timeout_100ms = 7;
  rig.config.reply_timeout_us = 2000;
  rig.probe();
  rig.bus.units[4].present = false;
  REQUIRE(rig.cycle(200000));
  REQUIRE(rig.driver.missing_mask() == (1u << 4));
  rig.bus.units[4] = EmulatedRoboclaw{};  // power-cycled: timeout forgotten
  REQUIRE(rig.cycle(200000));             // the speed command's ack clears it
  CHECK(rig.driver.missing_mask() == 0);
  REQUIRE(rig.cycle(200000));             // the next cycle re-sends command 14
  CHECK(rig.bus.units[4].serial_timeout == 7);
}

TEST_CASE("a read reply with a bad CRC is refused and leaves the old measurement") {
  Rig rig;
  rig.probe();
  rig.bus.units[1].meas1_qpps = 4242;
  REQUIRE(rig.cycle());
  REQUIRE(rig.driver.measured_qpps(1, 0) == 4242);
  rig.bus.units[1].meas1_qpps = 9999;
  rig.bus.units[1].fault = Fault::kBadCrc;
  const uint32_t crc_before = rig.driver.stats().crc_errors;
  REQUIRE(rig.cycle(200000));
  CHECK(rig.driver.stats().crc_errors > crc_before);
  CHECK(rig.driver.measured_qpps(1, 0) == 4242);
}

TEST_CASE("a partial reply ends in a timeout, not in a misread") {
  Rig rig;
  rig.probe();
  rig.bus.units[0].meas1_qpps = 77;
  rig.bus.units[0].fault = Fault::kPartial;
  REQUIRE(rig.cycle(200000));
  CHECK(rig.driver.stats().timeouts >= 1);
  CHECK(rig.driver.measured_qpps(0, 0) == 0);
  CHECK(rig.driver.measurement_age_us(0, rig.clock.now_us) == 0xFFFFFFFFu);
}

TEST_CASE("extra bytes after a reply are flushed before the next request and do not desync") {
  Rig rig;
  rig.probe();
  rig.bus.units[3].fault = Fault::kExtraBytes;
  for (uint8_t c = 0; c < 8; ++c) rig.bus.units[c].meas2_qpps = 10 + c;
  const uint32_t stale_before = rig.driver.roboclaw_stats().stale_bytes;
  REQUIRE(rig.cycle());
  CHECK(rig.driver.roboclaw_stats().stale_bytes >= stale_before + 4);  // after the ack and the read
  CHECK(rig.driver.missing_mask() == 0);
  for (uint8_t c = 0; c < 8; ++c) CHECK(rig.driver.measured_qpps(c, 1) == 10 + c);
}

TEST_CASE("stale bytes waiting in RX before a cycle are flushed, not taken as the reply") {
  Rig rig;
  rig.probe();
  rig.port.inject_now({0xFF, 0x00, 0x12, 0x34, 0xFF, 0xFF});
  rig.clock.advance(2000);
  rig.bus.units[0].meas1_qpps = 31337;
  REQUIRE(rig.cycle());
  CHECK(rig.driver.roboclaw_stats().stale_bytes >= 6);
  CHECK(rig.driver.measured_qpps(0, 0) == 31337);
  CHECK(rig.driver.stats().crc_errors == 0);
}

TEST_CASE("garbage replies never produce a measurement and never hang the bus") {
  Rig rig(2);
  rig.config.retries = 1;
  rig.probe();
  rig.bus.units[0].fault = Fault::kGarbage;
  rig.bus.units[0].meas1_qpps = 5;
  for (int i = 0; i < 200; ++i) {
    REQUIRE(rig.cycle(200000));
    CHECK(rig.driver.measured_qpps(0, 0) == 0);
  }
  CHECK(rig.driver.missing_mask() == 1u);
  CHECK(rig.driver.missing_mask() != 3u);
  CHECK(rig.bus.units[1].speed_commands == 200);
}

TEST_CASE("at 38400 the reads do not all fit; round robin reads every controller over a few cycles") {
  Rig rig(8, 38400);
  rig.config.baud = 38400;
  rig.config.cycle_budget_us = 50000;
  rig.probe();
  for (auto& u : rig.bus.units) u.reads = 0;
  for (int i = 0; i < 4; ++i) REQUIRE(rig.cycle());
  CHECK(rig.driver.roboclaw_stats().skipped_reads > 0);
  int total = 0;
  for (const auto& u : rig.bus.units) {
    CHECK(u.reads >= 1);
    total += u.reads;
  }
  CHECK(total < 32);
  // Every speed command still went out every cycle.
  for (const auto& u : rig.bus.units) CHECK(u.speed_commands == 4);
}

TEST_CASE("starting a cycle before the last ended counts an overrun and lets the exchange on the wire end") {
  Rig rig;
  rig.probe();
  REQUIRE(rig.driver.start_cycle(rig.clock.now_us));
  rig.driver.poll(rig.clock.now_us);  // first request on the wire
  REQUIRE_FALSE(rig.driver.cycle_done());
  REQUIRE(rig.driver.start_cycle(rig.clock.now_us));
  CHECK(rig.driver.roboclaw_stats().cycle_overruns == 1);
  REQUIRE(rig.run(66000));
  CHECK(rig.driver.stats().timeouts == 0);
  CHECK(rig.driver.missing_mask() == 0);
}

TEST_CASE("a version reply with a bad CRC does not count as probed, and no timeout is sent to it") {
  Rig rig(2);
  rig.bus.units[1].fault = Fault::kBadCrc;
  rig.probe();
  CHECK(rig.driver.probed_mask() == 1u);
  CHECK(rig.bus.units[1].serial_timeout == 0xEE);
  CHECK(rig.driver.stats().crc_errors == 3);  // first try + 2 retries
}

TEST_CASE("an absent controller in the probe: every try waits its full deadline, then the 10 ms gap") {
  Rig rig(2);
  rig.config.reply_timeout_us = 5000;
  rig.bus.units[0].present = false;
  rig.probe();
  std::vector<uint32_t> tries;
  for (const Written& w : rig.port.log()) {
    if (w.bytes[0] == 0x80) tries.push_back(w.at_us);
  }
  REQUIRE(tries.size() == 3);  // version: first try + 2 retries; no timeout command
  const uint32_t byte_us = rig.port.byte_time_us();
  const uint32_t min_spacing = (2 + 50) * byte_us + rig.config.reply_timeout_us + rig.config.retry_gap_us;
  CHECK(tries[1] - tries[0] >= min_spacing);
  CHECK(tries[2] - tries[1] >= min_spacing);
  CHECK(rig.driver.probed_mask() == 0x2);
  CHECK(rig.driver.missing_mask() == 0x1);
  CHECK(rig.driver.stats().timeouts == 3);
}

TEST_CASE("a request sent with a stale `now` is not timed out before its reply could arrive") {
  Rig rig(1);
  rig.probe();
  rig.bus.units[0].meas1_qpps = 123;
  REQUIRE(rig.driver.start_cycle(rig.clock.now_us));
  // The caller's pass began 20 ms ago (a long link or control pass).
  rig.driver.poll(rig.clock.now_us - 20000);
  REQUIRE(rig.run(66000));
  CHECK(rig.driver.stats().timeouts == 0);
  CHECK(rig.driver.measured_qpps(0, 0) == 123);
}

TEST_CASE("a reply deadline is the exact wire time of both frames plus reply_timeout, after any begin()") {
  // The wire times are worked out once at begin(); a later begin() at another baud must
  // use the new rate. Version read: 2 request + 50 reply bytes, 10 bits each, rounded up.
  for (const uint32_t baud : {9600u, 38400u, 115200u}) {
    CAPTURE(baud);
    Rig rig(1, baud);
    rig.bus.units[0].present = false;
    rig.config.baud = 9600u + 115200u - baud;  // some other rate first
    rig.begin();
    rig.config.baud = baud;
    rig.begin();
    rig.driver.start_probe(rig.clock.now_us);
    const uint32_t t0 = rig.clock.now_us;
    rig.driver.poll(t0);  // the request goes out
    REQUIRE(rig.port.log().size() == 1);
    rig.driver.poll(t0);  // the reply timer starts
    const uint32_t wait_us = (52u * 10u * 1000000u + baud - 1u) / baud + rig.config.reply_timeout_us;
    rig.clock.now_us = t0 + wait_us - 1;
    rig.driver.poll(rig.clock.now_us);
    CHECK(rig.driver.stats().timeouts == 0);
    rig.clock.now_us = t0 + wait_us;
    rig.driver.poll(rig.clock.now_us);
    CHECK(rig.driver.stats().timeouts == 1);
    // The retry waits out the gap to the microsecond, then goes out.
    rig.clock.now_us = t0 + wait_us + rig.config.retry_gap_us - 1;
    rig.driver.poll(rig.clock.now_us);
    CHECK(rig.port.log().size() == 1);
    rig.clock.now_us = t0 + wait_us + rig.config.retry_gap_us;
    rig.driver.poll(rig.clock.now_us);
    CHECK(rig.port.log().size() == 2);
  }
}

TEST_CASE("passes with nothing due change nothing: an idle bus sends nothing until the next cycle") {
  Rig rig(2);
  rig.probe();
  REQUIRE(rig.cycle());
  const size_t sent = rig.port.log().size();
  const uint32_t transactions = rig.driver.stats().transactions;
  for (int i = 0; i < 1000; ++i) {
    rig.clock.advance(100);
    rig.driver.poll(rig.clock.now_us);
  }
  CHECK(rig.port.log().size() == sent);
  CHECK(rig.driver.stats().transactions == transactions);
  CHECK(rig.driver.cycle_done());
  REQUIRE(rig.cycle());
  CHECK(rig.port.log().size() == sent + 6);  // speeds and a read for each of the two, two health reads
}

TEST_CASE("a reading never renewed is not fresh again when the microsecond clock wraps (71.6 min)") {
  // Issue 9 item 10: the age was now - measured_at in 32 bits, so 2^32 us after the last reading of a
  // controller whose replies all fail, its old speeds looked a few microseconds old again.
  Rig rig;
  rig.probe();
  rig.bus.units[1].meas1_qpps = 4242;
  REQUIRE(rig.cycle());
  const uint32_t measured_at = rig.clock.now_us;
  REQUIRE(rig.driver.measurement_age_us(1, measured_at) < 66000);
  rig.bus.units[1].fault = Fault::kBadCrc;  // from now on every read of it is refused
  // The firmware starts a bus cycle every 66 ms; the exchanges themselves do not matter here.
  const uint32_t period_us = 66000;
  const uint32_t cycles = 0xFFFFFFFFu / period_us + 1;  // one clock wrap
  for (uint32_t i = 0; i < cycles; ++i) {
    rig.clock.now_us += period_us;
    rig.driver.start_cycle(rig.clock.now_us);
  }
  const uint32_t since = rig.clock.now_us - measured_at;  // what 32 bits make of 71.6 min + a bit
  REQUIRE(since < 66000);
  CHECK(rig.driver.measurement_age_us(1, rig.clock.now_us) == 0xFFFFFFFFu);
  // A reading 10 s old is forgotten too, while a fresh one is reported as fresh.
  rig.bus.units[1].fault = Fault::kNone;
  REQUIRE(rig.cycle(400000));
  CHECK(rig.driver.measurement_age_us(1, rig.clock.now_us) < 400000);
}

TEST_CASE("health reads: each controller's error word every 8 cycles, battery, currents, temperature every 24") {
  Rig rig;
  rig.probe();
  rig.bus.units[6].status = 0x00020100;       // M1 speed error and an M2 over-current warning
  rig.bus.units[6].battery_dv = 71;
  rig.bus.units[6].current_ma10[0] = -523;    // 5.23 A backwards
  rig.bus.units[6].temp_dc = 412;
  for (int i = 0; i < 8; ++i) {
    REQUIRE(rig.cycle());
    rig.clock.advance(66000);
  }
  for (const auto& u : rig.bus.units) CHECK(u.health_reads[0] == 1);
  CHECK(rig.driver.error_mask() == 0x40);
  CHECK(rig.driver.health(6).error_bits == 0x0100);  // warnings (>= 0x10000) are not kept
  for (int i = 0; i < 16; ++i) {
    REQUIRE(rig.cycle());
    rig.clock.advance(66000);
  }
  for (const auto& u : rig.bus.units) {
    CHECK(u.health_reads[0] == 3);
    CHECK(u.health_reads[1] == 1);
    CHECK(u.health_reads[2] == 1);
    CHECK(u.health_reads[3] == 1);
  }
  CHECK(rig.driver.battery_mask() == 0xFF);
  CHECK(rig.driver.health(6).battery_dv == 71);
  CHECK(rig.driver.health(6).current_da[0] == 52);  // |I| in 0.1 A
  CHECK(rig.driver.health(6).current_da[1] == 2);
  CHECK(rig.driver.health(6).temp_c == 41);
  CHECK(rig.driver.health(0).temp_c == 25);
  CHECK(rig.driver.stats().timeouts == 0);
  CHECK(rig.driver.roboclaw_stats().skipped_reads == 0);
  rig.bus.units[6].status = 0;
  for (int i = 0; i < 8; ++i) {
    REQUIRE(rig.cycle());
    rig.clock.advance(66000);
  }
  CHECK(rig.driver.error_mask() == 0);
}

TEST_CASE("health reads skip a missing controller and fit after the speed reads at 115200") {
  Rig rig;
  rig.config.reply_timeout_us = 10000;
  rig.probe();
  rig.bus.units[2].present = false;
  for (int i = 0; i < 6; ++i) REQUIRE(rig.cycle(200000));  // until it is missing
  for (auto& u : rig.bus.units) u.health_reads[0] = u.health_reads[1] = 0;
  for (int i = 0; i < 24; ++i) {
    const uint32_t t0 = rig.clock.now_us;
    REQUIRE(rig.cycle(66000));
    CHECK(rig.clock.now_us - t0 <= rig.config.cycle_budget_us);
    rig.clock.now_us = t0 + 66000;
  }
  REQUIRE(rig.driver.missing_mask() == 0x04);
  for (uint8_t c = 0; c < 8; ++c) {
    if (c == 2) continue;
    CHECK(rig.bus.units[c].health_reads[0] >= 3);
    CHECK(rig.bus.units[c].health_reads[1] >= 1);
  }
  CHECK((rig.driver.battery_mask() & 0x04) == 0);
}
