// The host link's frame pass: one walk over a frame's body that both runs the CRC-16/0x1021 and
// COBS-codes the body in place. It is the link's hottest loop (a telemetry frame every cycle), so a
// board may supply its own: the portable one is in frame_pass.cpp, and a build that defines
// HTETRO_BOARD_FRAME_PASS leaves it out and links the board's (the Mega's, by hand in its instruction
// set with the page-aligned split CRC table: firmware/arduino/frame_pass_avr.cpp). Both must give the
// same bytes: the native tests pin the portable one, the AVR firmware's telemetry the host decodes pins
// the Mega's.
#pragma once

#include <stdint.h>

namespace htetro {

struct FramePass {
  uint16_t crc;        // the register after the body's last byte (no final XOR)
  uint8_t* last_code;  // where the code for the bytes after the body goes: the body's last zero, or code_at
};

// body_bytes (2..255) bytes at body through the CRC from crc_init; each zero byte is replaced by its
// distance from the previous code (first code_at, then each zero in turn), which is written there.
FramePass crc_cobs_pass(uint8_t* code_at, uint8_t* body, uint8_t body_bytes, uint16_t crc_init);

}  // namespace htetro
