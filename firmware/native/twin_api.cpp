// The hts_twin_* C API: the exchange loop of htetro.sim.world.World._run_take() in C++.
#include "twin_api.h"

#include <math.h>

#include <memory>
#include <string>
#include <vector>

#include "twin_buses.h"

using htetro::sim::EncoderBus;
using htetro::sim::EncoderBusConfig;
using htetro::sim::ReplySink;
using htetro::sim::RoboclawBus;
using htetro::sim::RoboclawBusConfig;

namespace {

constexpr size_t kTakeBytes = 4096;     // one hts_advance_take's buffer, as the Python back end's
constexpr double kUsPerS = 1e6;
constexpr double kSPerUs = 1e-6;
constexpr double kPlantDueS = 1e-9;     // world.py: a step is due within a ns of its time
constexpr double kEndS = 1e-12;         // world.py: run_until's end
constexpr double kBitsPerByte = 10.0;
constexpr uint8_t kHostPort = 0;
constexpr uint8_t kFromFirmware = 0;
constexpr uint8_t kToFirmware = 1;

struct CaptureRecord {
  double t_s;
  uint8_t port;
  uint8_t direction;
  uint8_t value;
};

}  // namespace

struct hts_twin final : ReplySink {
  hts_twin(hts_sim* board, const RoboclawBusConfig& rc, uint32_t rc_baud_, const EncoderBusConfig& enc,
           bool capture_)
      : sim(board), roboclaws(rc, *this), encoders(enc, *this), rc_baud(rc_baud_), enc_baud(enc.baud),
        capture(capture_) {}

  void reply(uint8_t port, const uint8_t* data, size_t len, double start_s) override {
    if (len == 0) return;
    hts_write_rx(sim, port, data, len, start_s * kUsPerS);  // -2: UART off, the bytes are lost
    if (capture) record_to_firmware(port, data, len, start_s);
  }

  // world.py _to_fw(): each byte's finish time at the port's present baud, after the line is free.
  void record_to_firmware(uint8_t port, const uint8_t* data, size_t len, double start_s) {
    const uint32_t baud = hts_baud(sim, port);
    const double byte_s = kBitsPerByte / (baud != 0 ? baud : 1);
    double t = start_s > line_free_s[port] ? start_s : line_free_s[port];
    for (size_t i = 0; i < len; ++i) {
      t += byte_s;
      records.push_back(CaptureRecord{t, port, kToFirmware, data[i]});
    }
    line_free_s[port] = t;
  }

  void record_from_firmware(uint8_t port, const uint8_t* data, const double* times, size_t len) {
    for (size_t i = 0; i < len; ++i) records.push_back(CaptureRecord{times[i], port, kFromFirmware, data[i]});
  }

  void check_bauds() {
    roboclaws.baud_mismatch = hts_baud(sim, RoboclawBus::kPort) != rc_baud;
    encoders.baud_mismatch = hts_baud(sim, EncoderBus::kPort) != enc_baud;
  }

  hts_sim* sim;
  RoboclawBus roboclaws;
  EncoderBus encoders;
  uint32_t rc_baud;
  uint32_t enc_baud;
  bool capture;
  double line_free_s[HTS_PORT_COUNT] = {0.0, 0.0, 0.0};
  std::vector<CaptureRecord> records;
  size_t records_taken = 0;
  uint8_t data[kTakeBytes];
  double times_s[kTakeBytes];
  std::vector<uint8_t> more_data[HTS_PORT_COUNT];
  std::vector<double> more_times[HTS_PORT_COUNT];
};

namespace {

// What a take beyond one full buffer leaves waiting, port by port (native_fut.py advance_take's tail).
void take_rest(hts_twin* twin) {
  constexpr size_t kChunk = 256;
  uint8_t data[kChunk];
  double times_us[kChunk];
  for (uint8_t p = 0; p < HTS_PORT_COUNT; ++p) {
    twin->more_data[p].clear();
    twin->more_times[p].clear();
    for (;;) {
      const int64_t got = hts_read_tx(twin->sim, p, data, times_us, kChunk);
      for (int64_t i = 0; i < got; ++i) {
        twin->more_data[p].push_back(data[i]);
        twin->more_times[p].push_back(times_us[i] * kSPerUs);
      }
      if (got < static_cast<int64_t>(kChunk)) break;
    }
  }
}

}  // namespace

extern "C" {

hts_twin* hts_twin_create(hts_sim* sim, const double* c, size_t count, const char* version, int capture) {
  if (sim == nullptr || c == nullptr || count != HTS_TWIN_CONFIG_COUNT) return nullptr;
  RoboclawBusConfig rc;
  rc.first_address = static_cast<uint8_t>(c[HTS_TWIN_RC_FIRST_ADDRESS]);
  rc.count = static_cast<uint8_t>(c[HTS_TWIN_RC_COUNT]);
  rc.reply_latency_s = c[HTS_TWIN_RC_REPLY_LATENCY_S];
  rc.gap_discard_s = c[HTS_TWIN_RC_GAP_DISCARD_S];
  rc.top_qpps = c[HTS_TWIN_RC_TOP_QPPS];
  rc.accel_qpps_s2 = c[HTS_TWIN_RC_ACCEL_QPPS_S2];
  rc.noise_qpps = c[HTS_TWIN_RC_NOISE_QPPS];
  rc.time_constant_s = c[HTS_TWIN_RC_TIME_CONSTANT_S];
  rc.battery_v = c[HTS_TWIN_RC_BATTERY_V];
  rc.version = version != nullptr ? version : "";
  rc.battery_drain_v_per_s = c[HTS_TWIN_RC_BATTERY_DRAIN_V_PER_S];
  rc.rc_error_address = c[HTS_TWIN_RC_ERROR_ADDRESS];
  rc.rc_error_bits = c[HTS_TWIN_RC_ERROR_BITS];
  rc.rc_error_at_s = c[HTS_TWIN_RC_ERROR_AT_S];
  rc.stall_index = static_cast<int>(c[HTS_TWIN_RC_STALL_INDEX]);
  rc.stall_at_s = c[HTS_TWIN_RC_STALL_AT_S];
  rc.free_current_a = c[HTS_TWIN_RC_FREE_CURRENT_A];
  rc.stall_current_a = c[HTS_TWIN_RC_STALL_CURRENT_A];
  rc.ambient_c = c[HTS_TWIN_RC_AMBIENT_C];
  rc.heat_c_per_a2 = c[HTS_TWIN_RC_HEAT_C_PER_A2];
  rc.thermal_tau_s = c[HTS_TWIN_RC_THERMAL_TAU_S];
  rc.ispeed_step_qpps = c[HTS_TWIN_RC_ISPEED_STEP_QPPS];
  if (!(rc.thermal_tau_s > 0.0) || !(rc.top_qpps > 0.0)) return nullptr;
  if (rc.count < 1 || rc.count > RoboclawBus::kMaxControllers) return nullptr;
  EncoderBusConfig enc;
  enc.baud = static_cast<uint32_t>(c[HTS_TWIN_ENC_BAUD]);
  for (int j = 0; j < 3; ++j) {
    enc.addresses[j] = static_cast<uint8_t>(c[HTS_TWIN_ENC_ADDRESS_0 + j]);
    enc.zero_counts[j] = static_cast<int32_t>(c[HTS_TWIN_ENC_ZERO_0 + j]);
    enc.direction[j] = static_cast<int32_t>(c[HTS_TWIN_ENC_DIRECTION_0 + j]);
  }
  enc.register_address = static_cast<uint16_t>(c[HTS_TWIN_ENC_REGISTER]);
  enc.counts_per_rev = static_cast<uint32_t>(c[HTS_TWIN_ENC_COUNTS_PER_REV]);
  enc.resolution_deg = c[HTS_TWIN_ENC_RESOLUTION_DEG];
  enc.reply_latency_s = c[HTS_TWIN_ENC_REPLY_LATENCY_S];
  if (enc.baud == 0 || enc.counts_per_rev < 2) return nullptr;
  hts_twin* twin = new hts_twin(sim, rc, static_cast<uint32_t>(c[HTS_TWIN_RC_BAUD]), enc, capture != 0);
  twin->check_bauds();
  return twin;
}

void hts_twin_destroy(hts_twin* twin) { delete twin; }

int hts_twin_run(hts_twin* twin, hts_twin_io* io) {
  const double until_s = io->until_s;
  const double next_plant_s = io->next_plant_s;
  for (int j = 0; j < 3; ++j) twin->encoders.theta_rad[j] = io->theta_rad[j];
  io->host_count = 0;
  const size_t max = io->host_max > 0 ? static_cast<size_t>(io->host_max) : 0;
  const double target_s = until_s < next_plant_s ? until_s : next_plant_s;
  const double end_s = until_s - kEndS;
  double now = hts_now_us(twin->sim) * kSPerUs;
  int64_t counts[HTS_PORT_COUNT];
  for (;;) {
    const double before = now;
    now = hts_advance_take(twin->sim, target_s, twin->data, twin->times_s, kTakeBytes, counts);
    const size_t n0 = static_cast<size_t>(counts[0]);
    const size_t n1 = static_cast<size_t>(counts[1]);
    const size_t n2 = static_cast<size_t>(counts[2]);
    const bool overflow = n0 + n1 + n2 == kTakeBytes;
    if (overflow) take_rest(twin);
    // The world's _deliver(): host, then the Roboclaw bus, then the encoder bus.
    const uint8_t* part[HTS_PORT_COUNT] = {twin->data, twin->data + n0, twin->data + n0 + n1};
    const double* part_t[HTS_PORT_COUNT] = {twin->times_s, twin->times_s + n0, twin->times_s + n0 + n1};
    const size_t part_n[HTS_PORT_COUNT] = {n0, n1, n2};
    bool host = false;
    for (uint8_t p = 0; p < HTS_PORT_COUNT; ++p) {
      std::vector<uint8_t> joined;
      std::vector<double> joined_t;
      const uint8_t* d = part[p];
      const double* t = part_t[p];
      size_t n = part_n[p];
      if (overflow && !twin->more_data[p].empty()) {
        joined.assign(d, d + n);
        joined.insert(joined.end(), twin->more_data[p].begin(), twin->more_data[p].end());
        joined_t.assign(t, t + n);
        joined_t.insert(joined_t.end(), twin->more_times[p].begin(), twin->more_times[p].end());
        d = joined.data();
        t = joined_t.data();
        n = joined.size();
      }
      if (n == 0) continue;
      if (twin->capture) twin->record_from_firmware(p, d, t, n);
      if (p == kHostPort) {
        // Bytes of this exchange after those held back (a frame's start) in this call.
        size_t at = static_cast<size_t>(io->host_count);
        bool delimiter = false;
        for (size_t i = 0; i < n; ++i) {
          delimiter = delimiter || d[i] == 0;
          if (at < max) {
            io->host_data[at] = d[i];
            io->host_times_s[at] = t[i];
            ++at;
          }
        }
        io->host_count = static_cast<int64_t>(at);
        host = io->whole_frames == 0 || delimiter || at >= HTS_TWIN_HOST_BATCH;
      } else if (p == RoboclawBus::kPort) {
        twin->roboclaws.feed(d, t, n);
      } else {
        twin->encoders.feed(d, t, n);
      }
    }
    io->now_s = now;
    if (now >= next_plant_s - kPlantDueS) return HTS_TWIN_PLANT;
    if (now <= before) return HTS_TWIN_STUCK;
    if (host) return HTS_TWIN_HOST;
    if (!(now < end_s)) return HTS_TWIN_DONE;
  }
}

int hts_twin_motor_prepare(hts_twin* twin, double t_s) {
  twin->check_bauds();  // a reset (new begin()) is noticed within one plant step, as in world.py
  return twin->roboclaws.prepare_step(t_s) ? 1 : 0;
}

void hts_twin_motor_step(hts_twin* twin, double dt_s, const double* noise) { twin->roboclaws.step(dt_s, noise); }

double* hts_twin_speeds(hts_twin* twin) { return twin->roboclaws.speeds(); }
double* hts_twin_counts(hts_twin* twin) { return twin->roboclaws.counts(); }

void hts_twin_set_silent(hts_twin* twin, uint32_t roboclaw_mask, uint32_t encoder_mask) {
  twin->roboclaws.silent_mask = roboclaw_mask;
  twin->encoders.silent_mask = encoder_mask;
}

uint32_t hts_twin_counter(const hts_twin* twin, int which) {
  switch (which) {
    case 0: return twin->roboclaws.bad_packets;
    case 1: return twin->roboclaws.ok_packets;
    case 2: return twin->encoders.requests_ok;
    case 3: return twin->encoders.bad_frames;
    case 4: return twin->roboclaws.baud_mismatch ? 1u : 0u;
    case 5: return twin->encoders.baud_mismatch ? 1u : 0u;
    case 6: return twin->roboclaws.speed_cycles;
    default: return 0;
  }
}

int64_t hts_twin_capture_take(hts_twin* twin, double* t_s, uint8_t* port, uint8_t* direction, uint8_t* data,
                              size_t max) {
  size_t n = 0;
  auto& recs = twin->records;
  while (n < max && twin->records_taken < recs.size()) {
    const CaptureRecord& r = recs[twin->records_taken++];
    t_s[n] = r.t_s;
    port[n] = r.port;
    direction[n] = r.direction;
    data[n] = r.value;
    ++n;
  }
  if (twin->records_taken == recs.size()) {
    recs.clear();
    twin->records_taken = 0;
  }
  return static_cast<int64_t>(n);
}

namespace {

// Block centres, headings and hinge points for block 1 at (x, y, h) (plant.py _chain_lists).
void chain(double block_size_m, const int32_t* hinge_sides, double x, double y, double h,
           const double* theta_rad, double* cx, double* cy, double* heading, double* hx, double* hy) {
  const double half = block_size_m / 2.0;
  cx[0] = x;
  cy[0] = y;
  heading[0] = h;
  for (int i = 0; i < 3; ++i) {
    const double s = hinge_sides[i];
    double c = cos(h), sn = sin(h);
    hx[i] = x + c * half - sn * s * half;
    hy[i] = y + sn * half + c * s * half;
    h = h + s * theta_rad[i];
    c = cos(h);
    sn = sin(h);
    x = hx[i] - (c * -half - sn * s * half);
    y = hy[i] - (sn * -half + c * s * half);
    cx[i + 1] = x;
    cy[i + 1] = y;
    heading[i + 1] = h;
  }
}

}  // namespace

void hts_plant_centres(double block_size_m, const int32_t* hinge_sides, const double* poses,
                       const double* thetas, size_t n, double* centres) {
  double cx[4], cy[4], heading[4], hx[3], hy[3];
  for (size_t k = 0; k < n; ++k) {
    const double* pose = poses + 3 * k;
    chain(block_size_m, hinge_sides, pose[0], pose[1], pose[2], thetas + 3 * k, cx, cy, heading, hx, hy);
    for (int i = 0; i < 4; ++i) {
      centres[8 * k + 2 * i] = cx[i];
      centres[8 * k + 2 * i + 1] = cy[i];
    }
  }
}

void hts_plant_fit_matrix(double block_size_m, double wheel_dist_m, const int32_t* hinge_sides,
                          const double* theta_rad, double* out) {
  double cx[4], cy[4], heading[4], hx[3], hy[3];
  chain(block_size_m, hinge_sides, 0.0, 0.0, 0.0, theta_rad, cx, cy, heading, hx, hy);
  // One row per wheel (plant.py _constraint_flat): drive direction, block-1 turn, hinges behind it.
  const double x1 = cx[0], y1 = cy[0];
  double* row = out;
  for (int i = 0; i < 4; ++i) {
    const double c = cos(heading[i]), s = sin(heading[i]);
    const double lc = wheel_dist_m * c, ls = wheel_dist_m * s;
    const double wheels[4][4] = {{cx[i] - lc, cy[i] - ls, -s, c},
                                 {cx[i] - ls, cy[i] + lc, c, s},
                                 {cx[i] + lc, cy[i] + ls, s, -c},
                                 {cx[i] + ls, cy[i] - lc, -c, -s}};
    for (const auto& w : wheels) {
      const double wx = w[0], wy = w[1], ex = w[2], ey = w[3];
      row[0] = ex;
      row[1] = ey;
      row[2] = (wx - x1) * ey - (wy - y1) * ex;
      for (int j = 0; j < 3; ++j) {
        row[3 + j] = j < i ? hinge_sides[j] * ((wx - hx[j]) * ey - (wy - hy[j]) * ex) : 0.0;
      }
      row += 6;
    }
  }
}

}  // extern "C"
