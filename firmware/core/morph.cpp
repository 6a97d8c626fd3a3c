#include "morph.h"

#include <math.h>

#include "float_bits.h"

namespace htetro {

uint8_t off_path_hinge(const Reference& ref, const float theta_rad[kHingeCount], float band_rad) {
  // (The reference starts on the path in both controllers; paper's rests at its
  // one leg's start, the straight line start..target.)
  const float* from = ref.leg_start_rad();
  const float* to = ref.leg_end_rad();
  float delta_rad[kHingeCount];
  float from_start_rad[kHingeCount];  // theta - from, for the fraction and the deviation alike
  float along = 0.0f;
  for (uint8_t h = 0; h < kHingeCount; ++h) {
    delta_rad[h] = to[h] - from[h];
    from_start_rad[h] = theta_rad[h] - from[h];
    along += from_start_rad[h] * delta_rad[h];
  }
  // Fraction of the line covered (by the leg's 1 / |delta|^2, made when the
  // leg began), clamped to the segment; a zero-length line is its end (the
  // plain error rule).
  const float inv_len2 = ref.leg_inv_len2();
  float f = inv_len2 == 0.0f ? 1.0f : along * inv_len2;
  f = f < 0.0f ? 0.0f : (f > 1.0f ? 1.0f : f);
  for (uint8_t h = 0; h < kHingeCount; ++h) {
    // The deviation from the nearest point, from + f delta.
    const float off_line_rad = from_start_rad[h] - f * delta_rad[h];
    if (fbits::abs_of(off_line_rad) > band_rad) return h;
  }
  return kHingeCount;
}

}  // namespace htetro
