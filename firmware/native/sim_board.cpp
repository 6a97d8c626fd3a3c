#include "sim_board.h"

namespace htetro {
namespace sim {

namespace {

// Puts bytes on one direction of a line, back to back: each starts once the line has
// finished the one before (and not before start_ns) and is stamped with its finish time.
void queue_on_line(std::deque<TimedByte>& line, uint64_t& line_free_ns, const uint8_t* data, size_t len,
                   uint64_t start_ns, uint64_t byte_ns) {
  for (size_t i = 0; i < len; ++i) {
    const uint64_t begin_ns = line_free_ns > start_ns ? line_free_ns : start_ns;
    line_free_ns = begin_ns + byte_ns;
    line.push_back(TimedByte{line_free_ns, data[i]});
  }
}

}  // namespace

void SimPort::begin(uint32_t baud) {
  baud_ = baud;
  rx_.clear();
}

uint64_t SimPort::byte_time_ns() const {
  if (baud_ == 0) return 0;
  return (kBitsPerByte * kNsPerS + baud_ / 2u) / baud_;
}

int SimPort::read() {
  if (rx_.empty()) return -1;
  const uint8_t value = rx_.front();
  rx_.pop_front();
  return value;
}

size_t SimPort::unfinished_tx() const {
  size_t unfinished = 0;
  for (auto it = tx_.rbegin(); it != tx_.rend() && it->time_ns > now_ns_; ++it) ++unfinished;
  return unfinished;
}

size_t SimPort::tx_free() const {
  // Of the bytes still to finish, the oldest two sit in the shift register and the UDR buffer.
  const size_t unfinished = unfinished_tx();
  const size_t hardware = board::kUartTxHardwareBytes;
  const size_t in_ring = unfinished > hardware ? unfinished - hardware : 0;
  return in_ring >= tx_capacity_ ? 0 : tx_capacity_ - in_ring;
}

size_t SimPort::write(const uint8_t* data, size_t len) {
  if (baud_ == 0 || data == nullptr) return 0;  // transmitter not enabled
  // As the board's driver: what the ring has free. (Bytes the USART has taken into its UDR
  // buffer and shift register, within microseconds on the board, are out of the ring at once.)
  const size_t room = tx_free();
  const size_t accepted = len < room ? len : room;
  queue_on_line(tx_, tx_last_done_ns_, data, accepted, now_ns_, byte_time_ns());
  return accepted;
}

bool SimPort::queue_rx(const uint8_t* data, size_t len, uint64_t start_ns) {
  if (baud_ == 0) return false;
  queue_on_line(pending_rx_, rx_line_free_ns_, data, len, start_ns, byte_time_ns());
  return true;
}

void SimPort::deliver_rx() {
  while (!pending_rx_.empty() && pending_rx_.front().time_ns <= now_ns_) {
    if (rx_.size() < rx_capacity_) {
      rx_.push_back(pending_rx_.front().value);
    } else {
      ++rx_overruns_;  // the ISR finds the ring full and drops the byte, as the board's driver does
    }
    pending_rx_.pop_front();
  }
}

size_t SimPort::take_tx(uint8_t* data, uint64_t* done_ns, size_t max) {
  size_t n = 0;
  while (n < max && !tx_.empty() && tx_.front().time_ns <= now_ns_) {
    data[n] = tx_.front().value;
    done_ns[n] = tx_.front().time_ns;
    tx_.pop_front();
    ++n;
  }
  return n;
}

void SimPort::hardware_reset() {
  baud_ = 0;
  rx_.clear();  // bytes still on the wire arrive after the new begin(), as on the board
  // Finished bytes stay for the peer to read; the rest never reaches the wire.
  while (!tx_.empty() && tx_.back().time_ns > now_ns_) tx_.pop_back();
  tx_last_done_ns_ = tx_.empty() ? 0 : tx_.back().time_ns;
}

void SimEeprom::update(uint16_t addr, uint8_t value) {
  if (addr >= kEepromBytes || cells_[addr] == value) return;
  cells_[addr] = value;
  ++writes_;
}

SimBoard::SimBoard()
    : host_(now_ns_, board::kHostRxBytes, board::kHostTxBytes),
      roboclaw_(now_ns_, board::kRoboclawRxBytes, board::kRoboclawTxBytes),
      encoder_(now_ns_, board::kEncoderRxBytes, board::kEncoderTxBytes),
      ports_{&host_, &roboclaw_, &encoder_} {}

void SimBoard::hardware_reset(ResetCause cause) {
  for (SimPort* p : ports_) p->hardware_reset();
  reset_cause_ = cause;
  last_feed_ns_ = now_ns_;
  reboot_requested_ = false;
}

}  // namespace sim
}  // namespace htetro
