#include "board_avr.h"

#include <Arduino.h>  // micros() from the core's wiring.c (timer 0)
#include <avr/eeprom.h>
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/wdt.h>

#include "board_limits.h"
#include "uart.h"

// Linker-script symbols: the end of the static data (.data then .bss; .noinit lies below them,
// firmware/arduino/sram.ini) and the top of SRAM. With no heap, everything between them belongs
// to the stack.
extern uint8_t __bss_end;
extern uint8_t __stack;

namespace {

constexpr uint8_t kStackPaint = 0xC5;
// Left in .noinit by reboot() so that the watchdog reset it causes is told apart
// from a hang, and by the watchdog's interrupt just before the reset of a hang: a bootloader
// may clear MCUSR (WDRF) before the firmware starts, this survives.
constexpr uint8_t kSoftwareResetMagic = 0xA5;
constexpr uint8_t kWatchdogResetMagic = 0x5A;
// Written once the firmware runs: SRAM holds it through every reset but a loss of power, whose
// SRAM comes up random (a chance of 2^-32 to read as this).
constexpr uint32_t kWarmMarker = 0x68746574ul;
// UCSR0B as the stk500v2 bootloader leaves it when it has waited for avrdude: RXEN0 | TXEN0.
constexpr uint8_t kBootloaderUart0 = _BV(RXEN0) | _BV(TXEN0);

// Buffer sizes: board_limits.h, shared with the native twin's simulated board.
using namespace htetro::board;
constexpr uint16_t kHostRx = kHostRxBytes, kHostTx = kHostTxBytes;
constexpr uint16_t kRoboclawRx = kRoboclawRxBytes, kRoboclawTx = kRoboclawTxBytes;
constexpr uint16_t kEncoderRx = kEncoderRxBytes, kEncoderTx = kEncoderTxBytes;
static_assert(kWatchdogTimeoutMs == 250, "start_watchdog() arms WDTO_250MS");

uint8_t host_rx[kHostRx], host_tx[kHostTx];
uint8_t roboclaw_rx[kRoboclawRx], roboclaw_tx[kRoboclawTx];
uint8_t encoder_rx[kEncoderRx], encoder_tx[kEncoderTx];

htetro::avr::Uart uart0({&UCSR0A, &UCSR0B, &UCSR0C, &UBRR0L, &UBRR0H, &UDR0}, host_rx, kHostRx, host_tx,
                        kHostTx);
htetro::avr::Uart uart1({&UCSR1A, &UCSR1B, &UCSR1C, &UBRR1L, &UBRR1H, &UDR1}, roboclaw_rx, kRoboclawRx,
                        roboclaw_tx, kRoboclawTx);
htetro::avr::Uart uart2({&UCSR2A, &UCSR2B, &UCSR2C, &UBRR2L, &UBRR2H, &UDR2}, encoder_rx, kEncoderRx,
                        encoder_tx, kEncoderTx);

}  // namespace

// Survive the C runtime's .bss clearing; written in .init3, before it. The link puts .noinit at a
// fixed address just above the stk500v2 bootloader's variables (0x200..0x211) and below the static
// data (firmware/arduino/sram.ini), so that a marker left by one build is found by the next one
// after a flash whatever either's static data, and clear of the bootloader's stack under RAMEND.
uint8_t htetro_mcusr_at_boot __attribute__((section(".noinit")));
uint8_t htetro_uart0_at_boot __attribute__((section(".noinit")));
uint8_t htetro_reset_magic __attribute__((section(".noinit")));
uint32_t htetro_warm_marker __attribute__((section(".noinit")));

// Runs before .data/.bss are set up and before main(): keep the reset flags before
// anything clears them, stop a watchdog left running by a watchdog reset (it stays
// enabled through the reset with the shortest period, and the C start-up alone could
// outlast it), and paint the future stack so its high-water mark can be measured.
// Naked, no calls, no stack: the stack pointer is set (.init2) but nothing is on it.
extern "C" void htetro_early_init() __attribute__((naked, used, section(".init3")));
extern "C" void htetro_early_init() {
  htetro_mcusr_at_boot = MCUSR;
  htetro_uart0_at_boot = UCSR0B;
  MCUSR = 0;
  wdt_disable();
  for (uint8_t* p = &__bss_end; p <= &__stack; ++p) *p = kStackPaint;
}

// The watchdog runs in interrupt-and-reset mode: a hang's first time-out lands here (the hardware
// then clears WDIE, so the next time-out resets even if this never ran, e.g. with interrupts off).
// Note the cause where the reset keeps it, and reset in 16 ms rather than one more period later
// (off, then on: a period change alone does not restart simavr's watchdog timer; harmless on the chip).
ISR(WDT_vect) {
  htetro_reset_magic = kWatchdogResetMagic;
  wdt_disable();
  wdt_enable(WDTO_15MS);
  for (;;) {
  }
}

ISR(USART0_RX_vect) { uart0.on_rx_complete(); }
ISR(USART0_UDRE_vect) { uart0.on_data_register_empty(); }
ISR(USART1_RX_vect) { uart1.on_rx_complete(); }
ISR(USART1_UDRE_vect) { uart1.on_data_register_empty(); }
ISR(USART2_RX_vect) { uart2.on_rx_complete(); }
ISR(USART2_UDRE_vect) { uart2.on_data_register_empty(); }

namespace htetro {
namespace avr {

namespace {
ResetCause decode_reset(uint8_t mcusr, uint8_t magic, uint8_t uart0, bool warm) {
  const bool software = magic == kSoftwareResetMagic;
  if (magic == kWatchdogResetMagic) return ResetCause::kWatchdog;  // whatever a bootloader left
  if (mcusr == 0) {
    // The stk500v2 bootloader clears MCUSR before it starts the application; what else it leaves
    // tells the cause. After a watchdog reset it jumps to the application at once, so UART0 is as
    // the reset left it (off); after any other reset it has waited for avrdude with UART0 on, and
    // the warm marker (SRAM kept) tells an external reset from a power-on. A brown-out that kept
    // SRAM reads as external there. UART0 still set up by this firmware: a jump to 0, no reset.
    if (uart0 == 0) return software ? ResetCause::kSoftware : ResetCause::kWatchdog;
    if (uart0 == kBootloaderUart0) return warm ? ResetCause::kExternal : ResetCause::kPowerOn;
    return ResetCause::kUnknown;
  }
  if (mcusr & _BV(WDRF)) return software ? ResetCause::kSoftware : ResetCause::kWatchdog;
  if (mcusr & _BV(BORF)) return ResetCause::kBrownOut;
  if (mcusr & _BV(EXTRF)) return ResetCause::kExternal;
  if (mcusr & _BV(PORF)) return ResetCause::kPowerOn;
  return ResetCause::kUnknown;
}
}  // namespace

uint16_t AvrEeprom::size() const { return static_cast<uint16_t>(E2END + 1); }

uint8_t AvrEeprom::read(uint16_t addr) const {
  if (addr > E2END) return 0xFF;
  return eeprom_read_byte(reinterpret_cast<const uint8_t*>(addr));
}

void AvrEeprom::update(uint16_t addr, uint8_t value) {
  if (addr > E2END) return;
  // A byte write takes 3.4 ms, and a parameter save of a few hundred changed bytes
  // outlasts the 250 ms watchdog. The wait is bounded by the hardware, not by the
  // program, and happens inside the main loop's call, so feeding the dog here cannot
  // hide a hang.
  while (!eeprom_is_ready()) wdt_reset();
  eeprom_update_byte(reinterpret_cast<uint8_t*>(addr), value);
}

AvrBoard::AvrBoard()
    : cause_(decode_reset(htetro_mcusr_at_boot, htetro_reset_magic, htetro_uart0_at_boot,
                          htetro_warm_marker == kWarmMarker)) {
  htetro_reset_magic = 0;
  htetro_warm_marker = kWarmMarker;
}

BytePort& AvrBoard::port(PortId id) {
  switch (id) {
    case PortId::kRoboclaw: return uart1;
    case PortId::kEncoder: return uart2;
    case PortId::kHost:
    default: return uart0;
  }
}

uint32_t AvrBoard::micros() { return ::micros(); }

void AvrBoard::feed_watchdog() { wdt_reset(); }

void AvrBoard::start_watchdog() {
  // WDTO_250MS in interrupt-and-reset mode (WDIE | WDE), by the timed sequence of wdt_enable().
  const uint8_t sreg = SREG;
  cli();
  wdt_reset();
  WDTCSR = _BV(WDCE) | _BV(WDE);
  WDTCSR = _BV(WDIE) | _BV(WDE) | WDTO_250MS;
  SREG = sreg;
}

void AvrBoard::reboot() {
  htetro_reset_magic = kSoftwareResetMagic;
  cli();
  wdt_enable(WDTO_15MS);
  for (;;) {
  }
}

uint16_t AvrBoard::stack_unused_bytes() {
  // The stack grows down from RAMEND; the paint left below its deepest point is unused.
  uint16_t n = 0;
  for (const uint8_t* p = &__bss_end; p <= &__stack && *p == kStackPaint; ++p) ++n;
  return n;
}

}  // namespace avr
}  // namespace htetro
