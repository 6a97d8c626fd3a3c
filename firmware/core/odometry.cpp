// Wheel odometry of block 1. See odometry.h.
#include "odometry.h"

#include <math.h>

namespace htetro {
namespace {

constexpr float kSPerUs = 1.0e-6f;

}  // namespace

float wheel_qpps_to_rad_s(int32_t speed_qpps, float counts_per_rev, int8_t sign) {
  if (sign == 0 || !(counts_per_rev > 0.0f)) return 0.0f;
  const float rate_rad_s = static_cast<float>(speed_qpps) * (kTwoPi / counts_per_rev);
  return sign < 0 ? -rate_rad_s : rate_rad_s;
}

BkmInverse make_bkm_inverse(float wheel_radius_m, float wheel_distance_m) {
  return BkmInverse{0.5f * wheel_radius_m, -wheel_radius_m / (4.0f * wheel_distance_m)};
}

Twist2 block_twist_from_wheels(const BkmInverse& inv, const float wheel_rad_s[kWheelsPerBlock]) {
  const float sum_rad_s = wheel_rad_s[0] + wheel_rad_s[1] + wheel_rad_s[2] + wheel_rad_s[3];
  Twist2 t;
  t.vx_m_s = inv.half_radius_m * (wheel_rad_s[1] - wheel_rad_s[3]);
  t.vy_m_s = inv.half_radius_m * (wheel_rad_s[0] - wheel_rad_s[2]);
  t.omega_rad_s = inv.omega_per_rad_s * sum_rad_s;
  return t;
}

Twist2 block_twist_from_wheels(float wheel_radius_m, float wheel_distance_m,
                               const float wheel_rad_s[kWheelsPerBlock]) {
  return block_twist_from_wheels(make_bkm_inverse(wheel_radius_m, wheel_distance_m), wheel_rad_s);
}

float wrap_angle_rad(float angle_rad) {
  // In range (every cycle but the one crossing +-pi) costs two compares. Otherwise fmodf, which is
  // exact for every finite float (x - 2 pi floor(x / 2 pi) loses the range from about 1e7 rad on,
  // where float32 rounding of the product exceeds pi), then one exact shift into [-pi, pi).
  if (angle_rad >= -kPi && angle_rad < kPi) return angle_rad;
  // avr-libc declares fmodf as fmod (double is 32-bit there).
  float r = static_cast<float>(fmodf(angle_rad, kTwoPi));  // (-2 pi, 2 pi), the sign of angle_rad
  if (r >= kPi) r -= kTwoPi;
  if (r < -kPi) r += kTwoPi;
  return r;
}

Pose2 integrate_pose(const Pose2& pose, const Twist2& twist, float dt_s) {
  // A robot standing still (every cycle outside motion) costs no sinf/cosf.
  if (twist.vx_m_s == 0.0f && twist.vy_m_s == 0.0f && twist.omega_rad_s == 0.0f) return pose;
  const float mid_rad = pose.heading_rad + 0.5f * twist.omega_rad_s * dt_s;
  const float c = static_cast<float>(cosf(mid_rad));  // avr-libc's cosf is double (= float)
  const float s = static_cast<float>(sinf(mid_rad));
  Pose2 out;
  out.x_m = pose.x_m + (c * twist.vx_m_s - s * twist.vy_m_s) * dt_s;
  out.y_m = pose.y_m + (s * twist.vx_m_s + c * twist.vy_m_s) * dt_s;
  out.heading_rad = wrap_angle_rad(pose.heading_rad + twist.omega_rad_s * dt_s);
  return out;
}

void Odometry::configure(const OdometryConfig& config) {
  mapped_ = true;
  for (uint8_t w = 0; w < kWheelsPerBlock; ++w) {
    const int8_t sign = config.route[w].sign;
    if (sign == 0) mapped_ = false;
    rad_s_per_qpps_[w] = wheel_qpps_to_rad_s(1, config.counts_per_rev, sign);
  }
  inverse_ = make_bkm_inverse(config.wheel_radius_m, config.wheel_distance_m);
  stale_after_us_ = config.stale_after_us;
}

void Odometry::reset(const Pose2& pose, uint32_t now_us) {
  pose_ = pose;
  pose_.heading_rad = wrap_angle_rad(pose.heading_rad);
  last_us_ = now_us;
  timed_ = true;
  tracking_ = true;
  gap_ = false;
}

bool Odometry::fresh(const WheelSample& sample) const {
  for (uint8_t w = 0; w < kWheelsPerBlock; ++w) {
    if (!sample.present[w] || sample.age_us[w] > stale_after_us_) return false;
  }
  return true;
}

void Odometry::update(const WheelSample& sample, uint32_t now_us) {
  // The first cycle only starts the clock: the pose refers to no earlier time. A reset_pose taken
  // during the main-loop pass stamps a time after this cycle's pass time: that step is "before",
  // not 71.6 minutes ahead as the unsigned difference says, so it integrates nothing.
  const int32_t elapsed_us = static_cast<int32_t>(now_us - last_us_);
  const float dt_s = timed_ && elapsed_us > 0 ? static_cast<float>(elapsed_us) * kSPerUs : 0.0f;
  last_us_ = now_us;
  timed_ = true;
  integrated_ = mapped_ && fresh(sample);
  if (!integrated_) {
    ++skipped_cycles_;
    gap_ = gap_ || tracking_;  // before the first reading (the boot probe) nothing is lost
    return;
  }
  tracking_ = true;
  float wheel_rad_s[kWheelsPerBlock];
  for (uint8_t w = 0; w < kWheelsPerBlock; ++w) {
    wheel_rad_s[w] = static_cast<float>(sample.measured_qpps[w]) * rad_s_per_qpps_[w];
  }
  pose_ = integrate_pose(pose_, block_twist_from_wheels(inverse_, wheel_rad_s), dt_s);
}

uint8_t Odometry::flags() const {
  uint8_t f = 0;
  if (integrated_) f |= kOdomValid;
  if (gap_) f |= kOdomGap;
  if (!mapped_) f |= kOdomUnmapped;
  return f;
}

}  // namespace htetro
