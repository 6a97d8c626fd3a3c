// What the Mega 2560 board layer provides, in one place: the UART ring sizes the Arduino layer
// allocates (firmware/arduino/board_avr.cpp) and the watchdog period it arms. The native twin's
// simulated board (firmware/native/sim_board.h) is built from the same numbers, so overruns,
// back-pressure and watchdog resets happen in the twin where they would happen on the board.
#pragma once

#include <stdint.h>

namespace htetro {
namespace board {

// Ring sizes in bytes (powers of two, at most 256: the driver's indices are uint8_t). A ring keeps
// one slot empty, so it holds size - 1 bytes. The host link's frames are at most 207 bytes on the
// wire (proto::kMaxEncodedFrame; a host command at most 23), at 250 kBd; the TX ring holds a telemetry
// frame and the largest reply together. The bus drivers put one frame on their bus at a time
// (Roboclaw <= 50 bytes, Modbus 8).
constexpr uint16_t kHostRxBytes = 256;
constexpr uint16_t kHostTxBytes = 256;
constexpr uint16_t kRoboclawRxBytes = 64;
constexpr uint16_t kRoboclawTxBytes = 64;
constexpr uint16_t kEncoderRxBytes = 32;
constexpr uint16_t kEncoderTxBytes = 32;
// Bytes the USART holds besides the TX ring: the UDR buffer and the shift register.
constexpr uint8_t kUartTxHardwareBytes = 2;

// The watchdog resets a main loop that stops feeding it for this long (WDTO_250MS).
constexpr uint16_t kWatchdogTimeoutMs = 250;

constexpr uint16_t kEepromBytes = 4096;  // ATmega2560

constexpr uint32_t kCpuHz = 16000000ul;
// The UART's divisor in double-speed mode (U2X): UBRR = F_CPU / (8 baud) - 1, rounded to the nearest
// (firmware/arduino/uart.cpp sets it so), and the rate that divisor really makes.
inline uint16_t uart_ubrr(uint32_t baud) {
  const uint32_t divisor = (kCpuHz + 4ul * baud) / (8ul * baud);
  return static_cast<uint16_t>(divisor > 0 ? divisor - 1 : 0);
}
inline uint32_t uart_actual_baud(uint32_t baud) { return kCpuHz / (8ul * (uart_ubrr(baud) + 1ul)); }
// True when the UART makes `baud` within max_permille (a receiver's sampling tolerates about 2-3 %
// between both ends).
inline bool uart_makes(uint32_t baud, uint32_t max_permille) {
  if (baud == 0) return false;
  const uint32_t actual = uart_actual_baud(baud);
  const uint32_t off = actual > baud ? actual - baud : baud - actual;
  return off * 1000ul <= max_permille * baud;
}

}  // namespace board
}  // namespace htetro
