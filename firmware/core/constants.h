// The robot's fixed numbers, defined once for the whole core: the chain's counts, pi, and the
// nominal geometry that both the parameter table's defaults (params.h) and the kinematics'
// Geometry defaults (kinematics.h) are made of. The twin's plant file
// (host/htetro/data/plant.toml) and the Python reference (host/htetro/reference.py) must give
// the same numbers; tests/python/test_builds_agree.py checks that they do.
#pragma once

#include <stdint.h>

namespace htetro {

constexpr float kPi = 3.14159265358979f;
constexpr float kTwoPi = 2.0f * kPi;

constexpr uint8_t kBlockCount = 4;
constexpr uint8_t kHingeCount = kBlockCount - 1;  // hinge i joins blocks i and i+1
constexpr uint8_t kWheelsPerBlock = 4;
constexpr uint8_t kWheelCount = kBlockCount * kWheelsPerBlock;  // 16
constexpr uint8_t kRoboclawCount = 8;         // controllers 0x80..0x87 on one bus
constexpr uint8_t kRoboclawChannelCount = 2;  // motors per controller
static_assert(kRoboclawCount * kRoboclawChannelCount == kWheelCount, "one motor output per wheel");

// Nominal geometry and drive of the hTetro (docs/model.md): 0.25 m blocks, hinges on the sides
// -1, +1, +1, 56 mm omni wheels 95 mm from the block centre, 8256 encoder counts per wheel turn,
// 56 rpm motors.
constexpr float kNominalBlockSizeM = 0.25f;
constexpr int8_t kNominalHinge1Side = -1;
constexpr int8_t kNominalHinge2Side = 1;
constexpr int8_t kNominalHinge3Side = 1;
constexpr float kNominalWheelRadiusM = 0.028f;
constexpr float kNominalWheelDistanceM = 0.095f;
constexpr uint32_t kNominalWheelCpr = 8256;
constexpr float kNominalMotorMaxRadS = 5.86f;

// The longest timed set_motion (30 min): the firmware's 32-bit microsecond clock compares times
// within half its wrap (35.8 min), so a longer deadline would read as passed. The host checks it too.
constexpr uint32_t kMaxMotionDurationMs = 1800000;

}  // namespace htetro
