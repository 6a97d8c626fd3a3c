// The firmware side of the host link: acks, nacks, duplicates, resynchronisation, back-pressure.
#include <doctest/doctest.h>

#include <random>

#include "test_link_support.h"

using namespace htetro;
using namespace htetro::linktest;

namespace {

proto::SetShape shape_msg(float a, float b, float c) {
  proto::SetShape m;
  m.theta_rad[0] = a;
  m.theta_rad[1] = b;
  m.theta_rad[2] = c;
  return m;
}

proto::HelloReq hello_req(uint32_t hash = proto::kProtocolHash) {
  proto::HelloReq m;
  m.protocol_hash = hash;
  return m;
}

// Exactly one reply of type M answering seq, or the test fails.
template <class M>
M only_reply(Rig& rig, uint8_t seq) {
  std::vector<Frame> frames = rig.take();
  REQUIRE(frames.size() == 1);
  M m;
  REQUIRE(as(frames[0], &m));
  CHECK(m.re_seq == seq);
  return m;
}

}  // namespace

TEST_CASE("link: a hello goes out at boot, and again in answer to hello_req, with the protocol hash") {
  Rig rig;
  rig.app.hello.build_id = 0x1234;
  rig.app.hello.state = static_cast<uint8_t>(proto::RobotState::kIdle);
  rig.pump();
  CHECK(rig.port.tx[0] == 0);  // a delimiter first: ends any noise the host received before us
  const proto::Hello boot = only_reply<proto::Hello>(rig, 0);
  CHECK(boot.protocol_hash == proto::kProtocolHash);
  CHECK(boot.build_id == 0x1234);
  CHECK(boot.max_payload == proto::kMaxPayload);
  rig.send(frame_of(42, hello_req()));
  const proto::Hello h = only_reply<proto::Hello>(rig, 42);
  CHECK(h.state == static_cast<uint8_t>(proto::RobotState::kIdle));
  CHECK_FALSE(rig.link.protocol_mismatch());
}

TEST_CASE("link: a command is executed once and acked; its retransmission is acked, not executed") {
  Rig rig;
  rig.pump();
  rig.take();
  const Bytes f = frame_of(7, shape_msg(0.61f, 0.35f, 1.57f));
  rig.send(f);
  proto::Ack ack = only_reply<proto::Ack>(rig, 7);
  CHECK(ack.msg_id == static_cast<uint8_t>(proto::MsgId::kSetShape));
  CHECK(rig.app.shape_calls == 1);
  CHECK(rig.app.shape[2] == doctest::Approx(1.57f));
  rig.send(f);  // the ack was lost, the host sends again
  ack = only_reply<proto::Ack>(rig, 7);
  CHECK(rig.app.shape_calls == 1);
  CHECK(rig.link.stats().rx_duplicates == 1);
  rig.send(frame_of(8, shape_msg(0.0f, 0.0f, 0.0f)));
  only_reply<proto::Ack>(rig, 8);
  CHECK(rig.app.shape_calls == 2);
}

TEST_CASE("link: a refused command is nacked with the Status as reason, and so is its duplicate") {
  Rig rig;
  rig.pump();
  rig.take();
  rig.app.shape_status = Status::kCollision;
  const Bytes f = frame_of(9, shape_msg(3.0f, 3.0f, 3.0f));
  rig.send(f);
  proto::Nack n = only_reply<proto::Nack>(rig, 9);
  CHECK(n.reason == static_cast<uint8_t>(proto::NackReason::kCollision));
  rig.app.shape_status = Status::kOk;  // even if it would now succeed, a duplicate is not re-run
  rig.send(f);
  n = only_reply<proto::Nack>(rig, 9);
  CHECK(n.reason == static_cast<uint8_t>(proto::NackReason::kCollision));
  CHECK(rig.app.shape_calls == 1);
}

TEST_CASE("link: reordered and late duplicates of older commands are acked and never re-run") {
  Rig rig;
  rig.pump();
  rig.take();
  const Bytes shape5 = frame_of(5, shape_msg(0.1f, 0.1f, 0.1f));
  const Bytes shape6 = frame_of(6, shape_msg(0.2f, 0.2f, 0.2f));
  rig.send(shape5);
  rig.send(shape6);
  rig.take();
  CHECK(rig.app.shape_calls == 2);
  rig.send(shape5);  // arrives late, after 6
  const proto::Ack ack = only_reply<proto::Ack>(rig, 5);
  CHECK(ack.msg_id == static_cast<uint8_t>(proto::MsgId::kSetShape));
  CHECK(rig.app.shape_calls == 2);
  CHECK(rig.app.shape[0] == doctest::Approx(0.2f));
  // Up to 127 ahead is new, and sequence numbers wrap: 6 -> 120 -> 240 -> 0 are all new.
  rig.send(frame_of(120, shape_msg(0.3f, 0.3f, 0.3f)));
  rig.send(frame_of(240, shape_msg(0.4f, 0.4f, 0.4f)));
  rig.send(frame_of(0, shape_msg(0.5f, 0.5f, 0.5f)));
  CHECK(rig.app.shape_calls == 5);
  rig.send(frame_of(250, shape_msg(0.6f, 0.6f, 0.6f)));  // behind 0: an old one
  CHECK(rig.app.shape_calls == 5);
}

TEST_CASE("link: an e-stop or stop of any sequence number is executed, never acked as a duplicate") {
  // Issue 9 item 1: an e-stop whose seq was 128..255 behind the last command was acked unseen.
  Rig rig;
  rig.pump();
  rig.take();
  rig.app.shape_status = Status::kCollision;
  rig.send(frame_of(200, shape_msg(3.0f, 3.0f, 3.0f)));
  CHECK(only_reply<proto::Nack>(rig, 200).reason == static_cast<uint8_t>(proto::NackReason::kCollision));
  // 1..128 behind (seq - last = 128..255) is what the window calls old.
  for (const uint8_t behind : {uint8_t{1}, uint8_t{64}, uint8_t{127}, uint8_t{128}}) {
    const uint8_t seq = static_cast<uint8_t>(200 - behind);
    INFO("e-stop " << int(behind) << " behind");
    const int before = rig.app.estop_calls;
    rig.send(frame_of(seq, proto::Estop{}));
    CHECK(rig.app.estop_calls == before + 1);
    CHECK(only_reply<proto::Ack>(rig, seq).msg_id == static_cast<uint8_t>(proto::MsgId::kEstop));
    const int stops = rig.app.stop_calls;
    rig.send(frame_of(seq, proto::Stop{}));
    CHECK(rig.app.stop_calls == stops + 1);
    only_reply<proto::Ack>(rig, seq);
  }
  // The window and the last answer are untouched: the retransmitted shape still gets its nack, unrun.
  rig.send(frame_of(200, shape_msg(3.0f, 3.0f, 3.0f)));
  CHECK(only_reply<proto::Nack>(rig, 200).reason == static_cast<uint8_t>(proto::NackReason::kCollision));
  CHECK(rig.app.shape_calls == 1);
  // A retransmitted e-stop (same seq as the last command) runs again too: it is idempotent.
  rig.send(frame_of(201, proto::Estop{}));
  rig.send(frame_of(201, proto::Estop{}));
  CHECK(rig.app.estop_calls == 4 + 2);
  CHECK(rig.take().size() == 2);
  // ... and what follows it is new as usual.
  rig.app.shape_status = Status::kOk;
  rig.send(frame_of(202, shape_msg(0.1f, 0.1f, 0.1f)));
  only_reply<proto::Ack>(rig, 202);
  CHECK(rig.app.shape_calls == 2);
}

TEST_CASE("link: the urgent e-stop runs at once whatever its seq and leaves the duplicate window alone") {
  // Issue 18 item 2: an e-stop sent on the main lane with a newer seq moved the window past a command
  // still being retransmitted, whose next copy was then acked as old without being run. The urgent
  // lane numbers its frames apart and never touches the window.
  Rig rig;
  rig.pump();
  rig.take();
  rig.send(frame_of(10, shape_msg(0.1f, 0.1f, 0.1f)));
  only_reply<proto::Ack>(rig, 10);
  for (const uint8_t seq : {uint8_t{11}, uint8_t{10}, uint8_t{138}, uint8_t{0}, uint8_t{9}}) {
    INFO("urgent seq " << int(seq));
    const int before = rig.app.estop_calls;
    rig.send(frame_of(seq, proto::EstopUrgent{}));
    CHECK(rig.app.estop_calls == before + 1);
    CHECK(only_reply<proto::Ack>(rig, seq).msg_id == static_cast<uint8_t>(proto::MsgId::kEstopUrgent));
  }
  // The retransmission of command 10 is still its duplicate: answered again, not run again.
  rig.send(frame_of(10, shape_msg(0.1f, 0.1f, 0.1f)));
  only_reply<proto::Ack>(rig, 10);
  CHECK(rig.app.shape_calls == 1);
  // Command 11's first copy was lost on the way; the e-stop overtook it (urgent seq 12). Its
  // retransmission is new to the firmware and runs (nacked here as the App refuses it in ESTOP):
  // never an ack for a command the firmware did not see.
  rig.send(frame_of(12, proto::EstopUrgent{}));
  only_reply<proto::Ack>(rig, 12);
  rig.app.motion_status = Status::kFaulted;
  proto::SetMotion motion;
  motion.v_m_s = 0.05f;
  rig.send(frame_of(11, motion));
  CHECK(only_reply<proto::Nack>(rig, 11).reason == static_cast<uint8_t>(proto::NackReason::kFaulted));
  CHECK(rig.app.motion_calls == 1);
  CHECK(rig.app.estop_calls == 6);
}

TEST_CASE("link: after a protocol mismatch the urgent e-stop still runs, any other command is refused") {
  Rig rig;
  rig.pump();
  rig.take();
  rig.send(frame_of(1, hello_req(proto::kProtocolHash ^ 1u)));
  only_reply<proto::Hello>(rig, 1);
  REQUIRE(rig.link.protocol_mismatch());
  rig.send(frame_of(2, proto::Estop{}));
  CHECK(only_reply<proto::Nack>(rig, 2).reason ==
        static_cast<uint8_t>(proto::NackReason::kProtocolMismatch));
  CHECK(rig.app.estop_calls == 0);
  rig.send(frame_of(3, proto::EstopUrgent{}));
  CHECK(only_reply<proto::Ack>(rig, 3).msg_id == static_cast<uint8_t>(proto::MsgId::kEstopUrgent));
  CHECK(rig.app.estop_calls == 1);
}

TEST_CASE("link: the urgent stop runs at once whatever its seq, also after a mismatch, window untouched") {
  Rig rig;
  rig.pump();
  rig.take();
  rig.send(frame_of(30, shape_msg(0.1f, 0.1f, 0.1f)));
  only_reply<proto::Ack>(rig, 30);
  for (const uint8_t seq : {uint8_t{31}, uint8_t{30}, uint8_t{200}}) {
    const int before = rig.app.stop_calls;
    rig.send(frame_of(seq, proto::StopUrgent{}));
    CHECK(rig.app.stop_calls == before + 1);
    CHECK(only_reply<proto::Ack>(rig, seq).msg_id == static_cast<uint8_t>(proto::MsgId::kStopUrgent));
  }
  CHECK(rig.app.estop_calls == 0);
  rig.send(frame_of(30, shape_msg(0.1f, 0.1f, 0.1f)));  // still the duplicate of the last command
  only_reply<proto::Ack>(rig, 30);
  CHECK(rig.app.shape_calls == 1);
  rig.send(frame_of(31, hello_req(proto::kProtocolHash ^ 1u)));
  only_reply<proto::Hello>(rig, 31);
  rig.send(frame_of(32, proto::StopUrgent{}));
  only_reply<proto::Ack>(rig, 32);
  CHECK(rig.app.stop_calls == 4);
}

TEST_CASE("link: an urgent e-stop with a payload is obeyed and nacked BAD_LENGTH") {
  Rig rig;
  rig.pump();
  rig.take();
  rig.send(frame(7, static_cast<uint8_t>(proto::MsgId::kEstopUrgent), {0x55}));
  CHECK(rig.app.estop_calls == 1);
  CHECK(only_reply<proto::Nack>(rig, 7).reason == static_cast<uint8_t>(proto::NackReason::kBadLength));
}

TEST_CASE("link: set_motion hands its duration to the App") {
  Rig rig;
  rig.pump();
  rig.take();
  proto::SetMotion motion;
  motion.v_m_s = 0.05f;
  motion.duration_ms = 2500;
  rig.send(frame_of(4, motion));
  only_reply<proto::Ack>(rig, 4);
  CHECK(rig.app.motion_duration_ms == 2500);
}

TEST_CASE("link: a copy damaged by one added byte is dropped unanswered; the retransmission runs once") {
  // Issue 9 item 2: with version 1 framing a 0x01 before the delimiter decoded as the frame plus a
  // 0x00 and passed the CRC; the link nacked BAD_LENGTH and replayed that nack to the good copy.
  Rig rig;
  rig.pump();
  rig.take();
  const Bytes good = frame_of(9, shape_msg(0.61f, 0.35f, 1.57f));
  Bytes longer = good;
  longer.insert(longer.end() - 1, 0x01);
  rig.send(longer);
  CHECK(rig.take().empty());
  CHECK(rig.link.stats().rx_errors == 1);
  CHECK(rig.app.shape_calls == 0);
  Bytes shorter = good;
  shorter.erase(shorter.end() - 2);  // one byte lost
  rig.send(shorter);
  CHECK(rig.take().empty());
  rig.send(good);
  only_reply<proto::Ack>(rig, 9);
  CHECK(rig.app.shape_calls == 1);
  CHECK(rig.link.stats().rx_duplicates == 0);
}

TEST_CASE("link: parameter set answers the value in force; a duplicate set answers it again") {
  Rig rig;
  rig.pump();
  rig.take();
  proto::ParamSet set;
  set.index = 2;  // an int parameter: 4.4 becomes 4
  set.value = 4.4f;
  const Bytes f = frame_of(11, set);
  rig.send(f);
  proto::ParamValue v = only_reply<proto::ParamValue>(rig, 11);
  CHECK(v.index == 2);
  CHECK(v.value == 4.0f);
  CHECK(v.type == static_cast<uint8_t>(proto::ParamType::kInt));
  rig.send(f);
  v = only_reply<proto::ParamValue>(rig, 11);
  CHECK(v.value == 4.0f);
  CHECK(rig.app.param_set_calls == 1);

  set.value = 99.0f;
  rig.send(frame_of(12, set));
  const proto::Nack n = only_reply<proto::Nack>(rig, 12);
  CHECK(n.reason == static_cast<uint8_t>(proto::NackReason::kOutOfRange));
  CHECK(n.detail == 2);
  CHECK(rig.app.params[2] == 4.0f);

  proto::ParamInfoReq req;
  req.index = 1;
  rig.send(frame_of(13, req));
  const proto::ParamInfo info = only_reply<proto::ParamInfo>(rig, 13);
  CHECK(info.count == RecordingApp::kParams);
  CHECK(info.value == 2.0f);
  CHECK(info.name[0] == 'p');
  req.index = 9;
  rig.send(frame_of(14, req));
  CHECK(only_reply<proto::Nack>(rig, 14).reason == static_cast<uint8_t>(proto::NackReason::kNoSuchItem));
}

TEST_CASE("link: unknown ids, firmware ids and wrong lengths are nacked with their reason") {
  Rig rig;
  rig.pump();
  rig.take();
  rig.send(frame(1, 0x7E, {}));
  CHECK(only_reply<proto::Nack>(rig, 1).reason == static_cast<uint8_t>(proto::NackReason::kUnknownMessage));
  rig.send(frame(2, static_cast<uint8_t>(proto::MsgId::kTelemetry), {}));
  CHECK(only_reply<proto::Nack>(rig, 2).reason == static_cast<uint8_t>(proto::NackReason::kNotACommand));
  rig.send(frame(3, static_cast<uint8_t>(proto::MsgId::kSetShape), {1, 2, 3}));
  CHECK(only_reply<proto::Nack>(rig, 3).reason == static_cast<uint8_t>(proto::NackReason::kBadLength));
  CHECK(rig.app.shape_calls == 0);
  rig.send(frame(4, static_cast<uint8_t>(proto::MsgId::kStop), {0}));
  CHECK(only_reply<proto::Nack>(rig, 4).reason == static_cast<uint8_t>(proto::NackReason::kBadLength));
  CHECK(rig.app.stop_calls == 0);
}

TEST_CASE("link: a host with another protocol hash is refused until it says hello with ours") {
  Rig rig;
  rig.pump();
  rig.take();
  rig.send(frame_of(1, hello_req(proto::kProtocolHash ^ 1u)));
  CHECK(only_reply<proto::Hello>(rig, 1).protocol_hash == proto::kProtocolHash);
  CHECK(rig.link.protocol_mismatch());
  rig.send(frame_of(2, shape_msg(0.1f, 0.1f, 0.1f)));
  CHECK(only_reply<proto::Nack>(rig, 2).reason ==
        static_cast<uint8_t>(proto::NackReason::kProtocolMismatch));
  CHECK(rig.app.shape_calls == 0);
  rig.send(frame_of(3, hello_req()));
  only_reply<proto::Hello>(rig, 3);
  rig.send(frame_of(4, shape_msg(0.1f, 0.1f, 0.1f)));
  only_reply<proto::Ack>(rig, 4);
  CHECK(rig.app.shape_calls == 1);
}

TEST_CASE("link: garbage, an oversize frame and a bad CRC are dropped; the next frame is taken") {
  Rig rig;
  rig.pump();
  rig.take();
  Bytes junk(600, 0x55);  // longer than any frame, no delimiter
  rig.send(junk);
  rig.send(frame_of(19, proto::Stop{}));  // ends the junk: lost with it (the host will resend)
  CHECK(rig.app.stop_calls == 0);
  Bytes good = frame_of(20, proto::Stop{});
  Bytes bad = good;
  bad[3] ^= 0x01;  // one bit flipped
  rig.send(bad);
  rig.send(good);
  only_reply<proto::Ack>(rig, 20);
  CHECK(rig.app.stop_calls == 1);
  CHECK(rig.link.stats().rx_oversize == 1);
  CHECK(rig.link.stats().rx_errors == 2);
  CHECK(rig.link.stats().rx_frames == 1);
}

TEST_CASE("link: the receiver keeps exactly what the largest host message needs") {
  // kRxKeptBytes comes from the protocol generator's kMaxHostPayload: every command and query fits,
  // and the largest fills it (a new, longer host message in htetro.json grows the buffer by itself).
  size_t largest = 0;
  for (int id = 0; id < proto::kFromFirmwareBit; ++id) {
    proto::with_message_type(static_cast<uint8_t>(id), [&](auto& m) {
      if (m.kPayloadBytes > largest) largest = m.kPayloadBytes;
    });
  }
  CHECK(largest == proto::ExternalPose::kPayloadBytes);  // today's largest: x, y, heading, time
  CHECK(largest == proto::kMaxHostPayload);
  CHECK(Link::kRxKeptBytes == proto::kFrameHeaderBytes + largest + proto::kFrameCrcBytes);
}

TEST_CASE("link: a payload longer than its message is refused BAD_LENGTH up to the protocol's largest") {
  Rig rig;
  rig.pump();
  rig.take();
  const uint8_t nack_bad_length = static_cast<uint8_t>(proto::NackReason::kBadLength);
  // Far longer than the receiver keeps, within max_payload: decoded, CRC-checked, answered.
  rig.send(frame(1, static_cast<uint8_t>(proto::MsgId::kSetShape), Bytes(100, 0x3F)));
  CHECK(only_reply<proto::Nack>(rig, 1).reason == nack_bad_length);
  CHECK(rig.app.shape_calls == 0);
  rig.send(frame(2, static_cast<uint8_t>(proto::MsgId::kExternalPose), Bytes(proto::kMaxHostPayload + 1, 7)));
  CHECK(only_reply<proto::Nack>(rig, 2).reason == nack_bad_length);
  // An e-stop is obeyed whatever its length, also one of the largest payload, with zeros in it.
  Bytes long_estop(proto::kMaxPayload, 0);
  long_estop[17] = 9;
  rig.send(frame(3, static_cast<uint8_t>(proto::MsgId::kEstop), long_estop));
  CHECK(rig.app.estop_calls == 1);
  CHECK(only_reply<proto::Nack>(rig, 3).reason == nack_bad_length);
  // A long frame with a CRC error is dropped like any other.
  Bytes damaged = frame(4, static_cast<uint8_t>(proto::MsgId::kEstop), Bytes(150, 0x11));
  damaged[120] ^= 0x04;
  rig.send(damaged);
  CHECK(rig.take().empty());
  CHECK(rig.app.estop_calls == 1);
  CHECK(rig.link.stats().rx_errors == 1);
  CHECK(rig.link.stats().rx_oversize == 0);
  CHECK(rig.link.stats().rx_frames == 3);
}

TEST_CASE("link: a frame longer than the protocol allows is dropped unanswered and counted as oversize") {
  Rig rig;
  rig.pump();
  rig.take();
  // One byte over max_payload, with a correct length byte and CRC: not a frame of this protocol.
  rig.send(frame(5, static_cast<uint8_t>(proto::MsgId::kEstop), Bytes(proto::kMaxPayload + 1, 0x22)));
  CHECK(rig.take().empty());
  CHECK(rig.app.estop_calls == 0);
  CHECK(rig.link.stats().rx_oversize == 1);
  CHECK(rig.link.stats().rx_errors == 1);
  CHECK(rig.link.stats().rx_frames == 0);
  // The receiver is in step again at the next delimiter.
  rig.send(frame_of(6, proto::Stop{}));
  only_reply<proto::Ack>(rig, 6);
  CHECK(rig.app.stop_calls == 1);
  CHECK(rig.link.stats().rx_oversize == 1);
}

TEST_CASE("link: a COBS code that runs past the delimiter is a damaged frame") {
  Rig rig;
  rig.pump();
  rig.take();
  Bytes cut = frame_of(7, proto::Stop{});  // 01 05 07 12 .. .. 00 after COBS: cut its last byte
  cut.erase(cut.end() - 2);
  rig.send(cut);
  CHECK(rig.take().empty());
  CHECK(rig.link.stats().rx_errors == 1);
  CHECK(rig.app.stop_calls == 0);
}

TEST_CASE("link: a corrupted stream never runs a command that was not sent, and resynchronises") {
  std::mt19937 rng(1234);
  for (int round = 0; round < 200; ++round) {
    Rig rig;
    rig.pump();
    rig.take();
    Bytes stream;
    const int n_frames = 8;
    for (int k = 0; k < n_frames; ++k) {
      proto::SetMotion m;
      m.v_m_s = 0.01f * static_cast<float>(k);
      m.phi_rad = 0.5f;
      m.omega_rad_s = -0.25f;
      Bytes f = frame_of(static_cast<uint8_t>(k + 1), m);
      stream.insert(stream.end(), f.begin(), f.end());
    }
    // Damage: flip bits, drop bytes, insert bytes, duplicate a frame.
    const int damage = static_cast<int>(rng() % 6) + 1;
    for (int d = 0; d < damage && !stream.empty(); ++d) {
      const size_t at = rng() % stream.size();
      switch (rng() % 3) {
        case 0: stream[at] ^= static_cast<uint8_t>(1u << (rng() % 8)); break;
        case 1: stream.erase(stream.begin() + static_cast<long>(at)); break;
        default: stream.insert(stream.begin() + static_cast<long>(at), static_cast<uint8_t>(rng())); break;
      }
    }
    rig.send(stream);
    // Whatever got through was one of the commands sent, bit for bit.
    if (rig.app.motion_calls > 0) {
      const float v = rig.app.motion[0];
      bool known = false;
      for (int k = 0; k < n_frames; ++k) known = known || v == 0.01f * static_cast<float>(k);
      CHECK(known);
      CHECK(rig.app.motion[1] == 0.5f);
      CHECK(rig.app.motion[2] == -0.25f);
    }
    CHECK(rig.app.motion_calls <= n_frames);
    // And a clean frame after the damage is always taken.
    const int before = rig.app.stop_calls;
    rig.send(Bytes{0});
    rig.send(frame_of(100, proto::Stop{}));
    CHECK(rig.app.stop_calls == before + 1);
    bool all_good = false;
    frames_in(rig.port.tx, &all_good);
    CHECK(all_good);  // everything the firmware sent is well formed
  }
}

TEST_CASE("link: with no TX room the link leaves commands in the UART instead of running them unanswered") {
  Rig rig;
  rig.pump();
  rig.take();
  // The port's TX ring one byte short of the largest reply (a telemetry frame and an event are in it).
  rig.port.tx_room = proto::encoded_frame_bytes(proto::kMaxReplyPayload) - 1;
  rig.port.push(frame_of(30, proto::Stop{}));
  for (int i = 0; i < 50; ++i) rig.link.poll(rig.now_us);
  CHECK(rig.app.stop_calls == 0);
  CHECK_FALSE(rig.port.rx.empty());
  CHECK(rig.link.stats().tx_dropped == 0);
  CHECK_FALSE(rig.link.send_telemetry(rig.now_us));  // no room: dropped and counted
  CHECK(rig.link.stats().tx_dropped == 1);
  REQUIRE(rig.link.send_event(proto::EventCode::kSettled, proto::EventLevel::kInfo, 0, 0, rig.now_us));
  rig.link.poll(rig.now_us);  // the event fits: it goes out, the stop still waits
  CHECK(rig.app.stop_calls == 0);
  rig.port.tx_room = InstantPort::kUnlimited;
  rig.pump(40);
  CHECK(rig.app.stop_calls == 1);
  std::vector<Frame> frames = rig.take();
  REQUIRE(frames.size() == 2);
  proto::Event event;
  CHECK(as(frames[0], &event));
  proto::Ack ack;
  REQUIRE(as(frames[1], &ack));
  CHECK(ack.re_seq == 30);
}

TEST_CASE("link: telemetry follows the subscription and carries the link statistics") {
  Rig rig;
  rig.pump();
  rig.take();
  rig.app.telemetry.cycle = 77;
  proto::TelemetrySubscribe sub;
  sub.period_cycles = 3;
  rig.send(frame_of(1, sub));
  only_reply<proto::Ack>(rig, 1);
  for (int i = 0; i < 9; ++i) rig.link.on_control_cycle(rig.now_us);
  rig.pump();
  std::vector<Frame> frames = rig.take();
  REQUIRE(frames.size() == 3);
  proto::Telemetry t;
  REQUIRE(as(frames[0], &t));
  CHECK(t.cycle == 77);
  CHECK(t.link_rx_frames == 1);
  CHECK(t.link_tx_frames == rig.link.stats().tx_frames - 2);
  // Firmware frames are numbered, so the host can count what it lost.
  CHECK(static_cast<uint8_t>(frames[1].seq - frames[0].seq) == 1);
  sub.period_cycles = 0;
  rig.send(frame_of(2, sub));
  rig.take();
  for (int i = 0; i < 9; ++i) rig.link.on_control_cycle(rig.now_us);
  rig.pump();
  CHECK(rig.take().empty());
  // A new session (hello) starts with telemetry off...
  sub.period_cycles = 1;
  rig.send(frame_of(3, sub));
  rig.send(frame_of(4, hello_req()));
  rig.take();
  rig.link.on_control_cycle(rig.now_us);
  rig.pump();
  CHECK(rig.take().empty());
  // A retransmitted hello is answered again and counted as a duplicate.
  const uint32_t dups = rig.link.stats().rx_duplicates;
  rig.send(frame_of(4, hello_req()));
  CHECK(only_reply<proto::Hello>(rig, 4).protocol_hash == proto::kProtocolHash);
  CHECK(rig.link.stats().rx_duplicates == dups + 1);
}

TEST_CASE("link: heartbeat at its period, events queued, last valid frame time for the failsafe") {
  Rig rig;
  rig.link.set_heartbeat_period_us(1000000);
  rig.pump();
  rig.take();
  CHECK_FALSE(rig.link.host_seen());
  rig.now_us += 1000000;
  rig.pump(1);
  std::vector<Frame> frames = rig.take();
  REQUIRE(frames.size() == 1);
  proto::Heartbeat hb;
  CHECK(as(frames[0], &hb));
  CHECK(hb.time_us == rig.now_us - 100);

  for (int i = 0; i < Link::kEventQueue; ++i)
    CHECK(rig.link.send_event(proto::EventCode::kFaultRaised, proto::EventLevel::kError, i, 0, 5));
  CHECK_FALSE(rig.link.send_event(proto::EventCode::kFaultRaised, proto::EventLevel::kError, 9, 0, 5));
  rig.pump(1);
  frames = rig.take();
  REQUIRE(frames.size() == Link::kEventQueue);
  proto::Event e;
  REQUIRE(as(frames[3], &e));
  CHECK(e.arg0 == 3);
  CHECK(e.code == static_cast<uint8_t>(proto::EventCode::kFaultRaised));

  Bytes bad = frame_of(1, proto::Stop{});
  bad[2] ^= 0x40;
  rig.send(bad);
  CHECK_FALSE(rig.link.host_seen());
  const uint32_t t = rig.now_us;
  rig.send(frame_of(1, proto::HostHeartbeat{}));
  CHECK(rig.link.host_seen());
  CHECK(rig.link.last_valid_frame_us() >= t);
  only_reply<proto::Ack>(rig, 1);
}

TEST_CASE("link: queued events go out oldest first as TX room allows, across many fills of the queue") {
  Rig rig;
  rig.pump();
  rig.take();
  const size_t event_frame = proto::encoded_frame_bytes(proto::Event::kPayloadBytes);
  int32_t next_sent = 0;    // arg0 of the next event offered
  int32_t next_seen = 0;    // arg0 the host must see next
  uint32_t dropped = 0;
  for (int round = 0; round < 25; ++round) {
    // Offer 1..4 events, then let 0..2 frames' worth of room open: the queue fills, drains, wraps.
    const int offered = 1 + round % 4;
    for (int k = 0; k < offered; ++k) {
      if (rig.link.send_event(proto::EventCode::kSettled, proto::EventLevel::kInfo, next_sent, 0, 1)) {
        ++next_sent;
      } else {
        ++dropped;  // full: this one is refused, the queued ones stay
      }
    }
    rig.port.tx_room = event_frame * static_cast<size_t>(round % 3);
    rig.link.poll(rig.now_us);
    for (const Frame& f : rig.take()) {
      proto::Event e;
      REQUIRE(as(f, &e));
      CHECK(e.arg0 == next_seen);
      ++next_seen;
    }
  }
  rig.port.tx_room = InstantPort::kUnlimited;
  rig.pump(1);
  for (const Frame& f : rig.take()) {
    proto::Event e;
    REQUIRE(as(f, &e));
    CHECK(e.arg0 == next_seen);
    ++next_seen;
  }
  CHECK(next_seen == next_sent);  // every accepted event arrived, in order, once
  CHECK(dropped > 0);
  CHECK(rig.link.stats().tx_dropped == dropped);
}

TEST_CASE("link: an e-stop is obeyed even when its frame has a wrong length") {
  Rig rig;
  rig.pump();
  rig.take();
  rig.send(frame(5, static_cast<uint8_t>(proto::MsgId::kEstop), {1}));
  CHECK(rig.app.estop_calls == 1);
  CHECK(only_reply<proto::Nack>(rig, 5).reason == static_cast<uint8_t>(proto::NackReason::kBadLength));
}

TEST_CASE("link: a frame built in the port's own buffer is the frame the copy path sends, byte for byte") {
  // The Mega's UART offers its TX ring (reserve_write): frames are built there with no copy. The same
  // session on a port that offers it and on one that does not must put the same bytes on the wire.
  Rig copied;
  Rig in_place;
  in_place.port.in_place = true;
  for (Rig* rig : {&copied, &in_place}) {
    rig->app.hello.build_id = 0xBEEF;
    rig->pump();
    proto::TelemetrySubscribe sub;
    sub.period_cycles = 1;
    rig->send(frame_of(1, sub));
    rig->send(frame_of(2, shape_msg(0.5f, 0.6f, 0.7f)));
    rig->app.shape_status = Status::kCollision;
    rig->send(frame_of(3, shape_msg(0.1f, 0.2f, 0.3f)));  // nacked
    rig->send(frame_of(3, shape_msg(0.1f, 0.2f, 0.3f)));  // its duplicate
    for (int i = 0; i < 5; ++i) {
      rig->link.send_event(proto::EventCode::kSettled, proto::EventLevel::kInfo, i, -i, rig->now_us);
      rig->link.on_control_cycle(rig->now_us);
      rig->pump();
    }
    rig->send(frame_of(4, hello_req()));
  }
  CHECK(in_place.port.commits > 0);  // the acks and nacks at least (wire images here)
  CHECK(in_place.port.bad_commits == 0);
  CHECK(in_place.port.tx.size() > 500);
  CHECK(in_place.port.tx == copied.port.tx);
  CHECK(frames_in(in_place.port.tx).size() == frames_in(copied.port.tx).size());
}
