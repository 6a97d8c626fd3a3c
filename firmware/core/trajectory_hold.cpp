// Trajectory hold. See trajectory_hold.h.
#include "trajectory_hold.h"

#include <math.h>
#include <string.h>

#include "float_bits.h"

namespace htetro {
namespace {

// Below this heading error R(e) is taken from its series (error < 2e-5 at the
// edge, a few multiplies instead of a sinf/cosf pair, ~3.6k AVR cycles).
constexpr float kSeriesLimitRad = 0.25f;
// Integral gain as a share of the proportional gain squared: k^2 / 4 puts the
// two poles of the PI on the first-order plant together (critical damping).
constexpr float kIntegralShare = 0.25f;

// v within [-limit, limit], by the floats' bits (float_bits.h).
float clampf(float v, float limit) { return fbits::clamp_sym(v, limit); }
using fbits::is_zero;

void rotation_of(float angle_rad, float* c, float* s) {
  if (fbits::bits_of(fbits::abs_of(angle_rad)) < fbits::bits_of(kSeriesLimitRad)) {  // |angle| < limit, NaN not
    const float a2 = angle_rad * angle_rad;
    *c = 1.0f - 0.5f * a2 * (1.0f - a2 * (1.0f / 12.0f));
    *s = angle_rad * (1.0f - a2 * (1.0f / 6.0f) * (1.0f - a2 * 0.05f));
    return;
  }
  *c = static_cast<float>(cosf(angle_rad));
  *s = static_cast<float>(sinf(angle_rad));
}

}  // namespace

HoldConfig make_hold_config(float kp_per_s, float kh_per_s, float v_max_m_s, float turn_max_rad_s, float dt_s) {
  return HoldConfig{kp_per_s, kh_per_s, v_max_m_s, turn_max_rad_s, kIntegralShare * kp_per_s * kp_per_s * dt_s,
                    kIntegralShare * kh_per_s * kh_per_s * dt_s, v_max_m_s * v_max_m_s};
}

void TrajectoryHold::turn_reference_to(float heading_rad) {
  ref_.heading_rad = wrap_angle_rad(heading_rad);
  ref_cos_ = static_cast<float>(cosf(ref_.heading_rad));
  ref_sin_ = static_cast<float>(sinf(ref_.heading_rad));
}

// The midpoint rule of integrate_pose() with the reference's cached (cos, sin)
// turned by half a step, then by the other half: a step turns by well under
// kSeriesLimitRad, so the rotations come from the series (a few multiplies)
// instead of two sinf/cosf pairs a cycle (bench/avr_costs.md).
void TrajectoryHold::advance_turning(const BodyCommand& motion, float dt_s) {
  // The half step's rotation is the same every cycle of a turn at one rate:
  // made when the half step's bits change.
  const float half_step_rad = 0.5f * motion.omega_rad_s * dt_s;
  if (fbits::bits_of(half_step_rad) != fbits::bits_of(half_step_rad_)) {
    half_step_rad_ = half_step_rad;
    rotation_of(half_step_rad, &half_c_, &half_s_);
  }
  const float half_c = half_c_;
  const float half_s = half_s_;
  const float mid_c = ref_cos_ * half_c - ref_sin_ * half_s;
  const float mid_s = ref_sin_ * half_c + ref_cos_ * half_s;
  ref_.x_m += (mid_c * motion.vx_m_s - mid_s * motion.vy_m_s) * dt_s;
  ref_.y_m += (mid_s * motion.vx_m_s + mid_c * motion.vy_m_s) * dt_s;
  const float c = mid_c * half_c - mid_s * half_s;
  const float s = mid_s * half_c + mid_c * half_s;
  // One Newton step back onto the unit circle, so rounding cannot grow the
  // pair's length over a long turn (its direction drifts by rounding only).
  const float unit = 1.5f - 0.5f * (c * c + s * s);
  ref_cos_ = c * unit;
  ref_sin_ = s * unit;
  ref_.heading_rad = wrap_angle_rad(ref_.heading_rad + motion.omega_rad_s * dt_s);
}

void TrajectoryHold::reframe(const PoseCorrection& c) {
  if (!active_) return;
  ref_ = apply_correction(c, ref_);
  turn_reference_to(ref_.heading_rad);
}

BodyCommand TrajectoryHold::command(const HoldConfig& config_, const BodyCommand& motion, const Pose2& pose,
                                    bool pose_ok, float dt_s) {
  const float turn_cap_rad_s_ = config_.turn_max_rad_s;
  if (!fbits::positive(config_.kp_per_s)) return motion;
  if (!active_) {
    ref_ = pose;
    turn_reference_to(pose.heading_rad);
    int_x_m_s_ = int_y_m_s_ = int_turn_rad_s_ = 0.0f;
    active_ = true;
  }
  BodyCommand out = motion;
  if (pose_ok) {
    // Position error in the reference's frame, capped as a velocity.
    const float ex = ref_.x_m - pose.x_m;
    const float ey = ref_.y_m - pose.y_m;
    const float ex_ref = ref_cos_ * ex + ref_sin_ * ey;
    const float ey_ref = -ref_sin_ * ex + ref_cos_ * ey;
    const float ki = config_.int_gain_per_cycle;
    int_x_m_s_ = clampf(int_x_m_s_ + ki * ex_ref, config_.v_max_m_s);
    int_y_m_s_ = clampf(int_y_m_s_ + ki * ey_ref, config_.v_max_m_s);
    float cx = config_.kp_per_s * ex_ref + int_x_m_s_;
    float cy = config_.kp_per_s * ey_ref + int_y_m_s_;
    const float c2 = cx * cx + cy * cy;
    if (fbits::greater(c2, config_.v_max2_m2_s2)) {  // c2 is a sum of squares, never NaN for finite poses
      const float k = config_.v_max_m_s / static_cast<float>(sqrtf(c2));
      cx *= k;
      cy *= k;
    }
    const float eh = wrap_angle_rad(ref_.heading_rad - pose.heading_rad);
    float c;
    float s;
    rotation_of(eh, &c, &s);
    const float vx = motion.vx_m_s + cx;
    const float vy = motion.vy_m_s + cy;
    out.vx_m_s = c * vx - s * vy;
    out.vy_m_s = s * vx + c * vy;
    const float kih = config_.turn_int_gain_per_cycle;
    int_turn_rad_s_ = clampf(int_turn_rad_s_ + kih * eh, turn_cap_rad_s_);
    out.omega_rad_s = motion.omega_rad_s + clampf(config_.kh_per_s * eh + int_turn_rad_s_, turn_cap_rad_s_);
  }
  // Advance the reference by the commanded twist (midpoint heading, as odometry).
  // Holding a place (no motion: the fast controller's reshaping) it stays.
  if (is_zero(motion.vx_m_s) && is_zero(motion.vy_m_s) && is_zero(motion.omega_rad_s)) return out;
  if (is_zero(motion.omega_rad_s)) {
    ref_.x_m += (ref_cos_ * motion.vx_m_s - ref_sin_ * motion.vy_m_s) * dt_s;
    ref_.y_m += (ref_sin_ * motion.vx_m_s + ref_cos_ * motion.vy_m_s) * dt_s;
  } else {
    advance_turning(motion, dt_s);
  }
  return out;
}

}  // namespace htetro
