// The generated C++ codec and the firmware link against protocol/vectors/frames.json, the same file
// pytest checks the Python codec against.
#include <doctest/doctest.h>

#include <stdio.h>
#include <stdlib.h>

#include <map>
#include <string>

#include "test_link_support.h"

using namespace htetro;
using namespace htetro::linktest;

namespace {

// ----------------------------------------------------------- a JSON reader just big enough for vectors

struct Json {
  enum Kind { kNull, kNumber, kString, kArray, kObject } kind = kNull;
  double number = 0.0;
  std::string text;
  std::vector<Json> items;
  std::map<std::string, Json> fields;
  const Json& operator[](const char* key) const {
    auto it = fields.find(key);
    REQUIRE_MESSAGE(it != fields.end(), "missing key " << key);
    return it->second;
  }
};

class Parser {
 public:
  explicit Parser(const std::string& s) : s_(s) {}
  Json value() {
    space();
    Json j;
    const char c = s_[i_];
    if (c == '{') {
      j.kind = Json::kObject;
      ++i_;
      while (space(), s_[i_] != '}') {
        const std::string key = string();
        space();
        ++i_;  // ':'
        j.fields[key] = value();
        space();
        if (s_[i_] == ',') ++i_;
      }
      ++i_;
    } else if (c == '[') {
      j.kind = Json::kArray;
      ++i_;
      while (space(), s_[i_] != ']') {
        j.items.push_back(value());
        space();
        if (s_[i_] == ',') ++i_;
      }
      ++i_;
    } else if (c == '"') {
      j.kind = Json::kString;
      j.text = string();
    } else {
      j.kind = Json::kNumber;
      char* end = nullptr;
      j.number = strtod(s_.c_str() + i_, &end);
      i_ = static_cast<size_t>(end - s_.c_str());
    }
    return j;
  }

 private:
  void space() {
    while (i_ < s_.size() && (s_[i_] == ' ' || s_[i_] == '\n' || s_[i_] == '\r' || s_[i_] == '\t')) ++i_;
  }
  std::string string() {
    std::string out;
    ++i_;  // opening quote
    while (s_[i_] != '"') {
      if (s_[i_] == '\\') ++i_;  // vectors hold plain ASCII: an escape is the next char
      out += s_[i_++];
    }
    ++i_;
    return out;
  }
  const std::string& s_;
  size_t i_ = 0;
};

Json load_vectors() {
  const std::string path = std::string(HTETRO_SOURCE_DIR) + "/protocol/vectors/frames.json";
  FILE* f = fopen(path.c_str(), "rb");
  REQUIRE_MESSAGE(f != nullptr, "cannot open " << path);
  std::string text;
  char buf[4096];
  size_t n;
  while ((n = fread(buf, 1, sizeof buf, f)) > 0) text.append(buf, n);
  fclose(f);
  return Parser(text).value();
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
      v = static_cast<T>(j.number);
    } else {
      CHECK(static_cast<double>(v) == j.number);  // float32 stored exactly in the vectors
    }
  }
  template <class T>
  void scalar(const char* name, T& v) {
    INFO("field " << name);
    one(fields[name], v);
    ++checked;
  }
  template <class T>
  void array(const char* name, T* v, size_t count) {
    INFO("field " << name);
    const Json& j = fields[name];
    REQUIRE(j.items.size() == count);
    for (size_t i = 0; i < count; ++i) one(j.items[i], v[i]);
    ++checked;
  }
  void text(const char* name, char* v, size_t count) {
    INFO("field " << name);
    const std::string& want = fields[name].text;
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
  CHECK(static_cast<uint32_t>(doc["protocol_hash"].number) == proto::kProtocolHash);
  const Json& vectors = doc["vectors"];
  REQUIRE(vectors.items.size() >= 20);
  for (const Json& v : vectors.items) {
    INFO("vector " << v["name"].text);
    const uint8_t id = static_cast<uint8_t>(v["id"].number);
    const Bytes payload = hex(v["payload"].text);
    const bool known = proto::with_message_type(id, [&](auto& msg) {
      // decode: every field as in the vector
      REQUIRE(decode(payload.data(), payload.size(), msg));
      FieldCheck check{v["fields"], false};
      visit_fields(msg, check);
      CHECK(check.checked == static_cast<int>(v["fields"].fields.size()));
      // encode from the vector's fields: the same payload and the same wire frame
      using M = typename std::remove_reference<decltype(msg)>::type;
      M built;
      FieldCheck set{v["fields"], true};
      visit_fields(built, set);
      VecSink sink;
      encode(built, sink);
      CHECK(sink.bytes == payload);
      CHECK(frame_of(static_cast<uint8_t>(v["seq"].number), built) == hex(v["frame"].text));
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
  for (const Json& v : doc["vectors"].items) by_name[v["name"].text] = &v;

  // set_shape (seq 7) -> the ack vector (the link's second frame, after the boot hello).
  {
    Rig rig;
    rig.pump();
    rig.port.tx.clear();
    rig.send(hex((*by_name["set_shape_paper_case"])["frame"].text));
    CHECK(rig.app.shape_calls == 1);
    CHECK(rig.app.shape[0] == static_cast<float>((*by_name["set_shape_paper_case"])["fields"]["theta_rad"].items[0].number));
    CHECK(rig.port.tx == hex((*by_name["ack"])["frame"].text));
  }
  // The same with a refusal -> the nack vector.
  {
    Rig rig;
    rig.app.shape_status = Status::kCollision;
    rig.pump();
    rig.port.tx.clear();
    rig.send(hex((*by_name["set_shape_paper_case"])["frame"].text));
    CHECK(rig.port.tx == hex((*by_name["nack_collision"])["frame"].text));
  }
  // hello_req -> the hello vector, filled by the app from the vector's fields.
  {
    Rig rig;
    const Json& hv = *by_name["hello"];
    FieldCheck set{hv["fields"], true};
    visit_fields(rig.app.hello, set);
    rig.pump();
    rig.port.tx.clear();
    rig.send(hex((*by_name["hello_req"])["frame"].text));
    CHECK(rig.port.tx == hex(hv["frame"].text));
  }
  // Every host vector is taken by the link as a valid frame (no CRC or framing error).
  for (const auto& kv : by_name) {
    const Json& v = *kv.second;
    if (static_cast<uint8_t>(v["id"].number) & proto::kFromFirmwareBit) continue;
    INFO("vector " << kv.first);
    Rig rig;
    rig.pump();
    rig.send(hex(v["frame"].text));
    CHECK(rig.link.stats().rx_frames == 1);
    CHECK(rig.link.stats().rx_errors == 0);
  }
}

TEST_CASE("protocol: frame sizes fit the firmware's buffers") {
  CHECK(proto::Telemetry::kPayloadBytes <= proto::kMaxPayload);
  CHECK(proto::encoded_frame_bytes(proto::Telemetry::kPayloadBytes) <= Link::kTxCapacity);
  CHECK(proto::encoded_frame_bytes(proto::Telemetry::kPayloadBytes) +
            proto::encoded_frame_bytes(proto::kMaxReplyPayload) <= Link::kTxCapacity);
  CHECK(proto::encoded_frame_bytes(0) == 6);  // overhead of a frame: COBS 1, seq, id, CRC 2, 0x00
}
