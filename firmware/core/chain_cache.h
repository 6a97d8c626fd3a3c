// The chain walked at one set of hinge angles, and the 16 wheels of a unit
// speed along one direction of the hinges at it: one walk a cycle serves the
// LKM and the RKM, and none while the angles read the same (a still hinge
// repeats its reading); the unit wheels are made again only when the walk or
// the direction changes. Both are pure functions of their inputs' bits, so a
// cached result is the one a fresh evaluation would give.
#pragma once

#include <stdint.h>

#include "constants.h"
#include "controller_types.h"
#include "kinematics.h"

namespace htetro {

// The wheels of a unit path speed along a direction, and what follows from them alone.
struct UnitWheels {
  float rad_s[kWheelCount];
  float largest_rad_s;   // max |b_k|
  float accel_rad_s2;    // the path acceleration along b the motors allow
  float stop_gain;       // 2 / (accel dt^2) for the stop distance (0: no acceleration)
  float unloaded_rad_s;  // the path speed that puts b's largest wheel at the limit
};

class ChainCache {
 public:
  // The chain at these angles, walked unless it already is; false when the kinematics refuse them.
  bool walk(const Geometry& geom, const float at_rad[kHingeCount]);
  // The walked chain if it is at exactly these angles (their bits), else null.
  const ChainPoses* at(const float theta_rad[kHingeCount]) const;
  // The chain last walked (valid after walk() returned true).
  const ChainPoses& poses() const { return chain_; }
  // The geometry changed: everything is made again.
  void invalidate();
  // The unit wheels along `dir` at the walked chain; null when the kinematics refuse them.
  const UnitWheels* unit_wheels(const ControllerConfig& config, const float dir[kHingeCount]);

 private:
  ChainPoses chain_{};
  float chain_theta_rad_[kHingeCount] = {0.0f, 0.0f, 0.0f};
  bool chain_valid_ = false;
  UnitWheels unit_{};
  float unit_dir_[kHingeCount] = {0.0f, 0.0f, 0.0f};
  bool unit_valid_ = false;
};

}  // namespace htetro
