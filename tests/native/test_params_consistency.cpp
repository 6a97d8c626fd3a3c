// Parameter table properties that must hold on every build: the table hash is computed from the
// fields (so the native and the AVR builds agree), and related parameters stay consistent.
#include <doctest/doctest.h>

#include <string.h>

#include <vector>

#include "params.h"

using namespace htetro;

namespace {

uint16_t bitwise_ccitt_false(const std::vector<uint8_t>& bytes) {
  uint16_t crc = 0xFFFF;
  for (uint8_t b : bytes) {
    crc = static_cast<uint16_t>(crc ^ (b << 8));
    for (int i = 0; i < 8; ++i) crc = (crc & 0x8000) ? static_cast<uint16_t>((crc << 1) ^ 0x1021) : static_cast<uint16_t>(crc << 1);
  }
  return crc;
}

void put_text(std::vector<uint8_t>& out, const char* text, size_t width) {
  const size_t n = strnlen(text, width);
  for (size_t i = 0; i < width; ++i) out.push_back(i < n ? static_cast<uint8_t>(text[i]) : 0);
}

void put_float(std::vector<uint8_t>& out, float v) {
  uint32_t bits;
  memcpy(&bits, &v, sizeof bits);
  for (int k = 0; k < 4; ++k) out.push_back(static_cast<uint8_t>(bits >> (8 * k)));
}

}  // namespace

TEST_CASE("params: the table hash is the CRC of the fields, as the AVR build (no padding) computes it") {
  // Issue 9 item 9: it was the CRC of the struct's bytes, padding included: 0x5E25 native, 0xACA6 AVR.
  std::vector<uint8_t> fields;
  for (uint8_t id = 0; id < kParamCount; ++id) {
    ParamInfo row;
    REQUIRE(param_info(id, row));
    put_text(fields, row.name, sizeof row.name);
    put_text(fields, row.unit, sizeof row.unit);
    fields.push_back(static_cast<uint8_t>(row.type));
    fields.push_back(row.check);
    put_float(fields, row.def);
    put_float(fields, row.min);
    put_float(fields, row.max);
  }
  CHECK(fields.size() == 38u * kParamCount);
  CHECK(param_table_hash() == bitwise_ccitt_false(fields));
}

TEST_CASE("params: theta_min_rad above theta_max_rad is refused, by set and in an EEPROM image") {
  // Issue 9 item 13: the window could be turned inside out, and the controller then refused every shape.
  Params p;
  const float lo = p.get(kThetaMinRad);
  const float hi = p.get(kThetaMaxRad);
  CHECK(p.set(kThetaMinRad, hi + 0.1f) == Status::kOutOfRange);
  CHECK(p.set(kThetaMinRad, hi) == Status::kOutOfRange);
  CHECK(p.set(kThetaMaxRad, lo - 0.1f) == Status::kOutOfRange);
  CHECK(p.get(kThetaMinRad) == lo);
  CHECK(p.get(kThetaMaxRad) == hi);
  CHECK(p.set(kThetaMaxRad, 3.0f) == Status::kOk);  // narrowing from either side is fine
  CHECK(p.set(kThetaMinRad, 0.2f) == Status::kOk);
  CHECK(p.set(kThetaMaxRad, 0.2f) == Status::kOutOfRange);
}

namespace {

class RamEeprom final : public Eeprom {
 public:
  uint16_t size() const override { return 4096; }
  uint8_t read(uint16_t addr) const override { return bytes[addr]; }
  void update(uint16_t addr, uint8_t value) override { bytes[addr] = value; }
  uint8_t bytes[4096];
  RamEeprom() { memset(bytes, 0xFF, sizeof bytes); }
};

void store_float(RamEeprom& e, ParamId id, float v) {
  uint32_t bits;
  memcpy(&bits, &v, sizeof bits);
  for (int k = 0; k < 4; ++k) e.bytes[param_record_addr(id) + kParamRecordValue + k] = static_cast<uint8_t>(bits >> (8 * k));
}

void fix_image_crc(RamEeprom& e) {
  std::vector<uint8_t> image(e.bytes + kParamImageAddr, e.bytes + kParamImageAddr + kParamImageSize - 2);
  const uint16_t crc = bitwise_ccitt_false(image);
  e.bytes[kParamImageAddr + kParamImageSize - 2] = static_cast<uint8_t>(crc >> 8);
  e.bytes[kParamImageAddr + kParamImageSize - 1] = static_cast<uint8_t>(crc);
}

}  // namespace

TEST_CASE("params: an EEPROM image with theta_min_rad >= theta_max_rad loads as corrupt, defaults in force") {
  RamEeprom e;
  Params saved;
  REQUIRE(saved.set(kSettleMs, 1500.0f) == Status::kOk);
  REQUIRE(saved.save(e) == Status::kOk);
  Params check;
  REQUIRE(check.load(e) == ParamLoad::kLoaded);  // the image as saved is good
  REQUIRE(check.get(kSettleMs) == 1500.0f);
  store_float(e, kThetaMinRad, 2.0f);  // each value in range on its own, the pair inside out
  store_float(e, kThetaMaxRad, 1.0f);
  fix_image_crc(e);
  Params loaded;
  CHECK(loaded.load(e) == ParamLoad::kCorrupt);
  CHECK(loaded.get(kSettleMs) == 1000.0f);  // defaults, nothing half-applied
  CHECK(loaded.get(kThetaMinRad) < loaded.get(kThetaMaxRad));
}
