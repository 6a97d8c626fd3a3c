// Non-blocking reader of the three absolute hinge encoders on one UART.
//
// The bus speaks whatever EncoderProtocol it is given (Modbus RTU in
// encoder_modbus.h); another encoder model is one new protocol class. Each cycle the
// three hinges are read one after another: wait for the protocol's inter-frame
// silence, flush stale RX bytes, send the request, wait for the complete reply with a
// deadline, check it. Raw counts become angles through the calibration in
// EncoderConfig. A reading is refused as implausible when it jumps farther than
// max_step_rad per elapsed cycle from the last accepted one; a hinge with no
// accepted reading for stale_after_cycles cycles is not valid(). The Firmware treats
// !valid() as a fault.
#pragma once

#include <stdint.h>

#include "bus_stats.h"
#include "constants.h"
#include "hal.h"
#include "timeout.h"

namespace htetro {

enum class EncoderReply : uint8_t {
  kOk = 0,
  kBadLength,    // frame shorter or longer than the protocol allows
  kBadCrc,
  kBadAddress,   // answered by another device
  kBadFunction,  // not the function asked for
  kException,    // the device answered with an error (e.g. Modbus exception)
  kBadValue,     // counts outside 0 .. counts_per_rev-1
};

// What a wire protocol of an absolute encoder must provide. Frames are short.
class EncoderProtocol {
 public:
  static constexpr uint8_t kMaxFrame = 16;
  // Writes the position request for device `address` into out; returns its length.
  virtual uint8_t build_request(uint8_t address, uint8_t* out) const = 0;
  // Longest reply the request can get (used for the deadline).
  virtual uint8_t max_reply_length() const = 0;
  // Total length of the reply whose first `len` bytes are `frame`, or 0 if it cannot
  // be told yet (lets an error reply end before the normal length).
  virtual uint8_t reply_length(const uint8_t* frame, uint8_t len) const = 0;
  // Checks a complete reply from `address`; on kOk stores the raw position.
  virtual EncoderReply parse_reply(uint8_t address, const uint8_t* frame, uint8_t len,
                                   uint32_t* counts) const = 0;
  // Silence the bus needs before a request (Modbus RTU: 3.5 characters).
  virtual uint32_t inter_frame_gap_us(uint32_t baud) const = 0;

 protected:
  ~EncoderProtocol() = default;
};

// Filled by the Firmware from the parameter table; the defaults here only serve tests.
struct EncoderConfig {
  uint8_t address[kHingeCount] = {1, 2, 3};  // device address of hinge i
  uint32_t baud = 38400;
  uint32_t counts_per_rev = 360;              // one count per degree
  int32_t zero_offset_counts[kHingeCount] = {0, 0, 0};  // raw reading at angle 0
  int8_t direction[kHingeCount] = {1, 1, 1};  // +1 or -1: sign of counts vs. angle
  // Angles are wrapped into [angle_min_rad, angle_min_rad + 2 pi). The hinges live in
  // [0, pi], so a window centred on pi/2 keeps both ends continuous.
  float angle_min_rad = -1.5707964f;
  uint32_t reply_timeout_us = 5000;           // wait beyond request+reply wire time
  float max_step_rad = 0.1f;                  // largest credible move per cycle
  uint8_t stale_after_cycles = 3;             // cycles without a good reading -> invalid
};

// Fault bits per hinge (fault_bits()).
constexpr uint8_t kHingeFaultTimeout = 1u << 0;   // the last read got no complete reply
constexpr uint8_t kHingeFaultBadReply = 1u << 1;  // the last reply failed a check
constexpr uint8_t kHingeFaultJump = 1u << 2;      // the last reading was an implausible jump
constexpr uint8_t kHingeFaultStale = 1u << 3;     // no good reading for stale_after_cycles

struct HingeCounters {
  uint16_t timeouts = 0;
  uint16_t bad_replies = 0;
  uint16_t jumps = 0;
};

class HingeEncoderBus {
 public:
  // Keeps references to all three; the port must already be opened at config.baud.
  void begin(BytePort& port, const EncoderProtocol& protocol, const EncoderConfig& config);

  // Read the three hinges once more. If the previous cycle is unfinished, its remaining
  // reads are dropped (the one on the wire ends first) and counted as an overrun.
  void start_cycle(uint32_t now_us);
  // Inline: a pass with nothing to do (cycle done, inter-frame silence still running,
  // or a reply still on its way) costs a few compares, not a call that saves a dozen
  // registers.
  void poll(uint32_t now_us) {
    if (nothing_due(now_us)) return;
    poll_step(now_us);
  }
  // Inline: the main loop asks every pass until the cycle's reads are in.
  bool cycle_done() const { return state_ == State::kIdle && hinge_ >= kHingeCount && !pending_cycle_; }

  // Inline: the control cycle asks each of them a few times a hinge (a call each was ~25 AVR cycles).
  bool valid(uint8_t hinge) const {  // has a good, non-stale reading
    return hinge < kHingeCount && has_reading_[hinge] && failed_cycles_[hinge] < config_.stale_after_cycles;
  }
  float angle_rad(uint8_t hinge) const {    // last accepted angle (check valid())
    return hinge < kHingeCount ? angle_rad_[hinge] : 0.0f;
  }
  uint32_t raw_counts(uint8_t hinge) const; // last raw reading that passed the checks
  uint8_t fault_bits(uint8_t hinge) const { return hinge < kHingeCount ? faults_[hinge] : 0; }
  uint8_t fault_mask() const;               // bit i: hinge i not valid()
  // Forget the jump reference: the next good reading is accepted wherever it is.
  void clear_faults();

  const HingeCounters& counters(uint8_t hinge) const;
  const BusStats& stats() const { return stats_; }
  uint32_t cycle_overruns() const { return overruns_; }
  uint32_t stale_bytes() const { return stale_bytes_; }

 private:
  enum class State : uint8_t { kIdle, kAwaitReply };
  // What poll_step() would do nothing about at now_us.
  bool nothing_due(uint32_t now_us) const {
    if (state_ == State::kIdle) {
      return hinge_ >= kHingeCount || !time_reached(now_us, last_activity_us_ + gap_us_);
    }
    // reply_deadline_.running(now_us), written out: one call level less keeps poll()
    // inlined into Firmware::poll() by avr-gcc 5.
    return reply_deadline_.armed && !time_reached(now_us, reply_deadline_.at_us) &&
           port_->available() == 0;
  }
  void poll_step(uint32_t now_us);
  void set_request_length(uint8_t len);
  bool flush_rx();  // true if any byte was waiting
  void send(uint32_t now_us);
  void receive(uint32_t now_us);
  void complete(uint32_t now_us);
  bool plausible(uint8_t hinge, float angle) const;
  void note_failure(uint8_t hinge, uint8_t fault);
  void end_read(uint8_t fault);
  float counts_to_rad(uint8_t hinge, uint32_t counts) const;

  BytePort* port_ = nullptr;
  const EncoderProtocol* protocol_ = nullptr;
  EncoderConfig config_{};
  BusStats stats_{};

  State state_ = State::kIdle;
  uint8_t hinge_ = kHingeCount;  // hinge being read; kHingeCount = cycle done
  bool pending_cycle_ = false;   // start_cycle() arrived while a read was on the wire
  ReplyDeadline reply_deadline_;
  uint32_t last_activity_us_ = 0;  // last byte seen or sent: the silence counts from here
  // Worked out at begin() (again only if a request's length changes) so that no pass
  // divides by the baud rate; the protocol's gap and reply length are fixed by then.
  uint32_t gap_us_ = 0;            // protocol's inter-frame silence at config.baud
  uint8_t request_len_ = 0;        // request length the two times below are for
  uint32_t request_wire_us_ = 0;   // wire time of that request
  uint32_t request_wait_us_ = 0;   // request + longest reply wire time + reply timeout
  float rad_per_count_ = 0.0f;     // 2 pi / counts_per_rev
  uint8_t frame_[EncoderProtocol::kMaxFrame] = {};
  uint8_t frame_len_ = 0;

  float angle_rad_[kHingeCount] = {};
  uint32_t raw_counts_[kHingeCount] = {};
  bool has_reference_[kHingeCount] = {};  // jump check against angle_rad_
  bool has_reading_[kHingeCount] = {};    // angle_rad_ holds an accepted reading
  uint8_t failed_cycles_[kHingeCount] = {};  // reads without an accepted reading
  uint8_t faults_[kHingeCount] = {};
  HingeCounters counters_[kHingeCount] = {};
  uint32_t overruns_ = 0;
  uint32_t stale_bytes_ = 0;
};

}  // namespace htetro
