// The bus peers of the twin; every branch follows host/htetro/sim/roboclaw.py and encoders.py.
#include "twin_buses.h"

#include <math.h>
#include <string.h>

#include "crc.h"

namespace htetro {
namespace sim {

namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kRadToDeg = 180.0 / kPi;       // what Python's math.degrees multiplies by
constexpr double kGapMarginS = 1e-8;            // as encoders.py: far above ns rounding, below any gap
constexpr double kTimeoutStepS = 0.1;           // command 14: the timeout in tenths of a second
constexpr uint8_t kAck = 0xFF;
constexpr double kFixedSilenceS = 0.00175;     // encoders.py FIXED_SILENCE_S
constexpr uint32_t kFixedSilenceAboveBaud = 19200;
constexpr uint16_t kMaxReadQuantity = 125;     // encoders.py MAX_READ_QUANTITY
constexpr double kRawSpeedStepQpps = 300.0;  // roboclaw.py RAW_SPEED_STEP_QPPS
constexpr double kAverageSpeedTauS = 1.0;    // roboclaw.py AVERAGE_SPEED_TAU_S
constexpr uint8_t kBufferEmpty = 0x80;       // roboclaw.py BUFFER_EMPTY
constexpr size_t kVersionMaxBytes = 48;      // roboclaw.py VERSION_MAX_BYTES

// Python's round(): to nearest, ties to even (the default FP rounding mode).
int64_t round_even(double x) { return static_cast<int64_t>(nearbyint(x)); }

int32_t be_i32(const uint8_t* p) {
  return static_cast<int32_t>(static_cast<uint32_t>(p[0]) << 24 | static_cast<uint32_t>(p[1]) << 16 |
                              static_cast<uint32_t>(p[2]) << 8 | p[3]);
}
uint32_t be_u32(const uint8_t* p) { return static_cast<uint32_t>(be_i32(p)); }

uint8_t* put_u32(uint8_t* p, uint32_t v) {
  p[0] = static_cast<uint8_t>(v >> 24);
  p[1] = static_cast<uint8_t>(v >> 16);
  p[2] = static_cast<uint8_t>(v >> 8);
  p[3] = static_cast<uint8_t>(v);
  return p + 4;
}
uint8_t* put_u16(uint8_t* p, uint16_t v) {
  p[0] = static_cast<uint8_t>(v >> 8);
  p[1] = static_cast<uint8_t>(v);
  return p + 2;
}

// Data bytes of a write command between (address, command) and the CRC; -1: not a write command.
int write_data_bytes(uint8_t cmd) {
  switch (cmd) {
    case 35: case 36: return 4;
    case 37: case 38: case 39: return 8;
    case 40: return 12;
    case 14: return 1;
    case 20: return 0;
    case 28: case 29: return 16;
    default: return -1;
  }
}

bool is_read_command(uint8_t cmd) {
  switch (cmd) {
    case 15: case 16: case 17: case 18: case 19: case 21: case 24: case 25: case 30: case 31: case 47:
    case 48: case 49: case 55: case 56: case 73: case 78: case 79: case 82: case 90: case 108:
      return true;
    default:
      return false;
  }
}

double clamp(double x, double lo, double hi) { return x < lo ? lo : x > hi ? hi : x; }

}  // namespace

// ---------------------------------------------------------------- Roboclaws

RoboclawBus::RoboclawBus(const RoboclawBusConfig& cfg, ReplySink& sink) : cfg_(cfg), sink_(sink) {
  if (cfg_.count > kMaxControllers) cfg_.count = kMaxControllers;
  for (double& t : temp_c_) t = cfg_.ambient_c;
  for (Controller& c : controllers_) {
    for (auto& ch : c.pid) {
      ch[0] = 0x00010000u;
      ch[1] = 0x00008000u;
      ch[2] = 0x00004000u;
      ch[3] = 7706u;
    }
  }
}

bool RoboclawBus::is_listener(uint8_t address) const {
  if (address < cfg_.first_address || address >= cfg_.first_address + cfg_.count) return false;
  return (silent_mask >> (address - cfg_.first_address) & 1u) == 0;
}

void RoboclawBus::feed(const uint8_t* data, const double* times_s, size_t n) {
  if (baud_mismatch) return;  // framing errors: nothing the controllers could decode
  const double gap = cfg_.gap_discard_s;
  for (size_t k = 0; k < n; ++k) {
    const double t = times_s[k];
    if (buf_len_ > 0 && t - last_byte_s_ > gap) {
      buf_len_ = 0;
      need_ = 0;
    }
    last_byte_s_ = t;
    if (buf_len_ < 2) {
      header_byte(data[k], t);
      continue;
    }
    buf_[buf_len_++] = data[k];
    if (buf_len_ == need_) {
      const size_t len = buf_len_;
      buf_len_ = 0;
      need_ = 0;
      write_packet(buf_, len, t);
    }
  }
}

void RoboclawBus::header_byte(uint8_t byte, double t_s) {
  if (buf_len_ == 0) {
    if (is_listener(byte)) buf_[buf_len_++] = byte;
    return;
  }
  if (is_read_command(byte)) {
    const uint8_t index = static_cast<uint8_t>(buf_[0] - cfg_.first_address);
    buf_len_ = 0;
    touch(index, t_s);
    read(index, byte, t_s);
    return;
  }
  const int data_len = write_data_bytes(byte);
  if (data_len < 0) {
    buf_len_ = 0;
    ++bad_packets;
    return;
  }
  buf_[buf_len_++] = byte;
  need_ = 4u + static_cast<size_t>(data_len);
}

void RoboclawBus::write_packet(const uint8_t* packet, size_t len, double t_s) {
  const uint16_t sent = static_cast<uint16_t>(packet[len - 2] << 8 | packet[len - 1]);
  if (crc16_xmodem(packet, len - 2) != sent) {
    ++bad_packets;  // silence: the host finds out by its timeout
    return;
  }
  const uint8_t index = static_cast<uint8_t>(packet[0] - cfg_.first_address);
  touch(index, t_s);
  write(index, packet[1], packet + 2);
  const uint8_t ack = kAck;
  sink_.reply(kPort, &ack, 1, t_s + cfg_.reply_latency_s);
}

void RoboclawBus::touch(uint8_t index, double t_s) {
  Controller& c = controllers_[index];
  c.last_packet_s = t_s;
  c.failsafe_tripped = false;
  ++c.packets_ok;
  ++ok_packets;
}

void RoboclawBus::write(uint8_t index, uint8_t cmd, const uint8_t* data) {
  double* cmd_qpps = cmd_qpps_ + 2 * index;
  switch (cmd) {
    case 35: cmd_qpps[0] = be_i32(data); break;
    case 36: cmd_qpps[1] = be_i32(data); break;
    case 37: {
      cmd_qpps[0] = be_i32(data);
      cmd_qpps[1] = be_i32(data + 4);
      const uint32_t bit = 1u << index;
      if (speeds_mask_ == 0 || (speeds_mask_ & bit) != 0) {
        ++speed_cycles;
        speeds_mask_ = 0;
      }
      speeds_mask_ |= bit;
      break;
    }
    case 38: case 39: cmd_qpps[cmd - 38] = be_i32(data + 4); break;  // (accel, speed)
    case 40:
      cmd_qpps[0] = be_i32(data + 4);
      cmd_qpps[1] = be_i32(data + 8);
      break;
    case 14: controllers_[index].timeout_s = static_cast<double>(data[0]) * kTimeoutStepS; break;
    case 20:
      counts_[2 * index] = 0.0;
      counts_[2 * index + 1] = 0.0;
      break;
    case 28: case 29: {  // D, P, I, QPPS on the wire; kept as P, I, D, QPPS
      uint32_t* pid = controllers_[index].pid[cmd - 28];
      pid[0] = be_u32(data + 4);
      pid[1] = be_u32(data + 8);
      pid[2] = be_u32(data);
      pid[3] = be_u32(data + 12);
      break;
    }
    default: break;
  }
}

void RoboclawBus::read(uint8_t index, uint8_t cmd, double t_s) {
  const double* speed = speed_qpps_ + 2 * index;
  const int64_t speeds[2] = {round_even(speed[0]), round_even(speed[1])};
  uint8_t data[64];
  uint8_t* p = data;
  if (cmd == 79) {  // the firmware's every-cycle read first
    const double step = cfg_.ispeed_step_qpps;
    int64_t out[2] = {speeds[0], speeds[1]};
    if (step > 0.0) {  // roboclaw.py: pulses in the last 1/300 s, times 300
      for (int ch = 0; ch < 2; ++ch) {
        out[ch] = static_cast<int64_t>(step * static_cast<double>(round_even(speed[ch] / step)));
      }
    }
    p = put_u32(p, static_cast<uint32_t>(out[0]));
    p = put_u32(p, static_cast<uint32_t>(out[1]));
    send_read(index, cmd, data, static_cast<size_t>(p - data), t_s);
    return;
  }
  const double* count = counts_ + 2 * index;
  const uint32_t counts[2] = {static_cast<uint32_t>(round_even(count[0]) & 0xFFFFFFFF),
                              static_cast<uint32_t>(round_even(count[1]) & 0xFFFFFFFF)};
  switch (cmd) {
    case 16: case 17: {
      const int ch = cmd - 16;
      p = put_u32(p, counts[ch]);
      *p++ = speeds[ch] < 0 ? 0x02 : 0x00;  // bit 1: direction backwards
      break;
    }
    case 18: case 19: {
      const int ch = cmd - 18;
      p = put_u32(p, static_cast<uint32_t>(speeds[ch]));  // signed, then the direction byte
      *p++ = speeds[ch] < 0 ? 1 : 0;
      break;
    }
    case 78:
      p = put_u32(p, counts[0]);
      p = put_u32(p, counts[1]);
      break;
    case 24: p = put_u16(p, static_cast<uint16_t>(round_even(battery_v(t_s) * 10))); break;
    case 49: {
      double amps[2];
      currents_a(index, amps);
      for (int ch = 0; ch < 2; ++ch) {
        const int64_t ma10 = round_even(amps[ch] * 100);
        p = put_u16(p, static_cast<uint16_t>(ma10 < 32767 ? ma10 : 32767));
      }
      break;
    }
    case 82: {
      const int64_t dc = round_even(temp_c_[index] * 10);
      p = put_u16(p, static_cast<uint16_t>(dc < 0 ? 0 : (dc > 65535 ? 65535 : dc)));
      break;
    }
    case 90: {
      const bool errored = cfg_.first_address + index == cfg_.rc_error_address && t_s >= cfg_.rc_error_at_s;
      p = put_u32(p, errored ? static_cast<uint32_t>(cfg_.rc_error_bits) : 0u);
      break;
    }
    case 21: {
      const size_t keep = kVersionMaxBytes - 2;
      const size_t n = cfg_.version.size() < keep ? cfg_.version.size() : keep;
      memcpy(p, cfg_.version.data(), n);
      p += n;
      *p++ = '\n';
      *p++ = 0;
      break;
    }
    case 15: *p++ = static_cast<uint8_t>(round_even(controllers_[index].timeout_s * 10)); break;
    case 25: p = put_u16(p, static_cast<uint16_t>(round_even(battery_v(t_s) * 10))); break;
    case 30: case 31: {
      const int ch = cmd - 30;
      const int64_t raw = static_cast<int64_t>(kRawSpeedStepQpps) * round_even(speed[ch] / kRawSpeedStepQpps);
      p = put_u32(p, static_cast<uint32_t>(raw));
      *p++ = raw < 0 ? 1 : 0;
      break;
    }
    case 47:
      *p++ = kBufferEmpty;
      *p++ = kBufferEmpty;
      break;
    case 48: {
      int64_t pwm[2];
      pwms(index, pwm);
      p = put_u16(p, static_cast<uint16_t>(pwm[0]));
      p = put_u16(p, static_cast<uint16_t>(pwm[1]));
      break;
    }
    case 108:
      p = put_u32(p, static_cast<uint32_t>(round_even(average_qpps_[2 * index])));
      p = put_u32(p, static_cast<uint32_t>(round_even(average_qpps_[2 * index + 1])));
      break;
    case 73: p = status(p, index, t_s, speeds, counts); break;
    default: {  // 55, 56: P, I, D, QPPS
      const uint32_t* pid = controllers_[index].pid[cmd - 55];
      for (int k = 0; k < 4; ++k) p = put_u32(p, pid[k]);
      break;
    }
  }
  send_read(index, cmd, data, static_cast<size_t>(p - data), t_s);
}

void RoboclawBus::send_read(uint8_t index, uint8_t cmd, const uint8_t* data, size_t len, double t_s) {
  const uint8_t head[2] = {static_cast<uint8_t>(cfg_.first_address + index), cmd};
  const uint16_t crc = crc16_1021(crc16_1021(kCrcXmodemInit, head, 2), data, len);
  uint8_t out[72];
  memcpy(out, data, len);
  put_u16(out + len, crc);
  sink_.reply(kPort, out, len + 2, t_s + cfg_.reply_latency_s);
}

// Command 73 in the order roboclaw.py _status() packs it.
uint8_t* RoboclawBus::status(uint8_t* p, uint8_t index, double t_s, const int64_t speeds[2],
                             const uint32_t counts[2]) const {
  const bool errored = cfg_.first_address + index == cfg_.rc_error_address && t_s >= cfg_.rc_error_at_s;
  const int64_t dc = round_even(temp_c_[index] * 10);
  const uint16_t temp = static_cast<uint16_t>(dc < 0 ? 0 : (dc > 65535 ? 65535 : dc));
  const uint16_t battery = static_cast<uint16_t>(round_even(battery_v(t_s) * 10));
  double amps[2];
  currents_a(index, amps);
  int64_t pwm[2];
  pwms(index, pwm);
  p = put_u32(p, static_cast<uint32_t>(round_even(t_s * 1000) & 0xFFFFFFFF));
  p = put_u32(p, errored ? static_cast<uint32_t>(cfg_.rc_error_bits) : 0u);
  p = put_u16(p, temp);
  p = put_u16(p, temp);
  p = put_u16(p, battery);
  p = put_u16(p, battery);
  p = put_u16(p, static_cast<uint16_t>(pwm[0]));
  p = put_u16(p, static_cast<uint16_t>(pwm[1]));
  for (int ch = 0; ch < 2; ++ch) {
    const int64_t ma10 = round_even(amps[ch] * 100);
    p = put_u16(p, static_cast<uint16_t>(ma10 < 32767 ? ma10 : 32767));
  }
  p = put_u32(p, counts[0]);
  p = put_u32(p, counts[1]);
  int64_t setpoint[2];
  for (int ch = 0; ch < 2; ++ch) {
    setpoint[ch] = round_even(cmd_qpps_[2 * index + ch]);
    p = put_u32(p, static_cast<uint32_t>(setpoint[ch]));
  }
  p = put_u32(p, static_cast<uint32_t>(speeds[0]));
  p = put_u32(p, static_cast<uint32_t>(speeds[1]));
  for (int ch = 0; ch < 2; ++ch) {
    const int64_t e = setpoint[ch] > speeds[ch] ? setpoint[ch] - speeds[ch] : speeds[ch] - setpoint[ch];
    p = put_u16(p, static_cast<uint16_t>(e < 65535 ? e : 65535));
  }
  p = put_u16(p, 0);
  p = put_u16(p, 0);
  return p;
}

void RoboclawBus::pwms(uint8_t index, int64_t out[2]) const {
  const double top = cfg_.top_qpps;
  for (int ch = 0; ch < 2; ++ch) {
    const double s = speed_qpps_[2 * index + ch];
    const double target = clamp(cmd_qpps_[2 * index + ch], -top, top);
    const double duty = clamp((s + 4.0 * (target - s)) / top, -1.0, 1.0);
    out[ch] = round_even(duty * 32767);
  }
}

double RoboclawBus::battery_v(double t_s) const {
  const double v = cfg_.battery_v - cfg_.battery_drain_v_per_s * t_s;
  return v > 0.0 ? v : 0.0;
}

void RoboclawBus::currents_a(uint8_t index, double out[2]) const {
  const double top = cfg_.top_qpps;
  for (int ch = 0; ch < 2; ++ch) {
    const double s = speed_qpps_[2 * index + ch];
    const double target = clamp(cmd_qpps_[2 * index + ch], -top, top);
    const double err = fabs(target - s) * 4.0 / top;
    out[ch] = cfg_.free_current_a * fabs(s) / top + cfg_.stall_current_a * (err < 1.0 ? err : 1.0);
  }
}

void RoboclawBus::heat(double t_s) {
  const double elapsed = t_s - heat_t_s_;
  heat_t_s_ = t_s;
  if (elapsed <= 0.0) return;
  const double k = 1.0 - exp(-elapsed / cfg_.thermal_tau_s);
  const double k_avg = 1.0 - exp(-elapsed / kAverageSpeedTauS);
  for (uint8_t i = 0; i < cfg_.count; ++i) {
    double a[2];
    currents_a(i, a);
    const double target = cfg_.ambient_c + cfg_.heat_c_per_a2 * (a[0] * a[0] + a[1] * a[1]);
    temp_c_[i] = temp_c_[i] + (target - temp_c_[i]) * k;
    for (int ch = 0; ch < 2; ++ch) {
      const double avg = average_qpps_[2 * i + ch];
      average_qpps_[2 * i + ch] = avg + (speed_qpps_[2 * i + ch] - avg) * k_avg;
    }
  }
}

bool RoboclawBus::prepare_step(double t_s) {
  heat(t_s);
  now_s_ = t_s;
  bool any = false;
  for (uint8_t i = 0; i < cfg_.count; ++i) {
    Controller& c = controllers_[i];
    if (c.timeout_s > 0.0 && !c.failsafe_tripped && t_s - c.last_packet_s > c.timeout_s) {
      c.failsafe_tripped = true;
      cmd_qpps_[2 * i] = 0.0;
      cmd_qpps_[2 * i + 1] = 0.0;
    }
  }
  for (uint8_t k = 0; k < 2 * cfg_.count; ++k) {
    // numpy's any(): NaN counts as set, -0.0 does not
    if (cmd_qpps_[k] != 0.0 || speed_qpps_[k] != 0.0) any = true;
  }
  return any;
}

void RoboclawBus::step(double dt_s, const double* noise) {
  if (dt_s != alpha_dt_) {
    const double tau = cfg_.time_constant_s;
    alpha_ = tau <= 0.0 ? 1.0 : 1.0 - exp(-dt_s / tau);
    alpha_dt_ = dt_s;
  }
  const double top = cfg_.top_qpps;
  const double step_max = cfg_.accel_qpps_s2 * dt_s;
  const double noise_std = cfg_.noise_qpps;
  const double half_dt = 0.5 * dt_s;
  for (uint8_t k = 0; k < 2 * cfg_.count; ++k) {
    const double target = clamp(cmd_qpps_[k], -top, top);
    const double s = speed_qpps_[k];
    const double dv = (target - s) * alpha_;
    double v = s + clamp(dv, -step_max, step_max);
    if (noise != nullptr) v = target == 0.0 && fabs(v) < noise_std ? 0.0 : v + noise[k];
    v = clamp(v, -top, top);
    if (static_cast<int>(k) == cfg_.stall_index && now_s_ >= cfg_.stall_at_s) v = 0.0;  // jammed
    counts_[k] = counts_[k] + (s + v) * half_dt;
    speed_qpps_[k] = v;
  }
}

// ---------------------------------------------------------------- hinge encoders

EncoderBus::EncoderBus(const EncoderBusConfig& cfg, ReplySink& sink)
    : cfg_(cfg), sink_(sink), char_s_(10.0 / cfg.baud), frame_gap_s_(3.5 * char_s_) {
  // encoders.py: the slave's own wait before it answers (the silence; 1.75 ms above 19200 baud)
  const double silence_s = cfg.baud > kFixedSilenceAboveBaud ? kFixedSilenceS : frame_gap_s_;
  reply_after_s_ = silence_s > cfg.reply_latency_s ? silence_s : cfg.reply_latency_s;
}

int32_t EncoderBus::counts(uint8_t hinge) const {
  double deg = theta_rad[hinge] * kRadToDeg;
  const double res = cfg_.resolution_deg;
  if (res > 0.0) deg = floor(deg / res + 0.5) * res;
  const int64_t raw = round_even(deg * cfg_.counts_per_rev / 360.0);
  const int64_t cpr = cfg_.counts_per_rev;
  const int64_t signed_counts = cfg_.zero_counts[hinge] + cfg_.direction[hinge] * raw;
  return static_cast<int32_t>((signed_counts % cpr + cpr) % cpr);
}

void EncoderBus::feed(const uint8_t* data, const double* times_s, size_t n) {
  if (baud_mismatch) return;
  if (buf_len_ == 0 && n == kRequestBytes) {
    // One whole request back to back: no room for a frame gap between two of its bytes.
    const double t = times_s[n - 1];
    if (t - times_s[0] < static_cast<double>(n - 1) * char_s_ + frame_gap_s_ - kGapMarginS) {
      last_byte_s_ = t;
      answer(data, t);
      return;
    }
  }
  for (size_t k = 0; k < n; ++k) {
    const double t = times_s[k];
    // The byte's start bit came one character before its stop bit finished at t.
    if (buf_len_ > 0 && (t - char_s_) - last_byte_s_ >= frame_gap_s_) {
      ++bad_frames;
      buf_len_ = 0;
    }
    last_byte_s_ = t;
    buf_[buf_len_++] = data[k];
    if (buf_len_ == kRequestBytes) {
      buf_len_ = 0;
      answer(buf_, t);
    }
  }
}

void EncoderBus::answer(const uint8_t* frame, double t_s) {
  const uint16_t sent = static_cast<uint16_t>(frame[6] | frame[7] << 8);
  if (crc16_modbus(frame, kRequestBytes - 2) != sent) {
    ++bad_frames;
    return;
  }
  const uint8_t addr = frame[0];
  const uint8_t func = frame[1];
  int hinge = -1;
  for (int j = 0; j < 3; ++j) {
    if (cfg_.addresses[j] == addr) {
      hinge = j;
      break;
    }
  }
  if (hinge < 0 || (silent_mask >> hinge & 1u)) return;  // another slave's, or unplugged: no answer
  const uint16_t reg = static_cast<uint16_t>(frame[2] << 8 | frame[3]);
  const uint16_t count = static_cast<uint16_t>(frame[4] << 8 | frame[5]);
  const double at = t_s + reply_after_s_;
  if (func != 0x03) {
    const uint8_t out[3] = {addr, static_cast<uint8_t>(func | 0x80), 0x01};
    send(out, 3, at);
  } else if (count < 1 || count > kMaxReadQuantity) {
    const uint8_t out[3] = {addr, 0x83, 0x03};
    send(out, 3, at);
  } else if (reg != cfg_.register_address || count != 1) {
    const uint8_t out[3] = {addr, 0x83, 0x02};
    send(out, 3, at);
  } else {
    ++requests_ok;
    const int32_t value = counts(static_cast<uint8_t>(hinge));
    const uint8_t out[5] = {addr, 0x03, 0x02, static_cast<uint8_t>(value >> 8), static_cast<uint8_t>(value)};
    send(out, 5, at);
  }
}

void EncoderBus::send(const uint8_t* frame, size_t len, double t_s) {
  uint8_t out[16];
  memcpy(out, frame, len);
  const uint16_t crc = crc16_modbus(frame, len);
  out[len] = static_cast<uint8_t>(crc);
  out[len + 1] = static_cast<uint8_t>(crc >> 8);
  sink_.reply(kPort, out, len + 2, t_s);
}

}  // namespace sim
}  // namespace htetro
