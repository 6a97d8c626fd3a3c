// The controllers' last stage: 16 wheel speeds -> one common scale to the
// motor limit -> QPPS per Roboclaw output.
#pragma once

#include "controller_types.h"

namespace htetro {

// Every wheel and every output at zero, scale 1.
void zero_output(ControllerOutput& out);
// out.wheel_rad_s scaled together to the motor limit (out.scale) and mapped to
// the Roboclaws' outputs; all zero when the wheel routes are not valid.
void send_output(const ControllerConfig& config, ControllerOutput& out);

}  // namespace htetro
