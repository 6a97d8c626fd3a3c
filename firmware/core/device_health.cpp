#include "device_health.h"

#include "protocol_gen.h"

namespace htetro {

namespace {

constexpr uint8_t kStallCountMax = 0xFF;

int32_t magnitude(int32_t v) { return v < 0 ? (v == INT32_MIN ? INT32_MAX : -v) : v; }

}  // namespace

void DeviceHealth::update(const RoboclawBus& bus, const WheelRoute route[kWheelCount],
                          const int32_t commanded_qpps[][kRoboclawChannels], bool driving, uint32_t now_us,
                          uint32_t fresh_us) {
  uint32_t live = 0;
  const uint8_t answering = static_cast<uint8_t>(~bus.missing_mask());
  if (bus.error_mask() & answering) live |= proto::mask_of(proto::FaultBit::kRoboclawError);
  update_battery(bus);
  if (stopped_) live |= proto::mask_of(proto::FaultBit::kBatteryLow);
  if (driving && config_.stall_cycles != 0) {
    if (check_stalls(bus, route, commanded_qpps, answering, now_us, fresh_us)) {
      live |= proto::mask_of(proto::FaultBit::kWheelStalled);
    }
  } else if (counting_) {
    for (uint8_t w = 0; w < kWheelCount; ++w) stall_count_[w] = 0;
    counting_ = false;
  }
  live_ = live;
}

// Counts each wheel's stalled cycles; true when one has stalled for stall_cycles. A wheel is judged
// only with a fresh reading of an answering controller (a missing one is named by its own fault).
// The controllers' freshness is worked out once, and the tables are read in place: this runs every
// cycle on the AVR for 16 wheels.
bool DeviceHealth::check_stalls(const RoboclawBus& bus, const WheelRoute route[kWheelCount],
                                const int32_t commanded_qpps[][kRoboclawChannels], uint8_t answering,
                                uint32_t now_us, uint32_t fresh_us) {
  bool judged[kRoboclawMax];
  const uint8_t fresh = static_cast<uint8_t>(bus.fresh_mask(now_us, fresh_us) & answering);
  for (uint8_t c = 0, bit = 1; c < kRoboclawMax; ++c, bit = static_cast<uint8_t>(bit << 1)) {
    judged[c] = (fresh & bit) != 0;
  }
  const int32_t* measured = bus.measured_table();
  const RoboclawHealth* health = bus.health_table();
  const int32_t* commanded = &commanded_qpps[0][0];
  const int32_t min_qpps = config_.stall_min_qpps;
  bool stalled = false;
  counting_ = false;
  for (uint8_t w = 0; w < kWheelCount; ++w) {
    const WheelRoute& r = route[w];
    bool stall = false;
    if (r.sign != 0 && r.controller < kRoboclawMax && r.channel < kRoboclawChannels && judged[r.controller]) {
      const uint8_t k = static_cast<uint8_t>(r.controller * kRoboclawChannels + r.channel);
      const int32_t cmd = magnitude(commanded[k]);
      if (cmd >= min_qpps) {
        const int32_t turning = magnitude(measured[k]);
        // The currents are read a controller every few cycles, so a reading at the limit may be an old
        // start's surge: it counts only while the wheel also lags well behind its command.
        stall = turning < (cmd >> 2) ||
                (turning < (cmd >> 1) && health[r.controller].current_da[r.channel] >= config_.stall_current_da);
      }
    }
    if (!stall) {
      stall_count_[w] = 0;
      continue;
    }
    counting_ = true;
    if (stall_count_[w] < kStallCountMax) ++stall_count_[w];
    if (stall_count_[w] >= config_.stall_cycles) {
      stalled = true;
      if (stalled_wheel_ == 0) {
        stalled_wheel_ = static_cast<uint8_t>(10u * (w / kWheelsPerBlock + 1u) + w % kWheelsPerBlock + 1u);
      }
    }
  }
  return stalled;
}

void DeviceHealth::update_battery(const RoboclawBus& bus) {
  const uint8_t read = static_cast<uint8_t>(bus.battery_mask() & ~bus.missing_mask());
  if (read == 0) return;  // keep the last verdict until a controller answers again
  uint16_t low = 0xFFFF;
  const RoboclawHealth* health = bus.health_table();
  for (uint8_t c = 0, bit = 1; c < kRoboclawMax; ++c, bit = static_cast<uint8_t>(bit << 1)) {
    if ((read & bit) && health[c].battery_dv < low) {
      low = health[c].battery_dv;
      low_controller_ = c;
    }
  }
  low_dv_ = low;
  const uint16_t hyst = config_.battery_hyst_dv;
  if (!warned_ && low < config_.battery_warn_dv) {
    warned_ = true;
    warning_pending_ = true;
  } else if (warned_ && low >= config_.battery_warn_dv + hyst) {
    warned_ = false;
  }
  if (!stopped_ && low < config_.battery_stop_dv) {
    stopped_ = true;
  } else if (stopped_ && low >= config_.battery_stop_dv + hyst) {
    stopped_ = false;
  }
}

bool DeviceHealth::take_warning() {
  const bool pending = warning_pending_;
  warning_pending_ = false;
  return pending;
}

}  // namespace htetro
