// Joint-space paths between two shapes and their self-collision check.
//
// A path is one to three straight legs in angle space through corners of the
// box spanned by the start and the target: corner m has hinge h at the target
// when bit h of m is set, at the start otherwise (corner 0 = start, 7 = target).
//
// Paper mode takes the paper's path: hinge by hinge in the configured order (a
// chain of corners, one bit added per leg), and only that one. The straight
// modes (fast controller, simultaneous, morph while moving) try the direct line
// first; when it self-collides they plan around it, trying in order of length
//   - the six two-leg paths through one corner (one or two hinges first),
//   - the six hinge-by-hinge orders (three legs),
// and execute the first one whose every sample is clear. A shape is refused
// (kCollision) only when none of these thirteen paths is clear: the start or
// target sits in a pocket of the free space that no box corner sees, for example
// a target that is itself clear but whose every hinge-by-hinge neighbour collides.
//
// Samples are every path_step_rad of the leading hinge along each leg. A sample
// costs ~2.2 ms on the Mega, so the check runs a few samples at a time between
// control cycles (advance()); wheels stay at zero meanwhile.
//
// Clearance (path_clearance_m): a sample is clear when no two blocks overlap
// and every pair keeps at least the clearance between them (its gap on the best
// of the four edge normals, too_close() in kinematics.h), so hinges lagging
// their plan do not make blocks touch. Except a pair already closer than the
// clearance where the leg starts or ends (the shapes the robot stands at: the
// start, the target, a detour's corner): such a pair is checked for overlap
// only on that leg. Every tetromino but I has blocks touching (O three pairs),
// and a shape change into or out of one must stay possible. Before a leg's
// samples its two stops' gaps are taken (one step of the budget each); a
// clearance of 0 skips them and checks overlap alone.
#pragma once

#include <stdint.h>

#include "kinematics.h"
#include "status.h"

namespace htetro {

constexpr uint8_t kPathMaxLegs = 3;
constexpr uint8_t kCornerStart = 0;
constexpr uint8_t kCornerTarget = 7;

// Which paths PathCheck::start considers.
enum class PathMode : uint8_t {
  kHingeByHinge = 0,  // paper: one hinge at a time in PathConfig::order, nothing else
  kStraightOnly = 1,  // the direct line, nothing else (paper's simultaneous mode and morph)
  kPlanned = 2,       // fast: the direct line, else the detours above
};

// The robot's geometry is passed beside it (the controller's own copy).
struct PathConfig {
  float step_rad = 0.035f;
  float clearance_m = 0.01f;  // gap kept between blocks not touching at a leg's ends (0: overlap only)
  uint8_t order[kHingeCount] = {0, 1, 2};
};

// One candidate path: the corner each leg ends at (the last is kCornerTarget).
struct PathPlan {
  uint8_t corner[kPathMaxLegs] = {kCornerTarget, kCornerTarget, kCornerTarget};
  uint8_t legs = 1;
};

// Corner m of the box start..target.
void path_corner(const float start_rad[kHingeCount], const float target_rad[kHingeCount],
                 uint8_t corner, float out_rad[kHingeCount]);

// Length of a plan: the sum over its legs of the largest hinge change (rad).
float path_length(const float start_rad[kHingeCount], const float target_rad[kHingeCount],
                  const PathPlan& plan);

class PathCheck {
 public:
  // The first candidate of `mode` is set up (plan() is valid at once); nothing
  // is checked until advance().
  void start(const float start_rad[kHingeCount], const float target_rad[kHingeCount],
             const PathConfig& config, PathMode mode);
  // Check up to max_samples more samples. kOk while running or once a path is
  // found clear (see running()); kCollision when every candidate collides.
  Status advance(const Geometry& geom, const PathConfig& config, uint16_t max_samples);
  bool running() const { return running_; }
  void cancel() { running_ = false; }
  uint16_t samples_checked() const { return checked_; }
  const float* start_rad() const { return start_; }
  const float* target_rad() const { return target_; }
  // The path being checked, or once running() is false after kOk, the clear one.
  const PathPlan& plan() const { return plan_; }
  // Leg `leg`'s end point (kHingeCount angles); leg 0 starts at start_rad().
  void leg_end(uint8_t leg, float out_rad[kHingeCount]) const;
  void leg_start(uint8_t leg, float out_rad[kHingeCount]) const;
  // Candidates tried so far (1 = the first one, the direct line or the paper's path).
  uint8_t candidates_tried() const { return tried_; }

 private:
  enum class Step : uint8_t { kDone, kStop, kSample };
  bool next_candidate();                           // false when none is left
  void begin_leg();                                // back to the plan's first sample
  // The next unit of work: kSample (sample_ set), kStop (a leg stop's gaps
  // noted in leg_stops_), kDone when the plan is exhausted.
  Step next_step(const Geometry& geom, const PathConfig& config);
  void note_stop(const Geometry& geom, const PathConfig& config, const float stop_rad[kHingeCount]);

  float start_[kHingeCount] = {0.0f, 0.0f, 0.0f};
  float target_[kHingeCount] = {0.0f, 0.0f, 0.0f};
  float sample_[kHingeCount] = {0.0f, 0.0f, 0.0f};
  PathPlan plan_{};
  uint16_t untried_ = 0;  // bit k: candidate k not tried yet
  uint8_t tried_ = 0;
  uint8_t leg_ = 0;
  uint16_t index_ = 0;    // sample number on the leg (every step_rad of its leading hinge)
  uint16_t checked_ = 0;
  // This leg's stops: bit k (kLegPairBits) pair k is closer than the clearance at one of
  // them; kLegStartNoted / kLegEndNoted: that stop's gaps are taken.
  uint8_t leg_stops_ = 0;
  bool running_ = false;
};

}  // namespace htetro
