// Wrap-safe time arithmetic on the free-running 32-bit microsecond clock
// (Board::micros() wraps every 71.6 minutes; a robot runs longer than that).
#pragma once

#include <stdint.h>

namespace htetro {

// True once `now_us` is at or past `at_us`, valid for intervals below 2^31 us.
inline bool time_reached(uint32_t now_us, uint32_t at_us) {
  return static_cast<int32_t>(now_us - at_us) >= 0;
}

// Wire time of `bytes` 8N1 characters (10 bit times each) at `baud`, rounded up.
inline uint32_t wire_time_us(uint32_t bytes, uint32_t baud) {
  const uint32_t kBitsPerChar = 10;
  const uint32_t kUsPerS = 1000000;
  if (baud == 0) return 0;
  // bytes * 10 * 1e6 overflows u32 above 429 bytes; frames here are < 64 bytes.
  return (bytes * kBitsPerChar * kUsPerS + baud - 1) / baud;
}

// One armed-or-not deadline.
struct Deadline {
  uint32_t at_us = 0;
  bool armed = false;

  void start(uint32_t now_us, uint32_t duration_us) {
    at_us = now_us + duration_us;
    armed = true;
  }
  void stop() { armed = false; }
  bool expired(uint32_t now_us) const { return armed && time_reached(now_us, at_us); }
};

// The reply deadline of one request/reply exchange on a bus. The timer starts at the
// first poll after the request (arm_once), not at the `now` the request was sent with:
// a caller whose `now` went stale during a long pass (or a long gap before this poll)
// must not turn that into a spurious timeout.
struct ReplyDeadline {
  uint32_t at_us = 0;    // valid once armed
  uint32_t wait_us = 0;  // request + reply wire time + reply timeout
  bool armed = false;    // at_us is set (first poll after the request)

  // At send: how long the reply may take; the timer waits for the next poll.
  void prepare(uint32_t reply_wait_us) {
    wait_us = reply_wait_us;
    armed = false;
  }
  // At every poll while the reply is awaited: starts the timer the first time only.
  void arm_once(uint32_t now_us) {
    if (armed) return;
    at_us = now_us + wait_us;
    armed = true;
  }
  // After arm_once(): the reply is late. (No armed test: receive() armed it first.)
  bool expired(uint32_t now_us) const { return time_reached(now_us, at_us); }
  // The timer runs and its end is still ahead.
  bool running(uint32_t now_us) const { return armed && !time_reached(now_us, at_us); }
};

}  // namespace htetro
