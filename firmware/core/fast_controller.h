// The fast controller (docs/state_machine.md "The fast controller"): a
// reference moves along the planned path at the largest speed that keeps every
// one of the 16 wheels at or under (1 - wheel_margin) of the motor limit, with
// the path acceleration the motors allow, slowing to stop at the leg's end, so
// all hinges arrive together; every hinge follows that reference by PI
// feedback on the reference of track_lag_s ago, held all the time.
//
// One cycle is two calls around the state machine's body command (the move's
// held trajectory, which only the state machine knows): begin_cycle() (the
// feedback, and the chain at the lead angles), then finish_cycle() (wheels,
// path speed, output, the reference moved on).
#pragma once

#include <stdint.h>

#include "chain_cache.h"
#include "constants.h"
#include "controller_types.h"
#include "disturbance_counter.h"
#include "hinge_estimate.h"
#include "kinematics.h"
#include "reference.h"

namespace htetro {

class FastController {
 public:
  // The parameters changed: what was prepared for the next cycle is stale.
  void configure() { lead_ready_ = false; }
  Reference& reference() { return ref_; }
  const Reference& reference() const { return ref_; }
  // The feedback's hinge angles: the reading refined by the wheels' rates.
  HingeEstimate& estimate() { return estimate_; }
  const HingeEstimate& estimate() const { return estimate_; }

  // Between cycles, for the hinge angles the next cycle gets: the reference of
  // track_lag ago and the lead angles, then the chain walked at them and, with
  // a leg under way, its unit wheels (valid for the next cycle only).
  void prepare(const ControllerConfig& config, ChainCache& chain, const float theta_rad[kHingeCount]);
  // The cycle is over: what prepare() made was for it.
  void end_cycle() { lead_ready_ = false; }

  // The feedback's hinge rates into feedback_rad_s and the chain walked at the
  // lead angles; false when the kinematics refuse them (nothing is driven).
  bool begin_cycle(const ControllerConfig& config, const ControllerInput& in, const float theta_rad[kHingeCount],
                   const DisturbanceCounter& counter, bool with_locomotion, HingePids& pids, ChainCache& chain,
                   float feedback_rad_s[kHingeCount]);
  // The wheels w = a + s b (a: the feedback and block 1's `motion`, null for
  // none; b: a unit speed along the leg) sent, the hinge rates commanded
  // (after the common scaling) into rate_cmd_rad_s, and the reference moved on.
  void finish_cycle(const ControllerConfig& config, const float feedback_rad_s[kHingeCount], const Twist2* motion,
                    HingePids& pids, ChainCache& chain, ControllerOutput& out, float rate_cmd_rad_s[kHingeCount]);

 private:
  void feedback(const ControllerConfig& config, const ControllerInput& in, const float theta_rad[kHingeCount],
                const DisturbanceCounter& counter, const float ref_fb[kHingeCount], bool with_locomotion,
                HingePids& pids, float feedback_rad_s[kHingeCount]);
  float path_speed(const ControllerConfig& config, const float a_rad_s[kWheelCount], const UnitWheels& unit,
                   const float feedback_rad_s[kHingeCount]) const;
  void lead_angles(const float theta_rad[kHingeCount], const float ref_fb[kHingeCount],
                   float lead_rad[kHingeCount]) const;

  Reference ref_;            // where the hinges should be
  HingeEstimate estimate_;   // the feedback's hinge angles (reading + wheels' rates)
  // What prepare() worked out on the way to the walk, for the reading
  // lead_theta_rad_ and the reference's version lead_ref_version_: the next
  // cycle takes them while both read the same (lead_ready_ lasts until its end).
  float lead_theta_rad_[kHingeCount] = {0.0f, 0.0f, 0.0f};
  float lead_ref_fb_rad_[kHingeCount] = {0.0f, 0.0f, 0.0f};
  float lead_rad_[kHingeCount] = {0.0f, 0.0f, 0.0f};
  uint8_t lead_ref_version_ = 0;
  bool lead_ready_ = false;
};

}  // namespace htetro
