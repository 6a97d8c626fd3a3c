// The paper's controller (section 2.4): a PID per hinge gives the hinge rates
// theta_dot*, which the RKM and BKM turn into wheel speeds. Hinge by hinge in
// the configured order, or every hinge at once (simultaneous, and while moving).
#pragma once

#include <stdint.h>

#include "constants.h"
#include "controller_types.h"

namespace htetro {

// What the paper's rates are worked out from, this cycle.
struct PaperHinges {
  const float* error_rad;        // target - reading
  const float* theta_rad;        // the reading
  const uint16_t* settle_cycles; // cycles each hinge has been in the settle band
  const float* start_rad;        // where the reconfiguration began (the checked path's start)
};

class PaperController {
 public:
  // A new run: from the first hinge of the order again.
  void restart() {
    active_hinge_ = kHingeCount;
    started_pos_ = 0;
  }
  // This cycle's hinge rates into rate_rad_s (all_hinges: every hinge moves).
  void rates(const ControllerConfig& config, const PaperHinges& hinges, bool all_hinges, HingePids& pids,
             float rate_rad_s[kHingeCount]);
  // The hinge being moved (0..2), kHingeCount when none or all.
  uint8_t active_hinge() const { return active_hinge_; }

 private:
  uint8_t active_hinge_ = kHingeCount;
  // The furthest place in the order that has started its move this run. A
  // hinge that has started keeps its target even when an earlier one drifts
  // out of the band (it is not sent back to where it started).
  uint8_t started_pos_ = 0;
};

}  // namespace htetro
