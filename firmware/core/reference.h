// The fast controller's reference: a point moving along the legs of a checked
// path at the speed the controller gives it, and its last few positions.
#pragma once

#include <stdint.h>

#include "constants.h"
#include "path.h"

namespace htetro {

// A delay of the fast reference in cycles, clamped to its history: whole cycles
// and the fraction between two (Reference::split(); worked out once per
// configuration, where a float-to-integer conversion is a library call).
struct LagSplit {
  uint8_t whole;
  float frac;
};

// The fast controller's reference: a point moving along the legs of a checked
// path, and its last few positions (the feedback compares the measurement with
// the reference of track_lag_cycles ago, as old as the measurement is).
class Reference {
 public:
  static constexpr uint8_t kMaxLag = 6;  // cycles of history kept
  // At the start of `path`'s clear plan, at rest.
  void start(const PathCheck& path);
  // At rest at `at_rad`, nothing left to travel (a held shape).
  void hold(const float at_rad[kHingeCount]);
  bool done() const { return leg_ >= legs_; }
  // Unit direction of the present leg (largest component +-1); zero when done.
  const float* direction() const { return dir_; }
  float remaining_rad() const { return done() ? 0.0f : leg_len_rad_ - along_rad_; }
  // The component along the present leg of hinge rates `rate_rad_s`, in the
  // leg's speed units (rate . dir / |dir|^2); 0 when done.
  float along_leg(const float rate_rad_s[kHingeCount]) const;
  float speed_rad_s() const { return speed_rad_s_; }
  // Move on by speed * dt_s along the leg (the speed achieved this cycle). At a
  // leg's end the next leg begins at rest.
  void advance(float speed_rad_s, float dt_s);
  const float* now_rad() const { return hist_[head_]; }
  // Where the reference was `cycles` ago (fractions interpolate; at most kMaxLag).
  void delayed_rad(float cycles, float out_rad[kHingeCount]) const;
  void delayed_rad(const LagSplit& lag, float out_rad[kHingeCount]) const;  // the same, split
  static LagSplit split(float cycles);
  // Changes whenever the reference does (start, hold, advance): what was
  // worked out from it stays valid while this reads the same.
  uint8_t version() const { return version_; }
  const float* leg_start_rad() const { return from_; }
  const float* leg_end_rad() const { return to_; }
  // 1 / |end - start|^2 of the present leg (0 for a zero-length one), worked
  // out when the leg begins (a division is ~480 AVR cycles).
  float leg_inv_len2() const { return inv_len2_; }
  const float* final_rad() const { return final_; }

 private:
  void begin_leg();
  void push(const float at_rad[kHingeCount]);
  PathCheck path_;  // start, target and the plan (corners) of the legs
  uint8_t legs_ = 0;
  uint8_t leg_ = 0;
  float from_[kHingeCount] = {0.0f, 0.0f, 0.0f};
  float to_[kHingeCount] = {0.0f, 0.0f, 0.0f};
  float dir_[kHingeCount] = {0.0f, 0.0f, 0.0f};
  float final_[kHingeCount] = {0.0f, 0.0f, 0.0f};
  float leg_len_rad_ = 0.0f;
  float inv_len2_ = 0.0f;
  float dir_norm2_inv_ = 0.0f;  // 1 / |dir|^2 = leg_len^2 / |end - start|^2, once per leg
  float along_rad_ = 0.0f;
  float speed_rad_s_ = 0.0f;
  float hist_[kMaxLag + 1][kHingeCount] = {};
  uint8_t head_ = 0;
  uint8_t version_ = 0;
};

}  // namespace htetro
