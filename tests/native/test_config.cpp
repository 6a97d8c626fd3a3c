// config.h: every row of the parameter table reaches some module's config, and
// each config takes its values from the rows it names.
#include <doctest/doctest.h>

#include <string.h>

#include <string>
#include <vector>

#include "config.h"

using namespace htetro;

namespace {

// Every module's config built from `p` into zeroed storage (so padding compares
// equal), as raw bytes per module.
struct AllConfigs {
  std::vector<std::vector<uint8_t>> bytes;
  std::vector<std::string> names;

  template <typename T, typename F>
  void add(const char* name, F make) {
    T c;
    memset(static_cast<void*>(&c), 0, sizeof c);
    make(c);
    const uint8_t* b = reinterpret_cast<const uint8_t*>(&c);
    bytes.emplace_back(b, b + sizeof c);
    names.emplace_back(name);
  }

  explicit AllConfigs(const Params& p) {
    add<ControllerConfig>("controller", [&](ControllerConfig& c) { make_controller_config(p, c); });
    add<OdometryConfig>("odometry", [&](OdometryConfig& c) { make_odometry_config(p, c); });
    add<HingeCheckConfig>("hinge_check", [&](HingeCheckConfig& c) { make_hinge_check_config(p, c); });
    add<EncoderConfig>("encoders", [&](EncoderConfig& c) { make_encoder_config(p, c); });
    add<ModbusConfig>("modbus", [&](ModbusConfig& c) { make_modbus_config(p, c); });
    add<RoboclawConfig>("roboclaw", [&](RoboclawConfig& c) { make_roboclaw_config(p, c); });
    add<FirmwareConfig>("firmware", [&](FirmwareConfig& c) { make_firmware_config(p, c); });
    add<PortConfig>("ports", [&](PortConfig& c) { make_port_config(p, c); });
    add<DeviceHealthConfig>("device_health", [&](DeviceHealthConfig& c) { make_device_health_config(p, c); });
  }
};

// Another value the store accepts for `id`, or false when none of the tries is.
bool other_value(const Params& p, uint8_t id, float* out) {
  ParamInfo row;
  REQUIRE(param_info(id, row));
  const float def = row.def;
  const float tries[] = {row.max, row.min, 0.5f * (row.min + row.max), -def, def + 1.0f, def * 0.5f, 0.0f, 132.0f};
  for (float v : tries) {
    if (v == def) continue;
    Params q = p;
    if (q.set(id, v) == Status::kOk) {
      *out = v;
      return true;
    }
  }
  return false;
}

}  // namespace

TEST_CASE("config: a change of any parameter reaches some module's config") {
  const Params defaults;
  const AllConfigs before(defaults);
  for (uint8_t id = 0; id < kParamCount; ++id) {
    ParamInfo row;
    REQUIRE(param_info(id, row));
    CAPTURE(std::string(row.name));
    float v = 0.0f;
    REQUIRE(other_value(defaults, id, &v));
    Params changed = defaults;
    REQUIRE(changed.set(id, v) == Status::kOk);
    const AllConfigs after(changed);
    bool reached = false;
    for (size_t m = 0; m < before.bytes.size(); ++m) reached = reached || before.bytes[m] != after.bytes[m];
    CHECK_MESSAGE(reached, "no module's config depends on this parameter");
  }
}

TEST_CASE("config: each module's fields come from their own parameters") {
  Params p;
  REQUIRE(p.set(kPoseGateM, 0.75f) == Status::kOk);
  REQUIRE(p.set(kWheelCpr, 1000.0f) == Status::kOk);
  REQUIRE(p.set(kLoopPeriodMs, 50.0f) == Status::kOk);
  REQUIRE(p.set(kWheelMapB2W3, 0.0f) == Status::kOk);  // not driven
  REQUIRE(p.set(kBlockSizeM, 0.3f) == Status::kOk);
  OdometryConfig oc;
  make_odometry_config(p, oc);
  CHECK(oc.gate_m == 0.75f);
  CHECK(oc.counts_per_rev == 1000.0f);
  CHECK(oc.stale_after_us == 2u * 50000u);
  CHECK(oc.route[4 + 2].sign == 0);
  CHECK(oc.route[4 + 3].sign != 0);
  CHECK(oc.geom.block_size_m == 0.3f);
  CHECK(oc.turn_lever_m == 0.3f);

  ControllerConfig cc;
  REQUIRE(make_controller_config(p, cc));
  CHECK(cc.dt_s == doctest::Approx(0.05f));
  CHECK(cc.geom.block_size_m == 0.3f);
  CHECK(cc.route[6].sign == 0);
  CHECK(cc.wheel_counts_per_rad == doctest::Approx(1000.0f / kTwoPi));

  REQUIRE(p.set(kEnc2Zero, 1234.0f) == Status::kOk);
  REQUIRE(p.set(kEnc3Dir, -1.0f) == Status::kOk);
  REQUIRE(p.set(kEncTimeoutMs, 7.0f) == Status::kOk);
  EncoderConfig ec;
  make_encoder_config(p, ec);
  CHECK(ec.zero_offset_counts[1] == 1234);
  CHECK(ec.direction[2] == -1);
  CHECK(ec.reply_timeout_us == 7000u);

  REQUIRE(p.set(kRcFailsafeMs, 250.0f) == Status::kOk);
  RoboclawConfig rc;
  make_roboclaw_config(p, rc);
  CHECK(rc.serial_timeout_100ms == 3);  // rounded up: never earlier than asked

  REQUIRE(p.set(kHostTimeoutMs, 800.0f) == Status::kOk);
  REQUIRE(p.set(kPathInline, 12.0f) == Status::kOk);
  FirmwareConfig fc;
  make_firmware_config(p, fc);
  CHECK(fc.period_us == 50000u);
  CHECK(fc.host_timeout_us == 800000u);
  CHECK(fc.path_inline_samples == 12);

  REQUIRE(p.set(kHingeCheckRad, 0.2f) == Status::kOk);
  HingeCheckConfig hc;
  make_hinge_check_config(p, hc);
  CHECK(hc.base_rad == 0.2f);
}
