#include "frame_pass.h"

#include "crc.h"

namespace htetro {

#if !defined(HTETRO_BOARD_FRAME_PASS)
FramePass crc_cobs_pass(uint8_t* code_at, uint8_t* body, uint8_t body_bytes, uint16_t crc_init) {
  uint16_t crc = crc_init;
  uint8_t* p = body;
  uint8_t left = body_bytes;  // a count down, not an end pointer: one register pair fewer in the loop
  do {
    const uint8_t byte = *p;
    crc = crc16_1021_step(crc, byte);
    if (byte == 0) {
      *code_at = static_cast<uint8_t>(p - code_at);
      code_at = p;
    }
    ++p;
  } while (--left != 0);
  return FramePass{crc, code_at};
}
#endif

}  // namespace htetro
