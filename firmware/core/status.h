// Result codes of the portable core. The host protocol maps each one to a
// numbered nack reason (protocol/), so keep the numbers stable.
#pragma once

#include <stdint.h>

namespace htetro {

enum class Status : uint8_t {
  kOk = 0,
  kNotFinite = 1,       // NaN or infinity in an input
  kOutOfRange = 2,      // an angle, rate or parameter outside its limits
  kCollision = 3,       // the shape, or the path to it, makes blocks overlap
  kBusy = 4,            // not possible in the present state
  kFaulted = 5,         // the robot is in FAULT or ESTOP
  kNoSuchItem = 6,      // unknown parameter index or name
  kStorageCorrupt = 7,  // EEPROM image failed its CRC or version check
  kBadLength = 8,       // wrong payload size
};

}  // namespace htetro
