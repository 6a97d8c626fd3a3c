// Hardware abstraction: the only things the portable core knows about a board.
// Implemented by the Arduino layer (firmware/arduino), by the native simulator
// (firmware/native) and by test doubles (tests/native). No Arduino headers here.
#pragma once

#include <stddef.h>
#include <stdint.h>

namespace htetro {

// A buffered, interrupt- or simulator-driven UART. Nothing here ever blocks:
// write() takes what fits in the TX buffer and reports how much that was.
class BytePort {
 public:
  virtual void begin(uint32_t baud) = 0;
  virtual size_t available() const = 0;  // bytes ready to read
  virtual int read() = 0;                // next byte, or -1 when none
  virtual size_t write(const uint8_t* data, size_t len) = 0;  // bytes accepted
  virtual size_t tx_free() const = 0;    // room left in the TX buffer
  virtual bool tx_idle() const = 0;      // every written byte has left the wire
  virtual uint32_t rx_overruns() const = 0;  // bytes lost to a full RX buffer
  // A frame written in place: len contiguous bytes of the TX buffer to fill, sent once commit_write(len)
  // is called; nullptr when the port cannot offer them (then write() as usual). No other write may come
  // between the two. Saves the copy of a frame built elsewhere (the Mega's UART; other ports need not).
  virtual uint8_t* reserve_write(size_t len) {
    (void)len;
    return nullptr;
  }
  virtual void commit_write(size_t len) { (void)len; }

 protected:
  ~BytePort() = default;
};

// Byte-addressed non-volatile store (the ATmega2560's 4 KB EEPROM).
class Eeprom {
 public:
  virtual uint16_t size() const = 0;
  virtual uint8_t read(uint16_t addr) const = 0;
  virtual void update(uint16_t addr, uint8_t value) = 0;  // writes only if it differs
 protected:
  ~Eeprom() = default;
};

enum class ResetCause : uint8_t {
  kPowerOn = 0,
  kExternal = 1,   // reset pin, e.g. the DTR pulse when the USB port opens
  kBrownOut = 2,
  kWatchdog = 3,   // the main loop hung
  kSoftware = 4,   // the firmware asked for it
  kUnknown = 5,
};

enum class PortId : uint8_t { kHost = 0, kRoboclaw = 1, kEncoder = 2 };
constexpr uint8_t kPortCount = 3;

class Board {
 public:
  virtual BytePort& port(PortId id) = 0;
  virtual Eeprom& eeprom() = 0;
  virtual uint32_t micros() = 0;          // free-running, wraps at 2^32
  virtual void feed_watchdog() = 0;       // called only from the main loop
  virtual ResetCause reset_cause() const = 0;
  virtual void reboot() = 0;              // does not return on hardware
  virtual uint16_t stack_unused_bytes() { return 0; }  // painted-stack high-water mark, 0 if unknown
 protected:
  ~Board() = default;
};

}  // namespace htetro
