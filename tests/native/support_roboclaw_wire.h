// Byte helpers of the Roboclaw packet-serial format for the device emulators in the
// tests: big-endian 32-bit fields and the CRC-16/XMODEM trailer (high byte first).
#pragma once

#include <stdint.h>

#include <vector>

#include "crc.h"

namespace htetro {
namespace test {

inline int32_t be32(const uint8_t* p) {
  return static_cast<int32_t>((uint32_t(p[0]) << 24) | (uint32_t(p[1]) << 16) | (uint32_t(p[2]) << 8) | p[3]);
}
inline void put_be32(std::vector<uint8_t>& out, int32_t v) {
  const uint32_t u = static_cast<uint32_t>(v);
  for (int s = 24; s >= 0; s -= 8) out.push_back(static_cast<uint8_t>(u >> s));
}
inline void put_be16(std::vector<uint8_t>& out, uint16_t v) {
  out.push_back(static_cast<uint8_t>(v >> 8));
  out.push_back(static_cast<uint8_t>(v));
}
// Appends the CRC-16/XMODEM of everything in `out` so far.
inline void put_xmodem(std::vector<uint8_t>& out) {
  const uint16_t crc = crc16_xmodem(out.data(), out.size());
  out.push_back(static_cast<uint8_t>(crc >> 8));
  out.push_back(static_cast<uint8_t>(crc));
}
// A write packet (addr, cmd, data, CRC) whose trailing CRC matches.
inline bool xmodem_ok(const std::vector<uint8_t>& f) {
  if (f.size() < 4) return false;
  const uint16_t crc = crc16_xmodem(f.data(), f.size() - 2);
  return f[f.size() - 2] == (crc >> 8) && f[f.size() - 1] == (crc & 0xFF);
}

}  // namespace test
}  // namespace htetro
