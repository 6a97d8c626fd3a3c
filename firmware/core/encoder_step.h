// Whether each hinge encoder's readings step as enc_cpr says: an encoder
// coarser than the firmware is told (a 2 deg encoder with enc_cpr 360) reads
// only every k-th count, so every change of its reading is a multiple of k
// counts. The monitor keeps the greatest common divisor of the changes it sees;
// once kChangesToDecide changes agree on a k > 1, the step is k counts. One
// change of a single count settles it at 1 for good (a fine encoder's first
// small move).
#pragma once

#include <stdint.h>

#include "constants.h"

namespace htetro {

class EncoderStepMonitor {
 public:
  static constexpr uint8_t kChangesToDecide = 8;
  // Forget what was seen (a new counts_per_rev: the counts mean other angles).
  void reset(uint32_t counts_per_rev);
  // A good reading of `hinge` in counts (0 .. counts_per_rev - 1).
  void observe(uint8_t hinge, uint32_t counts);
  // The step the readings take, in counts: 0 until decided, 1 when as told.
  uint16_t step_counts(uint8_t hinge) const;
  // Hinges decided since the last call with a step other than one count (bit h: hinge h).
  uint8_t take_new_mismatches();

 private:
  uint32_t counts_per_rev_ = 360;
  uint32_t last_counts_[kHingeCount] = {0, 0, 0};
  uint16_t divisor_[kHingeCount] = {0, 0, 0};  // gcd of the changes seen; 0 before the first
  uint8_t changes_[kHingeCount] = {0, 0, 0};   // changes seen, up to kChangesToDecide
  uint8_t seen_mask_ = 0;      // bit h: last_counts_[h] holds a reading
  uint8_t reported_mask_ = 0;  // bit h: its mismatch was taken
};

}  // namespace htetro
