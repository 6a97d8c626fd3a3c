// The hinge angles between the encoder's steps: the reading fused with the
// hinge rates the 16 wheels measure.
//
// An absolute hinge encoder reads the centre of the cell of step q
// (2 pi / enc_cpr) the hinge is in: the truth is anywhere in [y - q/2, y + q/2],
// and feedback on y alone sees nothing until the hinge has crossed into the
// next cell (2 deg on a coarse encoder): the hinge wanders inside it, and the
// step at a crossing kicks the feedback, which chatters at higher gains. The
// chain odometry (chain_odometry.h) measures each hinge's rate from the wheels
// every cycle; this observer integrates that rate and keeps the result inside
// what the encoder says:
//   - predicted:  x = x + rate dt;
//   - the cell:   x is kept inside [y - q/2, y + q/2] (its edge drags an
//     estimate that lags behind the hinge);
//   - a crossing: when the reading changed, the hinge crossed the new cell's
//     near edge during the last cycle, so it is at most
//     |rate| dt x kCrossingSlack past it: the estimate learns the hinge's
//     place to a fraction of the step there.
// What the wheels do not see (the floor's pull on a chain whose wheels have a
// gain error or slip) shows at the cell's edges and crossings; the feedback's
// integrator takes out its steady part. (A bias learnt from the crossings was
// tried: it made the default plant's hinges wander more, and the harsh one's
// no less.) Without a measured rate (a block's wheels stale or missing,
// odometry not tracking) the estimate is the reading itself. The estimate is
// never more than q/2 from the reading, so the controller's guard rails (the
// settle band, the hand-back threshold, the path check) work on the reading as
// they did; only the fast feedback uses the estimate.
#pragma once

#include <stdint.h>

#include "constants.h"

namespace htetro {

struct HingeEstimateConfig {
  float step_rad;  // the encoder's step, 2 pi / enc_cpr
  // A hinge whose readings were found to step coarser (encoder_step.h): its
  // measured step; 0 = step_rad.
  float measured_step_rad[kHingeCount] = {0.0f, 0.0f, 0.0f};
};

class HingeEstimate {
 public:
  // Follow the reading from the next update on (no rate history).
  void reset() { known_mask_ = 0; }
  // One cycle: `reading_rad` this cycle's accepted angles, `previous_rad` last
  // cycle's, `rate_rad_s` the wheels' hinge rates over the last cycle (bit j
  // of `rate_mask`: hinge j's rate was measured), dt_s the cycle.
  void update(const HingeEstimateConfig& config, const float reading_rad[kHingeCount],
              const float previous_rad[kHingeCount], const float rate_rad_s[kHingeCount], uint8_t rate_mask,
              float dt_s);
  // At the reading's time.
  const float* angle_rad() const { return angle_rad_; }
  // Hinge j `horizon_s` after the reading at the wheels' rate `rate_rad_s`
  // (this cycle's, the one update() took): where it is when the wheels get
  // the cycle's command. The reading itself while no rate is known.
  float ahead_rad(uint8_t hinge, float rate_rad_s, float horizon_s) const {
    return known(hinge) ? angle_rad_[hinge] + rate_rad_s * horizon_s : angle_rad_[hinge];
  }
  // Hinge j's estimate runs on measured rates (else it is the reading).
  bool known(uint8_t hinge) const { return (known_mask_ & (1u << hinge)) != 0; }

 private:
  float angle_rad_[kHingeCount] = {0.0f, 0.0f, 0.0f};
  uint8_t known_mask_ = 0;  // bit j: hinge j's estimate runs on measured rates
};

}  // namespace htetro
