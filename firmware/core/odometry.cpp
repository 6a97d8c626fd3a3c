// Wheel odometry of the chain and external pose fusion. See odometry.h.
#include "odometry.h"

#include <math.h>

#include "float_bits.h"

namespace htetro {
namespace {

constexpr float kSPerUs = 1.0e-6f;

using fbits::abs_of;
using fbits::bits_of;

constexpr uint32_t kMagnitudeBits = 0x7FFFFFFFu;
// The bits of pi, pi/4, 3pi/4 and 5pi/4 as floats (rounded to nearest), to compare magnitudes with
// (floats order as their bits; |x| by the sign bit: a float compare is a library call on the AVR).
constexpr uint32_t kPiBits = 0x40490FDBu;              // kPi, 3.14159274
constexpr uint32_t kQuarterPiBits = 0x3F490FDBu;       // 0.785398185
constexpr uint32_t kThreeQuarterPiBits = 0x4016CBE4u;  // 2.35619450
constexpr uint32_t kFiveQuarterPiBits = 0x407B53D1u;   // 3.92699075

// pi/2 and pi in two parts each: a head of 8 significant bits (a - head is exact for the angles it is
// taken from, Sterbenz) and the float nearest the rest.
constexpr float kHalfPiHigh = 1.5703125f;
constexpr float kHalfPiLow = 4.83826794897e-4f;
constexpr float kPiHigh = 3.140625f;
constexpr float kPiLow = 9.67653589793e-4f;

// sin r for |r| <= pi/4 (Cephes' sinf polynomial).
float sin_near_zero(float r) {
  const float z = r * r;
  return ((-1.9515295891e-4f * z + 8.3321608736e-3f) * z - 1.6666654611e-1f) * z * r + r;
}

// cos r >= 0 from s = sin r, |s| <= sin(pi/4) + a little.
float cos_from_sin(float s) { return static_cast<float>(sqrtf(1.0f - s * s)); }

// Learning the turn the floor adds per metre: a tenth of each fix's heading
// correction, only after 2 mm of way (standing still, a correction is noise),
// at most 1 rad/m (10 % gain error between the sides of a 0.1 m wheel base).
constexpr float kBiasShare = 0.1f;

// Hinge j is seen by a usable block past it (blocks j + 1 .. 3, 0-based).
uint8_t observed_hinges(uint8_t usable) {
  uint8_t out = 0;
  for (uint8_t j = 0; j < kHingeCount; ++j) {
    if ((usable >> (j + 1)) != 0) out = static_cast<uint8_t>(out | (1u << j));
  }
  return out;
}
constexpr float kBiasMinWayM = 0.002f;
constexpr float kBiasMaxRadPerM = 1.0f;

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
  // The range test by the bits (two float compares are library calls on the AVR): |a| < pi, or a is
  // -pi itself; a NaN's magnitude bits are above pi's, as its compares are false.
  const uint32_t bits = bits_of(angle_rad);
  const uint32_t mag = bits & kMagnitudeBits;
  if (mag < kPiBits || (mag == kPiBits && (bits >> 31) != 0)) return angle_rad;
  // avr-libc declares fmodf as fmod (double is 32-bit there).
  float r = static_cast<float>(fmodf(angle_rad, kTwoPi));  // (-2 pi, 2 pi), the sign of angle_rad
  if (r >= kPi) r -= kTwoPi;
  if (r < -kPi) r += kTwoPi;
  return r;
}

SinCos sin_cos(float angle_rad) {
  // avr-libc's sinf and cosf are ~1.8k AVR cycles each, sqrtf ~0.5k. The angle is brought within pi/4
  // of 0 (the nearest multiple of pi/2 taken off in two parts: the first has few bits, so the first
  // subtraction is exact), the sine there comes from a degree-7 polynomial (~1k: five products, three
  // sums; the single-precision minimax of Cephes' sinf, ~1 ulp on [-pi/4, pi/4]) and the cosine from it
  // by 1 - s^2 >= 1/2 (no cancellation, ~2 ulp). Beyond 5 pi / 4 in magnitude (never for a heading at
  // mid-step) and for NaN: both from the library.
  const uint32_t bits = bits_of(angle_rad);
  const uint32_t mag = bits & kMagnitudeBits;  // positive floats order as their bits
  const bool negative = (bits >> 31) != 0;
  SinCos out;
  if (mag >= kFiveQuarterPiBits) {
    out.sin = static_cast<float>(sinf(angle_rad));  // avr-libc's sinf is double (= float)
    out.cos = static_cast<float>(cosf(angle_rad));
    return out;
  }
  if (mag < kQuarterPiBits) {
    out.sin = sin_near_zero(angle_rad);
    out.cos = cos_from_sin(out.sin);
  } else if (mag <= kThreeQuarterPiBits) {  // a = +-pi/2 + r: sin a = +-cos r, cos a = -+sin r
    const float r = negative ? (angle_rad + kHalfPiHigh) + kHalfPiLow : (angle_rad - kHalfPiHigh) - kHalfPiLow;
    const float sr = sin_near_zero(r);
    const float cr = cos_from_sin(sr);
    out.sin = negative ? -cr : cr;
    out.cos = negative ? sr : -sr;
  } else {  // a = +-pi + r: sin a = -sin r, cos a = -cos r
    const float r = negative ? (angle_rad + kPiHigh) + kPiLow : (angle_rad - kPiHigh) - kPiLow;
    const float sr = sin_near_zero(r);
    out.sin = -sr;
    out.cos = -cos_from_sin(sr);
  }
  return out;
}

Pose2 integrate_pose(const Pose2& pose, const Twist2& twist, float dt_s) {
  // A robot standing still (every cycle outside motion) costs no sinf/cosf. (+-0 by the bits: a float
  // compare is a library call on the AVR.)
  if (((bits_of(twist.vx_m_s) | bits_of(twist.vy_m_s) | bits_of(twist.omega_rad_s)) & kMagnitudeBits) == 0) {
    return pose;
  }
  // The turn once: (0.5 w) dt and 0.5 (w dt) are the same float (a halving is exact).
  const float turn_rad = twist.omega_rad_s * dt_s;
  const float mid_rad = pose.heading_rad + 0.5f * turn_rad;
  const SinCos sc = sin_cos(mid_rad);
  const float c = sc.cos;
  const float s = sc.sin;
  Pose2 out;
  out.x_m = pose.x_m + (c * twist.vx_m_s - s * twist.vy_m_s) * dt_s;
  out.y_m = pose.y_m + (s * twist.vx_m_s + c * twist.vy_m_s) * dt_s;
  out.heading_rad = wrap_angle_rad(pose.heading_rad + turn_rad);
  return out;
}

Pose2 apply_correction(const PoseCorrection& c, const Pose2& pose) {
  const float dx = pose.x_m - c.pivot_before_x_m;
  const float dy = pose.y_m - c.pivot_before_y_m;
  const float cs = static_cast<float>(cosf(c.turn_rad));
  const float sn = static_cast<float>(sinf(c.turn_rad));
  return Pose2{c.pivot_after_x_m + cs * dx - sn * dy, c.pivot_after_y_m + sn * dx + cs * dy,
               wrap_angle_rad(pose.heading_rad + c.turn_rad)};
}

void Odometry::configure(const OdometryConfig& config) {
  driven_blocks_ = 0;
  reversed_ = 0;
  for (uint8_t b = 0; b < kBlockCount; ++b) {
    bool all = true;
    for (uint8_t k = 0; k < kWheelsPerBlock; ++k) {
      const uint8_t w = static_cast<uint8_t>(b * kWheelsPerBlock + k);
      const int8_t sign = config.route[w].sign;
      if (sign == 0) all = false;
      if (sign < 0) reversed_ = static_cast<uint16_t>(reversed_ | (1u << w));
    }
    if (all) driven_blocks_ = static_cast<uint8_t>(driven_blocks_ | (1u << b));
  }
  mapped_ = (driven_blocks_ & 1u) != 0;
  const float rad_s_per_qpps = wheel_qpps_to_rad_s(1, config.counts_per_rev, 1);
  const BkmInverse inverse = make_bkm_inverse(config.geom.wheel_radius_m, config.geom.wheel_distance_m);
  per_count_ = BkmInverse{inverse.half_radius_m * rad_s_per_qpps, inverse.omega_per_rad_s * rad_s_per_qpps};
  solver_.configure(config.geom);
  stale_after_us_ = config.stale_after_us;
  sensor_var_m2_ = config.sensor_var_m2;
  sensor_var_rad2_ = config.sensor_var_rad2;
  drift_var_m2_per_m_ = config.drift_var_m2_per_m;
  drift_var_rad2_per_m_ = config.drift_var_rad2_per_m;
  turn_lever_m_ = config.turn_lever_m;
  gate_m_ = config.gate_m;
  gate_rad_ = config.gate_rad;
}

void Odometry::reset(const Pose2& pose, uint32_t now_us) {
  pose_ = pose;
  pose_.heading_rad = wrap_angle_rad(pose.heading_rad);
  last_us_ = now_us;
  timed_ = true;
  tracking_ = true;
  gap_ = false;
  history_count_ = 0;
  external_ = false;
  rejected_ = false;
  remember(now_us);
}

uint8_t Odometry::usable_blocks(const WheelSample& sample) const {
  uint8_t mask = driven_blocks_;
  for (uint8_t w = 0; w < kWheelCount; ++w) {
    if (!sample.present[w] || sample.age_us[w] > stale_after_us_) {
      mask = static_cast<uint8_t>(mask & ~(1u << (w / kWheelsPerBlock)));
    }
  }
  return mask;
}

void Odometry::update(const WheelSample& sample, const float theta_rad[kHingeCount], uint32_t now_us) {
  WheelFit f;
  fit(sample, theta_rad, &f);
  integrate(f, now_us);
}

void Odometry::fit(const WheelSample& sample, const float theta_rad[kHingeCount], WheelFit* out) {
  const uint8_t usable = mapped_ ? usable_blocks(sample) : 0;
  Twist2 block_twist[kBlockCount];
  bool moved = false;
  for (uint8_t b = 0; b < kBlockCount; ++b) {
    // The inverse BKM on the counts themselves: integer sums, three
    // conversions a block instead of four and a float sum.
    int32_t q[kWheelsPerBlock];
    for (uint8_t k = 0; k < kWheelsPerBlock; ++k) {
      const uint8_t w = static_cast<uint8_t>(b * kWheelsPerBlock + k);
      q[k] = (usable & (1u << b)) == 0 ? 0 : ((reversed_ >> w) & 1u ? -sample.measured_qpps[w] : sample.measured_qpps[w]);
    }
    const int32_t dx = q[1] - q[3];
    const int32_t dy = q[0] - q[2];
    const int32_t sum = q[0] + q[1] + q[2] + q[3];
    moved = moved || dx != 0 || dy != 0 || sum != 0;
    block_twist[b] = Twist2{per_count_.half_radius_m * static_cast<float>(dx),
                            per_count_.half_radius_m * static_cast<float>(dy),
                            per_count_.omega_per_rad_s * static_cast<float>(sum)};
  }
  out->integrated = (usable & 1u) != 0;
  ChainTwist& chain_ = out->chain;
  chain_ = ChainTwist{};
  if (out->integrated && !moved) {
    // Every wheel reads still (the usual case outside motion): nothing to fit.
    chain_.block1 = Twist2{0.0f, 0.0f, 0.0f};
    for (uint8_t j = 0; j < kHingeCount; ++j) chain_.hinge_rate_rad_s[j] = 0.0f;
    chain_.observed_mask = observed_hinges(usable);
  } else if (out->integrated && !solver_.solve(theta_rad, block_twist, usable, &chain_)) {
    // No factor for this shape yet (refreshed between cycles), or no usable
    // shape (an angle outside the hinge range, say an encoder not read yet):
    // block 1's own wheels still give its twist; no hinge rate.
    chain_.block1 = block_twist[0];
    for (uint8_t j = 0; j < kHingeCount; ++j) chain_.hinge_rate_rad_s[j] = 0.0f;
    chain_.observed_mask = 0;
  }
}

float Odometry::integrate(const WheelFit& fit, uint32_t now_us) {
  // The first cycle only starts the clock: the pose refers to no earlier time. A reset_pose taken
  // during the main-loop pass stamps a time after this cycle's pass time: that step is "before",
  // not 71.6 minutes ahead as the unsigned difference says, so it integrates nothing.
  const int32_t elapsed_us = static_cast<int32_t>(now_us - last_us_);
  const float dt_s = timed_ && elapsed_us > 0 ? static_cast<float>(elapsed_us) * kSPerUs : 0.0f;
  last_us_ = now_us;
  timed_ = true;
  integrated_ = fit.integrated;
  const ChainTwist& chain_ = fit.chain;
  if (!integrated_) {
    ++skipped_cycles_;
    gap_ = gap_ || tracking_;  // before the first reading (the boot probe) nothing is lost
    return dt_s;
  }
  tracking_ = true;
  for (uint8_t j = 0; j < kHingeCount; ++j) hinge_rate_rad_s_[j] = chain_.hinge_rate_rad_s[j];
  hinges_observed_ = chain_.observed_mask;
  // The way moved this cycle: |v| dt, a turn and the hinges' turns as their
  // arcs at the lever (|a| + |b| bounds the length without a sqrt).
  const Twist2& t = chain_.block1;
  const float turns_rad_s = abs_of(t.omega_rad_s) + abs_of(chain_.hinge_rate_rad_s[0]) +
                            abs_of(chain_.hinge_rate_rad_s[1]) + abs_of(chain_.hinge_rate_rad_s[2]);
  const float way_m_s = abs_of(t.vx_m_s) + abs_of(t.vy_m_s) + turn_lever_m_ * turns_rad_s;
  const float way_m = way_m_s * dt_s;
  // The wheels miss a turn the floor adds (gain errors between wheels): the
  // fixes measure it per metre, and it is added here (per metre of the way's
  // rate: no division by dt).
  Twist2 turned = t;
  // Not before a fix has taught a bias (adding +0 changes no value; only a -0 turn would become +0).
  if (bits_of(turn_bias_rad_per_m_) != 0) turned.omega_rad_s += turn_bias_rad_per_m_ * way_m_s;
  pose_ = integrate_pose(pose_, turned, dt_s);
  way_since_fix_m_ += way_m;
  // The estimate's uncertainty grows with the way moved.
  var_m2_ += drift_var_m2_per_m_ * way_m;
  var_rad2_ += drift_var_rad2_per_m_ * way_m;
  remember(now_us);
  return dt_s;
}

void Odometry::remember(uint32_t now_us) {
  if (history_count_ != 0 && ++history_skip_ < kHistoryEvery) return;
  history_skip_ = 0;
  history_[history_head_] = pose_;
  history_us_[history_head_] = now_us;
  // The next slot by a compare (a modulo is a library call on the AVR).
  history_head_ = static_cast<uint8_t>(history_head_ + 1u >= kPoseHistory ? 0 : history_head_ + 1u);
  if (history_count_ < kPoseHistory) ++history_count_;
}

// The estimate at time_us, linear between the two remembered poses around it;
// a time after the newest one takes the newest (the pose has not moved on
// since: the next cycle has not run). False when older than the oldest.
bool Odometry::pose_at(uint32_t time_us, Pose2* out) const {
  if (static_cast<int32_t>(time_us - last_us_) >= 0) {
    *out = pose_;  // the pose has not moved on since the last cycle
    return true;
  }
  // The present pose, then the remembered ones, newest first.
  const Pose2* b = &pose_;
  uint32_t b_us = last_us_;
  uint8_t i = history_head_;
  for (uint8_t n = 0; n < history_count_; ++n) {
    i = static_cast<uint8_t>((i + kPoseHistory - 1) % kPoseHistory);
    const Pose2* a = &history_[i];
    const int32_t after_a_us = static_cast<int32_t>(time_us - history_us_[i]);
    if (after_a_us >= 0) {
      const float span_us = static_cast<float>(b_us - history_us_[i]);
      const float f = span_us > 0.0f ? static_cast<float>(after_a_us) / span_us : 1.0f;
      out->x_m = a->x_m + f * (b->x_m - a->x_m);
      out->y_m = a->y_m + f * (b->y_m - a->y_m);
      out->heading_rad = wrap_angle_rad(a->heading_rad + f * wrap_angle_rad(b->heading_rad - a->heading_rad));
      return true;
    }
    b = a;
    b_us = history_us_[i];
  }
  return false;
}

void Odometry::correct(const PoseCorrection& c) {
  pose_ = apply_correction(c, pose_);
  for (uint8_t n = 0; n < history_count_; ++n) {
    const uint8_t i = static_cast<uint8_t>((history_head_ + kPoseHistory - 1 - n) % kPoseHistory);
    history_[i] = apply_correction(c, history_[i]);
  }
}

Status Odometry::fuse(const Pose2& measured, uint32_t time_us, uint32_t now_us, PoseCorrection* applied) {
  if (applied != nullptr) applied->fused = false;
  if (!isfinite(measured.x_m) || !isfinite(measured.y_m) || !isfinite(measured.heading_rad)) {
    return Status::kNotFinite;
  }
  if (!tracking_ || history_count_ == 0) return Status::kBusy;
  Pose2 then;
  if (static_cast<int32_t>(time_us - now_us) > 0 || !pose_at(time_us, &then)) {
    rejected_ = true;
    return Status::kOutOfRange;
  }
  const float ex = measured.x_m - then.x_m;
  const float ey = measured.y_m - then.y_m;
  const float eh = wrap_angle_rad(measured.heading_rad - then.heading_rad);
  const bool recent = external_ && now_us - last_fix_us_ <= kExternalHoldUs;
  float gain = 1.0f;     // the first fix sets the frame
  float gain_h = 1.0f;
  if (!recent) {
    var_m2_ = sensor_var_m2_;
    var_rad2_ = sensor_var_rad2_;
    turn_bias_rad_per_m_ = 0.0f;
  } else if (ex * ex + ey * ey > gate_m_ * gate_m_ || eh > gate_rad_ || eh < -gate_rad_) {
    rejected_ = true;
    return Status::kOk;  // heard, and judged an outlier: the flag tells the host
  } else {
    gain = var_m2_ / (var_m2_ + sensor_var_m2_);
    gain_h = var_rad2_ / (var_rad2_ + sensor_var_rad2_);
    var_m2_ *= 1.0f - gain;
    var_rad2_ *= 1.0f - gain_h;
    // A heading correction after real motion is, in part, a turn the wheels
    // missed: learn a share of it per metre (slowly, so the sensor's noise
    // averages out), within what a floor can do.
    if (way_since_fix_m_ > kBiasMinWayM) {
      const float bias = turn_bias_rad_per_m_ + kBiasShare * gain_h * eh / way_since_fix_m_;
      turn_bias_rad_per_m_ = bias > kBiasMaxRadPerM ? kBiasMaxRadPerM : (bias < -kBiasMaxRadPerM ? -kBiasMaxRadPerM : bias);
    }
  }
  way_since_fix_m_ = 0.0f;
  PoseCorrection c;
  c.pivot_before_x_m = then.x_m;
  c.pivot_before_y_m = then.y_m;
  c.pivot_after_x_m = then.x_m + gain * ex;
  c.pivot_after_y_m = then.y_m + gain * ey;
  c.turn_rad = gain_h * eh;
  c.fused = true;
  c.reframe = !recent;
  correct(c);
  external_ = true;
  rejected_ = false;
  last_fix_us_ = now_us;
  if (applied != nullptr) *applied = c;
  return Status::kOk;
}

uint8_t Odometry::flags() const {
  uint8_t f = 0;
  if (integrated_) f |= kOdomValid;
  if (gap_) f |= kOdomGap;
  if (!mapped_) f |= kOdomUnmapped;
  if (external_ && static_cast<int32_t>(last_us_ - last_fix_us_) <= static_cast<int32_t>(kExternalHoldUs)) {
    f |= kOdomExternal;
  }
  if (rejected_) f |= kOdomRejected;
  return f;
}

}  // namespace htetro
