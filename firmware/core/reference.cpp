#include "reference.h"

#include <math.h>

#include "float_bits.h"

namespace htetro {

void Reference::start(const PathCheck& path) {
  path_ = path;
  path_.cancel();
  legs_ = path.plan().legs;
  leg_ = 0;
  speed_rad_s_ = 0.0f;
  for (uint8_t h = 0; h < kHingeCount; ++h) final_[h] = path.target_rad()[h];
  for (uint8_t k = 0; k <= kMaxLag; ++k) {
    for (uint8_t h = 0; h < kHingeCount; ++h) hist_[k][h] = path.start_rad()[h];
  }
  head_ = 0;
  ++version_;
  begin_leg();
}

void Reference::hold(const float at_rad[kHingeCount]) {
  legs_ = 0;
  leg_ = 0;
  speed_rad_s_ = 0.0f;
  for (uint8_t h = 0; h < kHingeCount; ++h) final_[h] = at_rad[h];
  ++version_;
  begin_leg();
  // The history keeps where the reference was: a held shape is approached at
  // the feedback's pace, not by a jump of the delayed reference.
}

void Reference::begin_leg() {
  for (; leg_ < legs_; ++leg_) {
    path_.leg_start(leg_, from_);
    path_.leg_end(leg_, to_);
    leg_len_rad_ = 0.0f;
    for (uint8_t h = 0; h < kHingeCount; ++h) leg_len_rad_ = fmaxf(leg_len_rad_, fbits::abs_of(to_[h] - from_[h]));
    if (leg_len_rad_ > 0.0f) {
      float len2 = 0.0f;
      for (uint8_t h = 0; h < kHingeCount; ++h) {
        const float delta = to_[h] - from_[h];
        dir_[h] = delta / leg_len_rad_;
        len2 += delta * delta;
      }
      inv_len2_ = len2 > 0.0f ? 1.0f / len2 : 0.0f;
      dir_norm2_inv_ = leg_len_rad_ * leg_len_rad_ * inv_len2_;  // |dir|^2 >= 1: its largest component is +-1
      along_rad_ = 0.0f;
      return;
    }
  }
  for (uint8_t h = 0; h < kHingeCount; ++h) {
    from_[h] = to_[h] = final_[h];
    dir_[h] = 0.0f;
  }
  leg_len_rad_ = along_rad_ = inv_len2_ = dir_norm2_inv_ = 0.0f;
}

float Reference::along_leg(const float rate_rad_s[kHingeCount]) const {
  return (rate_rad_s[0] * dir_[0] + rate_rad_s[1] * dir_[1] + rate_rad_s[2] * dir_[2]) * dir_norm2_inv_;
}

void Reference::advance(float speed_rad_s, float dt_s) {
  speed_rad_s_ = speed_rad_s;
  float at[kHingeCount];
  if (done()) {
    push(final_);
    return;
  }
  along_rad_ += speed_rad_s * dt_s;
  if (along_rad_ >= leg_len_rad_) {
    for (uint8_t h = 0; h < kHingeCount; ++h) at[h] = to_[h];
    ++leg_;
    begin_leg();
    speed_rad_s_ = 0.0f;  // a corner is taken at rest
  } else {
    for (uint8_t h = 0; h < kHingeCount; ++h) at[h] = from_[h] + dir_[h] * along_rad_;
  }
  push(at);
}

void Reference::push(const float at_rad[kHingeCount]) {
  ++version_;
  head_ = static_cast<uint8_t>((head_ + 1) % (kMaxLag + 1));
  for (uint8_t h = 0; h < kHingeCount; ++h) hist_[head_][h] = at_rad[h];
}

LagSplit Reference::split(float cycles) {
  const float c = cycles < 0.0f ? 0.0f : (cycles > kMaxLag ? static_cast<float>(kMaxLag) : cycles);
  const uint8_t whole = static_cast<uint8_t>(c);
  return LagSplit{whole, c - static_cast<float>(whole)};
}

void Reference::delayed_rad(float cycles, float out_rad[kHingeCount]) const { delayed_rad(split(cycles), out_rad); }

void Reference::delayed_rad(const LagSplit& lag, float out_rad[kHingeCount]) const {
  constexpr uint8_t kRing = kMaxLag + 1;
  // Ring positions whole and whole + 1 back from head_ (head_, whole < kRing):
  // one conditional wrap each, no division.
  uint8_t newer_at = static_cast<uint8_t>(head_ + kRing - lag.whole);
  if (newer_at >= kRing) newer_at = static_cast<uint8_t>(newer_at - kRing);
  const uint8_t older_at = newer_at == 0 ? static_cast<uint8_t>(kRing - 1) : static_cast<uint8_t>(newer_at - 1);
  const float* newer = hist_[newer_at];
  const float* older = hist_[older_at];
  for (uint8_t h = 0; h < kHingeCount; ++h) {
    out_rad[h] = lag.whole < kMaxLag ? newer[h] + (older[h] - newer[h]) * lag.frac : newer[h];
  }
}

}  // namespace htetro
