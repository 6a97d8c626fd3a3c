// Path candidates, their order and the sample-by-sample collision check. See path.h.
#include "path.h"

#include <math.h>

namespace htetro {
namespace {

float absf(float v) { return v < 0.0f ? -v : v; }

// Candidates of the straight modes: 0 the direct line, 1..6 through corner k,
// 7..12 hinge by hinge in one of the six orders.
constexpr uint8_t kCandidateCount = 13;
constexpr uint8_t kFirstCornerCandidate = 1;
constexpr uint8_t kFirstOrderCandidate = 7;
const uint8_t kOrders[6][kHingeCount] = {{0, 1, 2}, {0, 2, 1}, {1, 0, 2}, {1, 2, 0}, {2, 0, 1}, {2, 1, 0}};

// PathCheck::leg_stops_: the exempt pairs and which of the leg's two stops are noted.
constexpr uint8_t kLegPairBits = 0x07;
constexpr uint8_t kLegStartNoted = 0x40;
constexpr uint8_t kLegEndNoted = 0x80;
constexpr uint8_t kLegBothNoted = kLegStartNoted | kLegEndNoted;

uint8_t bit(uint8_t hinge) { return static_cast<uint8_t>(1u << hinge); }

PathPlan order_plan(const uint8_t order[kHingeCount]) {
  PathPlan p;
  p.legs = kPathMaxLegs;
  p.corner[0] = bit(order[0]);
  p.corner[1] = static_cast<uint8_t>(bit(order[0]) | bit(order[1]));
  p.corner[2] = kCornerTarget;
  return p;
}

PathPlan candidate_plan(uint8_t k) {
  PathPlan p;
  if (k >= kFirstOrderCandidate) return order_plan(kOrders[k - kFirstOrderCandidate]);
  if (k >= kFirstCornerCandidate) {
    p.legs = 2;
    p.corner[0] = k;  // corners 1..6
    p.corner[1] = kCornerTarget;
  }
  return p;
}

float leg_length(const float a[kHingeCount], const float b[kHingeCount]) {
  float m = 0.0f;
  for (uint8_t h = 0; h < kHingeCount; ++h) m = fmaxf(m, absf(b[h] - a[h]));
  return m;
}

// A leg between corners a and b moves the hinges of a ^ b, each by |target_h - start_h| (the same
// float leg_length() gets from the corners: the others move by an exact zero), so its length is
// the largest of those. Worked out for the eight hinge sets once per candidate search: the corner
// arithmetic for 13 candidates of up to 3 legs, twice each, was ~65k cycles (4 ms) on the Mega, inside
// set_shape's answer and longer than the main loop's guard before the control tick.
struct LegLengths {
  float of_set[1u << kHingeCount];  // index: the hinge set a leg moves (bit h = hinge h)
};

LegLengths leg_lengths(const float start_rad[kHingeCount], const float target_rad[kHingeCount]) {
  float change[kHingeCount];
  for (uint8_t h = 0; h < kHingeCount; ++h) change[h] = absf(target_rad[h] - start_rad[h]);
  LegLengths out;
  for (uint8_t set = 0; set < (1u << kHingeCount); ++set) {
    float m = 0.0f;
    for (uint8_t h = 0; h < kHingeCount; ++h) {
      if (set & bit(h)) m = fmaxf(m, change[h]);
    }
    out.of_set[set] = m;
  }
  return out;
}

}  // namespace

void path_corner(const float start_rad[kHingeCount], const float target_rad[kHingeCount],
                 uint8_t corner, float out_rad[kHingeCount]) {
  for (uint8_t h = 0; h < kHingeCount; ++h) out_rad[h] = (corner & bit(h)) ? target_rad[h] : start_rad[h];
}

float path_length(const float start_rad[kHingeCount], const float target_rad[kHingeCount],
                  const PathPlan& plan) {
  float from[kHingeCount];
  float to[kHingeCount];
  path_corner(start_rad, target_rad, kCornerStart, from);
  float total = 0.0f;
  for (uint8_t l = 0; l < plan.legs; ++l) {
    path_corner(start_rad, target_rad, plan.corner[l], to);
    total += leg_length(from, to);
    for (uint8_t h = 0; h < kHingeCount; ++h) from[h] = to[h];
  }
  return total;
}

void PathCheck::leg_start(uint8_t leg, float out_rad[kHingeCount]) const {
  path_corner(start_, target_, leg == 0 ? kCornerStart : plan_.corner[leg - 1], out_rad);
}

void PathCheck::leg_end(uint8_t leg, float out_rad[kHingeCount]) const {
  path_corner(start_, target_, plan_.corner[leg < plan_.legs ? leg : plan_.legs - 1], out_rad);
}

void PathCheck::start(const float start_rad[kHingeCount], const float target_rad[kHingeCount],
                      const PathConfig& config, PathMode mode) {
  for (uint8_t h = 0; h < kHingeCount; ++h) {
    start_[h] = start_rad[h];
    target_[h] = target_rad[h];
  }
  untried_ = mode == PathMode::kPlanned ? static_cast<uint16_t>((1u << kCandidateCount) - 1u) : 1u;
  tried_ = 0;
  checked_ = 0;
  running_ = true;
  if (mode == PathMode::kHingeByHinge) {
    untried_ = 0;  // the paper's path or nothing
    plan_ = order_plan(config.order);
    tried_ = 1;
    begin_leg();
    return;
  }
  next_candidate();  // the direct line: always there, always the shortest
}

// The shortest untried candidate whose legs all move (a leg of length 0 makes
// it a copy of a shorter one). The direct line goes first even when start and
// target are the same shape.
bool PathCheck::next_candidate() {
  const LegLengths lengths = leg_lengths(start_, target_);
  uint8_t best = kCandidateCount;
  float best_len = 0.0f;
  for (uint8_t k = 0; k < kCandidateCount; ++k) {
    if (!(untried_ & (1u << k))) continue;
    const PathPlan p = candidate_plan(k);
    bool degenerate = false;
    float len = 0.0f;  // summed leg by leg, as path_length() does
    uint8_t from = kCornerStart;
    for (uint8_t l = 0; l < p.legs; ++l) {
      const float leg = lengths.of_set[from ^ p.corner[l]];
      degenerate = degenerate || (k != 0 && leg <= 0.0f);
      len += leg;
      from = p.corner[l];
    }
    if (degenerate) {
      untried_ = static_cast<uint16_t>(untried_ & ~(1u << k));
      continue;
    }
    if (best == kCandidateCount || len < best_len) {
      best = k;
      best_len = len;
    }
  }
  if (best == kCandidateCount) return false;
  untried_ = static_cast<uint16_t>(untried_ & ~(1u << best));
  plan_ = candidate_plan(best);
  ++tried_;
  begin_leg();
  return true;
}

void PathCheck::begin_leg() {
  leg_ = 0;
  index_ = 0;
  leg_stops_ = 0;
}

// A stop closer than the clearance for pair k exempts it on the leg: a gap
// check there (not an overlap) would refuse every tetromino's own contacts.
void PathCheck::note_stop(const Geometry& geom, const PathConfig& config, const float stop_rad[kHingeCount]) {
  float gap_m[kCollisionPairs];
  if (pair_gaps(geom, stop_rad, gap_m) != Status::kOk) return;  // an invalid stop: its samples will say so
  for (uint8_t k = 0; k < kCollisionPairs; ++k) {
    if (gap_m[k] < config.clearance_m - kCollisionTolerance_m) {
      leg_stops_ = static_cast<uint8_t>(leg_stops_ | (1u << k));
    }
  }
}

PathCheck::Step PathCheck::next_step(const Geometry& geom, const PathConfig& config) {
  float from[kHingeCount];
  float to[kHingeCount];
  for (;;) {
    if (leg_ >= plan_.legs) return Step::kDone;
    leg_start(leg_, from);
    leg_end(leg_, to);
    const uint16_t count = static_cast<uint16_t>(ceilf(leg_length(from, to) / config.step_rad));
    if (index_ < count && config.clearance_m > 0.0f && (leg_stops_ & kLegBothNoted) != kLegBothNoted) {
      const bool at_start = (leg_stops_ & kLegStartNoted) == 0;
      note_stop(geom, config, at_start ? from : to);
      leg_stops_ = static_cast<uint8_t>(leg_stops_ | (at_start ? kLegStartNoted : kLegEndNoted));
      return Step::kStop;
    }
    if (index_ < count) {
      ++index_;
      const float f = static_cast<float>(index_) / static_cast<float>(count);
      for (uint8_t h = 0; h < kHingeCount; ++h) sample_[h] = index_ == count ? to[h] : from[h] + (to[h] - from[h]) * f;
      return Step::kSample;
    }
    ++leg_;
    index_ = 0;
    leg_stops_ = 0;
  }
}

Status PathCheck::advance(const Geometry& geom, const PathConfig& config, uint16_t max_samples) {
  for (uint16_t n = 0; running_ && n < max_samples; ++n) {
    const Step step = next_step(geom, config);
    if (step == Step::kDone) {
      running_ = false;  // every sample of this plan is clear
      break;
    }
    if (step == Step::kStop) continue;
    ++checked_;
    bool hit = false;
    // Samples stay inside the box start..target, both already range-checked.
    const Status s = too_close(geom, sample_, config.clearance_m, static_cast<uint8_t>(leg_stops_ & kLegPairBits), &hit);
    if (s == Status::kOk && !hit) continue;
    if (!next_candidate()) {
      running_ = false;
      return Status::kCollision;
    }
  }
  return Status::kOk;
}

}  // namespace htetro
