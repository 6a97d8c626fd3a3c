// The table-driven CRC-16/0x1021 against the textbook bitwise definition, for
// every register value and byte (the check values in test_crc.cpp pin the
// polynomial; this pins the table and its flash read for all 2^24 inputs).
#include <doctest/doctest.h>

#include "crc.h"

using namespace htetro;

namespace {

uint16_t bitwise_1021(uint16_t crc, uint8_t byte) {
  crc = static_cast<uint16_t>(crc ^ (static_cast<uint16_t>(byte) << 8));
  for (uint8_t bit = 0; bit < 8; ++bit) {
    crc = (crc & 0x8000u) ? static_cast<uint16_t>((crc << 1) ^ 0x1021u) : static_cast<uint16_t>(crc << 1);
  }
  return crc;
}

}  // namespace

TEST_CASE("crc16_1021_byte equals the bitwise definition for every register and byte") {
  uint32_t mismatches = 0;
  for (uint32_t crc = 0; crc <= 0xFFFFu; ++crc) {
    for (uint32_t byte = 0; byte <= 0xFFu; ++byte) {
      const uint16_t c = static_cast<uint16_t>(crc);
      const uint8_t b = static_cast<uint8_t>(byte);
      if (crc16_1021_byte(c, b) != bitwise_1021(c, b)) ++mismatches;
    }
  }
  CHECK(mismatches == 0);
}

TEST_CASE("crc16_1021 over a buffer equals byte-by-byte and detects a flipped bit") {
  uint8_t data[300];
  uint32_t x = 12345u;
  for (uint8_t& d : data) {
    x = x * 1103515245u + 12345u;
    d = static_cast<uint8_t>(x >> 16);
  }
  uint16_t want = kCrcCcittFalseInit;
  for (const uint8_t d : data) want = bitwise_1021(want, d);
  CHECK(crc16_ccitt_false(data, sizeof data) == want);
  data[150] ^= 0x10;
  CHECK(crc16_ccitt_false(data, sizeof data) != want);
}

TEST_CASE("the split table (the AVR frame pass's) is the word table's high and low bytes, page-aligned") {
  // The AVR's hand-written pass in link.cpp steps the register as
  //   top' = low ^ high[top ^ byte], low' = low[top ^ byte]:
  // the same step as crc16_1021_byte's for every register and byte when the halves match the table.
  uint32_t mismatches = 0;
  for (uint32_t crc = 0; crc <= 0xFFFFu; ++crc) {
    for (uint32_t byte = 0; byte <= 0xFFu; ++byte) {
      const uint8_t index = static_cast<uint8_t>((crc >> 8) ^ byte);
      const uint16_t split = static_cast<uint16_t>(
          (static_cast<uint16_t>(static_cast<uint8_t>(crc) ^ kCrc1021Split.high[index]) << 8) |
          kCrc1021Split.low[index]);
      if (split != bitwise_1021(static_cast<uint16_t>(crc), static_cast<uint8_t>(byte))) ++mismatches;
    }
  }
  CHECK(mismatches == 0);
  CHECK(reinterpret_cast<uintptr_t>(&kCrc1021Split.high[0]) % 256 == 0);
  CHECK(&kCrc1021Split.low[0] == &kCrc1021Split.high[0] + 256);
}
