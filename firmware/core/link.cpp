#include "link.h"

#include <stddef.h>
#include <stdint.h>

#include "crc.h"
#include "frame_pass.h"

namespace htetro {

// The nack reasons 1..31 are the core's Status codes, number for number (protocol/htetro.json).
#define HTETRO_SAME(a, b) static_cast<uint8_t>(a) == static_cast<uint8_t>(b)
static_assert(HTETRO_SAME(Status::kNotFinite, proto::NackReason::kNotFinite), "Status/NackReason");
static_assert(HTETRO_SAME(Status::kOutOfRange, proto::NackReason::kOutOfRange), "Status/NackReason");
static_assert(HTETRO_SAME(Status::kCollision, proto::NackReason::kCollision), "Status/NackReason");
static_assert(HTETRO_SAME(Status::kBusy, proto::NackReason::kBusy), "Status/NackReason");
static_assert(HTETRO_SAME(Status::kFaulted, proto::NackReason::kFaulted), "Status/NackReason");
static_assert(HTETRO_SAME(Status::kNoSuchItem, proto::NackReason::kNoSuchItem), "Status/NackReason");
static_assert(HTETRO_SAME(Status::kStorageCorrupt, proto::NackReason::kStorageCorrupt), "Status/NackReason");
static_assert(HTETRO_SAME(Status::kBadLength, proto::NackReason::kBadLength), "Status/NackReason");
// The hello reports hal.h's reset cause as the protocol's, value for value.
static_assert(HTETRO_SAME(ResetCause::kPowerOn, proto::ResetCause::kPowerOn), "ResetCause");
static_assert(HTETRO_SAME(ResetCause::kExternal, proto::ResetCause::kExternal), "ResetCause");
static_assert(HTETRO_SAME(ResetCause::kBrownOut, proto::ResetCause::kBrownOut), "ResetCause");
static_assert(HTETRO_SAME(ResetCause::kWatchdog, proto::ResetCause::kWatchdog), "ResetCause");
static_assert(HTETRO_SAME(ResetCause::kSoftware, proto::ResetCause::kSoftware), "ResetCause");
static_assert(HTETRO_SAME(ResetCause::kUnknown, proto::ResetCause::kUnknown), "ResetCause");
#undef HTETRO_SAME
static_assert(proto::kMaxPayload + proto::kFrameHeaderBytes + proto::kFrameCrcBytes < 254,
              "one COBS block per frame keeps the size arithmetic exact");
static_assert(Link::kRxMaxEncodedBytes < 256 && proto::kMaxPayload + proto::kFrameHeaderBytes +
                                                    proto::kFrameCrcBytes < 256,
              "the receiver counts a frame's bytes in uint8_t");

constexpr size_t Link::kRxMaxEncodedBytes;
constexpr size_t Link::kRxKeptBytes;
constexpr uint8_t Link::kEventQueue;

namespace {

constexpr uint8_t kDelimiter = 0x00;
constexpr uint8_t kCobsFullBlock = 0xFF;  // code of a 254-byte block not followed by a zero
constexpr size_t kMinRawFrame = proto::kFrameHeaderBytes + proto::kFrameCrcBytes;
// Positions in the decoded frame: length, seq, id, payload..., crc_hi, crc_lo.
constexpr size_t kLengthAt = 0;
constexpr size_t kSeqAt = 1;
constexpr size_t kIdAt = 2;
constexpr size_t kReplyRoom = proto::encoded_frame_bytes(proto::kMaxReplyPayload);
// Sequence numbers within this many behind the last command are old retransmissions.
constexpr uint8_t kSeqHalfWindow = 128;
// The CRC register after an intact frame, its own CRC included.
constexpr uint16_t kFrameCrcResidue = crc16_1021_residue(proto::kFrameCrcXorOut);

bool is_stop(uint8_t id) {
  return id == static_cast<uint8_t>(proto::MsgId::kStop) || id == static_cast<uint8_t>(proto::MsgId::kEstop);
}

bool is_query(uint8_t id) {
  return id == static_cast<uint8_t>(proto::MsgId::kHelloReq) ||
         id == static_cast<uint8_t>(proto::MsgId::kParamInfoReq) ||
         id == static_cast<uint8_t>(proto::MsgId::kParamGet) ||
         id == static_cast<uint8_t>(proto::MsgId::kScanReq) ||
         id == static_cast<uint8_t>(proto::MsgId::kScanVersionReq);
}

}  // namespace

// ---------------------------------------------------------------------------- frame builder

namespace {

// The portable payload encoder: the generated field-by-field little-endian writer into a buffer.
class BufferSink final : public proto::Sink {
 public:
  explicit BufferSink(uint8_t* out) : next_(out) {}
  void put(uint8_t byte) override { *next_++ = byte; }

 private:
  uint8_t* next_;
};

#if defined(__BYTE_ORDER__) && defined(__ORDER_LITTLE_ENDIAN__) && __BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__
constexpr bool kCpuIsLittleEndian = true;
#else
constexpr bool kCpuIsLittleEndian = false;
#endif

// Frame buffer layout: [COBS code][length seq id payload...][crc_hi crc_lo][delimiter].
constexpr uint8_t kBodyAt = 1;
constexpr uint8_t kPayloadAt = kBodyAt + proto::kFrameHeaderBytes;

// Appends the CRC to the body (header + payload, at kBodyAt) and COBS-encodes it in place: the body's
// bytes in one pass (frame_pass.h: the CRC, and each zero becomes the distance to the next zero, the code
// placeholder at frame[0] likewise), then the CRC's two bytes get the same zero test. A frame is one COBS
// block (< 254 bytes, asserted above), so a distance fits a uint8_t and no code reaches kCobsFullBlock.
void seal_frame(uint8_t* frame, uint8_t body_bytes) {
  const FramePass pass = crc_cobs_pass(frame, frame + kBodyAt, body_bytes, proto::kFrameCrcInit);
  uint8_t* code_at = pass.last_code;
  uint8_t* p = frame + kBodyAt + body_bytes;
  const uint16_t crc = static_cast<uint16_t>(pass.crc ^ proto::kFrameCrcXorOut);
  const uint8_t crc_bytes[proto::kFrameCrcBytes] = {static_cast<uint8_t>(crc >> 8), static_cast<uint8_t>(crc)};
  for (const uint8_t byte : crc_bytes) {
    *p = byte;
    if (byte == 0) {
      *code_at = static_cast<uint8_t>(p - code_at);
      code_at = p;
    }
    ++p;
  }
  *code_at = static_cast<uint8_t>(p - code_at);
  *p = kDelimiter;
}

// The generator declares a message's fields in wire order with fixed-size types (IEEE-754 binary32
// floats), so on a little-endian CPU a struct without padding (the AVR aligns nothing) is its payload
// byte for byte. Such a message is built right inside its frame (FrameImage): filling it is writing the
// payload, with no encoder and no copy (~190 virtual put() calls were ~8k cycles a telemetry frame on
// the Mega, the block copy that replaced them ~1.7k). Elsewhere (the native build pads most structs) the
// message is built apart and the generated field-by-field encoder writes it into the frame. Both give
// the bytes the shared protocol vectors pin.
template <class M>
constexpr bool is_wire_image() {
  return kCpuIsLittleEndian && sizeof(M) == M::kPayloadBytes;
}
template <bool kWireImage>
struct PayloadPath {};

template <class M>
constexpr size_t frame_bytes() {
  return proto::encoded_frame_bytes(M::kPayloadBytes);
}

template <class M>
struct FrameImage {
  uint8_t head[kPayloadAt];  // COBS code, length, seq, id
  M msg;                     // the payload
  uint8_t tail[proto::kFrameCrcBytes + 1];  // CRC, delimiter
};

// Storage for a FrameImage that runs none of the message's initialisers (a union's members are left
// unconstructed by its empty constructor).
template <class M>
union UnbuiltImage {
  UnbuiltImage() {}
  FrameImage<M> image;
};

template <class M>
void put_header(uint8_t* frame, uint8_t seq) {
  static_assert(frame_bytes<M>() == kPayloadAt + M::kPayloadBytes + proto::kFrameCrcBytes + 1, "frame layout");
  frame[kBodyAt + kLengthAt] = M::kPayloadBytes;  // under the CRC, so a frame one byte off fails
  frame[kBodyAt + kSeqAt] = seq;
  frame[kBodyAt + kIdAt] = static_cast<uint8_t>(M::id());
}

template <class M, class Fill>
void build_frame(uint8_t seq, Fill& fill, BytePort& port, PayloadPath<true>) {
  static_assert(offsetof(FrameImage<M>, msg) == kPayloadAt, "the message is the payload");
  static_assert(offsetof(FrameImage<M>, tail) == kPayloadAt + M::kPayloadBytes, "the CRC follows it");
  uint8_t* const in_place = alignof(M) == 1 ? port.reserve_write(frame_bytes<M>()) : nullptr;
  if (in_place != nullptr) {
    // Built where it is sent from (the Mega's TX ring): no frame on the stack and no copy (~1k cycles a
    // telemetry frame). The fill writes the whole message, as below.
    fill(*reinterpret_cast<M*>(in_place + kPayloadAt));
    put_header<M>(in_place, seq);
    seal_frame(in_place, static_cast<uint8_t>(proto::kFrameHeaderBytes + M::kPayloadBytes));
    port.commit_write(frame_bytes<M>());
    return;
  }
  // Not constructed: the message's own initialisers would zero its payload first (~750 cycles a
  // telemetry frame on the Mega) for bytes the fill writes anyway. Every fill writes the whole message:
  // send() copies one, and the telemetry's fill sets every field (pinned in test_firmware.cpp:
  // "telemetry's fill writes every byte of the message").
  UnbuiltImage<M> unbuilt;
  FrameImage<M>& image = unbuilt.image;
  fill(image.msg);
  uint8_t* const frame = reinterpret_cast<uint8_t*>(&image);
  put_header<M>(frame, seq);
  seal_frame(frame, static_cast<uint8_t>(proto::kFrameHeaderBytes + M::kPayloadBytes));
  port.write(frame, frame_bytes<M>());  // takes it whole (send_built checked the room)
}

template <class M, class Fill>
void build_frame(uint8_t seq, Fill& fill, BytePort& port, PayloadPath<false>) {
  M msg;
  fill(msg);
  uint8_t frame[frame_bytes<M>()];
  put_header<M>(frame, seq);
  BufferSink sink(frame + kPayloadAt);
  encode(msg, sink);
  seal_frame(frame, static_cast<uint8_t>(proto::kFrameHeaderBytes + M::kPayloadBytes));
  port.write(frame, frame_bytes<M>());  // takes it whole (send_built checked the room)
}

}  // namespace

// A frame is built whole in one contiguous run, for the CRC and COBS pass: in the port's own TX buffer
// when it offers one (reserve_write: the Mega's UART with room up to its ring's end), else on the stack
// (at most 207 bytes, no static SRAM) and then written into the port in one call.
template <class M, class Fill>
bool Link::send_built(Fill fill) {
  if (tx_free() < frame_bytes<M>()) return false;
  build_frame<M>(tx_seq_++, fill, *port_, PayloadPath<is_wire_image<M>()>{});
  ++stats_.tx_frames;
  return true;
}

template <class M>
bool Link::send(const M& msg) {
  return send_built<M>([&msg](M& m) { m = msg; });
}

// ---------------------------------------------------------------------------------- public

void Link::begin(BytePort& port, App& app) {
  port_ = &port;
  app_ = &app;
  hello_pending_ = true;  // tells a host waiting through the DTR reset that we are up
}

void Link::poll(uint32_t now_us) {
  if (port_ == nullptr) return;
  if (hello_pending_ && tx_free() > kReplyRoom) {
    // A delimiter first ends whatever the host's receiver holds (bootloader output, a frame cut by
    // the reset), so the boot hello is not lost glued to it.
    port_->write(&kDelimiter, 1);
    send_hello(0);
    hello_pending_ = false;
  }
  const uint32_t frames_before = stats_.rx_frames + stats_.rx_errors;
  // One frame at most per pass, and only with room for its answer: the rest waits in the UART.
  while (stats_.rx_frames + stats_.rx_errors == frames_before && tx_free() >= kReplyRoom) {
    const int byte = port_->read();
    if (byte < 0) break;
    take_byte(static_cast<uint8_t>(byte), now_us);
  }
  flush_events();
  if (heartbeat_period_us_ != 0) {
    if (!heartbeat_started_) {
      heartbeat_started_ = true;
      last_heartbeat_us_ = now_us;
    } else if (now_us - last_heartbeat_us_ >= heartbeat_period_us_) {
      last_heartbeat_us_ = now_us;
      send_heartbeat(now_us);
    }
  }
}

void Link::on_control_cycle(uint32_t now_us) {
  if (telemetry_period_cycles_ == 0) return;
  if (++cycles_since_telemetry_ < telemetry_period_cycles_) return;
  cycles_since_telemetry_ = 0;
  send_telemetry(now_us);
}

bool Link::send_telemetry(uint32_t /*now_us*/) {
  if (app_ == nullptr) return false;
  // send_built() refuses only for want of TX room: then the frame is dropped and counted.
  const bool sent = send_built<proto::Telemetry>([this](proto::Telemetry& t) {
    app_->fill_telemetry(t);
    t.link_rx_frames = stats_.rx_frames;
    t.link_rx_errors = stats_.rx_errors;
    t.link_rx_duplicates = stats_.rx_duplicates;
    t.link_tx_frames = stats_.tx_frames + 1;  // this one included
    t.link_tx_dropped = stats_.tx_dropped;
    t.link_rx_overruns = port_->rx_overruns();
  });
  if (!sent) ++stats_.tx_dropped;
  return sent;
}

bool Link::send_event(proto::EventCode code, proto::EventLevel level, int32_t arg0, int32_t arg1,
                      uint32_t now_us) {
  proto::Event e;
  e.time_us = now_us;
  e.code = static_cast<uint8_t>(code);
  e.level = static_cast<uint8_t>(level);
  e.arg0 = arg0;
  e.arg1 = arg1;
  if (!events_.push(e)) {  // full: the new one is dropped, the queued ones keep their order
    ++stats_.tx_dropped;
    return false;
  }
  return true;
}

void Link::flush_events() {
  while (!events_.empty() && send(events_.front())) events_.drop_front();
}

void Link::send_heartbeat(uint32_t now_us) {
  proto::Heartbeat hb;
  app_->fill_heartbeat(hb);
  hb.time_us = now_us;
  if (!send(hb)) ++stats_.tx_dropped;
}

// ---------------------------------------------------------------------------------- receive

// The frame is COBS-decoded and fed to the CRC byte by byte as it arrives; only its first kRxKeptBytes
// decoded bytes are stored. The checks are those of a decoder over the whole frame: a code that runs
// past the end, too short, longer than the protocol allows, a length byte or CRC that disagree.
void Link::take_byte(uint8_t byte, uint32_t now_us) {
  if (byte == kDelimiter) {
    if (rx_discarding_) {
      rx_discarding_ = false;  // the oversize frame ends here; resynchronised
    } else if (rx_encoded_ > 0) {
      end_frame(now_us);
    }
    rx_restart();
    return;
  }
  if (rx_discarding_) return;
  if (rx_encoded_ >= kRxMaxEncodedBytes) {
    ++stats_.rx_errors;
    ++stats_.rx_oversize;
    rx_discarding_ = true;
    rx_restart();
    return;
  }
  ++rx_encoded_;
  if (rx_block_left_ > 0) {
    --rx_block_left_;
    rx_keep(byte);
    return;
  }
  // A COBS code: the zero that ended the block before (none after a full block), then code - 1 bytes.
  if (rx_zero_next_) rx_keep(0);
  rx_block_left_ = static_cast<uint8_t>(byte - 1);
  rx_zero_next_ = byte != kCobsFullBlock;
}

void Link::rx_keep(uint8_t decoded_byte) {
  rx_crc_ = crc16_1021_byte(rx_crc_, decoded_byte);
  if (rx_decoded_ < kRxKeptBytes) rx_[rx_decoded_] = decoded_byte;
  ++rx_decoded_;  // at most kRxMaxEncodedBytes - 1: a frame never decodes longer than it is encoded
}

void Link::rx_restart() {
  rx_encoded_ = 0;
  rx_decoded_ = 0;
  rx_block_left_ = 0;
  rx_zero_next_ = false;
  rx_crc_ = proto::kFrameCrcInit;
}

void Link::end_frame(uint32_t now_us) {
  const size_t n = rx_decoded_;
  if (rx_block_left_ != 0 || n < kMinRawFrame || n - kMinRawFrame > proto::kMaxPayload) {
    ++stats_.rx_errors;  // a COBS code running past the delimiter, or a size no frame has
    return;
  }
  const size_t payload_len = n - kMinRawFrame;
  // A damaged copy (a byte lost, added or changed) is dropped unanswered: its seq and id cannot be
  // trusted, and answering it would make the intact retransmission a "duplicate" of a wrong answer.
  if (rx_[kLengthAt] != payload_len || rx_crc_ != kFrameCrcResidue) {
    ++stats_.rx_errors;
    return;
  }
  ++stats_.rx_frames;
  host_seen_ = true;
  last_valid_frame_us_ = now_us;
  // The payload holds min(payload_len, kMaxHostPayload) bytes: every handler checks the length against
  // its message's size before it reads one, so a longer payload is refused with BAD_LENGTH unread.
  dispatch(rx_[kSeqAt], rx_[kIdAt], rx_ + proto::kFrameHeaderBytes, payload_len);
}

void Link::dispatch(uint8_t seq, uint8_t id, const uint8_t* payload, size_t len) {
  if (id & proto::kFromFirmwareBit) {
    send_nack(seq, id, static_cast<uint8_t>(proto::NackReason::kNotACommand), 0);
    return;
  }
  if (id == static_cast<uint8_t>(proto::MsgId::kEstopUrgent) ||
      id == static_cast<uint8_t>(proto::MsgId::kStopUrgent)) {
    // The urgent lane: run at once, whatever the sequence state or a protocol mismatch, and kept
    // out of the duplicate window. The main lane's last command and answer stay as they are, so a
    // retransmission of it is still recognised (replayed, or run if it never arrived) instead of
    // being taken for an old frame behind a newer seq and acked unseen.
    // Obeyed even when malformed, like the e-stop: the host clearly wanted the robot stopped.
    const bool emergency = id == static_cast<uint8_t>(proto::MsgId::kEstopUrgent);
    const Status s = emergency ? app_->estop() : app_->stop();
    if (s == Status::kOk && len == 0) {
      send_ack(seq, id);
    } else {
      send_nack(seq, id, static_cast<uint8_t>(s == Status::kOk ? Status::kBadLength : s), 0);
    }
    return;
  }
  if (id == static_cast<uint8_t>(proto::MsgId::kHelloReq)) {
    // A hello starts a session whatever its sequence number: no duplicate check.
    proto::HelloReq req;
    if (!decode(payload, len, req)) {
      send_nack(seq, id, static_cast<uint8_t>(proto::NackReason::kBadLength), 0);
      return;
    }
    mismatch_ = req.protocol_hash != proto::kProtocolHash;
    if (have_last_ && seq == last_seq_ && id == last_id_) {
      ++stats_.rx_duplicates;  // a retransmitted hello: answer it, keep the session as it is
      send_hello(seq);
      return;
    }
    telemetry_period_cycles_ = 0;  // each session subscribes afresh
    have_last_ = true;
    last_seq_ = seq;
    last_id_ = id;
    last_kind_ = ReplyKind::kReexecute;
    send_hello(seq);
    return;
  }
  if (mismatch_) {
    send_nack(seq, id, static_cast<uint8_t>(proto::NackReason::kProtocolMismatch), 0);
    return;
  }
  if (is_stop(id) && have_last_ && !is_new_seq(seq)) {
    // Stop and e-stop are idempotent: an old or repeated copy is run again, never acked unseen. It
    // leaves the duplicate window and the last answer alone, so a later retransmission of the last
    // command is still recognised and answered as before.
    ++stats_.rx_duplicates;
    run_stop(seq, id, len);
    return;
  }
  if (have_last_) {
    const uint8_t ahead = static_cast<uint8_t>(seq - last_seq_);
    if (ahead == 0 && id == last_id_) {
      ++stats_.rx_duplicates;
      replay(seq, id, payload, len);
      return;
    }
    if (ahead >= kSeqHalfWindow) {
      // Older than the last command: its answer went out long ago. Ack, never run it again.
      ++stats_.rx_duplicates;
      send_ack(seq, id);
      return;
    }
  }
  have_last_ = true;
  last_seq_ = seq;
  last_id_ = id;
  execute(seq, id, payload, len);
}

void Link::replay(uint8_t seq, uint8_t id, const uint8_t* payload, size_t len) {
  switch (last_kind_) {
    case ReplyKind::kAck:
      send_ack(seq, id);
      break;
    case ReplyKind::kNack:
      send_nack(seq, id, last_reason_, last_detail_);
      break;
    case ReplyKind::kParamValue:
      send_param_value(seq, id, payload[0], nullptr);  // a parameter set: answer the value in force
      break;
    case ReplyKind::kReexecute:
      run_query(seq, id, payload, len);  // queries have no effect: run them again
      break;
  }
}

void Link::execute(uint8_t seq, uint8_t id, const uint8_t* payload, size_t len) {
  if (is_query(id)) {
    last_kind_ = ReplyKind::kReexecute;
    run_query(seq, id, payload, len);
    return;
  }
  const Status bad_length = Status::kBadLength;
  switch (static_cast<proto::MsgId>(id)) {
    case proto::MsgId::kSetShape: {
      proto::SetShape m;
      answer(seq, id, decode(payload, len, m) ? app_->set_shape(m.theta_rad) : bad_length, 0);
      return;
    }
    case proto::MsgId::kSetMotion: {
      proto::SetMotion m;
      answer(seq, id,
             decode(payload, len, m) ? app_->set_motion(m.v_m_s, m.phi_rad, m.omega_rad_s, m.duration_ms)
                                     : bad_length,
             0);
      return;
    }
    case proto::MsgId::kStop:
    case proto::MsgId::kEstop:
      answer(seq, id, stop_status(id, len), 0);
      return;
    case proto::MsgId::kClearFault:
      answer(seq, id, len == 0 ? app_->clear_fault() : bad_length, 0);
      return;
    case proto::MsgId::kResetPose: {
      proto::ResetPose m;
      answer(seq, id,
             decode(payload, len, m) ? app_->reset_pose(m.x_m, m.y_m, m.heading_rad) : bad_length,
             0);
      return;
    }
    case proto::MsgId::kExternalPose: {
      proto::ExternalPose m;
      answer(seq, id,
             decode(payload, len, m) ? app_->external_pose(m.x_m, m.y_m, m.heading_rad, m.time_us)
                                     : bad_length,
             0);
      return;
    }
    case proto::MsgId::kHostHeartbeat:
      answer(seq, id, len == 0 ? Status::kOk : bad_length, 0);
      return;
    case proto::MsgId::kTelemetrySubscribe: {
      proto::TelemetrySubscribe m;
      if (decode(payload, len, m)) {
        telemetry_period_cycles_ = m.period_cycles;
        cycles_since_telemetry_ = 0;
      }
      answer(seq, id, len == proto::TelemetrySubscribe::kPayloadBytes ? Status::kOk : bad_length, 0);
      return;
    }
    case proto::MsgId::kParamSet: {
      proto::ParamSet m;
      if (!decode(payload, len, m)) {
        answer(seq, id, bad_length, 0);
        return;
      }
      float in_force = 0.0f;
      const Status s = app_->param_set(m.index, m.value, &in_force);
      if (s != Status::kOk) {
        answer(seq, id, s, m.index);
        return;
      }
      last_kind_ = ReplyKind::kParamValue;
      send_param_value(seq, id, m.index, &in_force);
      return;
    }
    case proto::MsgId::kParamSave:
      answer(seq, id, len == 0 ? app_->param_save() : bad_length, 0);
      return;
    case proto::MsgId::kParamLoad:
      answer(seq, id, len == 0 ? app_->param_load() : bad_length, 0);
      return;
    case proto::MsgId::kParamReset:
      answer(seq, id, len == 0 ? app_->param_reset() : bad_length, 0);
      return;
    default:
      last_kind_ = ReplyKind::kNack;
      last_reason_ = static_cast<uint8_t>(proto::NackReason::kUnknownMessage);
      last_detail_ = id;
      send_nack(seq, id, last_reason_, last_detail_);
      return;
  }
}

Status Link::stop_status(uint8_t id, size_t len) {
  if (id == static_cast<uint8_t>(proto::MsgId::kEstop)) {
    // An e-stop is obeyed even when malformed: the host clearly wanted the robot stopped.
    const Status s = app_->estop();
    return len == 0 ? s : Status::kBadLength;
  }
  return len == 0 ? app_->stop() : Status::kBadLength;
}

void Link::run_stop(uint8_t seq, uint8_t id, size_t len) {
  const Status s = stop_status(id, len);
  if (s == Status::kOk) {
    send_ack(seq, id);
  } else {
    send_nack(seq, id, static_cast<uint8_t>(s), 0);
  }
}

bool Link::is_new_seq(uint8_t seq) const {
  const uint8_t ahead = static_cast<uint8_t>(seq - last_seq_);
  return ahead != 0 && ahead < kSeqHalfWindow;
}

bool Link::run_query(uint8_t seq, uint8_t id, const uint8_t* payload, size_t len) {
  const uint8_t bad_length = static_cast<uint8_t>(proto::NackReason::kBadLength);
  switch (static_cast<proto::MsgId>(id)) {
    case proto::MsgId::kHelloReq:
      send_hello(seq);
      return true;
    case proto::MsgId::kParamGet: {
      proto::ParamGet m;
      if (!decode(payload, len, m)) {
        send_nack(seq, id, bad_length, 0);
        return false;
      }
      return send_param_value(seq, id, m.index, nullptr);
    }
    case proto::MsgId::kScanReq: {
      proto::ScanReq m;
      proto::ScanResult r;
      const Status s = decode(payload, len, m) ? app_->scan(m.device, r) : Status::kBadLength;
      if (s != Status::kOk) {
        send_nack(seq, id, static_cast<uint8_t>(s), m.device);
        return false;
      }
      r.re_seq = seq;
      return send(r);
    }
    case proto::MsgId::kScanVersionReq: {
      proto::ScanVersionReq m;
      proto::ScanVersion r;
      const Status s = decode(payload, len, m) ? app_->scan_version(m.device, r) : Status::kBadLength;
      if (s != Status::kOk) {
        send_nack(seq, id, static_cast<uint8_t>(s), m.device);
        return false;
      }
      r.re_seq = seq;
      return send(r);
    }
    case proto::MsgId::kParamInfoReq: {
      proto::ParamInfoReq m;
      if (!decode(payload, len, m)) {
        send_nack(seq, id, bad_length, 0);
        return false;
      }
      proto::ParamInfo info;
      const Status s = app_->param_info(m.index, info);
      if (s != Status::kOk) {
        send_nack(seq, id, static_cast<uint8_t>(s), m.index);
        return false;
      }
      info.re_seq = seq;
      info.index = m.index;
      info.count = app_->param_count();
      send(info);
      return true;
    }
    default:
      return false;
  }
}

void Link::answer(uint8_t seq, uint8_t id, Status status, uint8_t detail) {
  if (status == Status::kOk) {
    last_kind_ = ReplyKind::kAck;
    send_ack(seq, id);
    return;
  }
  last_kind_ = ReplyKind::kNack;
  last_reason_ = static_cast<uint8_t>(status);
  last_detail_ = detail;
  send_nack(seq, id, last_reason_, detail);
}

void Link::send_ack(uint8_t seq, uint8_t id) {
  proto::Ack a;
  a.re_seq = seq;
  a.msg_id = id;
  if (send(a)) ++stats_.acks;
}

void Link::send_nack(uint8_t seq, uint8_t id, uint8_t reason, uint8_t detail) {
  proto::Nack k;
  k.re_seq = seq;
  k.msg_id = id;
  k.reason = reason;
  k.detail = detail;
  if (send(k)) ++stats_.nacks;
}

bool Link::send_param_value(uint8_t seq, uint8_t id, uint8_t index, const float* in_force) {
  proto::ParamValue v;
  proto::ParamType type = proto::ParamType::kFloat;
  const Status s = app_->param_get(index, &v.value, &type);
  if (s != Status::kOk) {
    send_nack(seq, id, static_cast<uint8_t>(s), index);
    return false;
  }
  if (in_force != nullptr) v.value = *in_force;
  v.re_seq = seq;
  v.index = index;
  v.type = static_cast<uint8_t>(type);
  return send(v);
}

void Link::send_hello(uint8_t seq) {
  proto::Hello h;
  app_->fill_hello(h);
  h.re_seq = seq;
  h.protocol_hash = proto::kProtocolHash;
  h.max_payload = proto::kMaxPayload;
  send(h);
}

}  // namespace htetro
