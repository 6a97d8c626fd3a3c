// A fixed-size FIFO of small records, the one queue type of the core (the
// controller's events, the host link's outgoing events). No heap: N slots inline.
#pragma once

#include <stdint.h>

namespace htetro {

template <class T, uint8_t N>
class EventQueue {
 public:
  static constexpr uint8_t kCapacity = N;
  bool empty() const { return count_ == 0; }
  bool full() const { return count_ == N; }
  uint8_t size() const { return count_; }
  // Append; false (nothing changed) when full.
  bool push(const T& item) {
    if (full()) return false;
    items_[(head_ + count_) % N] = item;
    ++count_;
    return true;
  }
  // Append, dropping the oldest when full (keeps the newest N).
  void push_overwrite(const T& item) {
    if (full()) drop_front();
    push(item);
  }
  const T& front() const { return items_[head_]; }
  // Remove the oldest into `out`; false when empty.
  bool pop(T& out) {
    if (empty()) return false;
    out = items_[head_];
    drop_front();
    return true;
  }
  void drop_front() {
    if (empty()) return;
    head_ = static_cast<uint8_t>((head_ + 1) % N);
    --count_;
  }
  void clear() { head_ = count_ = 0; }

 private:
  T items_[N] = {};
  uint8_t head_ = 0;
  uint8_t count_ = 0;
};

}  // namespace htetro
