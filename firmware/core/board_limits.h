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

}  // namespace board
}  // namespace htetro
