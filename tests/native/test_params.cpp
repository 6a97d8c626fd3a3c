// The parameter table and its EEPROM store: blank, corrupt and old-version
// images load defaults and say so; sets are validated; save writes only what changed.
#include <doctest/doctest.h>

#include <math.h>
#include <string.h>

#include <algorithm>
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
    e.bytes_[param_record_addr(kSettleMs) + kParamRecordValue] ^= 0x10;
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
    for (int k = 0; k < 4; ++k) e.bytes_[param_record_addr(kLoopPeriodMs) + kParamRecordValue + k] = static_cast<uint8_t>(bits >> (8 * k));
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
    for (int k = 0; k < 4; ++k) e.bytes_[param_record_addr(kWheelMapB1W2) + kParamRecordValue + k] = static_cast<uint8_t>(bits >> (8 * k));
    fix_crc(e);
    Params p;
    CHECK(p.load(e) == ParamLoad::kCorrupt);
    CHECK(p.get_int(kWheelMapB1W2) == 2);
  }
}

TEST_CASE("params: an image of an unknown layout loads defaults as old; another table merges") {
  RamEeprom good;
  Params a;
  REQUIRE(a.set(kSettleMs, 1500.0f) == Status::kOk);
  REQUIRE(a.save(good) == Status::kOk);
  SUBCASE("a layout this firmware does not know") {
    RamEeprom e = good;
    e.bytes_[2] = kParamLayoutVersion + 1;
    fix_crc(e);
    Params p;
    CHECK(p.load(e) == ParamLoad::kOldVersion);
    CHECK(p.get_int(kSettleMs) == 1000);
  }
  SUBCASE("same layout, different table (hash): the records are kept by key") {
    RamEeprom e = good;
    e.bytes_[5] ^= 0xFF;
    fix_crc(e);
    Params p;
    ParamMerge merge;
    CHECK(p.load(e, &merge) == ParamLoad::kMerged);
    CHECK(p.get_int(kSettleMs) == 1500);
    CHECK(merge.kept == kParamCount);
    CHECK(merge.reset == 0);
    CHECK(merge.added == 0);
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

// ---- the image of another table: records matched by each parameter's stable key ----

namespace {

struct Record {
  uint32_t key;
  ParamType type;
  float value;
};

uint32_t key_of(const char* name) {  // FNV-1a, as the firmware's param_key()
  uint32_t h = 2166136261u;
  for (const char* c = name; *c != '\0'; ++c) h = (h ^ static_cast<uint8_t>(*c)) * 16777619u;
  return h;
}

// A layout-2 image as another firmware (another table hash) would have saved it.
void write_image(RamEeprom& e, const std::vector<Record>& records, uint16_t hash) {
  std::vector<uint8_t> img = {static_cast<uint8_t>(kParamMagic >> 8), static_cast<uint8_t>(kParamMagic & 0xFF),
                              kParamLayoutVersion, static_cast<uint8_t>(records.size()),
                              static_cast<uint8_t>(hash >> 8), static_cast<uint8_t>(hash & 0xFF)};
  for (const Record& r : records) {
    uint32_t bits;
    memcpy(&bits, &r.value, 4);
    for (int k = 3; k >= 0; --k) img.push_back(static_cast<uint8_t>(r.key >> (8 * k)));
    img.push_back(static_cast<uint8_t>(r.type));
    for (int k = 0; k < 4; ++k) img.push_back(static_cast<uint8_t>(bits >> (8 * k)));
  }
  const uint16_t crc = crc16_ccitt_false(img.data(), img.size());
  img.push_back(static_cast<uint8_t>(crc >> 8));
  img.push_back(static_cast<uint8_t>(crc & 0xFF));
  for (size_t i = 0; i < img.size(); ++i) e.bytes_[kParamImageAddr + i] = img[i];
}

const uint16_t kOtherHash = 0x1234;

}  // namespace

TEST_CASE("params: every parameter has its own stable key, a 32-bit hash of its name") {
  for (uint8_t id = 0; id < kParamCount; ++id) {
    ParamInfo row;
    REQUIRE(param_info(id, row));
    CAPTURE(row.name);
    CHECK(param_key(id) == key_of(row.name));
    for (uint8_t other = 0; other < id; ++other) CHECK(param_key(other) != param_key(id));
  }
}

TEST_CASE("params: another table's image keeps every value that fits, defaults the rest, counts both") {
  REQUIRE(kOtherHash != param_table_hash());
  RamEeprom e;
  // Another order, a parameter this firmware lacks, one value out of today's range, a float where
  // an integer is kept (it is integral), one that is not, a type change that still fits.
  write_image(e,
              {{key_of("enc2_zero"), ParamType::kU32, 271.0f},
               {key_of("old_gone_param"), ParamType::kFloat, 9.0f},
               {key_of("enc2_dir"), ParamType::kI8, -1.0f},
               {key_of("loop_period_ms"), ParamType::kU16, 5.0f},         // below today's minimum 10
               {key_of("settle_ms"), ParamType::kFloat, 1500.0f},         // was a float: integral, fits
               {key_of("overrun_limit"), ParamType::kFloat, 2.5f},        // not an integer any more
               {key_of("wheel_b2w3"), ParamType::kI8, -31.0f},
               {key_of("wheel_b2w4"), ParamType::kI8, -32.0f},
               {key_of("block_size_m"), ParamType::kFloat, 0.3f}},
              kOtherHash);
  Params p;
  REQUIRE(p.set(kPid1Kp, 9.0f) == Status::kOk);  // a value in force before the load is not kept
  ParamMerge merge;
  CHECK(p.load(e, &merge) == ParamLoad::kMerged);
  CHECK(p.get_int(kEnc2Zero) == 271);
  CHECK(p.get_int(kEnc2Dir) == -1);
  CHECK(p.get_int(kSettleMs) == 1500);
  CHECK(p.get_int(kWheelMapB2W3) == -31);
  CHECK(p.get_int(kWheelMapB2W4) == -32);
  CHECK(p.get(kBlockSizeM) == 0.3f);
  CHECK(p.get_int(kLoopPeriodMs) == 66);   // default: 5 no longer fits
  CHECK(p.get_int(kOverrunLimit) == 3);    // default: 2.5 is no integer
  CHECK(p.get(kPid1Kp) == doctest::Approx(1.2f));
  CHECK(merge.kept == 6);
  CHECK(merge.reset == 2);
  CHECK(merge.added == kParamCount - 8);
  CHECK(e.writes == 0);  // loading never writes

  // Saved again, the image is this table's and loads whole.
  RamEeprom again;
  REQUIRE(p.save(again) == Status::kOk);
  Params q;
  CHECK(q.load(again) == ParamLoad::kLoaded);
  CHECK(q.get_int(kEnc2Zero) == 271);
}

TEST_CASE("params: a merged image whose kept values contradict each other defaults that group only") {
  RamEeprom e;
  write_image(e,
              {{key_of("enc1_zero"), ParamType::kU32, 90.0f},
               {key_of("wheel_b1w1"), ParamType::kI8, 2.0f},   // onto b1w2's default output: a clash
               {key_of("theta_min_rad"), ParamType::kFloat, 2.0f},
               {key_of("theta_max_rad"), ParamType::kFloat, 1.0f}},
              kOtherHash);
  Params p;
  ParamMerge merge;
  CHECK(p.load(e, &merge) == ParamLoad::kMerged);
  CHECK(p.get_int(kEnc1Zero) == 90);
  CHECK(p.get_int(kWheelMapB1W1) == 1);
  CHECK(p.get(kThetaMinRad) < p.get(kThetaMaxRad));
  CHECK(merge.kept == 1);
  CHECK(merge.reset == 3);
}

TEST_CASE("params: a merged image with a key twice, or cut short, is corrupt: defaults, nothing kept") {
  SUBCASE("a key twice") {
    RamEeprom e;
    write_image(e, {{key_of("enc1_zero"), ParamType::kU32, 90.0f}, {key_of("enc1_zero"), ParamType::kU32, 91.0f}},
                kOtherHash);
    Params p;
    CHECK(p.load(e) == ParamLoad::kCorrupt);
    CHECK(p.get_int(kEnc1Zero) == 0);
  }
  SUBCASE("a count past the end of the EEPROM") {
    RamEeprom e(kParamImageSize + 8);
    write_image(e, {{key_of("enc1_zero"), ParamType::kU32, 90.0f}}, kOtherHash);
    e.bytes_[3] = 250;
    Params p;
    CHECK(p.load(e) == ParamLoad::kCorrupt);
    CHECK(p.get_int(kEnc1Zero) == 0);
  }
}

TEST_CASE("params: a layout-1 image (values by index) of this very table still loads") {
  RamEeprom e;
  Params a;
  REQUIRE(a.set(kEnc3Zero, 123.0f) == Status::kOk);
  std::vector<uint8_t> img = {static_cast<uint8_t>(kParamMagic >> 8), static_cast<uint8_t>(kParamMagic & 0xFF), 1,
                              kParamCount, static_cast<uint8_t>(param_table_hash() >> 8),
                              static_cast<uint8_t>(param_table_hash() & 0xFF)};
  for (uint8_t id = 0; id < kParamCount; ++id) {
    const float v = a.get(static_cast<ParamId>(id));
    uint32_t bits;
    memcpy(&bits, &v, 4);
    for (int k = 0; k < 4; ++k) img.push_back(static_cast<uint8_t>(bits >> (8 * k)));
  }
  const uint16_t crc = crc16_ccitt_false(img.data(), img.size());
  img.push_back(static_cast<uint8_t>(crc >> 8));
  img.push_back(static_cast<uint8_t>(crc & 0xFF));
  std::copy(img.begin(), img.end(), e.bytes_.begin());
  Params p;
  CHECK(p.load(e) == ParamLoad::kLoaded);
  CHECK(p.get_int(kEnc3Zero) == 123);
  e.bytes_[5] ^= 0x01;  // another table's layout-1 image has no names to match: defaults, reported
  CHECK(p.load(e) == ParamLoad::kOldVersion);
  CHECK(p.get_int(kEnc3Zero) == 0);
}
