// The three CRC-16s on the robot's wires. The 0x1021 CRCs (Roboclaw, host link) use a
// 512-byte table in flash (about 4x faster than bitwise on the Mega, no SRAM); the Modbus
// CRC covers a few dozen bytes a cycle and stays bitwise.
#pragma once

#include <stddef.h>
#include <stdint.h>

#include "progmem.h"

namespace htetro {

// CRC-16 with polynomial 0x1021, MSB first, no reflection, no final XOR.
// init 0x0000 is CRC-16/XMODEM (Roboclaw packet serial); init 0xFFFF is
// CRC-16/CCITT-FALSE (the host protocol's frame check).
constexpr uint16_t kPoly1021 = 0x1021u;
uint16_t crc16_1021(uint16_t crc, const uint8_t* data, size_t len);
uint16_t crc16_1021_byte(uint16_t crc, uint8_t byte);

// Entry b is the remainder of b x^16: one lookup instead of eight shifts a byte. Made by the compiler
// from the polynomial (crc.cpp), in flash on the AVR: read it only through htetro_flash_u16.
struct Crc1021Table {
  uint16_t entry[256];
};
extern const Crc1021Table kCrc1021Table HTETRO_PROGMEM;

// The same table split into its high and its low bytes, each on its own 256-byte page of flash: a byte
// then costs two LPMs at an address whose low byte is the index, nothing to add (the Mega's hand-written
// frame pass, firmware/arduino/frame_pass_avr.cpp: 17.5 cycles a byte against ~31 with the word table).
struct Crc1021SplitTable {
  uint8_t high[256];
  uint8_t low[256];
};
extern const Crc1021SplitTable kCrc1021Split HTETRO_PROGMEM;

// One byte through the register, inline for loops that do more per byte than the CRC (the link's
// frame pass): the register's top byte meets the data byte, the table gives what falls out of the
// top, and the low byte shifts up unchanged. One word read from flash (~14 cycles on the Mega).
inline uint16_t crc16_1021_step(uint16_t crc, uint8_t byte) {
  const uint8_t index = static_cast<uint8_t>((crc >> 8) ^ byte);
  return static_cast<uint16_t>((crc << 8) ^ htetro_flash_u16(&kCrc1021Table.entry[index]));
}

// What the register holds after a frame and then its own check (the CRC with final XOR `xorout`, sent
// most significant byte first) went through it: the same for every frame, so a receiver checks a frame
// in the pass that reads it, without knowing in advance where the frame ends. It is `xorout` fed into
// a zero register (0x1D0F for CRC-16/GENIBUS); worked out bitwise here, so it is not a typed-in number.
constexpr uint16_t crc16_1021_residue(uint16_t xorout) {
  uint16_t crc = xorout;  // the two bytes of xorout fed into a zero register: 16 steps of the divisor
  for (uint8_t bit = 0; bit < 16; ++bit) {
    crc = (crc & 0x8000u) ? static_cast<uint16_t>((crc << 1) ^ kPoly1021) : static_cast<uint16_t>(crc << 1);
  }
  return crc;
}

constexpr uint16_t kCrcXmodemInit = 0x0000;
constexpr uint16_t kCrcCcittFalseInit = 0xFFFF;

inline uint16_t crc16_xmodem(const uint8_t* data, size_t len) {
  return crc16_1021(kCrcXmodemInit, data, len);
}
inline uint16_t crc16_ccitt_false(const uint8_t* data, size_t len) {
  return crc16_1021(kCrcCcittFalseInit, data, len);
}

// CRC-16/MODBUS: reflected polynomial 0xA001, init 0xFFFF; sent low byte first.
uint16_t crc16_modbus(const uint8_t* data, size_t len);

}  // namespace htetro
