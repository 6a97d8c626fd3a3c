// Constant tables in flash on AVR, plain memory elsewhere. avr-libc only, no Arduino.
#pragma once

#include <stdint.h>

#if defined(__AVR__)
#include <avr/pgmspace.h>
#define HTETRO_PROGMEM PROGMEM
inline uint8_t htetro_flash_u8(const void* p) { return pgm_read_byte(p); }
inline uint16_t htetro_flash_u16(const void* p) { return pgm_read_word(p); }  // two LPMs, Z+ between
inline float htetro_flash_float(const void* p) { return pgm_read_float(p); }
#else
#define HTETRO_PROGMEM
inline uint8_t htetro_flash_u8(const void* p) { return *static_cast<const uint8_t*>(p); }
inline uint16_t htetro_flash_u16(const void* p) { return *static_cast<const uint16_t*>(p); }
inline float htetro_flash_float(const void* p) { return *static_cast<const float*>(p); }
#endif
