// The hts_* C API: a SimBoard plus one firmware instance, stepped on simulated time.
#include "sim_api.h"

#include <math.h>

#include <memory>

#include "firmware.h"
#include "sim_board.h"

using htetro::Firmware;
using htetro::ResetCause;
using htetro::sim::SimBoard;
using htetro::sim::SimPort;

struct hts_sim {
  SimBoard board;
  std::unique_ptr<Firmware> firmware;
  uint64_t poll_quantum_ns = 0;
  uint32_t reset_count = 0;
};

namespace {

constexpr double kNsPerUsF = 1000.0;

uint64_t us_to_ns(double t_us) {
  if (!(t_us > 0.0)) return 0;  // negatives and NaN clamp to the start of time
  return static_cast<uint64_t>(llround(t_us * kNsPerUsF));
}

double ns_to_us(uint64_t t_ns) { return static_cast<double>(t_ns) / kNsPerUsF; }

// Power the MCU up again: a fresh firmware object is exactly what the board's reset gives
// (static state re-initialised), and setup() runs at once as after the bootloader.
void restart(hts_sim* sim, ResetCause cause) {
  sim->firmware.reset();
  sim->board.hardware_reset(cause);
  sim->firmware.reset(new Firmware());
  sim->firmware->setup(sim->board);
  ++sim->reset_count;
}

void deliver_all(SimBoard& board) {
  for (uint8_t p = 0; p < htetro::kPortCount; ++p) board.sim_port(p).deliver_rx();
}

bool valid_port(uint8_t port) { return port < htetro::kPortCount; }

}  // namespace

extern "C" {

hts_sim* hts_create(uint32_t poll_quantum_us) {
  hts_sim* sim = new hts_sim();
  const uint32_t quantum_us = poll_quantum_us == 0 ? HTS_DEFAULT_POLL_QUANTUM_US : poll_quantum_us;
  sim->poll_quantum_ns = static_cast<uint64_t>(quantum_us) * htetro::sim::kNsPerUs;
  sim->firmware.reset(new Firmware());
  sim->firmware->setup(sim->board);
  return sim;
}

void hts_destroy(hts_sim* sim) { delete sim; }

double hts_now_us(const hts_sim* sim) { return ns_to_us(sim->board.now_ns()); }

double hts_advance(hts_sim* sim, double until_us) {
  SimBoard& board = sim->board;
  const uint64_t until_ns = us_to_ns(until_us);
  while (board.now_ns() < until_ns) {
    sim->firmware->poll();
    if (board.take_reboot_request()) {
      restart(sim, ResetCause::kSoftware);
    } else if (board.watchdog_expired()) {
      restart(sim, ResetCause::kWatchdog);
    }
    uint64_t next_ns = board.now_ns() + sim->poll_quantum_ns;
    if (next_ns > until_ns) next_ns = until_ns;
    bool burst_ends = false;
    for (uint8_t p = 0; p < htetro::kPortCount; ++p) {
      const SimPort& port = board.sim_port(p);
      if (port.tx_busy() && port.tx_last_done_ns() <= next_ns) {
        next_ns = port.tx_last_done_ns();
        burst_ends = true;
      }
    }
    board.set_now_ns(next_ns);
    deliver_all(board);
    if (burst_ends) break;
  }
  return ns_to_us(board.now_ns());
}

int64_t hts_read_tx(hts_sim* sim, uint8_t port, uint8_t* data, double* done_us, size_t max) {
  if (!valid_port(port) || data == nullptr) return -1;
  constexpr size_t kChunk = 256;
  uint64_t times_ns[kChunk];
  size_t total = 0;
  while (total < max) {
    const size_t want = max - total < kChunk ? max - total : kChunk;
    const size_t got = sim->board.sim_port(port).take_tx(data + total, times_ns, want);
    if (done_us != nullptr) {
      for (size_t i = 0; i < got; ++i) done_us[total + i] = ns_to_us(times_ns[i]);
    }
    total += got;
    if (got < want) break;
  }
  return static_cast<int64_t>(total);
}

int64_t hts_read_all(hts_sim* sim, uint8_t* data, double* done_us, uint8_t* ports, size_t max) {
  if (data == nullptr) return -1;
  size_t total = 0;
  for (uint8_t p = 0; p < htetro::kPortCount && total < max; ++p) {
    const int64_t got = hts_read_tx(sim, p, data + total, done_us != nullptr ? done_us + total : nullptr,
                                    max - total);
    if (got < 0) return got;
    if (ports != nullptr) {
      for (int64_t i = 0; i < got; ++i) ports[total + static_cast<size_t>(i)] = p;
    }
    total += static_cast<size_t>(got);
  }
  return static_cast<int64_t>(total);
}

double hts_advance_read(hts_sim* sim, double until_us, uint8_t* data, double* done_us, uint8_t* ports,
                        size_t max, int64_t* count) {
  const double reached_us = hts_advance(sim, until_us);
  const int64_t n = hts_read_all(sim, data, done_us, ports, max);
  if (count != nullptr) *count = n;
  return reached_us;
}

double hts_advance_take(hts_sim* sim, double until_s, uint8_t* data, double* done_s, size_t max,
                        int64_t* counts) {
  constexpr double kUsPerS = 1e6;
  constexpr double kSPerUs = 1e-6;
  const double reached_us = hts_advance(sim, until_s * kUsPerS);
  size_t total = 0;
  for (uint8_t p = 0; p < htetro::kPortCount; ++p) {
    const int64_t got =
        data == nullptr || done_s == nullptr ? 0 : hts_read_tx(sim, p, data + total, done_s + total, max - total);
    for (int64_t i = 0; i < got; ++i) done_s[total + static_cast<size_t>(i)] *= kSPerUs;
    if (counts != nullptr) counts[p] = got;
    total += static_cast<size_t>(got);
  }
  return reached_us * kSPerUs;
}

uint32_t hts_tx_ready(const hts_sim* sim) {
  uint32_t mask = 0;
  for (uint8_t p = 0; p < htetro::kPortCount; ++p) {
    if (sim->board.sim_port(p).tx_ready()) mask |= 1u << p;
  }
  return mask;
}

int hts_write_rx(hts_sim* sim, uint8_t port, const uint8_t* data, size_t n, double start_us) {
  if (!valid_port(port) || (data == nullptr && n > 0)) return -1;
  SimBoard& board = sim->board;
  uint64_t start_ns = us_to_ns(start_us);
  if (start_ns < board.now_ns()) start_ns = board.now_ns();  // the past cannot be changed
  if (!board.sim_port(port).queue_rx(data, n, start_ns)) return -2;
  return 0;
}

uint32_t hts_baud(const hts_sim* sim, uint8_t port) {
  return valid_port(port) ? sim->board.sim_port(port).baud() : 0;
}

uint32_t hts_rx_overruns(const hts_sim* sim, uint8_t port) {
  return valid_port(port) ? sim->board.sim_port(port).rx_overruns() : 0;
}

int hts_reset(hts_sim* sim, uint8_t cause) {
  if (cause > HTS_RESET_SOFTWARE) return -1;
  restart(sim, static_cast<ResetCause>(cause));
  return 0;
}

uint8_t hts_reset_cause(const hts_sim* sim) { return static_cast<uint8_t>(sim->board.reset_cause()); }

uint32_t hts_reset_count(const hts_sim* sim) { return sim->reset_count; }

uint32_t hts_eeprom_size(const hts_sim* sim) { return sim->board.sim_eeprom().size(); }

size_t hts_eeprom_get(const hts_sim* sim, uint8_t* out, size_t max) {
  const auto& cells = sim->board.sim_eeprom().cells();
  const size_t n = max < cells.size() ? max : cells.size();
  for (size_t i = 0; i < n; ++i) out[i] = cells[i];
  return n;
}

int hts_eeprom_set(hts_sim* sim, const uint8_t* data, size_t n) {
  auto& cells = sim->board.sim_eeprom().cells();
  if (n > cells.size() || (data == nullptr && n > 0)) return -1;
  for (size_t i = 0; i < n; ++i) cells[i] = data[i];
  return 0;
}

uint32_t hts_eeprom_writes(const hts_sim* sim) { return sim->board.sim_eeprom().writes(); }

uint8_t hts_hinge_check(const hts_sim* sim, float* out) {
  const htetro::HingeCheck& check = sim->firmware->hinge_check();
  for (uint8_t j = 0; j < htetro::kHingeCount; ++j) {
    out[j] = check.disagreement_rad(j);
    out[htetro::kHingeCount + j] = check.allowance_rad(j);
  }
  return check.distrusted_mask();
}

uint32_t hts_motor_lag(const hts_sim* sim, float* out) {
  const htetro::Controller& ctl = sim->firmware->controller();
  out[0] = ctl.motor_lag().persistence();
  out[1] = ctl.motor_lag().engagement();
  out[2] = ctl.disturbance_gain();
  return ctl.motor_lag().fits();
}

}  // extern "C"
