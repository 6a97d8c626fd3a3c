#include <doctest/doctest.h>

#include "crc.h"
#include "protocol_gen.h"
#include "test_link_support.h"

using namespace htetro;

namespace {
const uint8_t kCheck[] = {'1', '2', '3', '4', '5', '6', '7', '8', '9'};
}

TEST_CASE("CRC-16/XMODEM matches its catalogue check value and the Roboclaw vectors") {
  CHECK(crc16_xmodem(kCheck, sizeof kCheck) == 0x31C3);
  // SpeedM1M2(1000, -1000) at 0x80 ends in CRC 0x8290 (docs/hardware.md).
  const uint8_t speed[] = {0x80, 0x25, 0x00, 0x00, 0x03, 0xE8, 0xFF, 0xFF, 0xFC, 0x18};
  CHECK(crc16_xmodem(speed, sizeof speed) == 0x8290);
  const uint8_t timeout[] = {0x80, 0x0E, 0x0A};
  CHECK(crc16_xmodem(timeout, sizeof timeout) == 0xB91F);
}

TEST_CASE("CRC-16/CCITT-FALSE check value (the EEPROM parameter image)") {
  CHECK(crc16_ccitt_false(kCheck, sizeof kCheck) == 0x29B1);
}

TEST_CASE("the host frame check is CRC-16/GENIBUS: the catalogue check value, table and bitwise") {
  const uint16_t frame_check =
      static_cast<uint16_t>(crc16_1021(proto::kFrameCrcInit, kCheck, sizeof kCheck) ^ proto::kFrameCrcXorOut);
  CHECK(frame_check == 0xD64E);
  CHECK(linktest::frame_crc(kCheck, sizeof kCheck) == 0xD64E);  // the tests' own bitwise one
}

TEST_CASE("CRC-16/MODBUS check value and the encoder request vector") {
  CHECK(crc16_modbus(kCheck, sizeof kCheck) == 0x4B37);
  const uint8_t request[] = {0x01, 0x03, 0x00, 0x00, 0x00, 0x01};
  const uint16_t crc = crc16_modbus(request, sizeof request);
  CHECK((crc & 0xFF) == 0x84);  // sent low byte first: 84 0A
  CHECK((crc >> 8) == 0x0A);
}
