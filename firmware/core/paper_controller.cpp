#include "paper_controller.h"

#include <math.h>

#include "float_bits.h"

namespace htetro {

// One hinge at a time: the first in the order not yet settled moves to its
// target; every other hinge is held by its own PID (the ones before it at the
// target, the ones after it where they were when the reconfiguration began,
// the path the check sampled). Simultaneous (all_hinges): every hinge moves
// and each one's cap is its share of the largest error, so a saturated move is
// a straight line in angle space.
void PaperController::rates(const ControllerConfig& config, const PaperHinges& hinges, bool all_hinges,
                            HingePids& pids, float rate_rad_s[kHingeCount]) {
  const float* error_rad = hinges.error_rad;
  const float* theta_rad = hinges.theta_rad;
  if (all_hinges) {
    float max_err = 0.0f;
    for (uint8_t h = 0; h < kHingeCount; ++h) max_err = fmaxf(max_err, fbits::abs_of(error_rad[h]));
    active_hinge_ = kHingeCount;
    for (uint8_t h = 0; h < kHingeCount; ++h) {
      const float share = max_err > 0.0f ? fbits::abs_of(error_rad[h]) / max_err : 1.0f;
      // A tiny floor keeps the cap valid (> 0) for a hinge with no error.
      const float cap = config.rate_max_rad_s * (share > 1.0e-3f ? share : 1.0e-3f);
      rate_rad_s[h] = pids.pid[h].update(error_rad[h], theta_rad[h], config.dt_s, config.gains[h], cap);
    }
    return;
  }
  uint8_t active_pos = kHingeCount;
  for (uint8_t k = 0; k < kHingeCount && active_pos == kHingeCount; ++k) {
    if (hinges.settle_cycles[config.path.order[k]] < config.settle_cycles) active_pos = k;
  }
  const uint8_t active = active_pos < kHingeCount ? config.path.order[active_pos] : kHingeCount;
  active_hinge_ = active;
  // A hinge that has started keeps going to its target when an earlier one leaves
  // the band again (slip, a coarse encoder): sending it back to its start made the
  // two chase each other and never settle.
  if (active_pos < kHingeCount && active_pos > started_pos_) {
    started_pos_ = active_pos;
    pids.pid[active].reset();  // a new set-point: its hold integrator no longer applies
  }
  const uint8_t moving_to = active_pos > started_pos_ ? active_pos : started_pos_;
  for (uint8_t k = 0; k < kHingeCount; ++k) {
    const uint8_t h = config.path.order[k];
    const float e = k <= moving_to ? error_rad[h] : hinges.start_rad[h] - theta_rad[h];
    rate_rad_s[h] = pids.pid[h].update(e, theta_rad[h], config.dt_s, config.gains[h], config.rate_max_rad_s);
  }
}

}  // namespace htetro
