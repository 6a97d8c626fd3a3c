#include "hinge_encoder.h"

#include <math.h>

#include "timeout.h"

namespace htetro {

namespace {

constexpr uint8_t kU8Max = 0xFF;
constexpr uint16_t kU16Max = 0xFFFF;

// Below 2 pi by far more than the rounding of (x - low) / kTwoPi could ever add.
constexpr float kTwoPiInside = 6.28f;

// x wrapped into [low, low + 2 pi).
float wrap_from(float x, float low) {
  const float offset = x - low;
  // Already inside (the usual case): the floor below is exactly +0, so the result is x
  // bit for bit; skip the float division (~500 cycles on the AVR).
  if (offset > 0.0f && offset < kTwoPiInside) return x;
  // avr-libc declares floorf/fabsf as the double versions (double is 32-bit there).
  return x - kTwoPi * static_cast<float>(floorf(offset / kTwoPi));
}

void bump(uint16_t& counter) {
  if (counter < kU16Max) ++counter;
}

}  // namespace

void HingeEncoderBus::begin(BytePort& port, const EncoderProtocol& protocol, const EncoderConfig& config) {
  port_ = &port;
  protocol_ = &protocol;
  config_ = config;
  if (config_.stale_after_cycles == 0) config_.stale_after_cycles = 1;
  state_ = State::kIdle;
  hinge_ = kHingeCount;
  pending_cycle_ = false;
  for (uint8_t i = 0; i < kHingeCount; ++i) {
    has_reference_[i] = false;
    has_reading_[i] = false;
    failed_cycles_[i] = config_.stale_after_cycles;
    faults_[i] = kHingeFaultStale;
  }
  gap_us_ = protocol.inter_frame_gap_us(config_.baud);
  const int32_t cpr = static_cast<int32_t>(config_.counts_per_rev);
  rad_per_count_ = cpr > 0 ? kTwoPi / static_cast<float>(cpr) : 0.0f;
  uint8_t request[EncoderProtocol::kMaxFrame];
  set_request_length(protocol.build_request(config_.address[0], request));
}

void HingeEncoderBus::set_request_length(uint8_t len) {
  request_len_ = len;
  request_wire_us_ = wire_time_us(len, config_.baud);
  request_wait_us_ = wire_time_us(static_cast<uint32_t>(len + protocol_->max_reply_length()), config_.baud) +
                     config_.reply_timeout_us;
}

void HingeEncoderBus::start_cycle(uint32_t now_us) {
  (void)now_us;
  if (!cycle_done()) {
    ++overruns_;
    // The reads of the old cycle that never happened count as missed readings: every hinge from the
    // current one on, except the one whose request is on the wire (its reply or timeout counts for it).
    // A hinge still waiting for a quiet line or for TX room has missed its read too.
    const uint8_t first = state_ == State::kAwaitReply ? static_cast<uint8_t>(hinge_ + 1) : hinge_;
    for (uint8_t i = first; i < kHingeCount; ++i) note_failure(i, 0);
  }
  if (state_ == State::kAwaitReply) {
    pending_cycle_ = true;  // the read on the wire ends (reply or timeout) first
    return;
  }
  hinge_ = 0;
}

void HingeEncoderBus::poll_step(uint32_t now_us) {
  if (port_ == nullptr) return;
  if (state_ == State::kAwaitReply) {
    receive(now_us);
    if (state_ == State::kAwaitReply) return;
  }
  if (hinge_ >= kHingeCount) return;
  if (!time_reached(now_us, last_activity_us_ + gap_us_)) return;
  // Bytes that arrived since the last frame are stale; the line was not silent, so
  // the silence starts again.
  if (flush_rx()) {
    last_activity_us_ = now_us;
    return;
  }
  send(now_us);
}

bool HingeEncoderBus::flush_rx() {
  bool any = false;
  while (port_->available() > 0) {
    if (port_->read() < 0) break;
    ++stale_bytes_;
    ++stats_.bytes_rx;
    any = true;
  }
  return any;
}

void HingeEncoderBus::send(uint32_t now_us) {
  uint8_t request[EncoderProtocol::kMaxFrame];
  const uint8_t len = protocol_->build_request(config_.address[hinge_], request);
  if (port_->tx_free() < len) return;  // never put half a frame on the wire
  port_->write(request, len);
  ++stats_.transactions;
  stats_.bytes_tx += len;
  frame_len_ = 0;
  if (len != request_len_) set_request_length(len);
  reply_deadline_.prepare(request_wait_us_);
  last_activity_us_ = now_us + request_wire_us_;  // end of our frame
  state_ = State::kAwaitReply;
}

void HingeEncoderBus::receive(uint32_t now_us) {
  reply_deadline_.arm_once(now_us);
  while (port_->available() > 0) {
    const int value = port_->read();
    if (value < 0) break;
    ++stats_.bytes_rx;
    last_activity_us_ = now_us;
    if (frame_len_ < EncoderProtocol::kMaxFrame) frame_[frame_len_++] = static_cast<uint8_t>(value);
    const uint8_t expected = protocol_->reply_length(frame_, frame_len_);
    if (expected != 0 && frame_len_ >= expected) {
      complete(now_us);
      return;
    }
  }
  if (reply_deadline_.expired(now_us)) {
    ++stats_.timeouts;
    bump(counters_[hinge_].timeouts);
    // A partial frame is a framing error too, but the cause reported is the timeout.
    end_read(kHingeFaultTimeout);
  }
}

void HingeEncoderBus::complete(uint32_t now_us) {
  (void)now_us;
  uint32_t counts = 0;
  const EncoderReply r = protocol_->parse_reply(config_.address[hinge_], frame_, frame_len_, &counts);
  if (r != EncoderReply::kOk) {
    ++stats_.crc_errors;
    bump(counters_[hinge_].bad_replies);
    end_read(kHingeFaultBadReply);
    return;
  }
  raw_counts_[hinge_] = counts;
  const float angle = counts_to_rad(hinge_, counts);
  if (has_reference_[hinge_] && !plausible(hinge_, angle)) {
    bump(counters_[hinge_].jumps);
    end_read(kHingeFaultJump);
    return;
  }
  angle_rad_[hinge_] = angle;
  has_reference_[hinge_] = true;
  has_reading_[hinge_] = true;
  failed_cycles_[hinge_] = 0;
  faults_[hinge_] = 0;
  end_read(0);
}

// A move no hinge can make: more than max_step_rad for every cycle since the last
// accepted reading.
bool HingeEncoderBus::plausible(uint8_t hinge, float angle) const {
  const float step = wrap_from(angle - angle_rad_[hinge], -kPi);
  const float allowed = config_.max_step_rad * static_cast<float>(failed_cycles_[hinge] + 1u);
  return static_cast<float>(fabsf(step)) <= allowed;
}

void HingeEncoderBus::note_failure(uint8_t hinge, uint8_t fault) {
  if (failed_cycles_[hinge] < kU8Max) ++failed_cycles_[hinge];
  uint8_t bits = fault;
  if (failed_cycles_[hinge] >= config_.stale_after_cycles) bits |= kHingeFaultStale;
  faults_[hinge] = bits;
}

void HingeEncoderBus::end_read(uint8_t fault) {
  if (fault != 0) note_failure(hinge_, fault);
  state_ = State::kIdle;
  if (pending_cycle_) {
    pending_cycle_ = false;
    hinge_ = 0;
  } else {
    ++hinge_;
  }
}

float HingeEncoderBus::counts_to_rad(uint8_t hinge, uint32_t counts) const {
  const int32_t cpr = static_cast<int32_t>(config_.counts_per_rev);
  if (cpr <= 0) return 0.0f;
  int32_t steps = static_cast<int32_t>(counts) - config_.zero_offset_counts[hinge];
  // Within one turn already (the usual case) the remainder is the value itself: no
  // 32-bit division.
  if (steps >= cpr || steps <= -cpr) steps %= cpr;
  if (config_.direction[hinge] < 0) steps = -steps;
  if (steps < 0) steps += cpr;
  const float angle = static_cast<float>(steps) * rad_per_count_;
  return wrap_from(angle, config_.angle_min_rad);
}

uint32_t HingeEncoderBus::raw_counts(uint8_t hinge) const {
  return hinge < kHingeCount ? raw_counts_[hinge] : 0;
}

uint8_t HingeEncoderBus::fault_mask() const {
  uint8_t mask = 0;
  for (uint8_t i = 0; i < kHingeCount; ++i) {
    if (!valid(i)) mask |= static_cast<uint8_t>(1u << i);
  }
  return mask;
}

void HingeEncoderBus::clear_faults() {
  for (uint8_t i = 0; i < kHingeCount; ++i) has_reference_[i] = false;
}

const HingeCounters& HingeEncoderBus::counters(uint8_t hinge) const {
  return counters_[hinge < kHingeCount ? hinge : 0];
}

}  // namespace htetro
