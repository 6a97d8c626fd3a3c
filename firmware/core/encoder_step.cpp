#include "encoder_step.h"

namespace htetro {
namespace {

uint16_t gcd(uint16_t a, uint16_t b) {
  while (b != 0) {
    const uint16_t r = static_cast<uint16_t>(a % b);
    a = b;
    b = r;
  }
  return a;
}

}  // namespace

void EncoderStepMonitor::reset(uint32_t counts_per_rev) {
  counts_per_rev_ = counts_per_rev;
  for (uint8_t h = 0; h < kHingeCount; ++h) {
    divisor_[h] = 0;
    changes_[h] = 0;
  }
  seen_mask_ = 0;
  reported_mask_ = 0;
}

void EncoderStepMonitor::observe(uint8_t hinge, uint32_t counts) {
  if (hinge >= kHingeCount || counts >= counts_per_rev_) return;
  const uint8_t bit = static_cast<uint8_t>(1u << hinge);
  const uint32_t last = last_counts_[hinge];
  last_counts_[hinge] = counts;
  if (!(seen_mask_ & bit)) {
    seen_mask_ = static_cast<uint8_t>(seen_mask_ | bit);
    return;
  }
  if (counts == last || divisor_[hinge] == 1) return;  // no change, or decided: as told
  // The change the short way round the revolution.
  uint32_t change = counts > last ? counts - last : last - counts;
  if (change > counts_per_rev_ / 2) change = counts_per_rev_ - change;
  if (change > 0xFFFFu) return;
  divisor_[hinge] = gcd(divisor_[hinge], static_cast<uint16_t>(change));
  if (changes_[hinge] < kChangesToDecide) ++changes_[hinge];
}

uint16_t EncoderStepMonitor::step_counts(uint8_t hinge) const {
  if (hinge >= kHingeCount) return 0;
  if (divisor_[hinge] == 1) return 1;
  return changes_[hinge] >= kChangesToDecide ? divisor_[hinge] : 0;
}

uint8_t EncoderStepMonitor::take_new_mismatches() {
  uint8_t found = 0;
  for (uint8_t h = 0; h < kHingeCount; ++h) {
    const uint8_t bit = static_cast<uint8_t>(1u << h);
    if (step_counts(h) > 1 && !(reported_mask_ & bit)) found = static_cast<uint8_t>(found | bit);
  }
  reported_mask_ = static_cast<uint8_t>(reported_mask_ | found);
  return found;
}

}  // namespace htetro
