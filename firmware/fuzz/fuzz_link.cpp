// libFuzzer target: arbitrary bytes from the host into the firmware's Link.
// Oracle beyond "no crash, no sanitizer report": every byte the link sends is part of a well-formed
// frame (COBS, length byte, CRC, a known firmware message id, the exact payload length of that message).
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>

#include "app.h"
#include "board_limits.h"
#include "crc.h"
#include "link.h"
#include "protocol_gen.h"

using namespace htetro;

namespace {

class FuzzPort final : public BytePort {
 public:
  const uint8_t* data = nullptr;
  size_t len = 0;
  size_t pos = 0;
  static constexpr size_t kTxRing = board::kHostTxBytes - 1;  // the Mega's host TX ring holds this
  size_t tx_room = kTxRing;
  uint8_t frame[512];
  size_t frame_len = 0;

  void begin(uint32_t) override {}
  size_t available() const override { return len - pos; }
  int read() override { return pos < len ? data[pos++] : -1; }
  size_t write(const uint8_t* d, size_t n) override {
    const size_t k = n < tx_room ? n : tx_room;
    for (size_t i = 0; i < k; ++i) check_byte(d[i]);
    tx_room -= k;
    return k;
  }
  size_t tx_free() const override { return tx_room; }
  bool tx_idle() const override { return tx_room == kTxRing; }
  uint32_t rx_overruns() const override { return 0; }
  void drain() { tx_room = kTxRing; }

 private:
  void check_byte(uint8_t b) {
    if (b != 0) {
      if (frame_len >= sizeof frame) abort();  // the firmware sent an endless frame
      frame[frame_len++] = b;
      return;
    }
    if (frame_len > 0) check_frame();  // a lone delimiter is allowed (sent at boot)
    frame_len = 0;
  }
  void check_frame() {
    uint8_t raw[512];
    size_t out = 0;
    size_t in = 0;
    while (in < frame_len) {
      const uint8_t code = frame[in++];
      if (in + code - 1 > frame_len) abort();
      for (uint8_t k = 1; k < code; ++k) raw[out++] = frame[in++];
      if (code != 0xFF && in < frame_len) raw[out++] = 0;
    }
    const size_t overhead = proto::kFrameHeaderBytes + proto::kFrameCrcBytes;
    if (out < overhead) abort();
    const uint16_t crc = static_cast<uint16_t>((raw[out - 2] << 8) | raw[out - 1]);
    const uint16_t want = static_cast<uint16_t>(crc16_1021(proto::kFrameCrcInit, raw, out - 2) ^
                                                proto::kFrameCrcXorOut);
    if (want != crc || raw[0] != out - overhead) abort();
    const uint8_t id = raw[2];
    size_t expected = 0;
    const bool known = proto::with_message_type(id, [&](auto& m) { expected = m.kPayloadBytes; });
    if (!known || !(id & proto::kFromFirmwareBit) || expected != out - overhead) abort();
  }
};

// An App whose answers depend on the input, so every reply path is reached.
class FuzzApp final : public App {
 public:
  uint8_t mood = 0;
  Status pick() { return static_cast<Status>(mood++ % 9); }
  Status set_shape(const float*) override { return pick(); }
  Status set_motion(float, float, float, uint32_t) override { return pick(); }
  Status stop() override { return pick(); }
  Status estop() override { return Status::kOk; }
  Status clear_fault() override { return pick(); }
  void fill_hello(proto::Hello&) override {}
  void fill_telemetry(proto::Telemetry& t) override { t.cycle = mood; }
  void fill_heartbeat(proto::Heartbeat&) override {}
  uint8_t param_count() const override { return 5; }
  Status param_info(uint8_t index, proto::ParamInfo& out) override {
    if (index >= 5) return Status::kNoSuchItem;
    out.name[0] = 'x';
    return Status::kOk;
  }
  Status param_get(uint8_t index, float* v, proto::ParamType* t) override {
    if (index >= 5) return Status::kNoSuchItem;
    *v = 1.0f;
    *t = proto::ParamType::kFloat;
    return Status::kOk;
  }
  Status param_set(uint8_t index, float v, float* in_force) override {
    if (index >= 5) return Status::kNoSuchItem;
    *in_force = v;
    return pick();
  }
  Status param_save() override { return pick(); }
  Status param_load() override { return pick(); }
  Status param_reset() override { return pick(); }
};

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  FuzzPort port;
  FuzzApp app;
  Link link;
  port.data = data;
  port.len = size;
  link.begin(port, app);
  link.set_heartbeat_period_us(size > 0 ? data[0] * 1000u : 0u);
  uint32_t now_us = 0;
  for (size_t pass = 0; pass < 2 * size + 16; ++pass) {
    link.poll(now_us);
    if (pass % 7 == 0) link.on_control_cycle(now_us);
    if (pass % 3 == 0) port.drain();  // the UART empties now and then
    if (pass % 11 == 0) {
      link.send_event(proto::EventCode::kSettled, proto::EventLevel::kInfo, 1, 2, now_us);
    }
    now_us += 997;
  }
  return 0;
}
