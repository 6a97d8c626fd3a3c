#include "wheel_limit.h"

#include <string.h>

#include "float_bits.h"

namespace htetro {
namespace {

// log2(num / |den|) in units of 2^-23, to within +-0.0861 * 2^23, for a finite
// num >= 0 and a finite den != 0: the difference of the bits without the sign
// (a positive float's bits are 2^23 (e + m) for the value 2^e (1 + m), and
// m - log2(1 + m) lies in [0, 0.0861)). Two such keys more than kRatioKeySlack
// apart order their ratios for certain.
int32_t ratio_key(float num, float den) {
  return static_cast<int32_t>(fbits::bits_of(num) & 0x7FFFFFFFu) - static_cast<int32_t>(fbits::bits_of(den) & 0x7FFFFFFFu);
}
constexpr int32_t kRatioKeySlack = 0x200000;  // 2^21: 0.25 in log2, > 2 x 0.0861

// wheel_limited_speed's first pass: each moving wheel's room in b's
// direction (never below 0) into room_rad_s, and the smallest key of
// room / |b| (the unloaded bound's included).
__attribute__((noinline)) int32_t wheel_rooms(const float a_rad_s[kWheelCount], const float b_rad_s[kWheelCount],
                                              float limit_rad_s, float largest_b_rad_s,
                                              float room_rad_s[kWheelCount]) {
  int32_t key_min = ratio_key(limit_rad_s, largest_b_rad_s);  // the unloaded bound competes too
  for (uint8_t k = 0; k < kWheelCount; ++k) {
    const uint32_t b_bits = fbits::bits_of(b_rad_s[k]);
    if ((b_bits << 1) == 0) continue;  // no bound from a wheel b does not move
    float room = (b_bits >> 31) == 0 ? limit_rad_s - a_rad_s[k] : limit_rad_s + a_rad_s[k];
    if (fbits::sign_set(room)) room = 0.0f;
    room_rad_s[k] = room;
    const int32_t key = static_cast<int32_t>(fbits::bits_of(room)) - static_cast<int32_t>(b_bits & 0x7FFFFFFFu);
    if (key < key_min) key_min = key;
  }
  return key_min;
}

// Its second pass: the exact tests, in wheel order, of the wheels whose key is
// at most key_max; the smallest room / |b| as that fraction.
__attribute__((noinline)) float smallest_ratio(const float b_rad_s[kWheelCount], const float room_rad_s[kWheelCount],
                                               int32_t key_max, float limit_rad_s, float largest_b_rad_s) {
  float best_room = limit_rad_s;
  float best_b = largest_b_rad_s;
  for (uint8_t k = 0; k < kWheelCount; ++k) {
    const uint32_t b_bits = fbits::bits_of(b_rad_s[k]);
    if ((b_bits << 1) == 0) continue;
    const float room = room_rad_s[k];
    const uint32_t mag_bits = b_bits & 0x7FFFFFFFu;
    if (static_cast<int32_t>(fbits::bits_of(room)) - static_cast<int32_t>(mag_bits) > key_max) continue;
    float mag;
    memcpy(&mag, &mag_bits, sizeof mag);
    if (room * best_b < best_room * mag) {
      best_room = room;
      best_b = mag;
    }
  }
  return !fbits::is_zero(best_b) && !fbits::sign_set(best_b) ? best_room / best_b : 0.0f;  // best_b > 0 (finite inputs)
}

}  // namespace

float wheel_limited_speed(const float a_rad_s[kWheelCount], const float b_rad_s[kWheelCount], float limit_rad_s,
                          float largest_b_rad_s) {
  // The smallest room_k / |b_k| (room_k: what wheel k has left in b's
  // direction), kept as a fraction: one division instead of sixteen (a float
  // division is ~500 cycles on the AVR). The ratios are ranked first by the
  // floats' bits: for a positive float, bits / 2^23 - 127 is its log2 to
  // within 0.0861, so a wheel whose bits(room) - bits(|b|) lies more than
  // kRatioKeySlack above the smallest cannot hold the smallest ratio. Only
  // the others get the exact test (two products and a compare each), in wheel
  // order as before: the same choice, for a few integer operations a wheel.
  // Only the rooms are kept (the keys are a subtraction of bits, made again
  // in the second pass), in this frame: each pass is a function of its own,
  // whose locals then stay within the AVR's short frame displacements.
  float room_rad_s[kWheelCount];
  const int32_t key_min = wheel_rooms(a_rad_s, b_rad_s, limit_rad_s, largest_b_rad_s, room_rad_s);
  return smallest_ratio(b_rad_s, room_rad_s, key_min + kRatioKeySlack, limit_rad_s, largest_b_rad_s);
}

}  // namespace htetro
