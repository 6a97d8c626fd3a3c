// Non-blocking driver of up to 8 Roboclaw motor controllers sharing one UART
// (packet serial, multi-unit mode, addresses first_address .. first_address+count-1).
//
// One exchange is on the wire at a time. Each one: flush stale RX bytes, send the
// request, wait for the complete reply with a per-exchange deadline, check it (only
// 0xFF is an ack; CRC-16/XMODEM over addr, cmd and the reply data for reads). A failed
// exchange keeps the bus silent for retry_gap_us (the Roboclaw discards a packet whose
// bytes are more than 10 ms apart, and asks for a 10 ms pause after an error) and is
// retried only while the cycle's budget allows. count_fault consecutive failed exchanges
// mark a controller missing; its first good answer clears that and re-sends its serial
// timeout (a Roboclaw that browned out has forgotten it).
//
// Usage (Firmware): begin() once; start_probe(); poll() every main-loop pass; at each
// control tick set_speed()/set_speeds() then start_cycle(); read measured_qpps() etc.
// Nothing here ever waits on the port.
#pragma once

#include <stdint.h>

#include "bus_stats.h"
#include "constants.h"
#include "hal.h"
#include "timeout.h"

namespace htetro {

constexpr uint8_t kRoboclawMax = kRoboclawCount;  // constants.h
constexpr uint8_t kRoboclawChannels = kRoboclawChannelCount;

// Filled by the Firmware from the parameter table; the defaults here only serve tests.
struct RoboclawConfig {
  uint8_t count = kRoboclawMax;       // controllers on the bus, 1..8
  uint8_t first_address = 0x80;       // packet-serial address of controller 0
  uint32_t baud = 115200;             // the port's baud rate, for wire-time estimates
  uint32_t reply_timeout_us = 10000;  // wait beyond the request+reply wire time (manual: 10 ms)
  uint32_t turnaround_us = 1000;      // expected controller latency, for the budget only
  uint32_t retry_gap_us = 10000;      // bus silence after a failed exchange (>= 10 ms)
  uint32_t cycle_budget_us = 50000;   // bus time a cycle may use after start_cycle()
  uint8_t retries = 2;                // extra attempts of a failed exchange, budget allowing
  uint8_t fault_after_failures = 3;   // consecutive failed exchanges -> controller missing
  uint8_t serial_timeout_100ms = 5;   // command 14 value: motors stop after this silence
};

// What a controller last said about itself (health reads, round-robin). The error word of command 90
// keeps its low 16 bits, the errors (a unit with one has stopped or limited its motors); the warnings
// above them do not stop anything and are not kept.
struct RoboclawHealth {
  uint16_t error_bits;    // command 90 & 0xFFFF
  uint16_t battery_dv;    // command 24, main battery in 0.1 V (0: not read yet)
  uint8_t current_da[2];  // command 49, |M1|, |M2| in 0.1 A, saturated at 25.5 A
  uint8_t temp_c;         // command 82, board temperature in whole deg C, saturated to 0..255
};

// Driver-specific counters beside the common BusStats.
struct RoboclawStats {
  uint32_t bad_acks = 0;        // a write answered by something other than 0xFF
  uint32_t stale_bytes = 0;     // bytes flushed from RX before a request
  uint32_t retries = 0;         // re-sent exchanges
  uint32_t skipped_reads = 0;   // speed reads dropped because the budget was spent
  uint32_t cycle_overruns = 0;  // start_cycle() found the previous cycle unfinished
};

class RoboclawBus {
 public:
  // Keeps references to both; the port must already be opened at config.baud.
  void begin(BytePort& port, const RoboclawConfig& config);

  // Probe every controller: read its firmware version (cmd 21), then set its serial
  // timeout (cmd 14). Cycles cannot start until the probe is done (cycle_done()).
  void start_probe(uint32_t now_us);

  // Speeds for the next cycle in QPPS; channel 0 = M1, 1 = M2. Kept until changed.
  void set_speed(uint8_t controller, uint8_t channel, int32_t speed_qpps);
  void set_speeds(const int32_t speed_qpps[][kRoboclawChannels]);  // config.count rows
  void stop_all();  // every speed 0 (still sent by the next cycles)

  // One control cycle: command 37 to every answering controller (always, even over
  // budget), then the same to one missing controller in turn (a recovery attempt, if it
  // fits), then command 79 reads round-robin while they fit in cycle_budget_us. Missing
  // controllers get no retries and no reads, so dead units cost at most one timeout
  // per cycle and never starve the live ones. If the previous
  // cycle is unfinished its remaining exchanges are dropped (the one on the wire ends
  // first). Returns false (and does nothing) while the probe is still running.
  bool start_cycle(uint32_t now_us);

  // Advance the state machine; call every main-loop pass. Inline: a pass with nothing
  // to do (bus idle and no job left, or a reply still on its way) costs a few compares,
  // not a call that saves a dozen registers.
  void poll(uint32_t now_us) {
    if (idle_with_nothing_due() || awaiting_quietly(now_us)) return;
    poll_step(now_us);
  }

  // Probe or cycle finished, bus idle. Inline: the main loop asks every pass until it is.
  bool cycle_done() const {
    return probe_finished_ && state_ == State::kIdle && !retry_pending_ && job_index_ >= job_count_;
  }
  bool probe_done() const { return probe_finished_; }
  uint8_t first_address() const { return config_.first_address; }

  // Bit c set: controller c failed fault_after_failures exchanges in a row.
  uint8_t missing_mask() const { return missing_mask_; }
  // Bit c set: the last speed command to controller c was not acknowledged (after its
  // retries). A controller can answer reads and still refuse writes.
  uint8_t unacked_mask() const { return unacked_mask_; }
  // Bit c set: controller c answered its firmware-version probe.
  uint8_t probed_mask() const { return probed_mask_; }

  // Last speed read back with command 79 (0 until one arrived).
  int32_t measured_qpps(uint8_t controller, uint8_t channel) const;
  // The same for all controllers at once, controller-major (kRoboclawChannels a row), for a caller that
  // reads many (telemetry) and checks the indices itself.
  const int32_t* measured_table() const { return &measured_qpps_[0][0]; }
  // Microseconds since that reading; 0xFFFFFFFF if none yet, or if it is older than 10 s at a cycle start.
  uint32_t measurement_age_us(uint8_t controller, uint32_t now_us) const;

  uint16_t failures(uint8_t controller) const;  // failed exchanges since begin()

  // Health of controller c (zeros until read). Every cycle, budget allowing after the speed reads,
  // one command 90 (the error word: each controller's every count cycles, within 1 s with 8 at 66 ms)
  // and one of 24, 49, 82 (each controller's every 3 * count cycles) go to the answering controllers
  // in turn.
  const RoboclawHealth& health(uint8_t controller) const;
  // All of them, controller by controller, for a caller that reads many and checks the indices itself.
  const RoboclawHealth* health_table() const { return health_; }
  // Bit c: controller c's speed reading is at most max_age_us old (measurement_age_us()).
  uint8_t fresh_mask(uint32_t now_us, uint32_t max_age_us) const {
    uint8_t mask = 0;
    for (uint8_t c = 0, bit = 1; c < kRoboclawMax; ++c, bit = static_cast<uint8_t>(bit << 1)) {
      if ((measured_mask_ & bit) && now_us - measured_at_us_[c] <= max_age_us) mask = static_cast<uint8_t>(mask | bit);
    }
    return mask;
  }
  // Bus scan of one controller (htetro scan): the next cycle reads its version (command 21, even if it
  // is missing), then its error word, battery, currents and temperature (health()), after the speed
  // commands. False while another scan runs.
  bool start_scan(uint8_t controller);
  // The scan has run (scan_present(): its version answered; scan_version(): the text, LF removed).
  bool scan_done() const { return scan_state_ == ScanState::kDone; }
  bool scan_running() const { return scan_state_ == ScanState::kQueued || scan_state_ == ScanState::kRunning; }
  uint8_t scan_controller() const { return scan_controller_; }
  bool scan_present() const { return scan_present_; }
  const char* scan_version() const { return scan_text_; }
  void end_scan() { scan_state_ = ScanState::kIdle; }
  static constexpr uint8_t kVersionTextMax = 48;  // the manual's limit, LF and NUL included

  // Bit c: controller c's last command 90 had error bits set.
  uint8_t error_mask() const { return error_mask_; }
  // Bit c: controller c's battery has been read (health(c).battery_dv is a reading).
  uint8_t battery_mask() const { return battery_mask_; }
  const BusStats& stats() const { return stats_; }
  const RoboclawStats& roboclaw_stats() const { return rstats_; }

 private:
  // The health reads last, in pairs of one frame size (timing_slot()).
  enum class Op : uint8_t { kVersion, kSetTimeout, kSpeeds, kReadSpeeds, kReadError, kReadCurrents,
                            kReadBattery, kReadTemp };
  struct Job {
    uint8_t controller;
    Op op;
  };
  enum class State : uint8_t { kIdle, kAwaitReply };
  enum class Progress : uint8_t { kMore, kDone, kBadFrame };
  // Probe: 2 per controller; cycle: re-setup + speeds + read per controller, two health reads.
  static constexpr uint8_t kHealthJobs = 2;
  static constexpr uint8_t kScanJobs = 5;  // version, error, battery, currents, temperature
  static constexpr uint8_t kMaxJobs = 3 * kRoboclawMax + kHealthJobs + kScanJobs;
  static constexpr uint8_t kScanJob = 0x80;  // Job::controller flag: a scan's exchange
  enum class ScanState : uint8_t { kIdle, kQueued, kRunning, kDone };
  static constexpr uint8_t kMaxRequest = 12;

  static constexpr uint8_t kOpCount = 8;
  // Ops with the same request and reply sizes share their wire times: 90 and 49 (2 + 6 bytes), 24 and
  // 82 (2 + 4 bytes).
  static constexpr uint8_t kTimingSlots = 6;
  static uint8_t timing_slot(Op op) {
    const uint8_t i = static_cast<uint8_t>(op);
    return i < 4 ? i : static_cast<uint8_t>(4u + ((i - 4u) >> 1));
  }

  // What poll_step() would do nothing about: no exchange, gap, retry, job or probe end.
  bool idle_with_nothing_due() const {
    return state_ == State::kIdle && !quiet_ && !retry_pending_ && job_index_ >= job_count_ &&
           !in_probe_;
  }
  // A reply is awaited, its timer runs, no byte has come and the deadline is ahead.
  bool awaiting_quietly(uint32_t now_us) const {
    return state_ == State::kAwaitReply && reply_deadline_.running(now_us) &&
           port_->available() == 0;
  }
  void poll_step(uint32_t now_us);
  void queue(uint8_t controller, Op op);
  bool take_next_job(uint32_t now_us);
  static bool is_health_read(Op op) { return op >= Op::kReadError; }
  void add_health_jobs(Job* jobs, uint8_t& n);
  void add_scan_jobs(Job* jobs, uint8_t& n);
  void scan_step_done(bool ok);
  void apply_health(uint8_t controller);
  bool fits_budget(uint32_t now_us, Op op) const;
  uint32_t exchange_us(Op op) const { return exchange_us_[timing_slot(op)]; }
  static uint8_t request_length(Op op);
  uint8_t reply_max(Op op) const;
  uint8_t build_request(uint8_t* out) const;
  void flush_rx();
  void send();
  void receive(uint32_t now_us);
  Progress take_byte(uint8_t byte);
  Progress take_version_byte(uint8_t byte);
  void keep_version_byte(uint8_t byte);
  static bool crc_matches(uint16_t crc, const uint8_t* wire);
  void finish(uint32_t now_us, bool ok);
  void apply_reply(uint32_t now_us);
  void forget_old_measurements(uint32_t now_us);  // before their age could wrap to "fresh"

  BytePort* port_ = nullptr;
  RoboclawConfig config_{};
  BusStats stats_{};
  RoboclawStats rstats_{};

  Job jobs_[kMaxJobs] = {};
  uint8_t job_count_ = 0;
  uint8_t job_index_ = 0;
  Job current_{0, Op::kVersion};  // the exchange on the wire, or to be retried
  uint8_t attempt_ = 0;           // 0 = first try
  bool retry_pending_ = false;    // send current_ again once the bus is quiet
  State state_ = State::kIdle;
  bool in_probe_ = false;
  bool probe_finished_ = false;
  uint32_t cycle_end_us_ = 0;     // start_cycle time + budget
  ReplyDeadline reply_deadline_;
  // Per Op, worked out at begin() so that no pass divides by the baud rate:
  uint32_t exchange_us_[kTimingSlots] = {};    // both frames' wire time + turnaround (budget)
  uint32_t wait_us_[kTimingSlots] = {};        // both frames' wire time + reply timeout
  uint32_t quiet_until_us_ = 0;   // no request before this (post-error gap)
  bool quiet_ = false;

  // Reply being assembled; the CRC runs over addr, cmd and the reply data.
  uint8_t reply_[kMaxRequest] = {};
  uint8_t reply_len_ = 0;
  uint8_t reply_tail_ = 0;        // CRC bytes seen after the version text's NUL
  uint16_t reply_crc_ = 0;
  bool version_nul_seen_ = false;

  int32_t speed_qpps_[kRoboclawMax][kRoboclawChannels] = {};
  int32_t measured_qpps_[kRoboclawMax][kRoboclawChannels] = {};
  uint32_t measured_at_us_[kRoboclawMax] = {};
  uint8_t measured_mask_ = 0;
  uint8_t consecutive_failures_[kRoboclawMax] = {};
  uint16_t failures_[kRoboclawMax] = {};
  uint8_t missing_mask_ = 0;
  uint8_t probed_mask_ = 0;
  uint8_t unacked_mask_ = 0;
  uint8_t needs_setup_mask_ = 0;  // serial timeout still to (re-)send
  uint8_t read_next_ = 0;         // round-robin cursor of the speed reads
  RoboclawHealth health_[kRoboclawMax] = {};
  uint8_t error_mask_ = 0;
  uint8_t battery_mask_ = 0;
  uint8_t error_next_ = 0;        // round-robin cursor of the command 90 reads
  uint8_t health_next_ = 0;       // controller of the next other health read
  uint8_t health_kind_ = 0;       // which one: 0 battery (24), 1 currents (49), 2 temperature (82)
  ScanState scan_state_ = ScanState::kIdle;
  uint8_t scan_controller_ = 0;
  bool scan_present_ = false;
  bool scanning_ = false;         // current_ is a scan's exchange
  char scan_text_[kVersionTextMax] = {};
  uint8_t recover_next_ = 0;      // round-robin cursor of the missing controllers' retries
};

}  // namespace htetro
