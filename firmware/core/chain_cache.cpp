#include "chain_cache.h"

#include <string.h>

#include "float_bits.h"

namespace htetro {

bool ChainCache::walk(const Geometry& geom, const float at_rad[kHingeCount]) {
  if (chain_valid_ && memcmp(chain_theta_rad_, at_rad, sizeof chain_theta_rad_) == 0) return true;
  unit_valid_ = false;  // made at the old chain
  chain_valid_ = chain_poses(geom, at_rad, &chain_) == Status::kOk;
  memcpy(chain_theta_rad_, at_rad, sizeof chain_theta_rad_);
  return chain_valid_;
}

const ChainPoses* ChainCache::at(const float theta_rad[kHingeCount]) const {
  return chain_valid_ && memcmp(chain_theta_rad_, theta_rad, sizeof chain_theta_rad_) == 0 ? &chain_ : nullptr;
}

void ChainCache::invalidate() {
  chain_valid_ = false;
  unit_valid_ = false;
}

const UnitWheels* ChainCache::unit_wheels(const ControllerConfig& config, const float dir[kHingeCount]) {
  if (!unit_valid_ || memcmp(unit_dir_, dir, sizeof unit_dir_) != 0) {
    memcpy(unit_dir_, dir, sizeof unit_dir_);
    unit_valid_ = chain_valid_ && chain_wheel_speeds(config.geom, config.wheel_factors, chain_, dir, nullptr,
                                                     unit_.rad_s) == Status::kOk;
    if (unit_valid_) {
      // Its largest wheel and the path acceleration the motors allow along it
      // (motor accel / top speed times the unloaded bound).
      unit_.largest_rad_s = fbits::max_abs_finite(unit_.rad_s, kWheelCount);  // checked finite above
      const float unloaded = unit_.largest_rad_s > 0.0f ? config.wheel_limit_rad_s / unit_.largest_rad_s : 0.0f;
      unit_.unloaded_rad_s = unloaded;
      unit_.accel_rad_s2 = unloaded * config.accel_per_speed_1_s;
      const float a_dt2 = unit_.accel_rad_s2 * config.dt_s * config.dt_s;
      unit_.stop_gain = a_dt2 > 0.0f ? 2.0f / a_dt2 : 0.0f;
    }
  }
  return unit_valid_ ? &unit_ : nullptr;
}

}  // namespace htetro
