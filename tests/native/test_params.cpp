// The parameter table and its EEPROM store: blank, corrupt and old-version
// images load defaults and say so; sets are validated; save writes only what changed.
#include <doctest/doctest.h>

#include <math.h>
#include <string.h>

#include <vector>

#include "board_limits.h"
#include "crc.h"
#include "params.h"
#include "support_board.h"

using namespace htetro;

namespace {

using test::RamEeprom;

void fix_crc(RamEeprom& e) {
  const uint16_t crc = crc16_ccitt_false(e.bytes_.data(), kParamImageSize - 2);
  e.bytes_[kParamImageSize - 2] = static_cast<uint8_t>(crc >> 8);
  e.bytes_[kParamImageSize - 1] = static_cast<uint8_t>(crc);
}

}  // namespace

TEST_CASE("params: defaults are the documented values") {
  Params p;
  CHECK(p.get_int(kLoopPeriodMs) == 66);
  CHECK(p.get_int(kHostBaud) == 250000);
  CHECK(p.get_int(kRoboclawBaud) == 115200);
  CHECK(p.get_int(kEncoderBaud) == 38400);
  CHECK(p.get_int(kHostTimeoutMs) == 500);
  CHECK(p.get_int(kWheelCpr) == 8256);
  CHECK(p.get(kMotorMaxRadS) == doctest::Approx(5.86f));
  CHECK(p.get(kRateMaxRadS) == doctest::Approx(0.09f));
  CHECK(p.get_int(kHingeOrder) == 123);
  CHECK_FALSE(p.get_bool(kSimultaneous));
  CHECK(p.get_int(kHinge1Side) == -1);
  CHECK(p.get_int(kHinge2Side) == 1);
  // Wheel map default: block b wheel w -> controller 2(b-1) + (w-1)/2, channel (w-1)%2.
  WheelRoute r;
  REQUIRE(decode_wheel_map(p.get(kWheelMapB3W4), r));
  CHECK(r.controller == 5);
  CHECK(r.channel == 1);
  CHECK(r.sign == 1);
}

TEST_CASE("params: rc_baud takes only the Roboclaw's rates that the Mega's UART makes within 2.5 %") {
  CHECK(Params().get_int(kRcTimeoutMs) == 10);  // the reply wait the Roboclaw manual suggests
  for (float ok : {2400.0f, 9600.0f, 19200.0f, 38400.0f, 57600.0f, 115200.0f}) {
    CAPTURE(ok);
    CHECK(Params::validate(kRoboclawBaud, ok) == Status::kOk);
  }
  // 230400 is a Roboclaw rate but -3.5 % at 16 MHz, 460800 cannot be made; the rest no Roboclaw takes.
  for (float bad : {230400.0f, 460800.0f, 250000.0f, 100000.0f, 4800.0f, 115201.0f}) {
    CAPTURE(bad);
    CHECK(Params::validate(kRoboclawBaud, bad) == Status::kOutOfRange);
  }
  CHECK(board::uart_actual_baud(115200) == 117647);  // +2.1 %
  CHECK(board::uart_actual_baud(230400) == 222222);  // -3.5 %
  Params p;
  CHECK(p.set(kRoboclawBaud, 230400.0f) == Status::kOutOfRange);
  CHECK(p.get_int(kRoboclawBaud) == 115200);  // nothing half-applied
}

TEST_CASE("params: every row is valid at its default and names are unique") {
  for (uint8_t id = 0; id < kParamCount; ++id) {
    ParamInfo row;
    REQUIRE(param_info(id, row));
    CAPTURE(row.name);
    CHECK(strlen(row.name) > 0);
    CHECK(row.min <= row.def);
    CHECK(row.def <= row.max);
    CHECK(Params::validate(id, row.def) == Status::kOk);
    CHECK(param_find(row.name) == id);
  }
  ParamInfo row;
  CHECK_FALSE(param_info(kParamCount, row));
  CHECK(param_find("no_such_param") == kParamCount);
}

TEST_CASE("params: the table hash is a CRC over the rows, stable between calls") {
  CHECK(param_table_hash() == param_table_hash());
  CHECK(param_table_hash() != 0);
}

TEST_CASE("params: sets out of range are refused with a reason and change nothing") {
  Params p;
  const uint16_t gen = p.generation();
  CHECK(p.set(kLoopPeriodMs, 5.0f) == Status::kOutOfRange);
  CHECK(p.set(kLoopPeriodMs, 66.5f) == Status::kOutOfRange);  // integer type
  CHECK(p.set(kRateMaxRadS, NAN) == Status::kNotFinite);
  CHECK(p.set(kRateMaxRadS, INFINITY) == Status::kNotFinite);
  CHECK(p.set(kHinge1Side, 0.0f) == Status::kOutOfRange);      // a side is -1 or +1
  CHECK(p.set(kHingeOrder, 122.0f) == Status::kOutOfRange);    // not a permutation
  CHECK(p.set(kHingeOrder, 124.0f) == Status::kOutOfRange);
  CHECK(p.set(kParamCount, 1.0f) == Status::kNoSuchItem);
  CHECK(p.set(kWheelMapB1W1, 3.0f) == Status::kOutOfRange);    // channel 3 does not exist
  CHECK(p.set(kWheelMapB1W1, 81.0f) == Status::kOutOfRange);   // controller 8 does not exist
  CHECK(p.get_int(kLoopPeriodMs) == 66);
  CHECK(p.get(kRateMaxRadS) == doctest::Approx(0.09f));
  CHECK(p.get_int(kHingeOrder) == 123);
  CHECK(p.generation() == gen);

  CHECK(p.set(kHingeOrder, 312.0f) == Status::kOk);
  uint8_t order[3];
  REQUIRE(decode_hinge_order(p.get(kHingeOrder), order));
  CHECK(order[0] == 2);
  CHECK(order[1] == 0);
  CHECK(order[2] == 1);
  CHECK(p.generation() != gen);
}

TEST_CASE("params: two wheels cannot share a motor output; unmap first to swap") {
  Params p;
  // Swap wheels b1w1 (code 1) and b1w2 (code 2).
  CHECK(p.set(kWheelMapB1W1, 2.0f) == Status::kOutOfRange);
  CHECK(p.set(kWheelMapB1W1, -2.0f) == Status::kOutOfRange);  // the sign does not free the slot
  CHECK(p.set(kWheelMapB1W1, 0.0f) == Status::kOk);
  CHECK(p.set(kWheelMapB1W2, -1.0f) == Status::kOk);  // reversed wiring too
  CHECK(p.set(kWheelMapB1W1, 2.0f) == Status::kOk);
  WheelRoute r;
  REQUIRE(decode_wheel_map(p.get(kWheelMapB1W2), r));
  CHECK(r.controller == 0);
  CHECK(r.channel == 0);
  CHECK(r.sign == -1);
}

TEST_CASE("params: blank EEPROM loads defaults and reports it") {
  RamEeprom e;
  Params p;
  CHECK(p.set(kSettleMs, 2000.0f) == Status::kOk);
  CHECK(p.load(e) == ParamLoad::kBlank);
  CHECK(p.get_int(kSettleMs) == 1000);
  CHECK(e.writes == 0);  // loading never writes
}

TEST_CASE("params: save then load restores every value; a second save writes nothing") {
  RamEeprom e;
  Params a;
  REQUIRE(a.set(kSettleMs, 1500.0f) == Status::kOk);
  REQUIRE(a.set(kPid2Kp, 1.25f) == Status::kOk);
  REQUIRE(a.set(kSimultaneous, 1.0f) == Status::kOk);
  REQUIRE(a.save(e) == Status::kOk);
  CHECK(e.writes > 0);
  CHECK(e.writes <= kParamImageSize);
  const uint32_t first = e.writes;
  REQUIRE(a.save(e) == Status::kOk);
  CHECK(e.writes == first);  // unchanged bytes are not rewritten

  Params b;
  CHECK(b.load(e) == ParamLoad::kLoaded);
  for (uint8_t id = 0; id < kParamCount; ++id) {
    CAPTURE(static_cast<int>(id));
    CHECK(b.get(static_cast<ParamId>(id)) == a.get(static_cast<ParamId>(id)));
  }
  // One changed value costs at most its 4 bytes and the 2 CRC bytes.
  REQUIRE(a.set(kSettleMs, 1600.0f) == Status::kOk);
  REQUIRE(a.save(e) == Status::kOk);
  CHECK(e.writes - first <= 6);
}

TEST_CASE("params: a corrupt image (flipped bit, bad magic, bad count) loads defaults") {
  RamEeprom good;
  Params a;
  REQUIRE(a.set(kSettleMs, 1500.0f) == Status::kOk);
  REQUIRE(a.save(good) == Status::kOk);

  SUBCASE("a flipped bit in a value") {
    RamEeprom e = good;
    e.bytes_[kParamImageHeader + 4 * kSettleMs] ^= 0x10;
    Params p;
    CHECK(p.load(e) == ParamLoad::kCorrupt);
    CHECK(p.get_int(kSettleMs) == 1000);
  }
  SUBCASE("a flipped bit in the CRC") {
    RamEeprom e = good;
    e.bytes_[kParamImageSize - 1] ^= 0x01;
    Params p;
    CHECK(p.load(e) == ParamLoad::kCorrupt);
  }
  SUBCASE("a wrong magic") {
    RamEeprom e = good;
    e.bytes_[0] = 0x00;
    Params p;
    CHECK(p.load(e) == ParamLoad::kCorrupt);
  }
  SUBCASE("a wrong count") {
    RamEeprom e = good;
    e.bytes_[3] = static_cast<uint8_t>(kParamCount - 1);
    fix_crc(e);
    Params p;
    CHECK(p.load(e) == ParamLoad::kCorrupt);
  }
  SUBCASE("a value out of range behind a valid CRC") {
    RamEeprom e = good;
    const float bad = 5.0f;  // loop_period_ms below its minimum of 10
    uint32_t bits;
    memcpy(&bits, &bad, 4);
    for (int k = 0; k < 4; ++k) e.bytes_[kParamImageHeader + 4 * kLoopPeriodMs + k] = static_cast<uint8_t>(bits >> (8 * k));
    fix_crc(e);
    Params p;
    CHECK(p.load(e) == ParamLoad::kCorrupt);
    CHECK(p.get_int(kLoopPeriodMs) == 66);
  }
  SUBCASE("two wheels on one output behind a valid CRC") {
    RamEeprom e = good;
    const float code = 1.0f;  // b1w2 onto b1w1's output
    uint32_t bits;
    memcpy(&bits, &code, 4);
    for (int k = 0; k < 4; ++k) e.bytes_[kParamImageHeader + 4 * kWheelMapB1W2 + k] = static_cast<uint8_t>(bits >> (8 * k));
    fix_crc(e);
    Params p;
    CHECK(p.load(e) == ParamLoad::kCorrupt);
    CHECK(p.get_int(kWheelMapB1W2) == 2);
  }
}

TEST_CASE("params: an image of another layout version or table loads defaults as old") {
  RamEeprom good;
  Params a;
  REQUIRE(a.set(kSettleMs, 1500.0f) == Status::kOk);
  REQUIRE(a.save(good) == Status::kOk);
  SUBCASE("older layout version") {
    RamEeprom e = good;
    e.bytes_[2] = kParamLayoutVersion - 1;
    fix_crc(e);
    Params p;
    CHECK(p.load(e) == ParamLoad::kOldVersion);
    CHECK(p.get_int(kSettleMs) == 1000);
  }
  SUBCASE("same layout, different table (hash)") {
    RamEeprom e = good;
    e.bytes_[5] ^= 0xFF;
    fix_crc(e);
    Params p;
    CHECK(p.load(e) == ParamLoad::kOldVersion);
  }
}

TEST_CASE("params: an EEPROM too small for the image is refused, never overrun") {
  RamEeprom tiny(16);
  Params p;
  CHECK(p.save(tiny) == Status::kOutOfRange);
  CHECK(tiny.writes == 0);
  CHECK(p.load(tiny) == ParamLoad::kTooSmall);
}

TEST_CASE("params: reset_defaults restores the table") {
  Params p;
  REQUIRE(p.set(kPid1Kp, 3.0f) == Status::kOk);
  p.reset_defaults();
  CHECK(p.get(kPid1Kp) == doctest::Approx(1.2f));
}
