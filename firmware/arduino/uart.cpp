#include "uart.h"

#include <avr/io.h>
#include <util/atomic.h>

#include "board_limits.h"

namespace htetro {
namespace avr {
namespace {

// n bytes (n < 256: a ring holds at most 255) four at a time, quicker than avr-libc's memcpy
// (bench/avr_costs.md).
void copy_ring_bytes(uint8_t* to, const uint8_t* from, uint8_t n) {
  uint8_t quads = static_cast<uint8_t>(n >> 2);
  if (quads != 0) {
    asm volatile(
        "1:\n\t"
        "ld __tmp_reg__, Z+\n\t"
        "st X+, __tmp_reg__\n\t"
        "ld __tmp_reg__, Z+\n\t"
        "st X+, __tmp_reg__\n\t"
        "ld __tmp_reg__, Z+\n\t"
        "st X+, __tmp_reg__\n\t"
        "ld __tmp_reg__, Z+\n\t"
        "st X+, __tmp_reg__\n\t"
        "dec %[q]\n\t"
        "brne 1b\n\t"
        : [q] "+r"(quads), "+x"(to), "+z"(from)
        :
        : "memory");
  }
  for (n &= 3u; n != 0; --n) *to++ = *from++;
}

}  // namespace

void Uart::begin(uint32_t baud) {
  if (baud == 0) return;
  // U2X: UBRR = F_CPU / (8 baud) - 1, rounded to the nearest divisor (board_limits.h, which the
  // parameter check of rc_baud uses too).
  static_assert(F_CPU == board::kCpuHz, "board_limits.h works the divisors out for 16 MHz");
  const uint16_t ubrr = board::uart_ubrr(baud);
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    *regs_.ucsrb = 0;  // stop the port while it is reconfigured
    *regs_.ucsra = _BV(U2X0);
    *regs_.ubrrh = static_cast<uint8_t>(ubrr >> 8);
    *regs_.ubrrl = static_cast<uint8_t>(ubrr);
    *regs_.ucsrc = _BV(UCSZ01) | _BV(UCSZ00);  // 8 data bits, no parity, 1 stop bit
    rx_head_ = rx_tail_ = 0;
    tx_head_ = tx_tail_ = 0;
    written_ = false;
    *regs_.ucsrb = _BV(RXEN0) | _BV(TXEN0) | _BV(RXCIE0);
  }
}

size_t Uart::available() const { return static_cast<uint8_t>(rx_head_ - rx_tail_) & rx_mask_; }

int Uart::read() {
  const uint8_t tail = rx_tail_;
  if (tail == rx_head_) return -1;
  const uint8_t byte = rx_buf_[tail];
  rx_tail_ = static_cast<uint8_t>((tail + 1) & rx_mask_);
  return byte;
}

size_t Uart::tx_free() const {
  // One slot stays empty so that head == tail means empty.
  return static_cast<uint8_t>(tx_mask_ - (static_cast<uint8_t>(tx_head_ - tx_tail_) & tx_mask_));
}

size_t Uart::write(const uint8_t* data, size_t len) {
  const size_t room = tx_free();
  const size_t n = len < room ? len : room;
  if (n == 0) return 0;
  // One or two block copies (the ring is a power of two; the ISR only reads below tail): a byte loop
  // through the members cost ~25 cycles a byte, ~5k for a telemetry frame.
  const uint8_t head = tx_head_;
  const size_t to_ring_end = static_cast<size_t>(tx_mask_) + 1 - head;
  if (n <= to_ring_end) {
    copy_ring_bytes(tx_buf_ + head, data, static_cast<uint8_t>(n));
  } else {
    copy_ring_bytes(tx_buf_ + head, data, static_cast<uint8_t>(to_ring_end));
    copy_ring_bytes(tx_buf_, data + to_ring_end, static_cast<uint8_t>(n - to_ring_end));
  }
  publish(static_cast<uint8_t>((head + n) & tx_mask_));
  return n;
}

void Uart::publish(uint8_t new_head) {
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    tx_head_ = new_head;
    // Clear a stale "transmit complete" so tx_idle() waits for these bytes.
    *regs_.ucsra = static_cast<uint8_t>((*regs_.ucsra & kUcsraKeep) | _BV(TXC0));
    written_ = true;
    *regs_.ucsrb |= _BV(UDRIE0);
  }
}

uint8_t* Uart::reserve_write(size_t len) {
  if (len == 0 || len > tx_free()) return nullptr;
  if (tx_head_ == tx_tail_) {
    // Empty: both ends to the start (the ISR sends nothing while they are equal, whatever their value).
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { tx_head_ = tx_tail_ = 0; }
  }
  const uint8_t head = tx_head_;
  // The bytes from head on are free up to tx_free(); contiguous only up to the ring's end.
  if (len > static_cast<size_t>(tx_mask_) + 1 - head) return nullptr;
  return tx_buf_ + head;
}

void Uart::commit_write(size_t len) { publish(static_cast<uint8_t>((tx_head_ + len) & tx_mask_)); }

bool Uart::tx_idle() const {
  if (!written_) return true;
  return tx_head_ == tx_tail_ && (*regs_.ucsra & _BV(TXC0));
}

uint32_t Uart::rx_overruns() const {
  uint32_t n;
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { n = rx_overruns_; }
  return n;
}

uint32_t Uart::framing_errors() const {
  uint32_t n;
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { n = framing_errors_; }
  return n;
}

}  // namespace avr
}  // namespace htetro
