// The generated C++ codec and the firmware link against protocol/vectors/frames.json, the same file
// pytest checks the Python codec against. The JSON is read with nlohmann::json (Debian's
// nlohmann-json3-dev). Nothing inside INFO() may itself assert: doctest evaluates INFO's expression
// while it reports a failure, under its reporter lock, and an assertion there re-enters it and hangs
// the run; so every INFO names a value computed before it.
#include <doctest/doctest.h>

#include <stdio.h>
#include <stdlib.h>

#include <fstream>
#include <map>
#include <string>

#include <nlohmann/json.hpp>

#include "board_limits.h"
#include "test_link_support.h"

using namespace htetro;
using namespace htetro::linktest;

namespace {

using Json = nlohmann::json;

Json load_vectors() {
  const std::string path = std::string(HTETRO_SOURCE_DIR) + "/protocol/vectors/frames.json";
  std::ifstream in(path);
  REQUIRE_MESSAGE(in.good(), "cannot open " << path);
  return Json::parse(in);
}

Bytes hex(const std::string& s) {
  Bytes out;
  for (size_t i = 0; i + 1 < s.size(); i += 2) {
    out.push_back(static_cast<uint8_t>(strtoul(s.substr(i, 2).c_str(), nullptr, 16)));
  }
  return out;
}

// Compares (or, with assign, sets) each field of a message with the vector's "fields".
struct FieldCheck {
  const Json& fields;
  bool assign;
  int checked = 0;

  template <class T>
  void one(const Json& j, T& v) {
    if (assign) {
      v = static_cast<T>(j.get<double>());
    } else {
      CHECK(static_cast<double>(v) == j.get<double>());  // float32 stored exactly in the vectors
    }
  }
  template <class T>
  void scalar(const char* name, T& v) {
    INFO("field " << name);
    one(fields.at(name), v);
    ++checked;
  }
  template <class T>
  void array(const char* name, T* v, size_t count) {
    INFO("field " << name);
    const Json& j = fields.at(name);
    REQUIRE(j.size() == count);
    for (size_t i = 0; i < count; ++i) one(j.at(i), v[i]);
    ++checked;
  }
  void text(const char* name, char* v, size_t count) {
    INFO("field " << name);
    const std::string want = fields.at(name).get<std::string>();
    if (assign) {
      memset(v, 0, count);
      memcpy(v, want.data(), want.size() < count ? want.size() : count);
    } else {
      CHECK(std::string(v, strnlen(v, count)) == want);
    }
    ++checked;
  }
};

}  // namespace

TEST_CASE("protocol vectors: the generated C++ codec encodes and decodes every vector bit for bit") {
  const Json doc = load_vectors();
  CHECK(doc.at("protocol_hash").get<uint32_t>() == proto::kProtocolHash);
  const Json& vectors = doc.at("vectors");
  REQUIRE(vectors.size() >= 20);
  for (const Json& v : vectors) {
    const std::string name = v.at("name").get<std::string>();
    INFO("vector " << name);
    const uint8_t id = v.at("id").get<uint8_t>();
    const Bytes payload = hex(v.at("payload").get<std::string>());
    const Bytes wire = hex(v.at("frame").get<std::string>());
    const uint8_t seq = v.at("seq").get<uint8_t>();
    const Json& fields = v.at("fields");
    const bool known = proto::with_message_type(id, [&](auto& msg) {
      // decode: every field as in the vector
      REQUIRE(decode(payload.data(), payload.size(), msg));
      FieldCheck check{fields, false};
      visit_fields(msg, check);
      CHECK(check.checked == static_cast<int>(fields.size()));
      // encode from the vector's fields: the same payload and the same wire frame
      using M = typename std::remove_reference<decltype(msg)>::type;
      M built;
      FieldCheck set{fields, true};
      visit_fields(built, set);
      VecSink sink;
      encode(built, sink);
      CHECK(sink.bytes == payload);
      CHECK(frame_of(seq, built) == wire);
      // a payload one byte short or long is refused
      if (!payload.empty()) CHECK_FALSE(decode(payload.data(), payload.size() - 1, msg));
      Bytes longer = payload;
      longer.push_back(0);
      CHECK_FALSE(decode(longer.data(), longer.size(), msg));
    });
    CHECK(known);
  }
}

TEST_CASE("protocol vectors: the firmware link takes the host frames and answers with the vector frames") {
  const Json doc = load_vectors();
  std::map<std::string, const Json*> by_name;
  for (const Json& v : doc.at("vectors")) by_name[v.at("name").get<std::string>()] = &v;
  auto wire = [&](const char* name) { return hex(by_name.at(name)->at("frame").get<std::string>()); };

  // set_shape (seq 7) -> the ack vector (the link's second frame, after the boot hello).
  {
    Rig rig;
    rig.pump();
    rig.port.tx.clear();
    rig.send(wire("set_shape_paper_case"));
    CHECK(rig.app.shape_calls == 1);
    const double theta1 = by_name.at("set_shape_paper_case")->at("fields").at("theta_rad").at(0).get<double>();
    CHECK(rig.app.shape[0] == static_cast<float>(theta1));
    CHECK(rig.port.tx == wire("ack"));
  }
  // The same with a refusal -> the nack vector.
  {
    Rig rig;
    rig.app.shape_status = Status::kCollision;
    rig.pump();
    rig.port.tx.clear();
    rig.send(wire("set_shape_paper_case"));
    CHECK(rig.port.tx == wire("nack_collision"));
  }
  // hello_req -> the hello vector, filled by the app from the vector's fields.
  {
    Rig rig;
    FieldCheck set{by_name.at("hello")->at("fields"), true};
    visit_fields(rig.app.hello, set);
    rig.pump();
    rig.port.tx.clear();
    rig.send(wire("hello_req"));
    CHECK(rig.port.tx == wire("hello"));
  }
  // Every host vector is taken by the link as a valid frame (no CRC or framing error).
  for (const auto& kv : by_name) {
    const Json& v = *kv.second;
    if (v.at("id").get<uint8_t>() & proto::kFromFirmwareBit) continue;
    INFO("vector " << kv.first);
    Rig rig;
    rig.pump();
    rig.send(hex(v.at("frame").get<std::string>()));
    CHECK(rig.link.stats().rx_frames == 1);
    CHECK(rig.link.stats().rx_errors == 0);
  }
}

TEST_CASE("protocol vectors: no single-byte insertion, deletion or substitution passes the firmware link") {
  // Every damaged copy of every vector goes through the firmware's own receiver. The only frames it
  // may take are intact copies of the original (a 0x00 added before or after the frame).
  const Json doc = load_vectors();
  long mutations = 0;
  long accepted_damaged = 0;
  long accepted_intact = 0;
  for (const Json& v : doc.at("vectors")) {
    const Bytes wire = hex(v.at("frame").get<std::string>());
    const Bytes body(wire.begin(), wire.end() - 1);  // the frame without its delimiter
    Rig rig;
    rig.pump();
    auto feed = [&](const Bytes& damaged) {
      ++mutations;
      Bytes stream{0};
      stream.insert(stream.end(), damaged.begin(), damaged.end());
      stream.push_back(0);
      int intact = 0;  // pieces between delimiters equal to the original frame
      Bytes piece;
      for (uint8_t b : stream) {
        if (b != 0) {
          piece.push_back(b);
          continue;
        }
        intact += piece == body;
        piece.clear();
      }
      const uint32_t before = rig.link.stats().rx_frames;
      rig.port.push(stream);
      for (int i = 0; i < 64 && !rig.port.rx.empty(); ++i) rig.link.poll(rig.now_us += 100);
      rig.port.tx.clear();
      accepted_damaged += static_cast<long>(rig.link.stats().rx_frames - before) - intact;
      accepted_intact += intact;
    };
    for (size_t i = 0; i <= wire.size(); ++i) {
      for (int b = 0; b < 256; ++b) {
        Bytes m = wire;
        m.insert(m.begin() + static_cast<long>(i), static_cast<uint8_t>(b));
        feed(m);
      }
    }
    for (size_t i = 0; i < wire.size(); ++i) {
      Bytes del = wire;
      del.erase(del.begin() + static_cast<long>(i));
      feed(del);
      for (int b = 0; b < 256; ++b) {
        if (b == wire[i]) continue;
        Bytes m = wire;
        m[i] = static_cast<uint8_t>(b);
        feed(m);
      }
    }
  }
  MESSAGE("firmware link mutation census: " << accepted_damaged << " of " << mutations
                                            << " damaged frames accepted");
  CHECK(mutations > 250000);
  CHECK(accepted_damaged == 0);
  // The census can see a frame: each vector is intact after a 0x00 added before it, or after it.
  CHECK(accepted_intact >= 2 * static_cast<long>(doc.at("vectors").size()));
}

TEST_CASE("protocol: frame sizes fit the firmware's buffers") {
  CHECK(proto::Telemetry::kPayloadBytes <= proto::kMaxPayload);
  // The link writes frames straight into the board's host TX ring, which holds size - 1 bytes: a
  // telemetry frame and the largest reply fit in it together.
  const size_t ring_holds = board::kHostTxBytes - 1;
  CHECK(proto::encoded_frame_bytes(proto::Telemetry::kPayloadBytes) +
            proto::encoded_frame_bytes(proto::kMaxReplyPayload) <= ring_holds);
  CHECK(proto::encoded_frame_bytes(0) == 7);  // overhead: COBS 1, length, seq, id, CRC 2, 0x00
}
