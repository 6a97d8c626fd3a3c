// Cross-check of the hinge encoders against the hinge rates the 16 wheels
// measure (the chain least squares of chain_odometry.h).
//
// While the robot reconfigures (block 1 held still, the hinges driven: in
// locomotion the floor's pull on the moving chain is as large as the hinges'
// corrections, and the wheels cannot see it), each hinge's encoder change is compared with
// the wheels' rate integrated over the same cycles. The difference is kept
// leaky (time constant kWindowS), so the slow disagreement of healthy parts
// (floor gain errors, slip: a few per cent of the motion) fades, while a stuck
// encoder (the wheels turn the hinge, the reading stays) or an offset (the
// reading steps, the wheels saw no turn) builds it up. A hinge whose
// difference passes base_rad + kTravelShare * (its leaky travel) is
// distrusted: the controller raises HINGEn_DISAGREES, a persistent fault that
// a `clear` does not lift. Only recalibrating that encoder (its enc parameters)
// or a restart trusts it again.
#pragma once

#include <stdint.h>

#include "kinematics.h"

namespace htetro {

struct HingeCheckConfig {
  float base_rad = 0.1f;  // disagreement allowed beyond the travel share; 0 turns the check off
};

class HingeCheck {
 public:
  // base_rad 0 turns the check off (and trusts every hinge).
  void configure(const HingeCheckConfig& config);
  // One control cycle: encoder angles (bit j of encoder_ok: a good reading),
  // the wheels' hinge rates (bit j of observed: measured this cycle), dt_s,
  // and whether the wheels are driven (nothing is compared at rest).
  void update(const float theta_rad[kHingeCount], uint8_t encoder_ok, const float rate_rad_s[kHingeCount],
              uint8_t observed, float dt_s, bool driving);
  // Encoder recalibrated: start it afresh, trusted.
  void trust_all();
  uint8_t distrusted_mask() const { return distrusted_; }
  float disagreement_rad(uint8_t hinge) const { return disagreement_rad_[hinge]; }

 private:
  float base_rad_ = 0.0f;
  float last_theta_rad_[kHingeCount] = {0.0f, 0.0f, 0.0f};
  float disagreement_rad_[kHingeCount] = {0.0f, 0.0f, 0.0f};
  float travel_rad_[kHingeCount] = {0.0f, 0.0f, 0.0f};
  uint8_t have_last_ = 0;   // bit j: last_theta_rad_[j] is a reading
  uint8_t distrusted_ = 0;
};

}  // namespace htetro
