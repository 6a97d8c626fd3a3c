#include "wheel_limit.h"

#include "float_bits.h"

namespace htetro {
namespace {

// The smallest room_k / |b_k| is found without a division per wheel (~500 AVR
// cycles each): the ratios are ranked first by a key made from the floats'
// bits, and only the wheels whose key is near the smallest get the exact test
// (two products and a compare). Kept for the AVR budget: the fast cycle calls
// this every cycle of a leg, 16 wheels each.
//
// The key: log2(num / |den|) in units of 2^-23, to within +-0.0861 * 2^23, for
// a finite num >= 0 and a finite den != 0 (a positive float's bits are
// 2^23 (e + m) for the value 2^e (1 + m), and m - log2(1 + m) lies in
// [0, 0.0861)). Two keys more than kRatioKeySlack apart order their ratios.
int32_t ratio_key(float num, float den) {
  return static_cast<int32_t>(fbits::magnitude_bits(num)) - static_cast<int32_t>(fbits::magnitude_bits(den));
}
constexpr int32_t kRatioKeySlack = 0x200000;  // 2^21: 0.25 in log2, > 2 x 0.0861

// First pass: each moving wheel's room in b's direction (never below 0) into
// room_rad_s, and the smallest key of room / |b| (the unloaded bound's included).
// Each pass is a function of its own, so that its locals stay within the AVR's
// short frame displacements.
__attribute__((noinline)) int32_t wheel_rooms(const float a_rad_s[kWheelCount], const float b_rad_s[kWheelCount],
                                              float limit_rad_s, float largest_b_rad_s,
                                              float room_rad_s[kWheelCount]) {
  int32_t key_min = ratio_key(limit_rad_s, largest_b_rad_s);
  for (uint8_t k = 0; k < kWheelCount; ++k) {
    const float b = b_rad_s[k];
    if (fbits::is_zero(b)) continue;  // no bound from a wheel b does not move
    float room = fbits::sign_set(b) ? limit_rad_s + a_rad_s[k] : limit_rad_s - a_rad_s[k];
    if (fbits::sign_set(room)) room = 0.0f;
    room_rad_s[k] = room;
    const int32_t key = ratio_key(room, b);
    if (key < key_min) key_min = key;
  }
  return key_min;
}

// Second pass: the exact tests, in wheel order, of the wheels whose key is at
// most key_max; the smallest room / |b| as that fraction.
__attribute__((noinline)) float smallest_ratio(const float b_rad_s[kWheelCount], const float room_rad_s[kWheelCount],
                                               int32_t key_max, float limit_rad_s, float largest_b_rad_s) {
  float best_room = limit_rad_s;
  float best_b = largest_b_rad_s;
  for (uint8_t k = 0; k < kWheelCount; ++k) {
    if (fbits::is_zero(b_rad_s[k])) continue;
    const float room = room_rad_s[k];
    if (ratio_key(room, b_rad_s[k]) > key_max) continue;
    const float mag = fbits::abs_of(b_rad_s[k]);
    if (room * best_b < best_room * mag) {
      best_room = room;
      best_b = mag;
    }
  }
  return fbits::positive(best_b) ? best_room / best_b : 0.0f;  // best_b > 0 (finite inputs)
}

}  // namespace

float wheel_limited_speed(const float a_rad_s[kWheelCount], const float b_rad_s[kWheelCount], float limit_rad_s,
                          float largest_b_rad_s) {
  float room_rad_s[kWheelCount];
  const int32_t key_min = wheel_rooms(a_rad_s, b_rad_s, limit_rad_s, largest_b_rad_s, room_rad_s);
  return smallest_ratio(b_rad_s, room_rad_s, key_min + kRatioKeySlack, limit_rad_s, largest_b_rad_s);
}

}  // namespace htetro
