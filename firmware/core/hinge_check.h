// Cross-check of the hinge encoders against the hinge rates the 16 wheels
// measure (the chain least squares of chain_odometry.h).
//
// Each hinge's encoder change is compared with the wheels' rate integrated
// over the same cycles. The difference is kept leaky (time constant
// kWindowS), so the slow disagreement of healthy parts (floor gain errors,
// slip: a few per cent of the motion) fades, while a stuck encoder (the wheels
// turn the hinge, the reading stays) or an offset (the reading steps, the
// wheels saw no turn) builds it up. A hinge whose difference passes its
// allowance, or whose reading stays frozen while the wheels turn it (below), is
// not distrusted at once: it is re-checked first (rechecking_mask(); the
// Firmware slows the wheels meanwhile, kRecheckSpeedNum) and only a re-check
// that confirms it latches: the controller raises HINGEn_DISAGREES, a persistent
// fault that a `clear` does not lift. Recalibrating (any encoder parameter set,
// `param load` / `param reset`, `htetro calibrate hinges --apply`) trusts the
// encoders again without a restart (Firmware::begin_encoders() -> trust_all()).
//
// A disagreement's re-check latches when the wheels turn the hinge and its encoder
// follows less than kFollowShare of that turn, or, with neither moving, when the
// disagreement is still there after kRecheckMaxS (an offset step under the jump
// check); it ends without a latch (that hinge's comparison starts afresh) when the
// encoder follows, or turns while the wheels' fit does not see it (friction).
//
// A frozen reading: the encoder's angle the same, bit for bit, while the wheels
// say the hinge turned more than kFrozenSteps encoder steps + kFrozenRad, plus
// kChainShare of what the other hinges turned meanwhile (a stiff hinge's motion
// shows in the wheels partly as its neighbours': the least squares does not
// know the friction). A hinge pushed against its stop (theta_min_rad /
// theta_max_rad) is not compared at all that cycle: the stop holds it. Named within a few cycles of a reshape
// (bench/hinge_check_bench.py has the times).
//
// A jump (the encoder bus refused a reading as implausible, HINGEn_IMPLAUSIBLE):
// the last accepted reading before it is kept as an anchor and the wheels' turn
// of that hinge integrated from then on. The next accepted reading must be the
// anchor plus that turn within base_rad: a hinge really moved while its readings
// were refused. Otherwise (a slipped coupling: the reading stepped, the wheels saw
// no turn) the hinge is distrusted at once, so `clear` lifts the IMPLAUSIBLE
// fault but not the disagreement; a shape is never reported settled on it.
//
// The allowance depends on what the robot does:
//   - reshaping (RECONFIGURING: block 1 held, the hinges driven): base_rad +
//     kTravelShare * the hinge's leaky travel by the wheels + kChainShare * the
//     other hinges' leaky travel (the stiff-hinge share again);
//   - locomoting with the shape held (move_correct): the hinges should stand
//     still, but the floor pulls the moving chain (gain errors, slip) and the
//     hinge feedback's answer shows in the wheels as a hinge rate the encoder
//     never sees. That pull grows with the speed, so the allowance is base_rad +
//     kMotionShare * the leaky body motion (body_motion_rad_s: rad) +
//     kMovingTravelShare * the hinge's leaky travel by its encoder (a morph on
//     the move). A stuck encoder leaves the hinge feedback chasing a reading
//     that never comes (the wheels drive the hinge on and on, the encoder shows
//     no travel): the difference builds past that allowance. An offset step
//     under the jump check counts as the encoder's own travel here (it is named
//     while reshaping, or as an implausible jump past enc_max_step).
//   - at rest, or locomoting without shape holding (paper's move_correct off:
//     the floor turns the unheld hinges, which the wheels do not see): nothing is
//     compared and the difference starts afresh.
// A stuck encoder that reads exactly what the controller wants while the robot
// only drives straight is not seen: nothing then turns that hinge by the
// wheels (docs/state_machine.md).
#pragma once

#include <stdint.h>

#include "float_bits.h"
#include "kinematics.h"

namespace htetro {

struct HingeCheckConfig {
  float base_rad = 0.1f;  // disagreement always allowed; 0 turns the check off
  float step_rad = 0.0174533f;       // one encoder count (2 pi / enc_cpr)
  float stop_low_rad = 0.0f;         // the hinges' mechanical stops (theta_min_rad, theta_max_rad)
  float stop_high_rad = 3.14159265f;
};

// While a hinge is re-checked the wheels run at this share of their command: a real
// fault does less harm, and the check sees the hinge turn at a known, gentle rate.
constexpr int32_t kRecheckSpeedNum = 5;   // 5/16 = 0.31
constexpr uint8_t kRecheckSpeedShift = 4;

// A turn moves the chain's far blocks up to about this many block sizes from block 1.
constexpr float kTurnReachBlocks = 3.0f;

// Block 1's motion as a rate of the chain's own scale: |vx| + |vy| over the
// block size, plus |omega| times the turn's reach in blocks (rad/s). The
// floor's pull on a held chain grows with it.
// The magnitudes by the sign bit (a float compare is a library call on the AVR; a -0 becomes +0). A
// block size that is a power of two (the nominal 0.25 m) is divided by as a product with its reciprocal,
// which is then exact: both are the one correctly rounded value of the same real number, bit for bit
// (a float division is ~500 AVR cycles). Other sizes are divided by.
inline float body_motion_rad_s(const Twist2& body, float block_size_m) {
  const float way_m_s = fbits::abs_of(body.vx_m_s) + fbits::abs_of(body.vy_m_s);
  const uint32_t size_bits = fbits::bits_of(block_size_m);
  float per_block_rad_s;
  // A positive power of two 2^e with a normal reciprocal: biased exponent 1..253, no mantissa bits. Its
  // reciprocal's bits are (254 - E) << 23 = 0x7F000000 - its bits (no shifts: a shift by 23 is a loop
  // on the AVR).
  if ((size_bits & 0x807FFFFFu) == 0 && size_bits >= 0x00800000u && size_bits <= 0x7E800000u) {
    per_block_rad_s = way_m_s * fbits::from_bits(0x7F000000u - size_bits);
  } else {
    per_block_rad_s = way_m_s / block_size_m;
  }
  return per_block_rad_s + kTurnReachBlocks * fbits::abs_of(body.omega_rad_s);
}

// What the robot does this cycle (HingeCheck::update).
enum class HingeMotion : uint8_t {
  kRest = 0,        // wheels not driven, or the shape not held while moving: nothing compared
  kReshaping = 1,   // RECONFIGURING
  kLocomoting = 2,  // LOCOMOTING with the shape held (or morphing on the move)
};

class HingeCheck {
 public:
  // base_rad 0 turns the check off (and trusts every hinge).
  void configure(const HingeCheckConfig& config);
  // One control cycle: encoder angles (bit j of encoder_ok: a good reading),
  // the wheels' hinge rates (bit j of observed: measured this cycle), dt_s,
  // what the robot does and, locomoting, block 1's commanded motion (body_motion_rad_s).
  // jumped: bit j, the encoder bus refused hinge j's last reading as an implausible jump; driven:
  // bit j, the reshape drives hinge j now (the paper controller holds the others: a held hinge's
  // reading rightly stays, it is never frozen).
  void update(const float theta_rad[kHingeCount], uint8_t encoder_ok, const float rate_rad_s[kHingeCount],
              uint8_t observed, float dt_s, HingeMotion motion, float body_rad_s, uint8_t jumped = 0,
              uint8_t driven = 0x7);
  // Encoder recalibrated: start it afresh, trusted.
  void trust_all();
  uint8_t distrusted_mask() const { return distrusted_; }
  // Bit j: hinge j's disagreement passed its allowance this cycle (a re-check follows).
  uint8_t tripped_mask() const { return tripped_; }
  // Bit j: hinge j is being re-checked (the wheels slowed) before a latch.
  uint8_t rechecking_mask() const { return rechecking_; }
  // Bit j: hinge j jumped and its new reading is not yet confirmed by the wheels.
  uint8_t jumped_mask() const { return jumped_; }
  float disagreement_rad(uint8_t hinge) const { return disagreement_rad_[hinge]; }
  // The disagreement hinge j may have now (the mode last seen); diagnostics.
  float allowance_rad(uint8_t hinge) const;

 private:
  void restart();
  void restart_hinge(uint8_t j);
  bool pushed_into_stop(float theta_rad, float wheels_rad) const;
  bool frozen_too_long(uint8_t j) const;
  void follow_jump(uint8_t j, float theta_rad, bool have_reading, bool jumped, float wheels_rad);
  void recheck(uint8_t j, float encoder_rad, float wheels_rad, float dt_s, bool tripped, bool frozen);

  float base_rad_ = 0.0f;
  float step_rad_ = 0.0174533f;
  float stop_low_rad_ = 0.0f;
  float stop_high_rad_ = 3.14159265f;
  float frozen_rad_[kHingeCount] = {0.0f, 0.0f, 0.0f};         // wheels' signed turn, reading unchanged
  float frozen_others_rad_[kHingeCount] = {0.0f, 0.0f, 0.0f};  // the other hinges' turn meanwhile
  float anchor_rad_[kHingeCount] = {0.0f, 0.0f, 0.0f};         // jumped: reading before, plus wheels since
  float recheck_s_[kHingeCount] = {0.0f, 0.0f, 0.0f};
  float recheck_wheels_rad_[kHingeCount] = {0.0f, 0.0f, 0.0f};
  float recheck_encoder_rad_[kHingeCount] = {0.0f, 0.0f, 0.0f};
  uint8_t rechecking_ = 0;
  uint8_t tripped_ = 0;
  uint8_t recheck_frozen_ = 0;  // bit j: the re-check is of a frozen reading
  uint8_t jumped_ = 0;
  float last_theta_rad_[kHingeCount] = {0.0f, 0.0f, 0.0f};
  float disagreement_rad_[kHingeCount] = {0.0f, 0.0f, 0.0f};
  float travel_rad_[kHingeCount] = {0.0f, 0.0f, 0.0f};
  float motion_rad_ = 0.0f;  // leaky body motion, locomoting
  uint8_t have_last_ = 0;   // bit j: last_theta_rad_[j] is a reading
  uint8_t distrusted_ = 0;
  HingeMotion motion_ = HingeMotion::kRest;
};

}  // namespace htetro
