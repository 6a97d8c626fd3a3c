// The whole firmware as one object: parameters, the three buses, the host link,
// the controller and the fixed-period control loop. The Arduino layer makes one
// static instance and calls setup() once, then poll() forever; the native
// simulator makes one per simulated robot. Nothing in here blocks.
//
// Timing of one control cycle (period loop_period_ms, from Board::micros()):
//   read the hinge angles the encoder bus finished during the last cycle,
//   run the controller, hand the 16 wheel speeds to the Roboclaw bus and start
//   its cycle (command 37 to all 8, then speed reads), start the next encoder
//   cycle, send telemetry if subscribed. The measured angles are therefore one
//   cycle (66 ms) old when used. Under the paper controller (rate_max_rad_s, default
//   0.09 rad/s) that is 0.34 deg, a third of the encoders' 1 deg step; the fast
//   controller moves the hinges several times faster and so does not use the
//   reading alone: it advances it by the hinge rates the wheels measure
//   (hinge_estimate.h) and by the reference's way since (controller.cpp).
#pragma once

#include <stdint.h>

#include "app.h"
#include "config.h"
#include "controller.h"
#include "device_health.h"
#include "encoder_modbus.h"
#include "encoder_step.h"
#include "hal.h"
#include "hinge_check.h"
#include "hinge_encoder.h"
#include "link.h"
#include "odometry.h"
#include "params.h"
#include "roboclaw.h"

namespace htetro {

constexpr uint8_t kFirmwareVersion[3] = {0, 1, 0};

// Loop timing figures reported in telemetry.
// A wheel count read in the wiring's sense -> the wheel's own sense (sign +1 or -1), saturated to int16 as
// telemetry carries it: the value of the int32 negation then the clamp, for every int32, without either
// (a handful of byte compares on the AVR).
#if defined(__GNUC__)
__attribute__((always_inline))  // two uses a wheel in the telemetry's loop: a call each costs more than it
#endif
inline int16_t own_sense_i16(int32_t wired, int8_t sign) {
  const int16_t low = static_cast<int16_t>(wired);
  const bool fits = static_cast<int32_t>(low) == wired;
  if (sign > 0) return fits ? low : (wired < 0 ? INT16_MIN : INT16_MAX);
  // -low fits unless low is INT16_MIN (its negation saturates to INT16_MAX, as -wired does).
  if (fits) return low == INT16_MIN ? INT16_MAX : static_cast<int16_t>(-low);
  return wired < 0 ? INT16_MAX : INT16_MIN;
}

struct LoopStats {
  uint32_t exec_last_us = 0;   // execution time of the last control cycle
  uint32_t exec_max_us = 0;    // worst execution time since boot
  uint32_t overruns = 0;       // ticks missed (a cycle started a full period late)
  uint32_t cycles = 0;         // control cycles run since boot
  uint8_t late_in_row = 0;     // consecutive late cycles (overrun_limit -> FAULT)
};

// The host port as the link sees it. While held (just before a control tick)
// it reads as empty, so the link starts no command that could delay the
// cycle; sending and everything else pass straight through.
class HeldPort final : public BytePort {
 public:
  void attach(BytePort& port) { port_ = &port; }
  void hold(bool on) { held_ = on; }
  void begin(uint32_t baud) override { port_->begin(baud); }
  size_t available() const override { return held_ ? 0 : port_->available(); }
  int read() override { return held_ ? -1 : port_->read(); }
  size_t write(const uint8_t* data, size_t len) override { return port_->write(data, len); }
  size_t tx_free() const override { return port_->tx_free(); }
  bool tx_idle() const override { return port_->tx_idle(); }
  uint32_t rx_overruns() const override { return port_->rx_overruns(); }
  uint8_t* reserve_write(size_t len) override { return port_->reserve_write(len); }
  void commit_write(size_t len) override { port_->commit_write(len); }

 private:
  BytePort* port_ = nullptr;
  bool held_ = false;
};

class Firmware final : public App {
 public:
  // Once after reset: read the reset cause, load parameters (defaults when the
  // EEPROM is blank/corrupt, reported), begin the ports at the parameter bauds,
  // start the Roboclaw probe and the host link.
  void setup(Board& board);

  // One pass of the main loop: service the ports, run a control cycle when its
  // period is due, use spare passes for the path check, feed the watchdog.
  void poll();

  // Introspection for tests and the simulator.
  RobotState state() const { return controller_.state(); }
  uint32_t faults() const;  // controller faults + reset/parameter/saturation flags
  const LoopStats& loop_stats() const { return loop_; }
  const Controller& controller() const { return controller_; }
  const Params& params() const { return params_; }
  ParamLoad param_load_result() const { return param_load_; }
  const RoboclawBus& roboclaw() const { return roboclaw_; }
  const HingeEncoderBus& encoders() const { return encoders_; }
  const Link& link() const { return link_; }
  const ControllerOutput& last_output() const { return out_; }
  const Odometry& odometry() const { return odometry_; }
  const HingeCheck& hinge_check() const { return hinge_check_; }
  const DeviceHealth& device_health() const { return health_; }
  // The odometry's fit of the next cycle's readings is made (between cycles, both buses done).
  bool wheel_fit_ready() const { return fit_ready_; }

  // App: host commands and reports (called by the link).
  Status set_shape(const float theta_rad[3]) override;
  Status set_motion(float v_m_s, float phi_rad, float omega_rad_s, uint32_t duration_ms) override;
  Status stop() override;
  Status estop() override;
  Status clear_fault() override;
  Status reset_pose(float x_m, float y_m, float heading_rad) override;
  Status external_pose(float x_m, float y_m, float heading_rad, uint32_t time_us) override;
  void fill_hello(proto::Hello& out) override;
  void fill_telemetry(proto::Telemetry& out) override;
  void fill_heartbeat(proto::Heartbeat& out) override;
  uint8_t param_count() const override { return kParamCount; }
  Status param_info(uint8_t index, proto::ParamInfo& out) override;
  Status param_get(uint8_t index, float* value, proto::ParamType* type) override;
  Status param_set(uint8_t index, float value, float* in_force) override;
  Status param_save() override;
  Status param_load() override;
  Status param_reset() override;
  Status scan(uint8_t device, proto::ScanResult& out) override;
  Status scan_version(uint8_t device, proto::ScanVersion& out) override;

 private:
  void begin_buses(uint32_t now_us);
  void begin_encoders();
  void apply_params();
  void control_cycle(uint32_t now_us);
  void update_timing(uint32_t now_us);
  void end_timed_motion(uint32_t now_us);
  ControllerInput gather_input(uint32_t now_us) const;
  void send_outputs(uint32_t now_us);
  void update_odometry(uint32_t now_us);
  // Each hinge encoder's readings against the step enc_cpr says (encoder_step.h):
  // a coarser one is reported once (ENCODER_STEP_MISMATCH) and its step given to
  // the controller's estimate.
  void check_encoder_steps();
  void apply_encoder_steps();
  HingeMotion hinge_motion() const;
  uint8_t driven_hinges() const;
  float body_motion() const;  // block 1's commanded motion for the cross-check (rad/s)
  void fit_wheels(uint32_t tick_us);
  void report_changes(uint32_t now_us, RobotState before, uint32_t faults_before);
  int32_t fault_detail(uint8_t bit) const;  // FAULT_RAISED arg1
  void update_health(uint32_t now_us);
  void event(proto::EventCode code, proto::EventLevel level, int32_t arg0, int32_t arg1);
  uint32_t period_us() const;
  bool time_to_spare(uint32_t now_us) const;  // room before the tick for a command or a path sample
  bool moving() const;

  Board* board_ = nullptr;
  Params params_;
  FirmwareConfig config_;           // the loop's own settings (config.h), from params_
  ParamLoad param_load_ = ParamLoad::kBlank;
  uint16_t params_seen_ = 0;        // Params::generation() the controller has
  ResetCause reset_cause_ = ResetCause::kUnknown;
  uint32_t info_flags_ = 0;         // watchdog reset / parameters defaulted, until cleared

  Controller controller_;
  ControllerOutput out_{};
  Odometry odometry_;
  HingeCheck hinge_check_;
  DeviceHealth health_;
  RoboclawBus roboclaw_;
  ModbusEncoderProtocol modbus_;
  HingeEncoderBus encoders_;
  EncoderStepMonitor encoder_steps_;
  uint32_t encoder_cpr_ = 0;  // the enc_cpr encoder_steps_ counts in
  HeldPort host_port_;
  Link link_;

  LoopStats loop_;
  uint32_t next_tick_us_ = 0;
  uint32_t motion_end_us_ = 0;      // a timed set_motion stops at this time ...
  uint32_t motion_duration_ms_ = 0;  // ... if this is not 0 (its duration, for the event)
  bool chain_prepared_ = false;     // the controller walked the chain for this cycle's hinge readings
  WheelFit fit_{};                  // the odometry's fit of the readings the next cycle integrates
  bool fit_ready_ = false;          // fit_ holds them (made between cycles, both buses done)
  bool health_due_ = false;         // the Roboclaws' health not yet judged since the last cycle
  RobotState reported_state_ = RobotState::kBoot;
  uint32_t reported_faults_ = 0;
  bool scanned_present_ = false;  // the last finished Roboclaw scan found its controller
};

}  // namespace htetro
