// What the host link calls into. Implemented by the firmware (class Firmware) and by test doubles.
// The link decodes and checks every frame, handles sequence numbers, duplicates, acks and nacks;
// the App only does the work and says whether it was possible (a Status, mapped 1:1 to a nack reason).
// Every method returns at once: nothing here may wait on a bus.
#pragma once

#include <stdint.h>

#include "protocol_gen.h"
#include "status.h"

namespace htetro {

class App {
 public:
  // Commands. kOk -> ack; anything else -> nack with that Status as the reason, and no effect.
  virtual Status set_shape(const float theta_rad[3]) = 0;
  // duration_ms: stop by itself that long after the ack (0 = until stopped or the host timeout).
  virtual Status set_motion(float v_m_s, float phi_rad, float omega_rad_s, uint32_t duration_ms) = 0;
  virtual Status stop() = 0;
  virtual Status estop() = 0;
  virtual Status clear_fault() = 0;
  // Set block 1's odometry pose (odometry frame). An App without odometry (a test double
  // of the link) refuses it as not possible: kBusy.
  virtual Status reset_pose(float x_m, float y_m, float heading_rad) {
    (void)x_m;
    (void)y_m;
    (void)heading_rad;
    return Status::kBusy;
  }

  // A pose of block 1 measured by a localisation system at time_us (the
  // firmware's clock), to fuse with odometry. Refused like reset_pose without odometry.
  virtual Status external_pose(float x_m, float y_m, float heading_rad, uint32_t time_us) {
    (void)x_m;
    (void)y_m;
    (void)heading_rad;
    (void)time_us;
    return Status::kBusy;
  }

  // Reports. The link fills re_seq, protocol_hash and max_payload of the hello, and the link_*
  // statistics of the telemetry, after these return.
  virtual void fill_hello(proto::Hello& out) = 0;
  virtual void fill_telemetry(proto::Telemetry& out) = 0;
  virtual void fill_heartbeat(proto::Heartbeat& out) = 0;

  // Parameter table. Values travel as float32 with a type tag (proto::ParamType).
  virtual uint8_t param_count() const = 0;
  // Fills type, value, default_value, min_value, max_value, name and unit (NUL-padded);
  // the link fills re_seq, index and count.
  virtual Status param_info(uint8_t index, proto::ParamInfo& out) = 0;
  virtual Status param_get(uint8_t index, float* value, proto::ParamType* type) = 0;
  // On kOk *in_force is the value now in force (it may differ from value, e.g. an int rounded).
  virtual Status param_set(uint8_t index, float value, float* in_force) = 0;
  virtual Status param_save() = 0;
  virtual Status param_load() = 0;   // kStorageCorrupt leaves the values in force unchanged
  virtual Status param_reset() = 0;  // defaults, not saved

  // Bus scan (protocol scan_req / scan_version_req): fills every field but re_seq.
  virtual Status scan(uint8_t device, proto::ScanResult& out) {
    (void)device;
    (void)out;
    return Status::kNoSuchItem;
  }
  virtual Status scan_version(uint8_t device, proto::ScanVersion& out) {
    (void)device;
    (void)out;
    return Status::kNoSuchItem;
  }

 protected:
  ~App() = default;
};

}  // namespace htetro
