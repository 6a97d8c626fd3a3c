// Interrupt-driven, ring-buffered USART driver for the ATmega2560 (USART0..3).
//
// Replaces the Arduino core's HardwareSerial, whose write() blocks when its 64-byte
// TX buffer is full and whose RX buffer is 64 bytes on every port. Here each port
// gets its own power-of-two buffers (sized by the caller, at most 256 bytes so the
// indices are single bytes and therefore atomic between ISR and main loop), write()
// takes only what fits and never waits, and lost bytes are counted.
#pragma once

#include <avr/io.h>
#include <stddef.h>
#include <stdint.h>

#include "hal.h"

namespace htetro {
namespace avr {

// The six registers of one USART. Bit positions are the same on USART0..3.
struct UartRegisters {
  volatile uint8_t* ucsra;
  volatile uint8_t* ucsrb;
  volatile uint8_t* ucsrc;
  volatile uint8_t* ubrrl;
  volatile uint8_t* ubrrh;
  volatile uint8_t* udr;
};

class Uart final : public BytePort {
 public:
  // Buffer sizes must be powers of two, 2..256.
  Uart(const UartRegisters& regs, uint8_t* rx_buffer, uint16_t rx_size, uint8_t* tx_buffer,
       uint16_t tx_size)
      : regs_(regs),
        rx_buf_(rx_buffer),
        tx_buf_(tx_buffer),
        rx_mask_(static_cast<uint8_t>(rx_size - 1)),
        tx_mask_(static_cast<uint8_t>(tx_size - 1)) {}

  // 8N1 with the double-speed (U2X) divisor, the closest to `baud` at F_CPU.
  void begin(uint32_t baud) override;
  size_t available() const override;
  int read() override;
  size_t write(const uint8_t* data, size_t len) override;
  size_t tx_free() const override;
  // In place: an empty ring is rewound to its start first, so a frame up to the ring's room is contiguous.
  uint8_t* reserve_write(size_t len) override;
  void commit_write(size_t len) override;
  bool tx_idle() const override;
  uint32_t rx_overruns() const override;
  uint32_t framing_errors() const;

  // Called only from the port's interrupt vectors. Defined here and always inlined, with
  // no call inside: an ISR that calls a function must save every call-clobbered register
  // (12 of them, about 50 cycles a byte); inlined, it saves only the few it uses.
  __attribute__((always_inline)) void on_rx_complete() {
    // The status flags belong to the byte in UDR: read them first.
    const uint8_t status = *regs_.ucsra;
    const uint8_t byte = *regs_.udr;
    if (status & _BV(DOR0)) ++rx_overruns_;  // the hardware lost a byte before this one
    if (status & _BV(FE0)) ++framing_errors_;
    const uint8_t head = rx_head_;
    const uint8_t next = static_cast<uint8_t>((head + 1) & rx_mask_);
    if (next == rx_tail_) {
      ++rx_overruns_;  // ring full: drop the new byte, keep the old ones in order
      return;
    }
    rx_buf_[head] = byte;
    rx_head_ = next;
  }
  __attribute__((always_inline)) void on_data_register_empty() {
    const uint8_t tail = tx_tail_;
    if (tail == tx_head_) {
      *regs_.ucsrb &= static_cast<uint8_t>(~_BV(UDRIE0));
      return;
    }
    *regs_.udr = tx_buf_[tail];
    // TXC is set only once this byte and any after it have left the shift register.
    *regs_.ucsra = static_cast<uint8_t>((*regs_.ucsra & kUcsraKeep) | _BV(TXC0));
    tx_tail_ = static_cast<uint8_t>((tail + 1) & tx_mask_);
  }

 private:
  void publish(uint8_t new_head);  // the bytes up to new_head go out

  // UCSRnA flags are cleared by writing 1 (TXC) or must be written 0 (FE, DOR, UPE);
  // only U2X and MPCM are settings worth keeping in a read-modify-write.
  static constexpr uint8_t kUcsraKeep = _BV(U2X0) | _BV(MPCM0);

  UartRegisters regs_;
  uint8_t* rx_buf_;
  uint8_t* tx_buf_;
  uint8_t rx_mask_;
  uint8_t tx_mask_;
  volatile uint8_t rx_head_ = 0;  // written by the RX ISR
  volatile uint8_t rx_tail_ = 0;  // written by read()
  volatile uint8_t tx_head_ = 0;  // written by write()
  volatile uint8_t tx_tail_ = 0;  // written by the UDRE ISR
  volatile uint32_t rx_overruns_ = 0;  // ring full or hardware overrun (DOR)
  volatile uint32_t framing_errors_ = 0;
  bool written_ = false;  // TXC means nothing before the first byte
};

}  // namespace avr
}  // namespace htetro
