// The hand-written part of the protocol codec: the byte sink the generated encoders write into and
// the little-endian reader the generated decoders read with. protocol_gen.h (generated from
// protocol/htetro.json) includes it; keeping it a real header lets the compiler and the linters see it.
#pragma once

#include <stddef.h>
#include <stdint.h>
#include <string.h>

namespace htetro {
namespace proto {

// Byte sink the encoders write a payload into (the link: a frame buffer on the stack).
class Sink {
 public:
  virtual void put(uint8_t byte) = 0;

 protected:
  ~Sink() = default;
};

inline void put_u8(Sink& s, uint8_t v) { s.put(v); }
inline void put_i8(Sink& s, int8_t v) { s.put(static_cast<uint8_t>(v)); }
inline void put_u16(Sink& s, uint16_t v) {
  s.put(static_cast<uint8_t>(v));
  s.put(static_cast<uint8_t>(v >> 8));
}
inline void put_i16(Sink& s, int16_t v) { put_u16(s, static_cast<uint16_t>(v)); }
inline void put_u32(Sink& s, uint32_t v) {
  put_u16(s, static_cast<uint16_t>(v));
  put_u16(s, static_cast<uint16_t>(v >> 16));
}
inline void put_i32(Sink& s, int32_t v) { put_u32(s, static_cast<uint32_t>(v)); }
inline void put_f32(Sink& s, float v) {
  static_assert(sizeof(float) == 4, "the wire carries IEEE-754 binary32");
  uint32_t bits;
  memcpy(&bits, &v, sizeof bits);
  put_u32(s, bits);
}

// Little-endian reader over a payload whose length the caller has checked.
class Reader {
 public:
  explicit Reader(const uint8_t* p) : p_(p) {}
  uint8_t u8() { return *p_++; }
  int8_t i8() { return static_cast<int8_t>(u8()); }
  uint16_t u16() {
    const uint16_t lo = u8();
    return static_cast<uint16_t>(lo | (static_cast<uint16_t>(u8()) << 8));
  }
  int16_t i16() { return static_cast<int16_t>(u16()); }
  uint32_t u32() {
    const uint32_t lo = u16();
    return lo | (static_cast<uint32_t>(u16()) << 16);
  }
  int32_t i32() { return static_cast<int32_t>(u32()); }
  float f32() {
    const uint32_t bits = u32();
    float v;
    memcpy(&v, &bits, sizeof v);
    return v;
  }

 private:
  const uint8_t* p_;
};

}  // namespace proto
}  // namespace htetro
