// The host link: COBS framing with a length byte and a CRC-16/GENIBUS, sequence numbers, ack/nack, duplicate
// suppression and dispatch of the messages of protocol/htetro.json into an App.
//
//   Link link;
//   link.begin(board.port(PortId::kHost), app);     // queues the boot hello
//   for (;;) { link.poll(now_us); ... if (cycle ran) link.on_control_cycle(now_us); }
//
// Frame on the wire: COBS(length, seq, msg_id, payload..., crc_hi, crc_lo) 0x00 (protocol/README.md).
// Nothing blocks: received bytes are taken only while the port's TX ring has room for the largest
// reply, so a command is never executed without its answer; reports that do not fit are dropped and
// counted.
// Static memory: the bytes of one received frame that a host message can use (header, the largest host
// payload, CRC: 21 bytes; the frame is decoded and checked as it arrives), 4 queued events. A frame is
// built whole where the port offers room for it (reserve_write: the Mega's UART TX ring), else on the
// stack (<= 207 bytes, a port without reserve_write such as the native twin's) and written in one call:
// the link has no ring of its own (the board's TX ring holds a telemetry frame and the largest reply).
#pragma once

#include <stddef.h>
#include <stdint.h>

#include "app.h"
#include "event_queue.h"
#include "hal.h"
#include "protocol_gen.h"

namespace htetro {

struct LinkStats {
  uint32_t rx_frames = 0;      // frames with a good CRC
  uint32_t rx_errors = 0;      // frames dropped: COBS error, CRC error, too short, oversize
  uint32_t rx_oversize = 0;    // of which longer than the protocol's largest frame (kMaxPayload)
  uint32_t rx_duplicates = 0;  // retransmissions answered again, not executed
  uint32_t tx_frames = 0;      // frames queued for the host
  uint32_t tx_dropped = 0;     // reports not sent for lack of TX room
  uint32_t acks = 0;
  uint32_t nacks = 0;
};

class Link {
 public:
  // Sizes in bytes. A frame of up to proto::kMaxPayload payload bytes is taken (decoded, CRC-checked,
  // answered); one longer than that is dropped and counted (rx_oversize). Of a frame the receiver keeps
  // the first kRxKeptBytes decoded bytes: a payload longer than any host message is only counted, then
  // refused (BAD_LENGTH) like any payload of the wrong size.
  static constexpr size_t kRxMaxEncodedBytes = proto::kMaxEncodedFrame - 1;  // without the delimiter
  static constexpr size_t kRxKeptBytes =
      proto::kFrameHeaderBytes + proto::kMaxHostPayload + proto::kFrameCrcBytes;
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
  template <class M, class Fill>
  bool send_built(Fill fill);  // fill(M&) writes the message where the frame is built
  size_t tx_free() const { return port_->tx_free(); }
  void take_byte(uint8_t byte, uint32_t now_us);
  void rx_keep(uint8_t decoded_byte);
  void rx_restart();
  void end_frame(uint32_t now_us);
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

  // The frame being received, decoded as its bytes arrive: length, seq, id, payload..., crc_hi, crc_lo.
  uint8_t rx_[kRxKeptBytes] = {};  // the first decoded bytes (all a host message needs)
  uint8_t rx_encoded_ = 0;         // COBS bytes of the frame so far, at most kRxMaxEncodedBytes
  uint8_t rx_decoded_ = 0;         // decoded bytes so far (kept or only counted)
  uint8_t rx_block_left_ = 0;      // data bytes still due in the present COBS block
  bool rx_zero_next_ = false;      // the present block ends in a zero, if another block follows
  bool rx_discarding_ = false;     // an oversize frame: drop bytes up to the next delimiter
  uint16_t rx_crc_ = proto::kFrameCrcInit;  // over every decoded byte, the frame's own CRC included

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
  bool hello_pending_ = false;  // the boot hello, after a delimiter

  EventQueue<proto::Event, kEventQueue> events_;  // sent oldest first as TX room allows

  LinkStats stats_;
};

}  // namespace htetro
