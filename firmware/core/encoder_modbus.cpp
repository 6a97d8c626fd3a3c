#include "encoder_modbus.h"

#include "crc.h"
#include "timeout.h"

namespace htetro {

namespace {

constexpr uint8_t kFnReadHolding = 0x03;
constexpr uint8_t kExceptionFlag = 0x80;
constexpr uint8_t kOneRegisterBytes = 2;
// Modbus over serial line, 2.5.1.1: 3.5 characters of silence between frames, but a
// fixed 1750 us above 19200 baud (timers that short cost a slave too much).
constexpr uint32_t kGapCharsX2 = 7;  // 3.5 characters, kept in integers
constexpr uint32_t kFixedGapAboveBaud = 19200;
constexpr uint32_t kFixedGapUs = 1750;

bool crc_ok(const uint8_t* frame, uint8_t len) {
  const uint16_t crc = crc16_modbus(frame, static_cast<size_t>(len - 2));
  return frame[len - 2] == static_cast<uint8_t>(crc) && frame[len - 1] == static_cast<uint8_t>(crc >> 8);
}

}  // namespace

uint8_t ModbusEncoderProtocol::build_request(uint8_t address, uint8_t* out) const {
  out[0] = address;
  out[1] = kFnReadHolding;
  out[2] = static_cast<uint8_t>(register_ >> 8);
  out[3] = static_cast<uint8_t>(register_);
  out[4] = 0x00;  // quantity of registers: 1
  out[5] = 0x01;
  const uint16_t crc = crc16_modbus(out, 6);
  out[6] = static_cast<uint8_t>(crc);  // low byte first
  out[7] = static_cast<uint8_t>(crc >> 8);
  return kRequestLength;
}

uint8_t ModbusEncoderProtocol::reply_length(const uint8_t* frame, uint8_t len) const {
  if (len < 2) return 0;
  return (frame[1] & kExceptionFlag) ? kExceptionLength : kReplyLength;
}

EncoderReply ModbusEncoderProtocol::parse_reply(uint8_t address, const uint8_t* frame, uint8_t len,
                                                uint32_t* counts) const {
  if (len < kExceptionLength) return EncoderReply::kBadLength;
  const bool exception = (frame[1] & kExceptionFlag) != 0;
  if (len != (exception ? kExceptionLength : kReplyLength)) return EncoderReply::kBadLength;
  if (!crc_ok(frame, len)) return EncoderReply::kBadCrc;
  if (frame[0] != address) return EncoderReply::kBadAddress;
  if ((frame[1] & static_cast<uint8_t>(~kExceptionFlag)) != kFnReadHolding) return EncoderReply::kBadFunction;
  if (exception) return EncoderReply::kException;
  if (frame[2] != kOneRegisterBytes) return EncoderReply::kBadLength;
  const uint32_t value = (static_cast<uint32_t>(frame[3]) << 8) | frame[4];
  if (counts_per_rev_ != 0 && value >= counts_per_rev_) return EncoderReply::kBadValue;
  *counts = value;
  return EncoderReply::kOk;
}

uint32_t ModbusEncoderProtocol::inter_frame_gap_us(uint32_t baud) const {
  if (baud > kFixedGapAboveBaud) return kFixedGapUs;
  return (wire_time_us(kGapCharsX2, baud) + 1) / 2;
}

}  // namespace htetro
