// Modbus RTU absolute encoder: read one holding register (function 0x03) holding
// the position in counts. Request addr 03 reg_hi reg_lo 00 01 crc_lo crc_hi; reply
// addr 03 02 val_hi val_lo crc_lo crc_hi; exception addr 83 code crc_lo crc_hi.
// CRC-16/MODBUS, low byte first.
#pragma once

#include <stdint.h>

#include "hinge_encoder.h"

namespace htetro {

class ModbusEncoderProtocol final : public EncoderProtocol {
 public:
  // register_address: the position register of the encoder model (a parameter).
  // counts_per_rev: readings at or above it are refused as kBadValue (0 = no check).
  explicit ModbusEncoderProtocol(uint16_t register_address = 0, uint32_t counts_per_rev = 0)
      : register_(register_address), counts_per_rev_(counts_per_rev) {}
  void configure(uint16_t register_address, uint32_t counts_per_rev) {
    register_ = register_address;
    counts_per_rev_ = counts_per_rev;
  }

  uint8_t build_request(uint8_t address, uint8_t* out) const override;
  uint8_t max_reply_length() const override { return kReplyLength; }
  uint8_t reply_length(const uint8_t* frame, uint8_t len) const override;
  EncoderReply parse_reply(uint8_t address, const uint8_t* frame, uint8_t len,
                           uint32_t* counts) const override;
  uint32_t inter_frame_gap_us(uint32_t baud) const override;

  static constexpr uint8_t kRequestLength = 8;
  static constexpr uint8_t kReplyLength = 7;
  static constexpr uint8_t kExceptionLength = 5;

 private:
  uint16_t register_;
  uint32_t counts_per_rev_;
};

}  // namespace htetro
