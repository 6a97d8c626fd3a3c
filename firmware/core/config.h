// The one place where the parameter table becomes each module's configuration.
//
// Every module takes a plain config struct (its own, declared beside it) and
// knows nothing of Params; the Firmware only wires modules: on a parameter
// change it calls the make_*_config below and hands the results over. So a
// parameter's unit conversion, its derived values and the checks between
// parameters (routes, geometry) are written once, here, and a test can check
// that every row of the table reaches some module (tests/native/test_config.cpp).
//
// Why one module and not a make_config beside each module: several configs
// derive from the same rows (the geometry and the wheel map feed the
// controller, the path check and the odometry; the loop period feeds the
// controller's dt, the odometry's staleness and the main loop), and each
// module then needed the parameter table's header and its own copy of those
// decodings. Here they are decoded once and the modules stay free of Params.
#pragma once

#include <stdint.h>

#include "controller.h"
#include "device_health.h"
#include "hinge_check.h"
#include "hinge_encoder.h"
#include "kinematics.h"
#include "odometry.h"
#include "params.h"
#include "roboclaw.h"

namespace htetro {

// The main loop's own settings (firmware.h).
struct FirmwareConfig {
  uint32_t period_us = 66000;           // control period
  uint32_t host_timeout_us = 500000;    // no valid host frame this long: the motion stops
  uint16_t path_inline_samples = 0;     // path samples checked inside the set-shape command
  uint8_t overrun_limit = 3;            // late cycles in a row -> FAULT (0: never)
};

// Settings read once at boot or on a recalibration (not kept in RAM).
struct PortConfig {
  uint32_t host_baud = 250000;
  uint32_t heartbeat_period_us = 1000000;  // unsolicited heartbeat (0: none)
};

// The Modbus encoder protocol's register and range check (encoder_modbus.h).
struct ModbusConfig {
  uint16_t register_address = 0;
  uint32_t counts_per_rev = 360;
};

// The robot's geometry (block size, hinge sides, wheel radius and distance).
void make_geometry(const Params& params, Geometry& out);
// The 16 wheel routes, block-major; false when one does not decode or two
// share a motor output (those are left not driven). The store's checks make
// false impossible for values it accepted.
bool make_wheel_routes(const Params& params, WheelRoute out[kWheelCount]);

// Fill `out` from the parameters; false when they cannot be used (the store's
// checks make that impossible; the controller then commands zero).
bool make_controller_config(const Params& params, ControllerConfig& out);
void make_odometry_config(const Params& params, OdometryConfig& out);
void make_hinge_check_config(const Params& params, HingeCheckConfig& out);
void make_encoder_config(const Params& params, EncoderConfig& out);
void make_modbus_config(const Params& params, ModbusConfig& out);
void make_roboclaw_config(const Params& params, RoboclawConfig& out);
// Battery limits, stall time (in control cycles) and current, stall speed floor.
void make_device_health_config(const Params& params, DeviceHealthConfig& out);
void make_firmware_config(const Params& params, FirmwareConfig& out);
void make_port_config(const Params& params, PortConfig& out);

}  // namespace htetro
