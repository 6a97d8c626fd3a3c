// The Mega's frame pass (frame_pass.h), by hand: the portable loop compiles to ~31 cycles a byte with
// the word CRC table; this one takes 17.5 with the page-aligned split table (crc.h), whose index is the
// table's address low byte, so nothing is added to it. Two bytes a loop, the register's top byte
// alternating between two registers; Z's high byte stays on the low table's page between bytes. A zero
// byte takes its code: the distance from the last one, the low bytes' difference (a frame is under 256
// bytes). An odd count takes one byte first, so the count must be at least 2 (a frame body holds its
// header). The build defines HTETRO_BOARD_FRAME_PASS so that the core leaves its own out.
#include <stdint.h>

#include "crc.h"
#include "frame_pass.h"

#if !defined(HTETRO_BOARD_FRAME_PASS)
#error "frame_pass_avr.cpp replaces the core's pass: build with -DHTETRO_BOARD_FRAME_PASS"
#endif

// One byte of the pass, the register's top byte in `from` and the new top byte to `to` (two registers
// taking turns, so the pair loop needs no move between bytes), Z's high byte on the low table's page
// on entry and exit. A zero byte takes its code (the distance from the last code, p - 1 - c) and
// becomes the last code; `skip` is the local label past that.
#define HTETRO_FRAME_BYTE(from, to, skip) \
  "ld   %[b], X+\n\t"                    \
  "mov  r30, " from "\n\t"               \
  "eor  r30, %[b]\n\t"                   \
  "dec  r31\n\t"                         \
  "lpm  " to ", Z\n\t"                   \
  "eor  " to ", %[lo]\n\t"               \
  "inc  r31\n\t"                         \
  "lpm  %[lo], Z\n\t"                    \
  "tst  %[b]\n\t"                        \
  "brne " skip "f\n\t"                   \
  "movw r30, %[c]\n\t"                   \
  "mov  %[b], %A[p]\n\t"                 \
  "sub  %[b], %A[c]\n\t"                 \
  "dec  %[b]\n\t"                        \
  "st   Z, %[b]\n\t"                     \
  "movw %[c], %[p]\n\t"                  \
  "subi %A[c], 1\n\t"                    \
  "sbci %B[c], 0\n\t"                    \
  "mov  r31, %[page]\n\t"                \
  "inc  r31\n\t"                         \
  skip ":\n\t"

namespace htetro {

FramePass crc_cobs_pass(uint8_t* code_at, uint8_t* body, uint8_t body_bytes, uint16_t crc_init) {
  uint8_t* p = body;
  uint8_t left = body_bytes;
  uint8_t crc_hi = static_cast<uint8_t>(crc_init >> 8);
  uint8_t crc_lo = static_cast<uint8_t>(crc_init);
  const uint8_t page = static_cast<uint8_t>(reinterpret_cast<uintptr_t>(&kCrc1021Split.high[0]) >> 8);
  uint8_t in;
  uint8_t t;
  asm volatile(
      "mov  r31, %[page]\n\t"
      "inc  r31\n\t"
      "sbrs %[n], 0\n\t"  // an even count goes straight to the pairs
      "rjmp 5f\n\t"
      HTETRO_FRAME_BYTE("%[hi]", "%[t]", "6")
      "mov  %[hi], %[t]\n\t"
      "5:\n\t"
      "lsr  %[n]\n\t"
      "1:\n\t"
      HTETRO_FRAME_BYTE("%[hi]", "%[t]", "3")
      HTETRO_FRAME_BYTE("%[t]", "%[hi]", "4")
      "dec  %[n]\n\t"
      "brne 1b\n\t"
      : [b] "=&r"(in), [t] "=&r"(t), [hi] "+r"(crc_hi), [lo] "+r"(crc_lo), [c] "+d"(code_at),
        [n] "+r"(left), [p] "+x"(p)
      : [page] "r"(page)
      : "r30", "r31", "memory");
  return FramePass{static_cast<uint16_t>((static_cast<uint16_t>(crc_hi) << 8) | crc_lo), code_at};
}

#undef HTETRO_FRAME_BYTE

}  // namespace htetro
