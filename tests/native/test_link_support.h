// Test doubles for the host link tests: an instant byte port, a recording App, and a host-side
// frame codec written independently of link.cpp (so the tests check the link, not themselves).
#pragma once

#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include <deque>
#include <vector>

#include "app.h"
#include "crc.h"
#include "hal.h"
#include "link.h"
#include "protocol_gen.h"

namespace htetro {
namespace linktest {

using Bytes = std::vector<uint8_t>;

// A port whose RX holds whatever the test pushes and whose TX takes up to tx_room bytes.
class InstantPort final : public BytePort {
 public:
  void begin(uint32_t) override {}
  size_t available() const override { return rx.size(); }
  int read() override {
    if (rx.empty()) return -1;
    const uint8_t b = rx.front();
    rx.pop_front();
    return b;
  }
  size_t write(const uint8_t* data, size_t len) override {
    const size_t n = len < tx_room ? len : tx_room;
    tx.insert(tx.end(), data, data + n);
    if (tx_room != kUnlimited) tx_room -= n;
    return n;
  }
  size_t tx_free() const override { return tx_room; }
  bool tx_idle() const override { return true; }
  uint32_t rx_overruns() const override { return overruns; }
  // With in_place set, frames may be built in the port's own buffer (as on the Mega's UART).
  uint8_t* reserve_write(size_t len) override {
    if (!in_place || len > tx_room || len > sizeof staging) return nullptr;
    memset(staging, 0xA5, sizeof staging);  // what a ring holds from earlier frames: not zeros
    reserved = len;
    return staging;
  }
  void commit_write(size_t len) override {
    if (len != reserved) ++bad_commits;  // not what was reserved: another write came between
    reserved = 0;
    ++commits;
    write(staging, len);
  }

  void push(const Bytes& b) { rx.insert(rx.end(), b.begin(), b.end()); }

  enum : size_t { kUnlimited = 1u << 20 };
  std::deque<uint8_t> rx;
  Bytes tx;
  size_t tx_room = kUnlimited;
  uint32_t overruns = 0;
  bool in_place = false;
  uint8_t staging[256] = {};
  size_t reserved = 0;
  int commits = 0;
  int bad_commits = 0;
};

// Records what the link asked for; statuses are scripted.
class RecordingApp final : public App {
 public:
  Status set_shape(const float theta_rad[3]) override {
    ++shape_calls;
    for (int i = 0; i < 3; ++i) shape[i] = theta_rad[i];
    return shape_status;
  }
  Status set_motion(float v, float phi, float omega, uint32_t duration_ms) override {
    ++motion_calls;
    motion_duration_ms = duration_ms;
    motion[0] = v;
    motion[1] = phi;
    motion[2] = omega;
    return motion_status;
  }
  Status stop() override {
    ++stop_calls;
    return Status::kOk;
  }
  Status estop() override {
    ++estop_calls;
    return Status::kOk;
  }
  Status clear_fault() override {
    ++clear_calls;
    return Status::kOk;
  }
  void fill_hello(proto::Hello& out) override { out = hello; }
  void fill_telemetry(proto::Telemetry& out) override {
    out = telemetry;
    ++telemetry_fills;
  }
  void fill_heartbeat(proto::Heartbeat& out) override {
    out.state = telemetry.state;
    out.faults = telemetry.faults;
  }
  uint8_t param_count() const override { return kParams; }
  Status param_info(uint8_t index, proto::ParamInfo& out) override {
    if (index >= kParams) return Status::kNoSuchItem;
    out.type = static_cast<uint8_t>(proto::ParamType::kFloat);
    out.value = params[index];
    out.min_value = 0.0f;
    out.max_value = 10.0f;
    strncpy(out.name, "p", sizeof out.name);
    out.name[1] = static_cast<char>('0' + index);
    return Status::kOk;
  }
  Status param_get(uint8_t index, float* value, proto::ParamType* type) override {
    if (index >= kParams) return Status::kNoSuchItem;
    *value = params[index];
    *type = index == 2 ? proto::ParamType::kInt : proto::ParamType::kFloat;
    return Status::kOk;
  }
  Status param_set(uint8_t index, float value, float* in_force) override {
    ++param_set_calls;
    if (index >= kParams) return Status::kNoSuchItem;
    if (!(value >= 0.0f && value <= 10.0f)) return Status::kOutOfRange;
    params[index] = index == 2 ? static_cast<float>(static_cast<int>(value + 0.5f)) : value;
    *in_force = params[index];
    return Status::kOk;
  }
  Status param_save() override {
    ++save_calls;
    return Status::kOk;
  }
  Status param_load() override { return load_status; }
  Status param_reset() override { return Status::kOk; }

  enum : uint8_t { kParams = 3 };
  float params[kParams] = {1.0f, 2.0f, 3.0f};
  Status shape_status = Status::kOk;
  Status motion_status = Status::kOk;
  Status load_status = Status::kOk;
  int shape_calls = 0, motion_calls = 0, stop_calls = 0, estop_calls = 0, clear_calls = 0;
  int param_set_calls = 0, save_calls = 0, telemetry_fills = 0;
  float shape[3] = {};
  float motion[3] = {};
  uint32_t motion_duration_ms = 0;
  proto::Hello hello;
  proto::Telemetry telemetry;
};

// ------------------------------------------------------------------- host-side codec (independent)

inline Bytes cobs_encode(const Bytes& raw) {
  Bytes out;
  size_t code_at = 0;
  out.push_back(0);
  uint8_t code = 1;
  for (uint8_t b : raw) {
    if (b == 0) {
      out[code_at] = code;
      code_at = out.size();
      out.push_back(0);
      code = 1;
    } else {
      out.push_back(b);
      if (++code == 0xFF) {
        out[code_at] = code;
        code_at = out.size();
        out.push_back(0);
        code = 1;
      }
    }
  }
  out[code_at] = code;
  return out;
}

inline bool cobs_decode(const Bytes& enc, Bytes* raw) {
  raw->clear();
  size_t i = 0;
  while (i < enc.size()) {
    const uint8_t code = enc[i++];
    if (code == 0 || i + code - 1 > enc.size()) return false;
    for (uint8_t k = 1; k < code; ++k) raw->push_back(enc[i++]);
    if (code != 0xFF && i < enc.size()) raw->push_back(0);
  }
  return true;
}

// The frame check, bit by bit (not the firmware's table): CRC-16/GENIBUS, poly 0x1021, init and
// final XOR 0xFFFF. Its catalogue check value is pinned in test_crc.cpp.
inline uint16_t frame_crc(const uint8_t* data, size_t len) {
  uint16_t crc = 0xFFFF;
  for (size_t i = 0; i < len; ++i) {
    crc = static_cast<uint16_t>(crc ^ (data[i] << 8));
    for (int bit = 0; bit < 8; ++bit) {
      crc = (crc & 0x8000) ? static_cast<uint16_t>((crc << 1) ^ 0x1021) : static_cast<uint16_t>(crc << 1);
    }
  }
  return static_cast<uint16_t>(crc ^ 0xFFFF);
}

// A whole wire frame (with the 0x00) from seq, id and payload: length, seq, id, payload, CRC.
inline Bytes frame(uint8_t seq, uint8_t id, const Bytes& payload) {
  Bytes raw{static_cast<uint8_t>(payload.size()), seq, id};
  raw.insert(raw.end(), payload.begin(), payload.end());
  const uint16_t crc = frame_crc(raw.data(), raw.size());
  raw.push_back(static_cast<uint8_t>(crc >> 8));
  raw.push_back(static_cast<uint8_t>(crc));
  Bytes out = cobs_encode(raw);
  out.push_back(0);
  return out;
}

struct VecSink final : proto::Sink {
  Bytes bytes;
  void put(uint8_t b) override { bytes.push_back(b); }
};

template <class M>
Bytes frame_of(uint8_t seq, const M& msg) {
  VecSink s;
  encode(msg, s);
  return frame(seq, static_cast<uint8_t>(M::id()), s.bytes);
}

struct Frame {
  uint8_t seq = 0;
  uint8_t id = 0;
  Bytes payload;
};

// Splits what the firmware sent into frames; frames that fail COBS or CRC make the test fail.
inline std::vector<Frame> frames_in(const Bytes& wire, bool* all_good = nullptr) {
  std::vector<Frame> out;
  Bytes enc;
  bool good = true;
  for (uint8_t b : wire) {
    if (b != 0) {
      enc.push_back(b);
      continue;
    }
    if (enc.empty()) continue;  // an empty frame (a lone delimiter) is allowed and means nothing
    Bytes raw;
    if (!cobs_decode(enc, &raw) || raw.size() < 5 || raw[0] != raw.size() - 5 ||
        frame_crc(raw.data(), raw.size() - 2) !=
            static_cast<uint16_t>((raw[raw.size() - 2] << 8) | raw.back())) {
      good = false;
    } else {
      out.push_back(Frame{raw[1], raw[2], Bytes(raw.begin() + 3, raw.end() - 2)});
    }
    enc.clear();
  }
  if (all_good != nullptr) *all_good = good && enc.empty();
  return out;
}

template <class M>
bool as(const Frame& f, M* out) {
  return f.id == static_cast<uint8_t>(M::id()) && decode(f.payload.data(), f.payload.size(), *out);
}

// A link wired to a port and an app, with helpers to talk to it as a host would.
struct Rig {
  InstantPort port;
  RecordingApp app;
  Link link;
  uint32_t now_us = 1000;
  size_t consumed = 0;  // firmware frames already returned by take()

  Rig() { link.begin(port, app); }

  void pump(int passes = 4) {
    for (int i = 0; i < passes; ++i) {
      link.poll(now_us);
      now_us += 100;
    }
  }
  // Sends bytes and polls until the link has taken them all (one frame per poll).
  void send(const Bytes& b) {
    port.push(b);
    for (int i = 0; i < 4096 && !port.rx.empty(); ++i) {
      link.poll(now_us);
      now_us += 100;
    }
    pump(2);
  }
  // Frames the firmware sent since the last take().
  std::vector<Frame> take() {
    std::vector<Frame> all = frames_in(port.tx);
    std::vector<Frame> fresh(all.begin() + static_cast<long>(consumed), all.end());
    consumed = all.size();
    return fresh;
  }
};

}  // namespace linktest
}  // namespace htetro
