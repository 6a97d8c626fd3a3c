// What the Roboclaws say about themselves, turned into faults (the health reads of roboclaw.h):
//   ROBOCLAW_ERROR  an answering controller's error word (command 90) has error bits: the unit has
//                   stopped or limited its motors. Live while it reports them.
//   BATTERY_LOW     the lowest main battery voltage (command 24) of the answering controllers is
//                   below battery_stop_v. Live until it is back at battery_stop_v + battery_hyst_v.
//                   Below battery_warn_v only a warning event, once, until it is back above
//                   battery_warn_v + battery_hyst_v: the robot drives on.
//   WHEEL_STALLED   a driven wheel commanded at least kStallMinShare of the motor's top speed turned
//                   less than a quarter of that (or less than half, its motor at stall_amps or more)
//                   for stall_ms in a row. Live that cycle only: with the wheels at zero nothing shows a stall any
//                   more, so a clear lifts it and the next drive finds a jam that is still there.
// Integer arithmetic only (deci-volts, deci-amps, counts): it runs every control cycle on the AVR.
#pragma once

#include <stdint.h>

#include "constants.h"
#include "params.h"
#include "roboclaw.h"

namespace htetro {

struct DeviceHealthConfig {
  uint16_t battery_warn_dv = 70;   // 7.0 V: 3.5 V a cell of a 2S pack
  uint16_t battery_stop_dv = 66;   // 6.6 V: 3.3 V a cell
  uint16_t battery_hyst_dv = 2;    // 0.2 V back above a limit before it is lifted
  uint8_t stall_cycles = 8;        // control cycles a stall must last (0: the stall check is off)
  uint8_t stall_current_da = 70;   // 7.0 A: a motor at its current limit
  uint16_t stall_min_qpps = 770;   // wheels commanded slower than this are not judged
};

class DeviceHealth {
 public:
  void configure(const DeviceHealthConfig& config) { config_ = config; }

  // Once a control cycle, before the controller: the bus's latest health readings, the speeds
  // commanded in the last cycle (controller-major, as sent) and whether they drove the wheels.
  void update(const RoboclawBus& bus, const WheelRoute route[kWheelCount],
              const int32_t commanded_qpps[][kRoboclawChannels], bool driving, uint32_t now_us,
              uint32_t fresh_us);

  // FaultBit masks of ROBOCLAW_ERROR, BATTERY_LOW, WHEEL_STALLED as of the last update.
  uint32_t live_faults() const { return live_; }
  // The lowest battery reading in 0.1 V (0: none yet) and the controller that read it.
  uint16_t battery_dv() const { return low_dv_; }
  uint8_t battery_controller() const { return low_controller_; }
  // True once each time the battery falls below battery_warn_v.
  bool take_warning();
  // The wheel WHEEL_STALLED names, 10 * block + wheel (1-based), 0 none; kept until forget_stall().
  uint8_t stalled_wheel() const { return stalled_wheel_; }
  void forget_stall() { stalled_wheel_ = 0; }

 private:
  void update_battery(const RoboclawBus& bus);
  bool check_stalls(const RoboclawBus& bus, const WheelRoute route[kWheelCount],
                    const int32_t commanded_qpps[][kRoboclawChannels], uint8_t answering, uint32_t now_us,
                    uint32_t fresh_us);

  DeviceHealthConfig config_{};
  uint32_t live_ = 0;
  uint8_t stall_count_[kWheelCount] = {};
  bool counting_ = false;  // some stall_count_ is not 0
  uint16_t low_dv_ = 0;
  uint8_t low_controller_ = 0;
  bool warned_ = false;
  bool warning_pending_ = false;
  bool stopped_ = false;
  uint8_t stalled_wheel_ = 0;
};

}  // namespace htetro
