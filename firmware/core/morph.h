// Morphing on the move: a new shape reached while the robot keeps moving
// (parameter morph_moving). The state machine stages it (its path checked
// while the robot moves in its shape), begins it and ends it (controller.cpp);
// what decides a hand-back during it is here.
#pragma once

#include <stdint.h>

#include "constants.h"
#include "reference.h"

namespace htetro {

// The morph's hand-back measure (in place of the error to the target, which is
// large by intent): how far each hinge is from the nearest point of the checked
// leg the reference is on (paper: the straight line start..target). Leaving it
// by more than band_rad means the hinges are where no collision check looked.
// Returns the first such hinge, kHingeCount when none. Finite angles, band >= 0.
uint8_t off_path_hinge(const Reference& ref, const float theta_rad[kHingeCount], float band_rad);

}  // namespace htetro
