// The fast controller's path speed at the wheels' limit: how far along a
// direction b the wheels can go from a before the first of them reaches the limit.
#pragma once

#include "constants.h"

namespace htetro {

// The largest s >= 0 with every |a_k + s b_k| <= limit_rad_s (each wheel's
// room in b's direction, never below 0, over |b_k|), and at most
// limit_rad_s / largest_b_rad_s (largest_b_rad_s = max |b_k| > 0). Finite inputs.
float wheel_limited_speed(const float a_rad_s[kWheelCount], const float b_rad_s[kWheelCount], float limit_rad_s,
                          float largest_b_rad_s);

}  // namespace htetro
