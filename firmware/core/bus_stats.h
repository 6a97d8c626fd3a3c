// Per-bus counters reported in telemetry (Klipper-style link statistics).
#pragma once

#include <stdint.h>

namespace htetro {

struct BusStats {
  uint32_t transactions = 0;  // requests sent
  uint32_t crc_errors = 0;    // replies that failed their CRC or framing
  uint32_t timeouts = 0;      // requests that got no complete reply in time
  uint32_t bytes_tx = 0;
  uint32_t bytes_rx = 0;
};

}  // namespace htetro
