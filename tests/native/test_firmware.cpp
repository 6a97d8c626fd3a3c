// The whole Firmware on a fake board: three scripted UARTs (byte-level Roboclaw
// and Modbus encoder emulators), a RAM EEPROM and a fake clock.
#include <doctest/doctest.h>

#include <math.h>
#include <string.h>

#include <algorithm>
#include <memory>
#include <string>
#include <vector>

#include "crc.h"
#include "fake_port.h"
#include "firmware.h"
#include "support_board.h"
#include "support_roboclaw_wire.h"
#include "test_link_support.h"

using namespace htetro;
using namespace htetro::test;

namespace {

using Bytes = std::vector<uint8_t>;
constexpr float kDeg = kPi / 180.0f;

// Eight Roboclaws in packet serial: 0xFF acks, read replies with CRC, silence for bad packets.
struct RoboclawFarm {
  struct Unit {
    bool present = true;
    bool hold_readings = false;  // read 79 answers m1/m2 as set by the test, not the last command
    int versions = 0;
    int speed_commands = 0;
    uint8_t serial_timeout = 0xEE;
    int32_t m1 = 0, m2 = 0;
    // health, as commands 90, 24, 49 and 82 report it
    uint32_t status = 0;
    uint16_t battery_dv = 74;
    int16_t current_ma10[2] = {10, 10};
    uint16_t temp_dc = 250;
    int health_reads = 0;
  } units[8];
  std::vector<Bytes> speed_frames;  // every command 37 received, whole

  void attach(FakePort& port) {
    port.set_responder([this](FakePort& p, const Bytes& f) { on_frame(p, f); });
  }
  void on_frame(FakePort& port, const Bytes& f) {
    if (f.size() < 2 || f[0] < 0x80 || f[0] > 0x87) return;
    Unit& u = units[f[0] - 0x80];
    if (!u.present) return;
    Bytes reply;
    if (f[1] == 21 && f.size() == 2) {
      ++u.versions;
      const char text[] = "USB Roboclaw 2x7a v4.1.34\n";
      reply = {f[0], f[1]};
      reply.insert(reply.end(), text, text + sizeof text);
      put_xmodem(reply);
      reply.erase(reply.begin(), reply.begin() + 2);
    } else if (f[1] == 14 && f.size() == 5 && xmodem_ok(f)) {
      u.serial_timeout = f[2];
      reply = {0xFF};
    } else if (f[1] == 37 && f.size() == 12 && xmodem_ok(f)) {
      ++u.speed_commands;
      if (!u.hold_readings) {
        u.m1 = be32(&f[2]);
        u.m2 = be32(&f[6]);
      }
      speed_frames.push_back(f);
      reply = {0xFF};
    } else if (f[1] == 79 && f.size() == 2) {
      reply = {f[0], f[1]};
      put_be32(reply, u.m1);
      put_be32(reply, u.m2);
      put_xmodem(reply);
      reply.erase(reply.begin(), reply.begin() + 2);
    } else if ((f[1] == 90 || f[1] == 24 || f[1] == 49 || f[1] == 82) && f.size() == 2) {
      ++u.health_reads;
      reply = {f[0], f[1]};
      if (f[1] == 90) put_be32(reply, static_cast<int32_t>(u.status));
      if (f[1] == 24) put_be16(reply, u.battery_dv);
      if (f[1] == 49) {
        put_be16(reply, static_cast<uint16_t>(u.current_ma10[0]));
        put_be16(reply, static_cast<uint16_t>(u.current_ma10[1]));
      }
      if (f[1] == 82) put_be16(reply, u.temp_dc);
      put_xmodem(reply);
      reply.erase(reply.begin(), reply.begin() + 2);
    } else {
      return;
    }
    port.inject(reply, port.tx_end_us() + 300);
  }
};

// Three Modbus RTU absolute encoders (addresses 1..3), 360 counts a turn.
struct EncoderFarm {
  uint16_t counts[3] = {45, 45, 180};
  bool silent[3] = {false, false, false};
  int requests = 0;

  void attach(FakePort& port) {
    port.set_responder([this](FakePort& p, const Bytes& f) { on_frame(p, f); });
  }
  void on_frame(FakePort& port, const Bytes& f) {
    if (f.size() != 8 || f[1] != 0x03 || f[0] < 1 || f[0] > 3) return;
    const uint16_t crc = crc16_modbus(f.data(), 6);
    if (f[6] != (crc & 0xFF) || f[7] != (crc >> 8)) return;
    ++requests;
    const int h = f[0] - 1;
    if (silent[h]) return;
    Bytes reply{f[0], 0x03, 0x02, static_cast<uint8_t>(counts[h] >> 8), static_cast<uint8_t>(counts[h])};
    const uint16_t rc = crc16_modbus(reply.data(), reply.size());
    reply.push_back(static_cast<uint8_t>(rc & 0xFF));
    reply.push_back(static_cast<uint8_t>(rc >> 8));
    port.inject(reply, port.tx_end_us() + 500);
  }
};

// The shared three-port board with the emulated devices on its buses.
class FakeBoard final : public ThreePortBoard {
 public:
  FakeBoard() {
    roboclaws.attach(rc);
    encoders.attach(enc);
  }
  RoboclawFarm roboclaws;
  EncoderFarm encoders;
};

// Runs the main loop for `us` microseconds of fake time, one pass every 100 us.
void run(Firmware& fw, FakeBoard& b, uint32_t us) {
  const uint32_t end = b.clock.now_us + us;
  while (static_cast<int32_t>(b.clock.now_us - end) < 0) {
    fw.poll();
    b.clock.advance(100);
  }
}

// Booted for a second (IDLE), then 0.3 s into a reshape towards [55, 45, 180] deg: the wheels turning.
void boot_and_start_reshaping(Firmware& fw, FakeBoard& b) {
  fw.setup(b);
  run(fw, b, 1000000);
  const float target[3] = {55 * kDeg, 45 * kDeg, 180 * kDeg};
  REQUIRE(fw.set_shape(target) == Status::kOk);
  run(fw, b, 300000);
}

bool all_speed_frames_zero_since(const RoboclawFarm& farm, size_t from) {
  for (size_t i = from; i < farm.speed_frames.size(); ++i) {
    if (be32(&farm.speed_frames[i][2]) != 0 || be32(&farm.speed_frames[i][6]) != 0) return false;
  }
  return true;
}

}  // namespace

TEST_CASE("firmware: boot probes every Roboclaw, reads the hinges and goes IDLE") {
  auto b = std::make_unique<FakeBoard>();
  auto fw = std::make_unique<Firmware>();
  fw->setup(*b);
  CHECK(fw->state() == RobotState::kBoot);
  CHECK(fw->param_load_result() == ParamLoad::kBlank);
  CHECK((fw->faults() & proto::mask_of(proto::FaultBit::kParamsDefaulted)) != 0);
  CHECK(b->host.byte_time_us() == 40);   // begun at host_baud 250000
  CHECK(b->rc.byte_time_us() == 87);     // rc_baud 115200
  CHECK(b->enc.byte_time_us() == 261);   // enc_baud 38400
  run(*fw, *b, 1000000);
  CHECK(fw->state() == RobotState::kIdle);
  for (const auto& u : b->roboclaws.units) {
    CHECK(u.versions >= 1);
    CHECK(u.serial_timeout == 5);  // rc_failsafe_ms 500 in 100 ms units
    CHECK(u.speed_commands > 0);
    CHECK(u.m1 == 0);
    CHECK(u.m2 == 0);
  }
  CHECK(fw->controller().theta_rad()[2] == doctest::Approx(180.0f * kDeg));
  // 66 ms period: 15 cycles in the first second (the first tick is at 66 ms).
  CHECK(fw->loop_stats().cycles == 15);
  CHECK(fw->loop_stats().overruns == 0);
  CHECK(b->feeds > 1000);
}

TEST_CASE("firmware: set_shape through the App drives wheels with command 37") {
  auto b = std::make_unique<FakeBoard>();
  auto fw = std::make_unique<Firmware>();
  fw->setup(*b);
  run(*fw, *b, 1000000);
  REQUIRE(fw->state() == RobotState::kIdle);
  const size_t before = b->roboclaws.speed_frames.size();
  const float target[3] = {55 * kDeg, 45 * kDeg, 180 * kDeg};
  App& app = *fw;
  CHECK(app.set_shape(target) == Status::kOk);
  CHECK(fw->state() == RobotState::kReconfiguring);
  run(*fw, *b, 300000);
  CHECK(fw->state() == RobotState::kReconfiguring);
  CHECK_FALSE(all_speed_frames_zero_since(b->roboclaws, before));
  // The bytes on the wire are what the controller computed, wheel by wheel.
  const ControllerOutput& out = fw->last_output();
  for (uint8_t c = 0; c < 8; ++c) {
    CHECK(b->roboclaws.units[c].m1 == out.speed_qpps[c][0]);
    CHECK(b->roboclaws.units[c].m2 == out.speed_qpps[c][1]);
  }
  // Block 1 (controllers 0 and 1) stands still while hinge 1 turns the rest.
  CHECK(out.speed_qpps[0][0] == 0);
  CHECK(out.speed_qpps[1][1] == 0);
  CHECK(out.speed_qpps[2][0] != 0);
  proto::Telemetry t;
  app.fill_telemetry(t);
  CHECK(t.state == static_cast<uint8_t>(RobotState::kReconfiguring));
  CHECK(t.theta_target_rad[0] == doctest::Approx(55 * kDeg));
  CHECK(t.bus_transactions[0] > 0);
  CHECK(t.bus_transactions[1] > 0);
  CHECK(t.loop_max_us >= t.loop_last_us);
}

TEST_CASE("firmware: the hinges' chain is walked between cycles, once the encoders have delivered") {
  auto b = std::make_unique<FakeBoard>();
  auto fw = std::make_unique<Firmware>();
  fw->setup(*b);
  run(*fw, *b, 1000000);
  REQUIRE(fw->state() == RobotState::kIdle);
  b->encoders.counts[0] = 50;  // a new shape read: the walk at the old angles no longer serves
  const uint32_t cycles = fw->loop_stats().cycles;
  while (fw->loop_stats().cycles == cycles) run(*fw, *b, 100);
  float theta[kHingeCount];
  // The reads of this period complete a few ms after the tick; the walk follows in the main loop.
  run(*fw, *b, 20000);
  REQUIRE(fw->loop_stats().cycles == cycles + 1);
  for (uint8_t h = 0; h < kHingeCount; ++h) theta[h] = fw->encoders().angle_rad(h);
  CHECK(theta[0] == doctest::Approx(50 * kDeg));
  CHECK(fw->controller().chain_at(theta) != nullptr);
}

TEST_CASE("firmware: the odometry's fit of a period's readings is made once both buses are done") {
  auto b = std::make_unique<FakeBoard>();
  auto fw = std::make_unique<Firmware>();
  fw->setup(*b);
  run(*fw, *b, 1000000);
  REQUIRE(fw->state() == RobotState::kIdle);
  for (auto& u : b->roboclaws.units) u.m1 = u.m2 = 0;
  const uint32_t cycles = fw->loop_stats().cycles;
  while (fw->loop_stats().cycles == cycles) run(*fw, *b, 100);
  CHECK_FALSE(fw->wheel_fit_ready());  // the readings of this period are still on the bus
  run(*fw, *b, 50000);                 // all read well before the next tick (66 ms)
  REQUIRE(fw->loop_stats().cycles == cycles + 1);
  CHECK(fw->roboclaw().cycle_done());
  CHECK(fw->wheel_fit_ready());
  run(*fw, *b, 20000);                 // the tick integrates it
  CHECK(fw->loop_stats().cycles == cycles + 2);
  CHECK(fw->odometry().valid());
}

TEST_CASE("firmware: telemetry's measured wheel speeds are in the wheel's own sense, clamped to int16") {
  auto b = std::make_unique<FakeBoard>();
  auto fw = std::make_unique<Firmware>();
  fw->setup(*b);
  run(*fw, *b, 1000000);
  REQUIRE(fw->state() == RobotState::kIdle);
  // Half the wheels wired backwards (a negative wheel-map code), so the sign is taken out for real.
  App& app = *fw;
  for (uint8_t w = 0; w < kWheelCount; w += 2) {
    const uint8_t id = static_cast<uint8_t>(kWheelMapB1W1 + w);
    float in_force = 0.0f;
    REQUIRE(app.param_set(id, -fw->params().get(static_cast<ParamId>(id)), &in_force) == Status::kOk);
  }
  // Readings of every size and sign, up to the int32 edge, on both channels of all eight.
  const int32_t readings[8][2] = {{1200, -1200},    {32767, -32768}, {32768, -32769}, {40000, -40000},
                                  {INT32_MAX, INT32_MIN}, {0, 1},  {-7, 7},         {123456, -5}};
  for (uint8_t c = 0; c < 8; ++c) {
    b->roboclaws.units[c].hold_readings = true;
    b->roboclaws.units[c].m1 = readings[c][0];
    b->roboclaws.units[c].m2 = readings[c][1];
  }
  run(*fw, *b, 300000);
  proto::Telemetry t;
  app.fill_telemetry(t);
  int negative_wired = 0;
  for (uint8_t w = 0; w < kWheelCount; ++w) {
    CAPTURE(static_cast<int>(w));
    const WheelRoute& r = fw->controller().config().route[w];
    REQUIRE(r.sign != 0);  // the default map drives every wheel
    const int64_t own = static_cast<int64_t>(r.sign) * readings[r.controller][r.channel];
    const int64_t clamped = own > INT16_MAX ? INT16_MAX : (own < INT16_MIN ? INT16_MIN : own);
    CHECK(t.wheel_meas_qpps[w] == clamped);
    if (r.sign < 0) ++negative_wired;
  }
  CHECK(negative_wired == kWheelCount / 2);
}

TEST_CASE("firmware: own_sense_i16 is the int32 negation then the int16 clamp, for every kind of int32") {
  auto reference = [](int32_t wired, int8_t sign) {
    const int64_t own = sign > 0 ? wired : -static_cast<int64_t>(wired);
    return static_cast<int16_t>(own > INT16_MAX ? INT16_MAX : (own < INT16_MIN ? INT16_MIN : own));
  };
  std::vector<int32_t> values = {INT32_MIN, INT32_MIN + 1, INT32_MAX, INT32_MAX - 1, 0, 1, -1};
  for (int32_t edge : {32767, 32768, 32769, 65535, 65536, 65537}) {  // around both int16 edges and wraps
    for (int32_t d = -2; d <= 2; ++d) {
      values.push_back(edge + d);
      values.push_back(-(edge + d));
    }
  }
  uint32_t x = 12345u;
  for (int i = 0; i < 200000; ++i) {  // xorshift: every magnitude, both signs
    x ^= x << 13;
    x ^= x >> 17;
    x ^= x << 5;
    values.push_back(static_cast<int32_t>(x >> (x & 31u)) * ((x & 64u) != 0 ? -1 : 1));
    values.push_back(static_cast<int32_t>(x));
  }
  int mismatches = 0;
  for (const int32_t v : values) {
    for (const int8_t sign : {int8_t{1}, int8_t{-1}}) {
      if (own_sense_i16(v, sign) != reference(v, sign)) ++mismatches;
    }
  }
  CHECK(mismatches == 0);
}

TEST_CASE("firmware: telemetry's fill writes every byte of the message") {
  // The AVR builds the frame in storage the message's initialisers never zeroed (link.cpp): a field the
  // fill skipped would go out as stack garbage. Two messages prefilled with different bytes must encode
  // alike after the fill, the link's own fields set as Link::send_telemetry sets them.
  auto b = std::make_unique<FakeBoard>();
  auto fw = std::make_unique<Firmware>();
  boot_and_start_reshaping(*fw, *b);
  struct Collect final : proto::Sink {
    Bytes bytes;
    void put(uint8_t byte) override { bytes.push_back(byte); }
  };
  App& app = *fw;
  Bytes encoded[2];
  const uint8_t patterns[2] = {0xA5, 0x5A};
  for (int k = 0; k < 2; ++k) {
    proto::Telemetry t;
    memset(&t, patterns[k], sizeof t);
    app.fill_telemetry(t);
    t.link_rx_frames = t.link_rx_errors = t.link_rx_duplicates = 0;
    t.link_tx_frames = t.link_tx_dropped = t.link_rx_overruns = 0;
    Collect c;
    encode(t, c);
    encoded[k] = c.bytes;
  }
  REQUIRE(encoded[0].size() == proto::Telemetry::kPayloadBytes);
  CHECK(encoded[0] == encoded[1]);
}

TEST_CASE("firmware: a silent hinge encoder is a FAULT and every wheel goes to zero") {
  auto b = std::make_unique<FakeBoard>();
  auto fw = std::make_unique<Firmware>();
  fw->setup(*b);
  // The fake board's encoders stand still while its Roboclaws report the wheels turning: to the
  // encoder cross-check a frozen reading (HINGEn_DISAGREES, hinge_check.h). Off: this is the silence.
  float in_force = 0.0f;
  REQUIRE(fw->param_set(kHingeCheckRad, 0.0f, &in_force) == Status::kOk);
  run(*fw, *b, 1000000);
  const float target[3] = {55 * kDeg, 45 * kDeg, 180 * kDeg};
  REQUIRE(fw->set_shape(target) == Status::kOk);
  run(*fw, *b, 300000);
  REQUIRE_FALSE(all_speed_frames_zero_since(b->roboclaws, 0));
  b->encoders.silent[1] = true;
  run(*fw, *b, 400000);  // enc_stale_cyc = 3 cycles without a reading
  CHECK(fw->state() == RobotState::kFault);
  CHECK((fw->faults() & proto::mask_of(proto::FaultBit::kHinge2Stale)) != 0);
  const size_t mark = b->roboclaws.speed_frames.size();
  run(*fw, *b, 500000);
  CHECK(b->roboclaws.speed_frames.size() > mark);  // still commanded, every cycle
  CHECK(all_speed_frames_zero_since(b->roboclaws, mark));
  CHECK(fw->clear_fault() == Status::kFaulted);  // the encoder is still silent
  b->encoders.silent[1] = false;
  run(*fw, *b, 300000);
  CHECK(fw->clear_fault() == Status::kOk);
  CHECK(fw->state() == RobotState::kIdle);
}

TEST_CASE("firmware: a hinge under re-check drives the wheels slowed; a confirmed one stops them") {
  // The fake board's encoders stand still while its Roboclaws report the wheels turning: to the cross-
  // check (hinge_check.h) a frozen reading under a reshape. It is re-checked with the wheels at 5/16 of
  // their command, then latched (HINGEn_DISAGREES), the wheels to zero.
  auto b = std::make_unique<FakeBoard>();
  auto fw = std::make_unique<Firmware>();
  fw->setup(*b);
  run(*fw, *b, 1000000);
  const float target[3] = {55 * kDeg, 45 * kDeg, 180 * kDeg};
  REQUIRE(fw->set_shape(target) == Status::kOk);
  const auto largest_since = [&](size_t from) {
    int32_t most = 0;
    for (size_t i = from; i < b->roboclaws.speed_frames.size(); ++i) {
      for (const size_t at : {size_t{2}, size_t{6}}) {
        const int32_t v = static_cast<int32_t>(be32(&b->roboclaws.speed_frames[i][at]));
        most = std::max(most, v < 0 ? -v : v);
      }
    }
    return most;
  };
  int32_t before = 0;
  int32_t during = -1;
  bool latched = false;
  for (int k = 0; k < 60 && !latched; ++k) {
    const size_t mark = b->roboclaws.speed_frames.size();
    run(*fw, *b, 66000);
    const bool rechecking = fw->hinge_check().rechecking_mask() != 0;
    latched = (fw->faults() & kFaultHingeDisagreeMask) != 0;
    if (latched) break;
    if (rechecking && during < 0) {
      run(*fw, *b, 66000);  // the next cycle's commands go out slowed
      during = largest_since(b->roboclaws.speed_frames.size() - 8);
    } else if (!rechecking && during < 0) {
      before = largest_since(mark);
    }
  }
  REQUIRE(during >= 0);
  CHECK(before > 0);
  CHECK(during < before / 2);
  run(*fw, *b, 1000000);
  CHECK((fw->faults() & kFaultHingeDisagreeMask) != 0);
  CHECK(fw->state() == RobotState::kFault);
  const size_t mark = b->roboclaws.speed_frames.size();
  run(*fw, *b, 300000);
  CHECK(all_speed_frames_zero_since(b->roboclaws, mark));
}

TEST_CASE("firmware: a Roboclaw that never answers is a named fault after the probe") {
  auto b = std::make_unique<FakeBoard>();
  b->roboclaws.units[3].present = false;
  auto fw = std::make_unique<Firmware>();
  fw->setup(*b);
  run(*fw, *b, 2000000);
  CHECK(fw->state() == RobotState::kFault);
  CHECK((fw->faults() & proto::mask_of(proto::FaultBit::kRoboclaw83Missing)) != 0);
  CHECK((fw->faults() & proto::mask_of(proto::FaultBit::kRoboclaw82Missing)) == 0);
}

TEST_CASE("firmware: parameters survive a reboot only when saved; watchdog reset is reported") {
  auto b = std::make_unique<FakeBoard>();
  {
    auto fw = std::make_unique<Firmware>();
    fw->setup(*b);
    float in_force = 0;
    CHECK(fw->param_set(kSettleMs, 1500.0f, &in_force) == Status::kOk);
    CHECK(in_force == 1500.0f);
    CHECK(fw->param_set(kSettleMs, -1.0f, &in_force) == Status::kOutOfRange);
    CHECK(b->rom.writes == 0);  // nothing written before an explicit save
    CHECK(fw->param_save() == Status::kOk);
    CHECK(b->rom.writes > 0);
  }
  b->cause = ResetCause::kWatchdog;
  auto fw = std::make_unique<Firmware>();
  fw->setup(*b);
  CHECK(fw->param_load_result() == ParamLoad::kLoaded);
  CHECK(fw->params().get_int(kSettleMs) == 1500);
  CHECK((fw->faults() & proto::mask_of(proto::FaultBit::kParamsDefaulted)) == 0);
  CHECK((fw->faults() & proto::mask_of(proto::FaultBit::kWatchdogReset)) != 0);
  proto::Hello h;
  fw->fill_hello(h);
  CHECK(h.reset_cause == static_cast<uint8_t>(ResetCause::kWatchdog));
  CHECK(h.param_table_hash == param_table_hash());
  CHECK(h.param_count == kParamCount);
  CHECK(h.control_period_us == 66000);
  // A corrupt image: param_load refuses and keeps the values in force.
  b->rom.bytes_[10] ^= 0x01;
  CHECK(fw->param_load() == Status::kStorageCorrupt);
  CHECK(fw->params().get_int(kSettleMs) == 1500);
}

TEST_CASE("firmware: an image saved by another parameter table keeps its values, no defaults fault") {
  auto b = std::make_unique<FakeBoard>();
  {
    auto fw = std::make_unique<Firmware>();
    fw->setup(*b);
    float in_force = 0;
    REQUIRE(fw->param_set(kEnc2Zero, 271.0f, &in_force) == Status::kOk);
    REQUIRE(fw->param_save() == Status::kOk);
  }
  b->rom.bytes_[kParamImageAddr + 5] ^= 0xFF;  // as a firmware with another table hash saved it
  const uint16_t crc = crc16_ccitt_false(&b->rom.bytes_[kParamImageAddr], kParamImageSize - 2);
  b->rom.bytes_[kParamImageAddr + kParamImageSize - 2] = static_cast<uint8_t>(crc >> 8);
  b->rom.bytes_[kParamImageAddr + kParamImageSize - 1] = static_cast<uint8_t>(crc);
  auto fw = std::make_unique<Firmware>();
  fw->setup(*b);
  CHECK(fw->param_load_result() == ParamLoad::kMerged);
  CHECK(fw->params().get_int(kEnc2Zero) == 271);
  CHECK((fw->faults() & proto::mask_of(proto::FaultBit::kParamsDefaulted)) == 0);
  CHECK(fw->param_load() == Status::kOk);  // the load command takes it too
  CHECK(fw->params().get_int(kEnc2Zero) == 271);
}

TEST_CASE("firmware: the loop keeps its period without drift and counts missed ticks") {
  auto b = std::make_unique<FakeBoard>();
  auto fw = std::make_unique<Firmware>();
  fw->setup(*b);
  run(*fw, *b, 66000 * 100 + 50);
  CHECK(fw->loop_stats().cycles == 100);
  CHECK(fw->loop_stats().overruns == 0);
  b->clock.advance(3 * 66000);  // the main loop stalls for three periods
  run(*fw, *b, 1000);
  // Three ticks fell due during the stall: one runs (late), two are missed.
  CHECK(fw->loop_stats().overruns == 2);
  CHECK(fw->loop_stats().cycles == 101);  // missed ticks are skipped, not bunched
  run(*fw, *b, 66000 * 10);
  CHECK(fw->loop_stats().cycles == 111);
}

TEST_CASE("firmware: host silence while moving stops every wheel (host timeout FAULT)") {
  auto b = std::make_unique<FakeBoard>();
  auto fw = std::make_unique<Firmware>();
  fw->setup(*b);
  run(*fw, *b, 1000000);
  REQUIRE(fw->state() == RobotState::kIdle);
  proto::HelloReq hello;
  hello.protocol_hash = proto::kProtocolHash;
  b->host.inject_now(linktest::frame_of(1, hello));
  proto::SetMotion motion;
  motion.v_m_s = 0.05f;
  b->host.inject(linktest::frame_of(2, motion), b->clock.now_us + 2000);
  run(*fw, *b, 100000);
  CHECK(fw->link().stats().rx_frames == 2);
  CHECK(fw->state() == RobotState::kLocomoting);
  // The host keeps the link alive with heartbeats for a second...
  for (uint8_t seq = 3; seq < 8; ++seq) {
    b->host.inject_now(linktest::frame_of(seq, proto::HostHeartbeat{}));
    run(*fw, *b, 200000);
    CHECK(fw->state() == RobotState::kLocomoting);
  }
  REQUIRE_FALSE(all_speed_frames_zero_since(b->roboclaws, b->roboclaws.speed_frames.size() - 8));
  // ...then goes silent: host_timeout_ms (500) later the robot is stopped.
  run(*fw, *b, 600000);
  CHECK(fw->state() == RobotState::kFault);
  CHECK((fw->faults() & proto::mask_of(proto::FaultBit::kHostLinkTimeout)) != 0);
  const size_t mark = b->roboclaws.speed_frames.size();
  run(*fw, *b, 300000);
  CHECK(all_speed_frames_zero_since(b->roboclaws, mark));
}

TEST_CASE("firmware: geometry and wheel-map parameters are refused while moving, like the encoder ones") {
  // Issue 9 item 13: a new wheel radius or wheel map changed the wheel speeds of the motion under way.
  auto b = std::make_unique<FakeBoard>();
  auto fw = std::make_unique<Firmware>();
  fw->setup(*b);
  run(*fw, *b, 1000000);
  REQUIRE(fw->state() == RobotState::kIdle);
  const float target[3] = {55 * kDeg, 45 * kDeg, 180 * kDeg};
  App& app = *fw;
  REQUIRE(app.set_shape(target) == Status::kOk);
  run(*fw, *b, 200000);
  REQUIRE(fw->state() == RobotState::kReconfiguring);
  float in_force = 0.0f;
  for (const ParamId id : {kBlockSizeM, kHinge2Side, kWheelRadiusM, kWheelDistM, kWheelCpr, kWheelMapB3W2,
                           kEnc1Zero}) {
    ParamInfo row;
    REQUIRE(param_info(id, row));
    INFO("parameter " << row.name);
    float now = 0.0f;
    proto::ParamType type;
    REQUIRE(app.param_get(id, &now, &type) == Status::kOk);
    const float other = id == kHinge2Side ? -now : (id == kWheelMapB3W2 ? 0.0f : now * 1.01f + 1.0f * (now == 0));
    CHECK(app.param_set(id, other, &in_force) == Status::kBusy);
    float after = 0.0f;
    REQUIRE(app.param_get(id, &after, &type) == Status::kOk);
    CHECK(after == now);
  }
  CHECK(app.param_set(kSettleMs, 1200.0f, &in_force) == Status::kOk);  // tuning is still allowed
  REQUIRE(app.stop() == Status::kOk);
  run(*fw, *b, 100000);
  CHECK(app.param_set(kWheelRadiusM, 0.03f, &in_force) == Status::kOk);  // and idle, geometry is
}

TEST_CASE("firmware: a parameter set through the link reaches the loop and the controller at once") {
  // The Firmware takes every module's config from config.h on each change (tests/native/test_config.cpp
  // checks the tables); here the wiring: the loop's period and the controller's gains follow a param_set.
  auto b = std::make_unique<FakeBoard>();
  auto fw = std::make_unique<Firmware>();
  fw->setup(*b);
  run(*fw, *b, 1000000);
  REQUIRE(fw->state() == RobotState::kIdle);
  App& app = *fw;
  float in_force = 0.0f;
  REQUIRE(app.param_set(kFastKp, 4.5f, &in_force) == Status::kOk);
  CHECK(fw->controller().config().fast_gains.kp == 4.5f);
  REQUIRE(app.param_set(kLoopPeriodMs, 100.0f, &in_force) == Status::kOk);
  CHECK(fw->controller().config().dt_s == doctest::Approx(0.1f));
  proto::Hello hello{};
  app.fill_hello(hello);
  CHECK(hello.control_period_us == 100000u);
  const uint32_t cycles = fw->loop_stats().cycles;
  run(*fw, *b, 1000000);
  CHECK(fw->loop_stats().cycles - cycles == doctest::Approx(10).epsilon(0.11));
}

// ---------------------------------------------------------------- device health (issue 22 item 1)

TEST_CASE("firmware: a Roboclaw's error bits are a named FAULT within a second, lifted once they are gone") {
  auto b = std::make_unique<FakeBoard>();
  auto fw = std::make_unique<Firmware>();
  boot_and_start_reshaping(*fw, *b);
  REQUIRE(fw->state() == RobotState::kReconfiguring);
  b->roboclaws.units[3].status = 0x00010080;  // M2 driver fault, with an over-current warning
  const uint32_t t0 = b->clock.now_us;
  while (fw->state() != RobotState::kFault && b->clock.now_us - t0 < 2000000) run(*fw, *b, 1000);
  const uint32_t detect_us = b->clock.now_us - t0;
  MESSAGE("ROBOCLAW_ERROR detected after " << detect_us / 1000 << " ms");
  CHECK(detect_us < 1000000);
  CHECK((fw->faults() & proto::mask_of(proto::FaultBit::kRoboclawError)) != 0);
  CHECK(fw->roboclaw().error_mask() == 0x08);           // 0x83 named
  CHECK(fw->roboclaw().health(3).error_bits == 0x0080);  // the warning is not an error bit
  const size_t mark = b->roboclaws.speed_frames.size();
  run(*fw, *b, 300000);
  CHECK(all_speed_frames_zero_since(b->roboclaws, mark));
  CHECK(fw->clear_fault() == Status::kFaulted);  // still reported
  b->roboclaws.units[3].status = 0x00010000;     // a warning only: nothing stopped
  run(*fw, *b, 1000000);
  CHECK(fw->roboclaw().error_mask() == 0);
  CHECK(fw->clear_fault() == Status::kOk);
  CHECK(fw->state() == RobotState::kIdle);
}

TEST_CASE("firmware: a low battery warns and drives on, below battery_stop_v it is a FAULT with hysteresis") {
  auto b = std::make_unique<FakeBoard>();
  auto fw = std::make_unique<Firmware>();
  fw->setup(*b);
  run(*fw, *b, 2000000);
  CHECK(fw->device_health().battery_dv() == 74);
  REQUIRE(fw->set_motion(0.05f, 0.0f, 0.0f, 0) == Status::kOk);
  b->roboclaws.units[5].battery_dv = 69;  // below battery_warn_v 7.0
  run(*fw, *b, 2000000);                  // every battery is read within 3 * 8 cycles (1.6 s)
  CHECK(fw->device_health().battery_dv() == 69);
  CHECK(fw->device_health().battery_controller() == 5);
  CHECK((fw->faults() & proto::mask_of(proto::FaultBit::kBatteryLow)) == 0);
  CHECK(fw->state() == RobotState::kLocomoting);  // a warning: the robot drives on
  b->roboclaws.units[5].battery_dv = 65;     // below battery_stop_v 6.6
  run(*fw, *b, 2500000);
  CHECK(fw->state() == RobotState::kFault);
  CHECK((fw->faults() & proto::mask_of(proto::FaultBit::kBatteryLow)) != 0);
  b->roboclaws.units[5].battery_dv = 67;  // above 6.6 but inside the 0.2 V hysteresis
  run(*fw, *b, 2500000);
  CHECK(fw->clear_fault() == Status::kFaulted);
  b->roboclaws.units[5].battery_dv = 68;
  run(*fw, *b, 2500000);
  CHECK(fw->clear_fault() == Status::kOk);
}

TEST_CASE("firmware: a wheel commanded but not turning for stall_ms is WHEEL_STALLED, named, wheels to zero") {
  auto b = std::make_unique<FakeBoard>();
  auto fw = std::make_unique<Firmware>();
  fw->setup(*b);
  run(*fw, *b, 1000000);
  b->roboclaws.units[2].hold_readings = true;  // controller 0x82 M1: wheel b2w1 reads 0 whatever it is told
  b->roboclaws.units[2].m1 = 0;
  proto::SetMotion motion;
  REQUIRE(fw->set_motion(0.05f, 0.0f, 0.0f, 0) == Status::kOk);
  const uint32_t t0 = b->clock.now_us;
  while (fw->state() != RobotState::kFault && b->clock.now_us - t0 < 3000000) run(*fw, *b, 1000);
  const uint32_t detect_us = b->clock.now_us - t0;
  MESSAGE("WHEEL_STALLED detected after " << detect_us / 1000 << " ms (stall_ms 500)");
  CHECK(detect_us >= 500000);
  CHECK(detect_us < 800000);
  CHECK((fw->faults() & proto::mask_of(proto::FaultBit::kWheelStalled)) != 0);
  CHECK(fw->device_health().stalled_wheel() == 21);
  const size_t mark = b->roboclaws.speed_frames.size();
  run(*fw, *b, 300000);
  CHECK(all_speed_frames_zero_since(b->roboclaws, mark));
  // With the wheels at zero nothing shows a stall: clear lifts it (a jam still there is found again).
  CHECK(fw->clear_fault() == Status::kOk);
  CHECK(fw->device_health().stalled_wheel() == 0);
}

TEST_CASE("firmware: wheels that follow their commands raise no stall, however long they drive") {
  auto b = std::make_unique<FakeBoard>();
  auto fw = std::make_unique<Firmware>();
  fw->setup(*b);
  run(*fw, *b, 1000000);
  REQUIRE(fw->set_motion(0.05f, 0.0f, 0.2f, 0) == Status::kOk);
  run(*fw, *b, 3000000);
  CHECK(fw->state() == RobotState::kLocomoting);
  CHECK((fw->faults() & kFaultDeviceMask) == 0);
}

// ---------------------------------------------------------------- bus scan (issue 22 item 4)

namespace {

proto::ScanResult scan_until_done(Firmware& fw, FakeBoard& b, uint8_t device) {
  proto::ScanResult r;
  for (int i = 0; i < 20; ++i) {
    REQUIRE(fw.scan(device, r) == Status::kOk);
    if (r.done) return r;
    run(fw, b, 66000);
  }
  FAIL("the scan never finished");
  return r;
}

}  // namespace

TEST_CASE("firmware: a bus scan reads a Roboclaw's version and health on the bus, and finds an absent one") {
  auto b = std::make_unique<FakeBoard>();
  b->roboclaws.units[6].present = false;
  b->roboclaws.units[2].battery_dv = 81;
  b->roboclaws.units[2].temp_dc = 333;
  b->roboclaws.units[2].current_ma10[1] = -150;
  auto fw = std::make_unique<Firmware>();
  fw->setup(*b);
  run(*fw, *b, 1000000);
  const int versions_before = b->roboclaws.units[2].versions;
  proto::ScanResult r;
  REQUIRE(fw->scan(2, r) == Status::kOk);
  CHECK(r.done == 0);  // on the bus in the next cycle
  r = scan_until_done(*fw, *b, 2);
  CHECK(b->roboclaws.units[2].versions == versions_before + 1);  // really asked
  CHECK(r.present == 1);
  CHECK(r.address == 0x82);
  CHECK(r.battery_dv == 81);
  CHECK(r.temp_c == 33);
  CHECK(r.current_da[1] == 15);
  proto::ScanVersion v;
  REQUIRE(fw->scan_version(2, v) == Status::kOk);
  CHECK(std::string(v.text) == "USB Roboclaw 2x7a v4.1.34");
  CHECK(fw->scan_version(3, v) == Status::kOutOfRange);
  r = scan_until_done(*fw, *b, 6);
  CHECK(r.present == 0);
  CHECK(r.address == 0x86);
  CHECK(fw->scan_version(6, v) == Status::kOutOfRange);
  // encoders: their latest reading, at once
  REQUIRE(fw->scan(8, r) == Status::kOk);
  CHECK(r.done == 1);
  CHECK(r.present == 1);
  CHECK(r.address == 1);
  CHECK(r.angle_rad == doctest::Approx(45 * kDeg));
  b->encoders.silent[2] = true;
  run(*fw, *b, 400000);
  REQUIRE(fw->scan(10, r) == Status::kOk);
  CHECK(r.present == 0);
  CHECK(fw->scan(11, r) == Status::kOutOfRange);
}

TEST_CASE("firmware: a bus scan is refused while the robot moves") {
  auto b = std::make_unique<FakeBoard>();
  auto fw = std::make_unique<Firmware>();
  fw->setup(*b);
  run(*fw, *b, 1000000);
  REQUIRE(fw->set_motion(0.05f, 0.0f, 0.0f, 0) == Status::kOk);
  run(*fw, *b, 200000);
  proto::ScanResult r;
  CHECK(fw->scan(0, r) == Status::kBusy);
}
