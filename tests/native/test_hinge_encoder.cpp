// HingeEncoderBus + ModbusEncoderProtocol against byte-level emulated Modbus RTU
// encoders (function 0x03, CRC-16/MODBUS low byte first) and the public vector.
#include <doctest/doctest.h>

#include <math.h>
#include <string.h>

#include <random>
#include <vector>

#include "crc.h"
#include "encoder_modbus.h"
#include "fake_port.h"
#include "hinge_encoder.h"

using namespace htetro;
using namespace htetro::test;

namespace {

using Bytes = std::vector<uint8_t>;
constexpr float kDegToRad = kPi / 180.0f;

enum class Fault { kNone, kSilent, kBadCrc, kWrongAddress, kWrongFunction, kException, kPartial, kExtra, kGarbage };

struct EmulatedEncoder {
  uint16_t counts = 0;
  Fault fault = Fault::kNone;
  int requests = 0;
};

void put_modbus_crc(Bytes& f) {
  const uint16_t crc = crc16_modbus(f.data(), f.size());
  f.push_back(static_cast<uint8_t>(crc));
  f.push_back(static_cast<uint8_t>(crc >> 8));
}

struct EmulatedEncoders {
  EmulatedEncoder units[3];  // addresses 1, 2, 3
  uint16_t register_address = 0;
  uint32_t latency_us = 500;
  std::mt19937 rng{99};

  void attach(FakePort& port) {
    port.set_responder([this](FakePort& p, const Bytes& f) { on_frame(p, f); });
  }
  void on_frame(FakePort& port, const Bytes& f) {
    if (f.size() != 8 || f[0] < 1 || f[0] > 3) return;
    Bytes check(f.begin(), f.end() - 2);
    put_modbus_crc(check);
    if (check != f) return;  // a bad frame gets no answer
    if (f[1] != 0x03 || ((f[2] << 8) | f[3]) != register_address || f[4] != 0 || f[5] != 1) return;
    EmulatedEncoder& u = units[f[0] - 1];
    ++u.requests;
    Bytes reply{f[0], 0x03, 0x02, static_cast<uint8_t>(u.counts >> 8), static_cast<uint8_t>(u.counts)};
    switch (u.fault) {
      case Fault::kNone: put_modbus_crc(reply); break;
      case Fault::kSilent: return;
      case Fault::kBadCrc: put_modbus_crc(reply); reply[6] ^= 0x40; break;
      case Fault::kWrongAddress: reply[0] = static_cast<uint8_t>(f[0] + 1); put_modbus_crc(reply); break;
      case Fault::kWrongFunction: reply[1] = 0x04; put_modbus_crc(reply); break;
      case Fault::kException: reply = {f[0], 0x83, 0x02}; put_modbus_crc(reply); break;
      case Fault::kPartial: put_modbus_crc(reply); reply.resize(4); break;
      case Fault::kExtra: put_modbus_crc(reply); reply.push_back(0x00); reply.push_back(0x11); break;
      case Fault::kGarbage:
        reply.assign(rng() % 12, 0);
        for (auto& b : reply) b = static_cast<uint8_t>(rng());
        break;
    }
    port.inject(reply, port.tx_end_us() + latency_us);
  }
};

struct Rig {
  FakeClock clock;
  FakePort port{clock, 38400, 32, 32};
  EmulatedEncoders encoders;
  EncoderConfig config;
  ModbusEncoderProtocol protocol{0, 360};
  HingeEncoderBus bus;

  Rig() {
    clock.now_us = 5000;
    encoders.attach(port);
  }
  void begin() { bus.begin(port, protocol, config); }
  bool cycle(uint32_t max_us = 66000) {
    bus.start_cycle(clock.now_us);
    return run_until(clock, [this](uint32_t now) { bus.poll(now); }, [this] { return bus.cycle_done(); }, max_us,
                     50);
  }
};

}  // namespace

TEST_CASE("the Modbus request is the documented frame 01 03 00 00 00 01 84 0A") {
  ModbusEncoderProtocol p(0, 360);
  uint8_t out[EncoderProtocol::kMaxFrame];
  REQUIRE(p.build_request(1, out) == 8);
  CHECK(Bytes(out, out + 8) == Bytes{0x01, 0x03, 0x00, 0x00, 0x00, 0x01, 0x84, 0x0A});
  ModbusEncoderProtocol q(0x1234, 360);
  REQUIRE(q.build_request(3, out) == 8);
  CHECK(out[2] == 0x12);
  CHECK(out[3] == 0x34);
}

TEST_CASE("Modbus reply parsing checks length, CRC, address, function, byte count and range") {
  ModbusEncoderProtocol p(0, 360);
  uint32_t counts = 12345;
  Bytes good{0x02, 0x03, 0x02, 0x00, 0x5A};
  put_modbus_crc(good);
  CHECK(p.parse_reply(2, good.data(), 7, &counts) == EncoderReply::kOk);
  CHECK(counts == 90);
  CHECK(p.parse_reply(1, good.data(), 7, &counts) == EncoderReply::kBadAddress);
  CHECK(p.parse_reply(2, good.data(), 6, &counts) == EncoderReply::kBadLength);
  Bytes bad = good;
  bad[4] ^= 1;
  CHECK(p.parse_reply(2, bad.data(), 7, &counts) == EncoderReply::kBadCrc);
  Bytes out_of_range{0x02, 0x03, 0x02, 0x01, 0x68};  // 360
  put_modbus_crc(out_of_range);
  CHECK(p.parse_reply(2, out_of_range.data(), 7, &counts) == EncoderReply::kBadValue);
  Bytes count4{0x02, 0x03, 0x04, 0x00, 0x5A};
  put_modbus_crc(count4);
  CHECK(p.parse_reply(2, count4.data(), 7, &counts) == EncoderReply::kBadLength);
  Bytes exc{0x02, 0x83, 0x02};
  put_modbus_crc(exc);
  CHECK(p.reply_length(exc.data(), 2) == 5);
  CHECK(p.parse_reply(2, exc.data(), 5, &counts) == EncoderReply::kException);
  CHECK(counts == 90);  // untouched on error
  // 3.5 characters, but a fixed 1.75 ms above 19200 baud.
  CHECK(p.inter_frame_gap_us(38400) == 1750);
  CHECK(p.inter_frame_gap_us(9600) == 3646);
}

TEST_CASE("three hinges are read in one cycle and turned into angles by the calibration") {
  Rig rig;
  rig.config.zero_offset_counts[0] = 10;
  rig.config.direction[1] = -1;
  rig.config.zero_offset_counts[2] = 350;
  rig.begin();
  CHECK(rig.bus.fault_mask() == 0x7);  // nothing read yet
  rig.encoders.units[0].counts = 100;  // 90 deg
  rig.encoders.units[1].counts = 315;  // -315 = 45 deg
  rig.encoders.units[2].counts = 345;  // -5 deg: stays negative, not 355
  const uint32_t t0 = rig.clock.now_us;
  REQUIRE(rig.cycle());
  CHECK(rig.clock.now_us - t0 < 20000);  // 3 reads at 38400 fit well inside a cycle
  CHECK(rig.bus.fault_mask() == 0);
  CHECK(rig.bus.angle_rad(0) == doctest::Approx(90 * kDegToRad).epsilon(1e-5));
  CHECK(rig.bus.angle_rad(1) == doctest::Approx(45 * kDegToRad).epsilon(1e-5));
  CHECK(rig.bus.angle_rad(2) == doctest::Approx(-5 * kDegToRad).epsilon(1e-5));
  CHECK(rig.bus.raw_counts(2) == 345);
  CHECK(rig.bus.stats().transactions == 3);
  // 180 deg is reached, not wrapped to -180.
  rig.config.zero_offset_counts[0] = 0;
  rig.begin();
  rig.encoders.units[0].counts = 180;
  REQUIRE(rig.cycle());
  CHECK(rig.bus.angle_rad(0) == doctest::Approx(kPi).epsilon(1e-5));
}

TEST_CASE("requests keep the Modbus inter-frame silence after the last byte on the line") {
  Rig rig;
  rig.begin();
  REQUIRE(rig.cycle());
  const auto& log = rig.port.log();
  REQUIRE(log.size() == 3);
  // Reply of hinge i ends at request + 8 + latency + 7 bytes; the next request waits 1750 us more.
  const uint32_t byte_us = rig.port.byte_time_us();
  for (size_t i = 1; i < log.size(); ++i) {
    const uint32_t reply_end = log[i - 1].at_us + 8 * byte_us + rig.encoders.latency_us + 7 * byte_us;
    CHECK(log[i].at_us >= reply_end + 1750);
  }
}

TEST_CASE("silence: timeouts are counted and the hinge goes stale after stale_after_cycles") {
  Rig rig;
  rig.config.stale_after_cycles = 3;
  rig.begin();
  REQUIRE(rig.cycle());
  REQUIRE(rig.bus.valid(1));
  rig.encoders.units[1].fault = Fault::kSilent;
  for (int i = 1; i <= 3; ++i) {
    REQUIRE(rig.cycle());
    CHECK((rig.bus.fault_bits(1) & kHingeFaultTimeout) != 0);
    CHECK(rig.bus.counters(1).timeouts == i);
    CHECK(rig.bus.valid(1) == (i < 3));
  }
  CHECK((rig.bus.fault_bits(1) & kHingeFaultStale) != 0);
  CHECK(rig.bus.fault_mask() == 0x2);
  CHECK(rig.bus.valid(0));
  CHECK(rig.bus.valid(2));
  rig.encoders.units[1].fault = Fault::kNone;
  REQUIRE(rig.cycle());
  CHECK(rig.bus.valid(1));
  CHECK(rig.bus.fault_bits(1) == 0);
}

TEST_CASE("bad replies of every kind are refused and counted, the good hinges unaffected") {
  const Fault faults[] = {Fault::kBadCrc, Fault::kWrongAddress, Fault::kWrongFunction, Fault::kException,
                          Fault::kPartial};
  for (Fault f : faults) {
    CAPTURE(static_cast<int>(f));
    Rig rig;
    rig.begin();
    rig.encoders.units[0].counts = 30;
    rig.encoders.units[2].counts = 30;
    REQUIRE(rig.cycle());
    rig.encoders.units[0].counts = 33;
    rig.encoders.units[0].fault = f;
    rig.encoders.units[2].counts = 31;
    REQUIRE(rig.cycle());
    CHECK(rig.bus.fault_bits(0) != 0);
    CHECK(rig.bus.raw_counts(0) == 30);  // old reading kept
    CHECK(rig.bus.raw_counts(2) == 31);
    CHECK(rig.bus.fault_bits(2) == 0);
    const HingeCounters& c = rig.bus.counters(0);
    CHECK(c.bad_replies + c.timeouts == 1);
  }
}

TEST_CASE("an exception reply ends the read at once instead of waiting for the timeout") {
  Rig rig;
  rig.begin();
  rig.encoders.units[0].fault = Fault::kException;
  REQUIRE(rig.cycle());
  CHECK(rig.bus.counters(0).bad_replies == 1);
  CHECK(rig.bus.counters(0).timeouts == 0);
  CHECK(rig.bus.stats().timeouts == 0);
}

TEST_CASE("an implausible jump is refused; clear_faults() accepts the new position") {
  Rig rig;
  rig.config.max_step_rad = 0.1f;  // 5.7 deg per cycle
  rig.begin();
  rig.encoders.units[2].counts = 90;
  REQUIRE(rig.cycle());
  rig.encoders.units[2].counts = 95;  // 5 deg: plausible
  REQUIRE(rig.cycle());
  CHECK(rig.bus.raw_counts(2) == 95);
  rig.encoders.units[2].counts = 140;  // 45 deg in one cycle
  REQUIRE(rig.cycle());
  CHECK((rig.bus.fault_bits(2) & kHingeFaultJump) != 0);
  CHECK(rig.bus.counters(2).jumps == 1);
  CHECK(rig.bus.angle_rad(2) == doctest::Approx(95 * kDegToRad).epsilon(1e-5));
  rig.bus.clear_faults();
  REQUIRE(rig.cycle());
  CHECK(rig.bus.fault_bits(2) == 0);
  CHECK(rig.bus.angle_rad(2) == doctest::Approx(140 * kDegToRad).epsilon(1e-5));
}

TEST_CASE("the jump check allows more after missed cycles and works across the wrap") {
  Rig rig;
  rig.config.max_step_rad = 0.1f;
  rig.begin();
  rig.encoders.units[0].counts = 2;
  REQUIRE(rig.cycle());
  rig.encoders.units[0].counts = 358;  // -2 deg: a 4 deg step across zero
  REQUIRE(rig.cycle());
  CHECK(rig.bus.fault_bits(0) == 0);
  CHECK(rig.bus.angle_rad(0) == doctest::Approx(-2 * kDegToRad).epsilon(1e-5));
  rig.encoders.units[0].fault = Fault::kSilent;
  REQUIRE(rig.cycle());
  rig.encoders.units[0].fault = Fault::kNone;
  rig.encoders.units[0].counts = 8;  // 10 deg after two cycles: within 2 x 5.7 deg
  REQUIRE(rig.cycle());
  CHECK(rig.bus.fault_bits(0) == 0);
  CHECK(rig.bus.raw_counts(0) == 8);
}

TEST_CASE("stale and extra bytes on the line are flushed before a request and do not desync") {
  Rig rig;
  rig.begin();
  rig.encoders.units[0].fault = Fault::kExtra;
  rig.encoders.units[0].counts = 10;
  rig.encoders.units[1].counts = 20;
  rig.encoders.units[2].counts = 30;
  rig.port.inject_now({0x01, 0x03, 0x02, 0x00, 0x63});  // a stray partial frame
  rig.clock.advance(2000);                              // has arrived before the cycle
  REQUIRE(rig.cycle());
  CHECK(rig.bus.stale_bytes() >= 7);
  CHECK(rig.bus.fault_mask() == 0);
  CHECK(rig.bus.raw_counts(0) == 10);
  CHECK(rig.bus.raw_counts(1) == 20);
  CHECK(rig.bus.raw_counts(2) == 30);
}

TEST_CASE("a request waits until the line has been silent for the inter-frame gap") {
  Rig rig;
  rig.begin();
  rig.clock.advance(5000);
  // Noise that keeps the line busy for 20 bytes (5.2 ms) from now.
  rig.port.inject_now(Bytes(20, 0x5A));
  const uint32_t noise_end = rig.clock.now_us + 20 * rig.port.byte_time_us();
  rig.clock.advance(rig.port.byte_time_us());  // the first noise byte is in
  REQUIRE(rig.cycle());
  REQUIRE(rig.port.log().size() == 3);
  CHECK(rig.port.log()[0].at_us >= noise_end + 1750);
  CHECK(rig.bus.fault_mask() == 0);
}

TEST_CASE("garbage replies are never taken as positions and never hang the bus") {
  Rig rig;
  rig.begin();
  rig.encoders.units[1].counts = 45;
  REQUIRE(rig.cycle());
  rig.encoders.units[1].fault = Fault::kGarbage;
  for (int i = 0; i < 300; ++i) {
    REQUIRE(rig.cycle());
    CHECK(rig.bus.raw_counts(1) == 45);
  }
  CHECK_FALSE(rig.bus.valid(1));
  CHECK(rig.bus.valid(0));
  CHECK(rig.bus.counters(1).timeouts + rig.bus.counters(1).bad_replies == 300);
}

TEST_CASE("a cycle started before the last ended counts an overrun and restarts from hinge 1") {
  Rig rig;
  rig.begin();
  rig.bus.start_cycle(rig.clock.now_us);
  rig.bus.poll(rig.clock.now_us);  // hinge 1's request is on the wire
  rig.bus.start_cycle(rig.clock.now_us);
  CHECK(rig.bus.cycle_overruns() == 1);
  REQUIRE(run_until(rig.clock, [&](uint32_t now) { rig.bus.poll(now); }, [&] { return rig.bus.cycle_done(); },
                    66000));
  CHECK(rig.encoders.units[0].requests == 2);
  CHECK(rig.bus.fault_mask() == 0);
}

TEST_CASE("a request sent with a stale `now` is not timed out before its reply could arrive") {
  Rig rig;
  rig.begin();
  rig.encoders.units[0].counts = 12;
  rig.bus.start_cycle(rig.clock.now_us);
  rig.bus.poll(rig.clock.now_us - 20000);  // the caller's pass began 20 ms ago
  REQUIRE(run_until(rig.clock, [&](uint32_t now) { rig.bus.poll(now); }, [&] { return rig.bus.cycle_done(); },
                    66000));
  CHECK(rig.bus.stats().timeouts == 0);
  CHECK(rig.bus.raw_counts(0) == 12);
}

TEST_CASE("at 9600 baud the reply deadline and the 3.5-character gap hold to the microsecond") {
  // Wire times and the gap are worked out at begin(); these are their exact values:
  // 8 + 7 bytes = ceil(150e6 / 9600) us, the gap (3.5 chars) 3646 us.
  Rig rig;
  rig.port.begin(9600);
  rig.config.baud = 9600;
  rig.encoders.units[0].fault = Fault::kSilent;
  rig.begin();
  rig.bus.start_cycle(rig.clock.now_us);
  const uint32_t t0 = rig.clock.now_us;
  rig.bus.poll(t0);  // hinge 1's request goes out
  REQUIRE(rig.port.log().size() == 1);
  rig.bus.poll(t0);  // the reply timer starts
  const uint32_t wait_us = (150u * 1000000u + 9599u) / 9600u + rig.config.reply_timeout_us;
  rig.clock.now_us = t0 + wait_us - 1;
  rig.bus.poll(rig.clock.now_us);
  CHECK(rig.bus.stats().timeouts == 0);
  // Noise on the line just before the deadline restarts the silence.
  rig.port.inject_now(Bytes{0x00});
  rig.clock.advance(rig.port.byte_time_us());
  const uint32_t noise_seen = rig.clock.now_us;
  rig.bus.poll(noise_seen);  // the byte is taken into the frame, then the deadline passes
  CHECK(rig.bus.stats().timeouts == 1);
  CHECK(rig.port.log().size() == 1);
  rig.clock.now_us = noise_seen + 3646 - 1;
  rig.bus.poll(rig.clock.now_us);
  CHECK(rig.port.log().size() == 1);
  rig.clock.now_us = noise_seen + 3646;
  rig.bus.poll(rig.clock.now_us);
  CHECK(rig.port.log().size() == 2);  // hinge 2's request
  CHECK(rig.port.log()[1].bytes[0] == 2);
}

TEST_CASE("angles are bit for bit the calibration formula for every count, offset, direction and window") {
  // The reference is the plain formula: ((counts - zero) mod cpr, signed by direction, into
  // [0, cpr)) * (2 pi / cpr), wrapped into [angle_min, angle_min + 2 pi) with floorf.
  struct Case {
    int32_t zero;
    int8_t direction;
    float angle_min_rad;
  };
  const Case cases[] = {{0, 1, -1.5707964f}, {90, -1, -1.5707964f}, {-400, 1, 0.0f},
                        {725, -1, -3.14159265f}, {359, 1, 1.0f}, {-1, -1, -0.5f}};
  for (const Case& c : cases) {
    CAPTURE(c.zero);
    CAPTURE(static_cast<int>(c.direction));
    Rig rig;
    rig.config.zero_offset_counts[0] = c.zero;
    rig.config.direction[0] = c.direction;
    rig.config.angle_min_rad = c.angle_min_rad;
    rig.begin();
    for (uint16_t counts = 0; counts < 360; ++counts) {
      rig.encoders.units[0].counts = counts;
      REQUIRE(rig.cycle());
      REQUIRE(rig.bus.valid(0));
      int32_t steps = (static_cast<int32_t>(counts) - c.zero) % 360;
      if (c.direction < 0) steps = -steps;
      if (steps < 0) steps += 360;
      const float two_pi = 6.28318531f;
      const float raw = static_cast<float>(steps) * (two_pi / 360.0f);
      const float expected = raw - two_pi * floorf((raw - c.angle_min_rad) / two_pi);
      const float got = rig.bus.angle_rad(0);
      CAPTURE(counts);
      CHECK(memcmp(&got, &expected, sizeof got) == 0);
    }
  }
}

TEST_CASE("a hinge that is due but never polled goes stale like the others (a babbling line)") {
  // Issue 9 item 7: start_cycle() counted the missed reads from the hinge after the current one, so
  // the hinge waiting for a quiet line (its request never sent) kept its old reading as valid.
  Rig rig;
  rig.begin();
  REQUIRE(rig.cycle());
  REQUIRE(rig.bus.fault_mask() == 0);
  // Now something babbles on the bus: a byte every 200 us, so the 3.5-character silence never comes.
  for (int cycle = 0; cycle < rig.config.stale_after_cycles + 1; ++cycle) {
    rig.bus.start_cycle(rig.clock.now_us);
    for (uint32_t t = 0; t < 66000; t += 50) {
      if (t % 200 == 0) rig.port.inject_now({0x55});
      rig.bus.poll(rig.clock.now_us);
      rig.clock.now_us += 50;
    }
  }
  CHECK(rig.encoders.units[0].requests == 1);  // hinge 1 was due all along, never sent
  for (uint8_t h = 0; h < kHingeCount; ++h) {
    INFO("hinge " << int(h));
    CHECK_FALSE(rig.bus.valid(h));
    CHECK((rig.bus.fault_bits(h) & kHingeFaultStale) != 0);
  }
}
