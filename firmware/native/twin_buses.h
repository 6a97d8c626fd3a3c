// The twin's bus peers in C++: eight Roboclaws in packet-serial multi-unit mode and three Modbus
// RTU hinge encoders, byte for byte, the same behaviour as the readable reference in Python
// (host/htetro/sim/roboclaw.py and encoders.py), operation for operation in double precision, so a
// run gives the same bytes at the same times for a seed (tests/python/test_sim_twin_native.py
// compares the bus captures of both).
//
// Outside the portable core: heap and the standard library are fine here.
#pragma once

#include <stddef.h>
#include <stdint.h>

#include <string>
#include <vector>

namespace htetro {
namespace sim {

// Where an emulator's answer goes: the bytes start on the wire at start_s (or when the line is free).
class ReplySink {
 public:
  virtual void reply(uint8_t port, const uint8_t* data, size_t len, double start_s) = 0;

 protected:
  ~ReplySink() = default;
};

struct RoboclawBusConfig {
  uint8_t first_address;
  uint8_t count;              // 1..8
  double reply_latency_s;
  double gap_discard_s;       // a pause longer than this inside a packet discards it
  double top_qpps;
  double accel_qpps_s2;
  double noise_qpps;          // speed noise std per plant step (0 = none)
  double time_constant_s;
  double battery_v;
  std::string version;
  // roboclaw.py's health model (plant keys of the same names)
  double battery_drain_v_per_s;
  double rc_error_address;     // 0: none
  double rc_error_bits;
  double rc_error_at_s;
  int stall_index;             // flat (controller * 2 + channel) of the wheel_stall motor, -1 none
  double stall_at_s;
  double free_current_a;
  double stall_current_a;
  double ambient_c;
  double heat_c_per_a2;
  double thermal_tau_s;
  double ispeed_step_qpps;     // command 79's quantum, 0: rounded to a count
};

class RoboclawBus {
 public:
  static constexpr uint8_t kMaxControllers = 8;
  static constexpr uint8_t kPort = 1;

  RoboclawBus(const RoboclawBusConfig& cfg, ReplySink& sink);

  void feed(const uint8_t* data, const double* times_s, size_t n);
  // Failsafe timeouts at t; true when a motor is commanded or turning (then step() must run).
  bool prepare_step(double t_s);
  // Velocity loops over dt; noise (count * 2 values, already scaled: the speed noise) or null.
  void step(double dt_s, const double* noise);

  double* speeds() { return speed_qpps_; }   // [controller][channel], what the encoders see
  double* counts() { return counts_; }
  const double* commanded() const { return cmd_qpps_; }
  uint32_t silent_mask = 0;                 // bit i: controller i is unplugged (fault injection)
  bool baud_mismatch = false;
  uint32_t bad_packets = 0;
  uint32_t ok_packets = 0;
  // Control cycles seen (roboclaw.py speed_cycles): a command 37 to a controller that already had one
  // since the last mark starts the next.
  uint32_t speed_cycles = 0;

 private:
  struct Controller {
    double timeout_s = 0.0;
    double last_packet_s = 0.0;
    bool failsafe_tripped = false;
    uint32_t pid[2][4];   // P, I, D, QPPS per channel
    uint32_t packets_ok = 0;
  };

  bool is_listener(uint8_t address) const;
  void header_byte(uint8_t byte, double t_s);
  void write_packet(const uint8_t* packet, size_t len, double t_s);
  void touch(uint8_t index, double t_s);
  void write(uint8_t index, uint8_t cmd, const uint8_t* data);
  void read(uint8_t index, uint8_t cmd, double t_s);
  void send_read(uint8_t index, uint8_t cmd, const uint8_t* data, size_t len, double t_s);
  double battery_v(double t_s) const;
  void currents_a(uint8_t index, double out[2]) const;
  void heat(double t_s);
  void pwms(uint8_t index, int64_t out[2]) const;
  uint8_t* status(uint8_t* p, uint8_t index, double t_s, const int64_t speeds[2], const uint32_t counts[2]) const;

  RoboclawBusConfig cfg_;
  ReplySink& sink_;
  Controller controllers_[kMaxControllers];
  double speed_qpps_[kMaxControllers * 2] = {};
  double counts_[kMaxControllers * 2] = {};
  double cmd_qpps_[kMaxControllers * 2] = {};
  double temp_c_[kMaxControllers] = {};
  double average_qpps_[kMaxControllers * 2] = {};  // command 108
  double heat_t_s_ = 0.0;
  double now_s_ = 0.0;  // the plant step's time (prepare_step), for the stall
  uint8_t buf_[32];
  size_t buf_len_ = 0;
  size_t need_ = 0;
  uint32_t speeds_mask_ = 0;
  double last_byte_s_ = -1.0;
  double alpha_dt_ = -1.0;
  double alpha_ = 1.0;
};

struct EncoderBusConfig {
  uint32_t baud;
  uint8_t addresses[3];
  uint16_t register_address;
  uint32_t counts_per_rev;
  double resolution_deg;
  int32_t zero_counts[3];
  int32_t direction[3];
  double reply_latency_s;
};

class EncoderBus {
 public:
  static constexpr size_t kRequestBytes = 8;
  static constexpr uint8_t kPort = 2;

  EncoderBus(const EncoderBusConfig& cfg, ReplySink& sink);

  void feed(const uint8_t* data, const double* times_s, size_t n);
  int32_t counts(uint8_t hinge) const;

  double theta_rad[3] = {0.0, 0.0, 0.0};  // the hinges' true angles now (set by the plant)
  uint32_t silent_mask = 0;               // bit j: encoder of hinge j unplugged
  bool baud_mismatch = false;
  uint32_t requests_ok = 0;
  uint32_t bad_frames = 0;

 private:
  void answer(const uint8_t* frame, double t_s);
  void send(const uint8_t* frame, size_t len, double t_s);

  EncoderBusConfig cfg_;
  ReplySink& sink_;
  double char_s_;
  double frame_gap_s_;
  double reply_after_s_;
  uint8_t buf_[kRequestBytes];
  size_t buf_len_ = 0;
  double last_byte_s_ = -1.0;
};

}  // namespace sim
}  // namespace htetro
