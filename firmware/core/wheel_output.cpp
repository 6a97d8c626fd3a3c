#include "wheel_output.h"

namespace htetro {

void zero_output(ControllerOutput& out) {
  for (uint8_t w = 0; w < kWheelCount; ++w) out.wheel_rad_s[w] = 0.0f;
  for (uint8_t c = 0; c < kRoboclawCount; ++c) {
    for (uint8_t ch = 0; ch < kRoboclawChannelCount; ++ch) out.speed_qpps[c][ch] = 0;
  }
  out.scale = 1.0f;
}

void send_output(const ControllerConfig& config, ControllerOutput& out) {
  if (!config.routes_ok) {
    zero_output(out);
    return;
  }
  out.scale = scale_to_limit(out.wheel_rad_s, config.motor_max_rad_s);
  for (uint8_t c = 0; c < kRoboclawCount; ++c) {
    for (uint8_t ch = 0; ch < kRoboclawChannelCount; ++ch) out.speed_qpps[c][ch] = 0;
  }
  int8_t sign[kWheelCount];
  for (uint8_t w = 0; w < kWheelCount; ++w) sign[w] = config.route[w].sign;
  int32_t qpps[kWheelCount];
  wheels_rad_s_to_qpps_per_rad(out.wheel_rad_s, config.wheel_counts_per_rad, sign, qpps);
  for (uint8_t w = 0; w < kWheelCount; ++w) {
    const WheelRoute& r = config.route[w];
    if (r.sign != 0) out.speed_qpps[r.controller][r.channel] = qpps[w];  // 0: not driven
  }
}

}  // namespace htetro
