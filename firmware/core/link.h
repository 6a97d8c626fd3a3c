// The host link: COBS framing with a length byte and a CRC-16/GENIBUS, sequence numbers, ack/nack, duplicate
// suppression and dispatch of the messages of protocol/htetro.json into an App.
//
//   Link link;
//   link.begin(board.port(PortId::kHost), app);     // queues the boot hello
//   for (;;) { link.poll(now_us); ... if (cycle ran) link.on_control_cycle(now_us); }
//
// Frame on the wire: COBS(length, seq, msg_id, payload..., crc_hi, crc_lo) 0x00 (protocol/README.md).
// Nothing blocks: received bytes are taken only while the TX ring has room for the largest reply,
// so a command is never executed without its answer; reports that do not fit are dropped and counted.
// Static memory: an RX buffer of one encoded frame (206 bytes), a 256-byte TX ring, 4 queued events; a
// frame is built on the stack (<= 207 bytes) and copied into the ring whole.
#pragma once

#include <stddef.h>
#include <stdint.h>

#include "app.h"
#include "hal.h"
#include "protocol_gen.h"

namespace htetro {

struct LinkStats {
  uint32_t rx_frames = 0;      // frames with a good CRC
  uint32_t rx_errors = 0;      // frames dropped: COBS error, CRC error, too short, oversize
  uint32_t rx_oversize = 0;    // of which longer than the RX buffer
  uint32_t rx_duplicates = 0;  // retransmissions answered again, not executed
  uint32_t tx_frames = 0;      // frames queued for the host
  uint32_t tx_dropped = 0;     // reports not sent for lack of TX room
  uint32_t acks = 0;
  uint32_t nacks = 0;
};

class Link {
 public:
  // Sizes in bytes. The RX buffer holds one encoded frame without its delimiter.
  static constexpr size_t kRxCapacity = proto::kMaxEncodedFrame - 1;
  static constexpr size_t kTxCapacity = 256;  // an index of uint8_t wraps by itself
  static constexpr uint8_t kEventQueue = 4;

  void begin(BytePort& port, App& app);
  // Period of the firmware's unsolicited heartbeat (from the parameter table); 0 = none.
  void set_heartbeat_period_us(uint32_t period_us) { heartbeat_period_us_ = period_us; }

  // One pass: push queued bytes out, take received bytes, dispatch at most one frame, send due
  // heartbeat and queued events. Call it every main-loop pass; it never waits.
  void poll(uint32_t now_us);
  // Call once per control cycle: sends telemetry when the subscription says so.
  void on_control_cycle(uint32_t now_us);
  // Sends one telemetry frame now; false (and counted) if the TX ring has no room.
  bool send_telemetry(uint32_t now_us);
  // Queues an event; false if the small queue is full (counted as dropped).
  bool send_event(proto::EventCode code, proto::EventLevel level, int32_t arg0, int32_t arg1,
                  uint32_t now_us);

  // For the host-timeout failsafe: time of the last frame that passed its CRC.
  bool host_seen() const { return host_seen_; }
  uint32_t last_valid_frame_us() const { return last_valid_frame_us_; }
  uint16_t telemetry_period_cycles() const { return telemetry_period_cycles_; }
  bool protocol_mismatch() const { return mismatch_; }
  const LinkStats& stats() const { return stats_; }

 private:
  enum class ReplyKind : uint8_t { kAck, kNack, kReexecute, kParamValue };

  template <class M>
  bool send(const M& msg);
  size_t tx_free() const;
  void queue_tx(const uint8_t* bytes, uint8_t len);  // the caller has checked tx_free()
  void tx_push(uint8_t byte) {
    tx_[tx_head_++] = byte;
    ++tx_count_;
  }
  void flush_tx();
  void take_byte(uint8_t byte, uint32_t now_us);
  void handle_frame(size_t encoded_len, uint32_t now_us);
  void dispatch(uint8_t seq, uint8_t id, const uint8_t* payload, size_t len);
  void execute(uint8_t seq, uint8_t id, const uint8_t* payload, size_t len);
  void replay(uint8_t seq, uint8_t id, const uint8_t* payload, size_t len);
  bool run_query(uint8_t seq, uint8_t id, const uint8_t* payload, size_t len);
  Status stop_status(uint8_t id, size_t len);            // runs a stop or an e-stop
  void run_stop(uint8_t seq, uint8_t id, size_t len);    // ... and answers, outside the window
  bool is_new_seq(uint8_t seq) const;                     // 1..127 ahead of the last command
  void answer(uint8_t seq, uint8_t id, Status status, uint8_t detail);
  void send_ack(uint8_t seq, uint8_t id);
  void send_nack(uint8_t seq, uint8_t id, uint8_t reason, uint8_t detail);
  bool send_param_value(uint8_t seq, uint8_t id, uint8_t index, const float* in_force);
  void send_hello(uint8_t seq);
  void send_heartbeat(uint32_t now_us);
  void flush_events();

  BytePort* port_ = nullptr;
  App* app_ = nullptr;

  uint8_t rx_[kRxCapacity] = {};
  size_t rx_len_ = 0;
  bool rx_discarding_ = false;  // an oversize frame: drop bytes up to the next delimiter

  uint8_t tx_[kTxCapacity] = {};
  uint8_t tx_head_ = 0;     // next byte written; the oldest unsent is tx_head_ - tx_count_
  uint16_t tx_count_ = 0;  // bytes queued, 0..kTxCapacity
  uint8_t tx_seq_ = 0;

  // Duplicate suppression: the last command executed and how it was answered.
  bool have_last_ = false;
  uint8_t last_seq_ = 0;
  uint8_t last_id_ = 0;
  ReplyKind last_kind_ = ReplyKind::kAck;
  uint8_t last_reason_ = 0;
  uint8_t last_detail_ = 0;

  bool mismatch_ = false;
  bool host_seen_ = false;
  uint32_t last_valid_frame_us_ = 0;
  uint16_t telemetry_period_cycles_ = 0;
  uint16_t cycles_since_telemetry_ = 0;
  uint32_t heartbeat_period_us_ = 0;
  uint32_t last_heartbeat_us_ = 0;
  bool heartbeat_started_ = false;
  bool hello_pending_ = false;

  proto::Event events_[kEventQueue];
  uint8_t event_count_ = 0;

  LinkStats stats_;
};

}  // namespace htetro
