#include "roboclaw.h"

#include "crc.h"
#include "timeout.h"

namespace htetro {

namespace {

// Packet-serial command numbers and frame sizes (Roboclaw user manual).
constexpr uint8_t kCmdSetSerialTimeout = 14;
constexpr uint8_t kCmdReadVersion = 21;
constexpr uint8_t kCmdSpeedM1M2 = 37;
constexpr uint8_t kCmdReadSpeeds = 79;
constexpr uint8_t kCmdReadBattery = 24;   // main battery, u16 in 0.1 V
constexpr uint8_t kCmdReadCurrents = 49;  // M1, M2 currents, two s16 in 10 mA
constexpr uint8_t kCmdReadTemp = 82;      // board temperature, u16 in 0.1 deg C
constexpr uint8_t kCmdReadError = 90;     // status / error word, u32 (firmware 4.1.34 and later)
constexpr uint8_t kAck = 0xFF;
constexpr uint8_t kCrcBytes = 2;
constexpr uint8_t kReadSpeedsData = 8;                      // two s32
constexpr uint8_t kReadErrorData = 4;                       // u32
constexpr uint8_t kReadBatteryData = 2;                     // u16
constexpr uint8_t kReadCurrentsData = 4;                    // two s16
constexpr uint8_t kReadTempData = 2;                        // u16
constexpr uint8_t kHealthKinds = 3;                         // 24, 49, 82 in turn
constexpr uint16_t kErrorBitsMask = 0xFFFF;                 // command 90: errors below 0x10000
constexpr uint8_t kVersionReplyMax = 50;                    // text, LF, NUL, CRC
constexpr uint8_t kLenSpeeds = 12;
constexpr uint8_t kLenSetTimeout = 5;
constexpr uint8_t kLenRead = 2;
// avr-libc hides the <stdint.h> limit macros from C++.
constexpr uint8_t kU8Max = 0xFF;
constexpr uint16_t kU16Max = 0xFFFF;
constexpr uint32_t kNoMeasurement = 0xFFFFFFFFu;
// A reading older than this is forgotten at the next cycle start: far beyond any staleness limit,
// and far before the 32-bit microsecond clock wraps (71.6 min), when its age would look fresh again.
constexpr uint32_t kForgetMeasurementUs = 10000000ul;

uint8_t bit_of(uint8_t controller) { return static_cast<uint8_t>(1u << controller); }

// The controller after c (< count) in a round of count: (c + 1) % count without the division, which is
// a ~200-cycle library call on the AVR (start_cycle's two round-robin walks made 16 of them a cycle).
uint8_t next_in_round(uint8_t c, uint8_t count) { return c + 1u >= count ? 0 : static_cast<uint8_t>(c + 1u); }

void put_be32(uint8_t* out, int32_t value) {
  const uint32_t u = static_cast<uint32_t>(value);
  out[0] = static_cast<uint8_t>(u >> 24);
  out[1] = static_cast<uint8_t>(u >> 16);
  out[2] = static_cast<uint8_t>(u >> 8);
  out[3] = static_cast<uint8_t>(u);
}

uint16_t get_be16(const uint8_t* in) {
  return static_cast<uint16_t>((static_cast<uint16_t>(in[0]) << 8) | in[1]);
}

// A current of command 49 (s16, 10 mA) as |I| in 0.1 A, saturated to a byte.
uint8_t current_da(const uint8_t* in) {
  int32_t ma10 = static_cast<int16_t>(get_be16(in));
  if (ma10 < 0) ma10 = -ma10;
  const int32_t da = (ma10 + 5) / 10;
  return static_cast<uint8_t>(da > kU8Max ? kU8Max : da);
}

int32_t get_be32(const uint8_t* in) {
  const uint32_t u = (static_cast<uint32_t>(in[0]) << 24) | (static_cast<uint32_t>(in[1]) << 16) |
                     (static_cast<uint32_t>(in[2]) << 8) | static_cast<uint32_t>(in[3]);
  return static_cast<int32_t>(u);
}

// Appends the CRC-16/XMODEM of out[0..len) big-endian; returns the new length.
uint8_t seal(uint8_t* out, uint8_t len) {
  const uint16_t crc = crc16_xmodem(out, len);
  out[len] = static_cast<uint8_t>(crc >> 8);
  out[len + 1] = static_cast<uint8_t>(crc);
  return static_cast<uint8_t>(len + kCrcBytes);
}

}  // namespace

void RoboclawBus::begin(BytePort& port, const RoboclawConfig& config) {
  port_ = &port;
  config_ = config;
  if (config_.count > kRoboclawMax) config_.count = kRoboclawMax;
  read_next_ = recover_next_ = 0;  // the round-robin cursors stay below count (next_in_round)
  error_next_ = health_next_ = health_kind_ = 0;
  state_ = State::kIdle;
  job_count_ = job_index_ = 0;
  retry_pending_ = false;
  probe_finished_ = false;
  in_probe_ = false;
  for (uint8_t i = 0; i < kOpCount; ++i) {
    const Op op = static_cast<Op>(i);
    const uint32_t wire_us =
        wire_time_us(static_cast<uint32_t>(request_length(op) + reply_max(op)), config_.baud);
    exchange_us_[timing_slot(op)] = wire_us + config_.turnaround_us;
    wait_us_[timing_slot(op)] = wire_us + config_.reply_timeout_us;
  }
}

void RoboclawBus::queue(uint8_t controller, Op op) {
  if (job_count_ < kMaxJobs) jobs_[job_count_++] = Job{controller, op};
}

void RoboclawBus::start_probe(uint32_t now_us) {
  (void)now_us;
  job_count_ = job_index_ = 0;
  retry_pending_ = false;
  for (uint8_t c = 0; c < config_.count; ++c) {
    queue(c, Op::kVersion);
    queue(c, Op::kSetTimeout);
  }
  probed_mask_ = 0;
  missing_mask_ = 0;
  needs_setup_mask_ = static_cast<uint8_t>((1u << config_.count) - 1u);
  probe_finished_ = false;
  in_probe_ = true;
}

void RoboclawBus::set_speed(uint8_t controller, uint8_t channel, int32_t speed_qpps) {
  if (controller < kRoboclawMax && channel < kRoboclawChannels) {
    speed_qpps_[controller][channel] = speed_qpps;
  }
}

void RoboclawBus::set_speeds(const int32_t speed_qpps[][kRoboclawChannels]) {
  for (uint8_t c = 0; c < config_.count; ++c) {
    speed_qpps_[c][0] = speed_qpps[c][0];
    speed_qpps_[c][1] = speed_qpps[c][1];
  }
}

void RoboclawBus::stop_all() {
  for (uint8_t c = 0; c < kRoboclawMax; ++c) speed_qpps_[c][0] = speed_qpps_[c][1] = 0;
}

bool RoboclawBus::start_cycle(uint32_t now_us) {
  if (!probe_finished_) return false;
  if (!cycle_done()) ++rstats_.cycle_overruns;
  job_index_ = 0;
  retry_pending_ = false;  // a retry of the old cycle is dropped with it
  cycle_end_us_ = now_us + config_.cycle_budget_us;
  forget_old_measurements(now_us);
  // The job list in four walks over the controllers with a moving bit (a variable shift is a loop on
  // the AVR) and the jobs written in place: at most count set-ups + count commands + one recovery +
  // count reads <= 3 count - 2 jobs (a set-up and a read only for an answering controller), inside
  // kMaxJobs; the bound is kept as queue() kept it.
  const uint8_t count = config_.count;
  const uint8_t missing = missing_mask_;
  const uint8_t setup = static_cast<uint8_t>(needs_setup_mask_ & ~missing);
  uint8_t n = 0;
  auto add = [this, &n](uint8_t controller, Op op) {
    if (n < kMaxJobs) jobs_[n++] = Job{controller, op};
  };
  // A controller back from the missing list gets its serial timeout first.
  uint8_t bit = 1;
  for (uint8_t c = 0; c < count; ++c, bit = static_cast<uint8_t>(bit << 1)) {
    if (setup & bit) add(c, Op::kSetTimeout);
  }
  // Answering controllers first: a dead one costs a timeout and a 10 ms gap, and must
  // not push the live ones' commands out of the cycle.
  bit = 1;
  for (uint8_t c = 0; c < count; ++c, bit = static_cast<uint8_t>(bit << 1)) {
    if (!(missing & bit)) add(c, Op::kSpeeds);
  }
  add_scan_jobs(jobs_, n);
  // One missing controller per cycle, in turn, is tried again (budget allowing).
  if (missing != 0) {
    uint8_t c = recover_next_;
    for (uint8_t k = 0; k < count; ++k, c = next_in_round(c, count)) {
      if (missing & bit_of(c)) {
        add(c, Op::kSpeeds);
        recover_next_ = next_in_round(c, count);
        break;
      }
    }
  }
  uint8_t c = read_next_;
  bit = bit_of(c);
  for (uint8_t k = 0; k < count; ++k) {
    if (!(missing & bit)) add(c, Op::kReadSpeeds);
    if (++c >= count) {
      c = 0;
      bit = 1;
    } else {
      bit = static_cast<uint8_t>(bit << 1);
    }
  }
  add_health_jobs(jobs_, n);
  job_count_ = n;
  return true;
}

bool RoboclawBus::start_scan(uint8_t controller) {
  if (controller >= config_.count || scan_running()) return false;
  scan_controller_ = controller;
  scan_present_ = false;
  scan_text_[0] = '\0';
  scan_state_ = ScanState::kQueued;
  return true;
}

// A queued scan's five exchanges, right after the speed commands (the robot stands still during a
// scan: it is a bring-up tool), marked as the scan's so that no round-robin cursor moves for them.
void RoboclawBus::add_scan_jobs(Job* jobs, uint8_t& n) {
  if (scan_state_ != ScanState::kQueued || n + kScanJobs > kMaxJobs) return;
  const uint8_t c = static_cast<uint8_t>(scan_controller_ | kScanJob);
  jobs[n++] = Job{c, Op::kVersion};
  jobs[n++] = Job{c, Op::kReadError};
  jobs[n++] = Job{c, Op::kReadBattery};
  jobs[n++] = Job{c, Op::kReadCurrents};
  jobs[n++] = Job{c, Op::kReadTemp};
  scan_state_ = ScanState::kRunning;
}

// One of the scan's exchanges ended: a version that did not answer ends it (absent: the others would
// only time out), the temperature is its last.
void RoboclawBus::scan_step_done(bool ok) {
  if (current_.op == Op::kVersion) scan_present_ = ok;
  if (current_.op == Op::kReadTemp || (current_.op == Op::kVersion && !ok)) scan_state_ = ScanState::kDone;
}

// The cycle's two health reads, last (lowest priority: they go only if the budget allows): the error
// word of the next answering controller, and the next of battery, currents, temperature.
void RoboclawBus::add_health_jobs(Job* jobs, uint8_t& n) {
  const uint8_t count = config_.count;
  const uint8_t missing = missing_mask_;
  if (missing == static_cast<uint8_t>((1u << count) - 1u)) return;  // nobody answers
  uint8_t c = error_next_;
  while (missing & bit_of(c)) c = next_in_round(c, count);
  if (n < kMaxJobs) jobs[n++] = Job{c, Op::kReadError};
  c = health_next_;
  uint8_t kind = health_kind_;
  while (missing & bit_of(c)) {
    c = next_in_round(c, count);
    kind = 0;
  }
  const Op op = kind == 0 ? Op::kReadBattery : (kind == 1 ? Op::kReadCurrents : Op::kReadTemp);
  if (n < kMaxJobs) jobs[n++] = Job{c, op};
}

uint8_t RoboclawBus::reply_max(Op op) const {
  switch (op) {
    case Op::kVersion: return kVersionReplyMax;
    case Op::kReadSpeeds: return kReadSpeedsData + kCrcBytes;
    case Op::kReadError:
    case Op::kReadCurrents: return kReadErrorData + kCrcBytes;
    case Op::kReadBattery:
    case Op::kReadTemp: return kReadBatteryData + kCrcBytes;
    default: return 1;
  }
}

uint8_t RoboclawBus::request_length(Op op) {
  switch (op) {
    case Op::kSpeeds: return kLenSpeeds;
    case Op::kSetTimeout: return kLenSetTimeout;
    default: return kLenRead;
  }
}

bool RoboclawBus::fits_budget(uint32_t now_us, Op op) const {
  const uint32_t start_us = (quiet_ && !time_reached(now_us, quiet_until_us_)) ? quiet_until_us_ : now_us;
  return time_reached(cycle_end_us_, start_us + exchange_us(op));
}

void RoboclawBus::poll_step(uint32_t now_us) {
  if (port_ == nullptr) return;
  if (state_ == State::kAwaitReply) {
    receive(now_us);
    if (state_ == State::kAwaitReply) return;
  }
  if (quiet_ && !time_reached(now_us, quiet_until_us_)) return;
  quiet_ = false;
  if (!retry_pending_ && !take_next_job(now_us)) {
    if (in_probe_) {
      in_probe_ = false;
      probe_finished_ = true;
    }
    return;
  }
  send();
}

// Moves the next job worth doing into current_; false when the list is used up.
bool RoboclawBus::take_next_job(uint32_t now_us) {
  while (job_index_ < job_count_) {
    Job job = jobs_[job_index_++];
    if (job.controller & kScanJob) {
      job.controller = static_cast<uint8_t>(job.controller & ~kScanJob);
      // after a version that did not answer the scan is over: its other reads are dropped
      if (scan_state_ != ScanState::kRunning) continue;
      current_ = job;
      attempt_ = 0;
      scanning_ = true;
      return true;
    }
    scanning_ = false;
    const uint8_t b = bit_of(job.controller);
    if (job.op == Op::kSetTimeout && in_probe_ && !(probed_mask_ & b)) continue;  // absent
    if (job.op == Op::kSetTimeout && !(needs_setup_mask_ & b)) continue;
    if (job.op == Op::kReadSpeeds && (missing_mask_ & b)) continue;  // went missing this cycle
    if (job.op == Op::kSpeeds && (missing_mask_ & b) && !fits_budget(now_us, job.op)) continue;
    if (job.op == Op::kReadSpeeds && !fits_budget(now_us, job.op)) {
      ++rstats_.skipped_reads;
      continue;
    }
    if (is_health_read(job.op)) {
      if ((missing_mask_ & b) || !fits_budget(now_us, job.op)) continue;  // again next cycle
      if (job.op == Op::kReadError) {
        error_next_ = next_in_round(job.controller, config_.count);
      } else if (++health_kind_ >= kHealthKinds) {
        health_kind_ = 0;
        health_next_ = next_in_round(job.controller, config_.count);
      } else {
        health_next_ = job.controller;
      }
    }
    if (job.op == Op::kReadSpeeds) read_next_ = next_in_round(job.controller, config_.count);
    current_ = job;
    attempt_ = 0;
    return true;
  }
  return false;
}

uint8_t RoboclawBus::build_request(uint8_t* out) const {
  const uint8_t c = current_.controller;
  out[0] = static_cast<uint8_t>(config_.first_address + c);
  switch (current_.op) {
    case Op::kVersion:
      out[1] = kCmdReadVersion;
      return kLenRead;
    case Op::kReadSpeeds:
      out[1] = kCmdReadSpeeds;
      return kLenRead;
    case Op::kReadError:
      out[1] = kCmdReadError;
      return kLenRead;
    case Op::kReadBattery:
      out[1] = kCmdReadBattery;
      return kLenRead;
    case Op::kReadCurrents:
      out[1] = kCmdReadCurrents;
      return kLenRead;
    case Op::kReadTemp:
      out[1] = kCmdReadTemp;
      return kLenRead;
    case Op::kSetTimeout:
      out[1] = kCmdSetSerialTimeout;
      out[2] = config_.serial_timeout_100ms;
      return seal(out, 3);
    case Op::kSpeeds:
      out[1] = kCmdSpeedM1M2;
      put_be32(out + 2, speed_qpps_[c][0]);
      put_be32(out + 6, speed_qpps_[c][1]);
      return seal(out, 10);
  }
  return 0;
}

void RoboclawBus::flush_rx() {
  while (port_->available() > 0) {
    if (port_->read() < 0) break;
    ++rstats_.stale_bytes;
    ++stats_.bytes_rx;
  }
}

void RoboclawBus::send() {
  uint8_t request[kMaxRequest];
  const uint8_t len = build_request(request);
  // The port is ours alone and idle between exchanges, so this wait is at most one
  // pass; never hand the UART a partial packet.
  if (port_->tx_free() < len) {
    retry_pending_ = true;
    return;
  }
  retry_pending_ = false;
  flush_rx();
  port_->write(request, len);
  if (attempt_ > 0) ++rstats_.retries;
  ++stats_.transactions;
  stats_.bytes_tx += len;
  reply_len_ = 0;
  version_nul_seen_ = false;
  reply_crc_ = crc16_xmodem(request, kLenRead);  // reads: CRC starts over addr, cmd
  // len is request_length(op), so the wait worked out at begin() for op applies
  reply_deadline_.prepare(wait_us_[timing_slot(current_.op)]);
  state_ = State::kAwaitReply;
}

void RoboclawBus::receive(uint32_t now_us) {
  reply_deadline_.arm_once(now_us);
  while (port_->available() > 0) {
    const int value = port_->read();
    if (value < 0) break;
    ++stats_.bytes_rx;
    const Progress p = take_byte(static_cast<uint8_t>(value));
    if (p == Progress::kMore) continue;
    if (p == Progress::kBadFrame) ++stats_.crc_errors;
    finish(now_us, p == Progress::kDone);
    return;
  }
  if (reply_deadline_.expired(now_us)) {
    ++stats_.timeouts;
    finish(now_us, false);
  }
}

// Feeds one reply byte to the frame being assembled.
RoboclawBus::Progress RoboclawBus::take_byte(uint8_t byte) {
  switch (current_.op) {
    case Op::kSetTimeout:
    case Op::kSpeeds:
      if (byte == kAck) return Progress::kDone;
      ++rstats_.bad_acks;
      return Progress::kBadFrame;
    case Op::kReadSpeeds:
    case Op::kReadError:
    case Op::kReadBattery:
    case Op::kReadCurrents:
    case Op::kReadTemp: {
      // A fixed-length read: data, then the CRC over addr, cmd and the data.
      reply_[reply_len_++] = byte;
      const uint8_t data = static_cast<uint8_t>(reply_max(current_.op) - kCrcBytes);
      if (reply_len_ < data + kCrcBytes) return Progress::kMore;
      return crc_matches(crc16_1021(reply_crc_, reply_, data), reply_ + data) ? Progress::kDone
                                                                                : Progress::kBadFrame;
    }
    case Op::kVersion:
      return take_version_byte(byte);
  }
  return Progress::kBadFrame;
}

// The version text has no fixed length: it ends with LF, NUL, then the CRC.
RoboclawBus::Progress RoboclawBus::take_version_byte(uint8_t byte) {
  ++reply_len_;
  if (!version_nul_seen_) {
    reply_crc_ = crc16_1021_byte(reply_crc_, byte);
    version_nul_seen_ = (byte == 0);
    reply_tail_ = 0;
    if (scanning_) keep_version_byte(byte);
  } else {
    reply_[reply_tail_++] = byte;
    if (reply_tail_ == kCrcBytes) {
      return crc_matches(reply_crc_, reply_) ? Progress::kDone : Progress::kBadFrame;
    }
  }
  return reply_len_ < kVersionReplyMax ? Progress::kMore : Progress::kBadFrame;
}

// The scan's copy of the text (the line feed left out, always NUL-terminated).
void RoboclawBus::keep_version_byte(uint8_t byte) {
  uint8_t at = 0;
  while (at < kVersionTextMax - 1 && scan_text_[at] != '\0') ++at;
  if (reply_len_ == 1) at = 0;  // a new reply (a retry) starts the text afresh
  if (byte == '\n' || at >= kVersionTextMax - 1) return;
  scan_text_[at] = static_cast<char>(byte);
  scan_text_[at + 1] = '\0';
}

bool RoboclawBus::crc_matches(uint16_t crc, const uint8_t* wire) {
  return wire[0] == static_cast<uint8_t>(crc >> 8) && wire[1] == static_cast<uint8_t>(crc);
}

void RoboclawBus::finish(uint32_t now_us, bool ok) {
  state_ = State::kIdle;
  const uint8_t c = current_.controller;
  const uint8_t b = bit_of(c);
  if (ok) {
    consecutive_failures_[c] = 0;
    if (missing_mask_ & b) {
      missing_mask_ = static_cast<uint8_t>(missing_mask_ & ~b);
      needs_setup_mask_ |= b;  // it may have reset and forgotten its serial timeout
    }
    apply_reply(now_us);
    if (scanning_) scan_step_done(true);
    return;
  }
  if (failures_[c] < kU16Max) ++failures_[c];
  if (consecutive_failures_[c] < kU8Max) ++consecutive_failures_[c];
  if (consecutive_failures_[c] >= config_.fault_after_failures) {
    missing_mask_ |= b;
    // Its error word is unknown now (the missing fault covers it); read afresh when it is back.
    error_mask_ = static_cast<uint8_t>(error_mask_ & ~b);
  }
  quiet_ = true;
  quiet_until_us_ = now_us + config_.retry_gap_us;
  const bool budget_ok = in_probe_ || fits_budget(now_us, current_.op);
  retry_pending_ = attempt_ < config_.retries && !(missing_mask_ & b) && budget_ok;
  if (retry_pending_) {
    ++attempt_;
  } else if (scanning_) {
    scan_step_done(false);
  } else if (current_.op == Op::kSpeeds) {
    unacked_mask_ |= b;  // its motors may not be doing what this cycle asked
  }
}

void RoboclawBus::apply_reply(uint32_t now_us) {
  const uint8_t c = current_.controller;
  const uint8_t b = bit_of(c);
  switch (current_.op) {
    case Op::kVersion:
      probed_mask_ |= b;
      break;
    case Op::kSetTimeout:
      needs_setup_mask_ = static_cast<uint8_t>(needs_setup_mask_ & ~b);
      break;
    case Op::kReadSpeeds:
      measured_qpps_[c][0] = get_be32(reply_);
      measured_qpps_[c][1] = get_be32(reply_ + 4);
      measured_at_us_[c] = now_us;
      measured_mask_ |= b;
      break;
    case Op::kSpeeds:
      unacked_mask_ = static_cast<uint8_t>(unacked_mask_ & ~b);
      break;
    default:
      apply_health(c);
      break;
  }
}

void RoboclawBus::apply_health(uint8_t c) {
  RoboclawHealth& h = health_[c];
  const uint8_t b = bit_of(c);
  switch (current_.op) {
    case Op::kReadError:
      // The word is big-endian: its low 16 bits, the errors, are the last two data bytes.
      h.error_bits = static_cast<uint16_t>(get_be16(reply_ + 2) & kErrorBitsMask);
      error_mask_ = h.error_bits != 0 ? static_cast<uint8_t>(error_mask_ | b)
                                      : static_cast<uint8_t>(error_mask_ & ~b);
      break;
    case Op::kReadBattery:
      h.battery_dv = get_be16(reply_);
      battery_mask_ |= b;
      break;
    case Op::kReadCurrents:
      h.current_da[0] = current_da(reply_);
      h.current_da[1] = current_da(reply_ + 2);
      break;
    case Op::kReadTemp: {
      const uint16_t dc = get_be16(reply_);
      const uint16_t whole = static_cast<uint16_t>((dc + 5u) / 10u);
      h.temp_c = static_cast<uint8_t>(whole > kU8Max ? kU8Max : whole);
      break;
    }
    default:
      break;
  }
}

const RoboclawHealth& RoboclawBus::health(uint8_t controller) const {
  return health_[controller < kRoboclawMax ? controller : 0];
}

int32_t RoboclawBus::measured_qpps(uint8_t controller, uint8_t channel) const {
  if (controller >= kRoboclawMax || channel >= kRoboclawChannels) return 0;
  return measured_qpps_[controller][channel];
}

void RoboclawBus::forget_old_measurements(uint32_t now_us) {
  uint8_t bit = 1;
  for (uint8_t c = 0; c < kRoboclawMax; ++c, bit = static_cast<uint8_t>(bit << 1)) {
    if ((measured_mask_ & bit) && now_us - measured_at_us_[c] > kForgetMeasurementUs) {
      measured_mask_ = static_cast<uint8_t>(measured_mask_ & ~bit);
    }
  }
}

uint32_t RoboclawBus::measurement_age_us(uint8_t controller, uint32_t now_us) const {
  if (controller >= kRoboclawMax || !(measured_mask_ & bit_of(controller))) return kNoMeasurement;
  return now_us - measured_at_us_[controller];
}

uint16_t RoboclawBus::failures(uint8_t controller) const {
  return controller < kRoboclawMax ? failures_[controller] : 0;
}

}  // namespace htetro
