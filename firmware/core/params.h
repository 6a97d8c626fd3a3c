// The parameter table: the one place a tunable of the firmware lives.
//
// Every parameter has a name, a display type, a default, a range and a unit,
// all kept in flash (one row of HTETRO_PARAM_TABLE below). The values in force
// sit in one float array in SRAM (integers up to 2^24 are exact in float32).
// The store persists that array in EEPROM as one record per parameter, keyed by
// the parameter's stable id (a 32-bit hash of its name, param_key()) with its type,
// behind a magic, a layout version, the table hash, the count and a CRC. An image
// of another table (a firmware that added, removed or changed rows) keeps every
// value whose key is still in the table and that still fits its row's type, range
// and checks; the rest load their defaults (ParamLoad::kMerged). A broken image
// loads defaults and is reported. The EEPROM is written only on an explicit save().
#pragma once

#include <stddef.h>
#include <stdint.h>

#include "constants.h"
#include "hal.h"
#include "status.h"

namespace htetro {

enum class ParamType : uint8_t {
  kBool = 0,
  kU8 = 1,
  kI8 = 2,
  kU16 = 3,
  kI16 = 4,
  kU32 = 5,
  kI32 = 6,
  kFloat = 7,
};

// Extra checks on top of [min, max]; integer types must also be integral.
enum ParamCheck : uint8_t {
  kCheckNone = 0,
  kCheckSign = 1,      // exactly -1 or +1 (hinge sides, directions)
  kCheckOrder = 2,     // three digits, a permutation of 1, 2, 3 (e.g. 123, 312)
  kCheckWheelMap = 3,  // sign * (10 * controller + channel), controller 0..7, channel 1..2;
                       // 0 = wheel not driven. No two wheels may share a (controller, channel).
  kCheckRoboclawBaud = 4,  // a packet-serial rate a Roboclaw takes (2400, 9600, 19200, 38400, 57600,
                           // 115200, 230400, 460800) that the Mega's UART makes within 2.5 %: all
                           // up to 115200 (+2.1 %); 230400 is -3.5 % off, 460800 out of reach
};

// X(id, name, type, check, default, min, max, unit). Names are at most 15
// characters, units at most 7. A name is the parameter's identity in the EEPROM:
// renaming a row makes it a new parameter (its saved value then loads as gone),
// so give a changed meaning a new name rather than reusing an old one.
#define HTETRO_WHEEL_MAP_ROW(X, b, w) \
  X(kWheelMapB##b##W##w, "wheel_b" #b "w" #w, kI8, kCheckWheelMap,    \
    ((b) - 1) * 20 + (((w) - 1) / 2) * 10 + ((w) - 1) % 2 + 1, -72, 72, "code")

#define HTETRO_PARAM_TABLE(X)                                                        \
  /* timing and ports (ports take effect after a reboot) */                          \
  X(kLoopPeriodMs, "loop_period_ms", kU16, kCheckNone, 66, 10, 1000, "ms")           \
  X(kHostBaud, "host_baud", kU32, kCheckNone, 250000, 9600, 1000000, "baud")         \
  X(kRoboclawBaud, "rc_baud", kU32, kCheckRoboclawBaud, 115200, 2400, 460800, "baud") \
  X(kEncoderBaud, "enc_baud", kU32, kCheckNone, 38400, 1200, 115200, "baud")         \
  X(kHostTimeoutMs, "host_timeout_ms", kU16, kCheckNone, 500, 50, 10000, "ms")       \
  X(kOverrunLimit, "overrun_limit", kU8, kCheckNone, 3, 0, 255, "cycles")            \
  /* geometry (docs/model.md); defaults: the nominal values of constants.h */     \
  X(kBlockSizeM, "block_size_m", kFloat, kCheckNone, kNominalBlockSizeM, 0.05f, 1.0f, "m") \
  X(kHinge1Side, "hinge1_side", kI8, kCheckSign, kNominalHinge1Side, -1, 1, "sign")  \
  X(kHinge2Side, "hinge2_side", kI8, kCheckSign, kNominalHinge2Side, -1, 1, "sign")  \
  X(kHinge3Side, "hinge3_side", kI8, kCheckSign, kNominalHinge3Side, -1, 1, "sign")  \
  X(kWheelRadiusM, "wheel_radius_m", kFloat, kCheckNone, kNominalWheelRadiusM, 0.005f, 0.2f, "m") \
  X(kWheelDistM, "wheel_dist_m", kFloat, kCheckNone, kNominalWheelDistanceM, 0.01f, 0.5f, "m") \
  X(kWheelCpr, "wheel_cpr", kU32, kCheckNone, kNominalWheelCpr, 1, 1000000, "count") \
  X(kMotorMaxRadS, "motor_max_rad_s", kFloat, kCheckNone, kNominalMotorMaxRadS, 0.1f, 50.0f, "rad/s") \
  /* wheel acceleration the motors reach (Roboclaw default ramp: 0.2 s to top speed) */ \
  X(kMotorAccelRadS2, "motor_acc_rads2", kFloat, kCheckNone, 30.0f, 1.0f, 1000.0f, "rad/s2") \
  /* hinge encoders */                                                               \
  X(kEncCpr, "enc_cpr", kU32, kCheckNone, 360, 2, 1048576, "count")                  \
  X(kEncRegister, "enc_register", kU16, kCheckNone, 0, 0, 65535, "reg")              \
  X(kEnc1Addr, "enc1_addr", kU8, kCheckNone, 1, 1, 247, "addr")                      \
  X(kEnc2Addr, "enc2_addr", kU8, kCheckNone, 2, 1, 247, "addr")                      \
  X(kEnc3Addr, "enc3_addr", kU8, kCheckNone, 3, 1, 247, "addr")                      \
  X(kEnc1Zero, "enc1_zero", kU32, kCheckNone, 0, 0, 1048575, "count")                \
  X(kEnc2Zero, "enc2_zero", kU32, kCheckNone, 0, 0, 1048575, "count")                \
  X(kEnc3Zero, "enc3_zero", kU32, kCheckNone, 0, 0, 1048575, "count")                \
  X(kEnc1Dir, "enc1_dir", kI8, kCheckSign, 1, -1, 1, "sign")                         \
  X(kEnc2Dir, "enc2_dir", kI8, kCheckSign, 1, -1, 1, "sign")                         \
  X(kEnc3Dir, "enc3_dir", kI8, kCheckSign, 1, -1, 1, "sign")                         \
  X(kEncTimeoutMs, "enc_timeout_ms", kU8, kCheckNone, 10, 2, 50, "ms")               \
  /* a hinge the fast controller drives turns up to ~1.2 rad/s: 0.08 rad a cycle */  \
  X(kEncMaxStepRad, "enc_max_step", kFloat, kCheckNone, 0.25f, 0.02f, 3.2f, "rad") \
  X(kEncStaleCycles, "enc_stale_cyc", kU8, kCheckNone, 3, 1, 100, "cycles")          \
  /* hinge PIDs: output theta_dot* in rad/s from an error in rad */                  \
  X(kPid1Kp, "pid1_kp", kFloat, kCheckNone, 1.2f, 0, 100, "1/s")                     \
  X(kPid1Ki, "pid1_ki", kFloat, kCheckNone, 0.05f, 0, 100, "1/s2")                   \
  X(kPid1Kd, "pid1_kd", kFloat, kCheckNone, 0, 0, 100, "1")                          \
  X(kPid2Kp, "pid2_kp", kFloat, kCheckNone, 1.2f, 0, 100, "1/s")                     \
  X(kPid2Ki, "pid2_ki", kFloat, kCheckNone, 0.05f, 0, 100, "1/s2")                   \
  X(kPid2Kd, "pid2_kd", kFloat, kCheckNone, 0, 0, 100, "1")                          \
  X(kPid3Kp, "pid3_kp", kFloat, kCheckNone, 1.2f, 0, 100, "1/s")                     \
  X(kPid3Ki, "pid3_ki", kFloat, kCheckNone, 0.05f, 0, 100, "1/s2")                   \
  X(kPid3Kd, "pid3_kd", kFloat, kCheckNone, 0, 0, 100, "1")                          \
  X(kRateMaxRadS, "rate_max_rad_s", kFloat, kCheckNone, 0.09f, 0.001f, 2.0f, "rad/s") \
  /* 0 paper: the published controller; 1 fast: hinge rates set by the wheels' limit */ \
  X(kController, "controller", kU8, kCheckNone, 1, 0, 1, "0p/1f")                    \
  /* fast: share of the motor limit kept free for the feedback and the disturbances */ \
  X(kWheelMargin, "wheel_margin", kFloat, kCheckNone, 0.08f, 0, 0.5f, "frac")        \
  /* fast: feedback from the planned reference, and its age against the measurement */ \
  X(kFastKp, "fast_kp", kFloat, kCheckNone, 7.0f, 0, 100, "1/s")                     \
  X(kFastKi, "fast_ki", kFloat, kCheckNone, 1.0f, 0, 100, "1/s2")                    \
  /* fast: damping on the hinge rate the wheels measure, against the reference's */  \
  X(kFastKd, "fast_kd", kFloat, kCheckNone, 0.6f, 0, 10, "1")                         \
  /* fast, holding: the hinge-rate disturbance the wheels measure (the rate the */ \
  /* commands give through a motor lag of motor_tau_s, minus the measured), fed */ \
  /* back at that gain; 0 = off (docs/state_machine.md has the bench figures) */ \
  X(kFastKdist, "fast_kdist", kFloat, kCheckNone, 1.5f, 0, 5, "1")                   \
  X(kMotorTauS, "motor_tau_s", kFloat, kCheckNone, 0.05f, 0.001f, 2.0f, "s")          \
  /* fast: the motors' lag (command to measured hinge rate) estimated online, */    \
  /* from motor_tau_s on (0: motor_tau_s as set); the counter comes in from an */   \
  /* estimated lag of lag_engage_s, fully at 1.25 times it (motor_lag.h) */       \
  X(kMotorLagEst, "motor_lag_est", kBool, kCheckNone, 1, 0, 1, "bool")               \
  X(kLagEngageS, "lag_engage_s", kFloat, kCheckNone, 0.19f, 0.01f, 2.0f, "s")         \
  X(kTrackLagS, "track_lag_s", kFloat, kCheckNone, 0.09f, 0, 0.3f, "s")               \
  /* controller selector */                                                          \
  X(kSettleBandRad, "settle_band_rad", kFloat, kCheckNone, 0.026f, 0.001f, 0.5f, "rad") \
  X(kSettleMs, "settle_ms", kU16, kCheckNone, 1000, 0, 60000, "ms")                  \
  X(kHandbackRad, "handback_rad", kFloat, kCheckNone, 0.07f, 0.002f, 1.0f, "rad")    \
  X(kHingeOrder, "hinge_order", kU16, kCheckOrder, 123, 123, 321, "digits")          \
  X(kSimultaneous, "simultaneous", kBool, kCheckNone, 0, 0, 1, "bool")               \
  /* 0 off, 1 on, 2 auto (on under the fast controller, off under paper) */          \
  X(kMoveCorrect, "move_correct", kU8, kCheckNone, 2, 0, 2, "0/1/2a")                \
  /* 1: a shape set while moving morphs on the move (LKM + RKM); 0: stop, reconfigure */ \
  X(kMorphMoving, "morph_moving", kU8, kCheckNone, 2, 0, 2, "0/1/2a")                \
  X(kPathStepRad, "path_step_rad", kFloat, kCheckNone, 0.035f, 0.005f, 0.2f, "rad")  \
  /* gap a path keeps between blocks not touching where a leg starts or ends (path.h): */ \
  /* 1 cm is ~1 deg of hinge lag at the chain's longest lever; 0 checks overlap only */ \
  X(kPathMarginM, "path_margin_m", kFloat, kCheckNone, 0.01f, 0, 0.1f, "m")           \
  /* path samples checked inside the set-shape command, each ~2 ms of main loop on */ \
  /* the Mega (the rest run between cycles, clear of the tick; the target is always) */ \
  X(kPathInline, "path_inline", kU16, kCheckNone, 0, 0, 2000, "count")               \
  /* position and heading feedback: a move holds its world-frame trajectory */     \
  /* (trajectory_hold.h; hold_kp 0 = open loop), external poses are fused */          \
  /* (odometry.h), the hinge encoders are checked against the wheels */             \
  X(kHoldKp, "hold_kp", kFloat, kCheckNone, 1.0f, 0, 20.0f, "1/s")                   \
  X(kHoldKh, "hold_kh", kFloat, kCheckNone, 1.0f, 0, 20.0f, "1/s")                   \
  X(kHoldVMax, "hold_v_max", kFloat, kCheckNone, 0.05f, 0, 1.0f, "m/s")              \
  /* fast: block 1 held in place while reshaping too; worth it with a pose sensor */  \
  /* much finer than the centimetre a reshaping drifts (docs/state_machine.md) */     \
  X(kHoldReshape, "hold_reshape", kBool, kCheckNone, 0, 0, 1, "bool")                \
  /* fusion: sensor noise (std) and odometry drift (std growth per sqrt(m)) */     \
  X(kPoseNoiseM, "pose_noise_m", kFloat, kCheckNone, 0.01f, 0.0001f, 10.0f, "m")      \
  X(kPoseNoiseRad, "pose_noise_rad", kFloat, kCheckNone, 0.0175f, 0.0001f, 3.2f, "rad") \
  X(kOdomDriftM, "odom_drift_m", kFloat, kCheckNone, 0.04f, 0.0001f, 10.0f, "m/rtm")  \
  X(kOdomDriftRad, "odom_drift_rad", kFloat, kCheckNone, 0.07f, 0.0001f, 10.0f, "rad/rtm") \
  X(kPoseGateM, "pose_gate_m", kFloat, kCheckNone, 0.5f, 0.01f, 100.0f, "m")          \
  X(kPoseGateRad, "pose_gate_rad", kFloat, kCheckNone, 0.5f, 0.01f, 3.2f, "rad")     \
  X(kHingeCheckRad, "hinge_check_rad", kFloat, kCheckNone, 0.1f, 0, 3.2f, "rad")     \
  /* command limits */                                                               \
  X(kThetaMinRad, "theta_min_rad", kFloat, kCheckNone, 0, -3.2f, 3.2f, "rad")        \
  X(kThetaMaxRad, "theta_max_rad", kFloat, kCheckNone, kPi, -3.2f, 3.2f, "rad")      \
  X(kVMaxMS, "v_max_m_s", kFloat, kCheckNone, 0.2f, 0, 2.0f, "m/s")                  \
  X(kWMaxRadS, "w_max_rad_s", kFloat, kCheckNone, 1.0f, 0, 10.0f, "rad/s")           \
  /* Roboclaw bus */                                                                 \
  X(kRcTimeoutMs, "rc_timeout_ms", kU8, kCheckNone, 10, 1, 100, "ms")                \
  X(kRcRetries, "rc_retries", kU8, kCheckNone, 2, 0, 5, "count")                     \
  X(kRcBudgetMs, "rc_budget_ms", kU16, kCheckNone, 50, 5, 1000, "ms")                \
  X(kRcFailsafeMs, "rc_failsafe_ms", kU16, kCheckNone, 500, 0, 25500, "ms")          \
  X(kRcMissLimit, "rc_miss_limit", kU8, kCheckNone, 3, 1, 100, "cycles")             \
  /* host link: unsolicited heartbeat period (telemetry is subscribed by the host) */ \
  X(kHeartbeatMs, "heartbeat_ms", kU16, kCheckNone, 1000, 0, 60000, "ms")            \
  /* wheel map: one per (block, wheel), see kCheckWheelMap */                        \
  HTETRO_WHEEL_MAP_ROW(X, 1, 1) HTETRO_WHEEL_MAP_ROW(X, 1, 2)                        \
  HTETRO_WHEEL_MAP_ROW(X, 1, 3) HTETRO_WHEEL_MAP_ROW(X, 1, 4)                        \
  HTETRO_WHEEL_MAP_ROW(X, 2, 1) HTETRO_WHEEL_MAP_ROW(X, 2, 2)                        \
  HTETRO_WHEEL_MAP_ROW(X, 2, 3) HTETRO_WHEEL_MAP_ROW(X, 2, 4)                        \
  HTETRO_WHEEL_MAP_ROW(X, 3, 1) HTETRO_WHEEL_MAP_ROW(X, 3, 2)                        \
  HTETRO_WHEEL_MAP_ROW(X, 3, 3) HTETRO_WHEEL_MAP_ROW(X, 3, 4)                        \
  HTETRO_WHEEL_MAP_ROW(X, 4, 1) HTETRO_WHEEL_MAP_ROW(X, 4, 2)                        \
  HTETRO_WHEEL_MAP_ROW(X, 4, 3) HTETRO_WHEEL_MAP_ROW(X, 4, 4)                        \
  /* a move begun from rest waits, standing, until the pose estimate's heading */    \
  /* std is at most move_wait_rad (0 = never), at most move_wait_max_s */            \
  X(kMoveWaitRad, "move_wait_rad", kFloat, kCheckNone, 0, 0, 0.2f, "rad")            \
  X(kMoveWaitMaxS, "move_wait_max_s", kFloat, kCheckNone, 30.0f, 0, 300.0f, "s")     \
  /* device health (device_health.h); battery defaults for a 2S LiPo (docs/hardware.md */ \
  /* gives the 3S values); stall_ms 0 turns the stall check off */                  \
  X(kBatteryWarnV, "battery_warn_v", kFloat, kCheckNone, 7.0f, 0, 40.0f, "V")         \
  X(kBatteryStopV, "battery_stop_v", kFloat, kCheckNone, 6.6f, 0, 40.0f, "V")         \
  X(kBatteryHystV, "battery_hyst_v", kFloat, kCheckNone, 0.2f, 0, 5.0f, "V")          \
  X(kStallMs, "stall_ms", kU16, kCheckNone, 500, 0, 10000, "ms")                      \
  X(kStallAmps, "stall_amps", kFloat, kCheckNone, 5.0f, 0.1f, 25.0f, "A")

#define HTETRO_PARAM_ENUM(id, name, type, check, def, lo, hi, unit) id,
enum ParamId : uint8_t { HTETRO_PARAM_TABLE(HTETRO_PARAM_ENUM) kParamCount };
#undef HTETRO_PARAM_ENUM

constexpr uint8_t kParamNameMax = 15;  // characters, without the NUL
constexpr uint8_t kParamUnitMax = 7;

// A row of the table, in flash. Read it with param_info().
struct ParamInfo {
  char name[kParamNameMax + 1];
  char unit[kParamUnitMax + 1];
  ParamType type;
  uint8_t check;
  float def;
  float min;
  float max;
};

// Copy row `id` of the flash table into `out`; false for an unknown id.
bool param_info(uint8_t id, ParamInfo& out);
// Index of the parameter called `name`, or kParamCount when there is none.
uint8_t param_find(const char* name);
// CRC-16 over every row (names, units, types, checks, defaults, ranges): the
// host and the EEPROM image use it to notice a different table.
uint16_t param_table_hash();
// The stable id of row `id` in the EEPROM: the 32-bit FNV-1a hash of its name (the
// table's names give distinct keys, tests/native/test_params.cpp checks it).
uint32_t param_key(uint8_t id);

// Why the values in force are what they are after load().
enum class ParamLoad : uint8_t {
  kLoaded = 0,      // the EEPROM image was valid
  kBlank = 1,       // erased EEPROM (never saved): defaults
  kCorrupt = 2,     // bad CRC, bad count or a value out of range: defaults
  kOldVersion = 3,  // written by a firmware with another layout or table: defaults
  kTooSmall = 4,    // the EEPROM cannot hold the image: defaults
  kMerged = 5,      // an image of another table: values kept by key where they fit (ParamMerge)
};

// What a load of another table's image kept: values matched by key that fit their
// row, values found that did not (type, range, check, or a clash with another kept
// value: default instead), and rows of this table the image did not hold (default).
struct ParamMerge {
  uint8_t kept = 0;
  uint8_t reset = 0;
  uint8_t added = 0;
};

// Where the image lives in the EEPROM and how big it is.
constexpr uint16_t kParamImageAddr = 0;
constexpr uint8_t kParamLayoutVersion = 2;     // 1: values by index, loaded for the same table only
constexpr uint16_t kParamMagic = 0x4854;  // "HT"
constexpr uint16_t kParamImageHeader = 6;  // magic(2) version(1) count(1) hash(2)
constexpr uint16_t kParamRecordSize = 9;   // key(4, big-endian) type(1) value(4, little-endian)
constexpr uint16_t kParamRecordValue = 5;  // offset of the value in its record
constexpr uint16_t param_image_size(uint8_t count) {
  return static_cast<uint16_t>(kParamImageHeader + kParamRecordSize * count + 2u);  // + CRC
}
constexpr uint16_t kParamImageSize = param_image_size(kParamCount);
// EEPROM address of record `index` of an image (the current table's records are in table order).
constexpr uint16_t param_record_addr(uint8_t index) {
  return static_cast<uint16_t>(kParamImageAddr + kParamImageHeader + kParamRecordSize * index);
}

class Params {
 public:
  Params() { reset_defaults(); }

  float get(ParamId id) const { return values_[id]; }
  // Integer parameters are stored exactly; this rounds for safety.
  int32_t get_int(ParamId id) const;
  bool get_bool(ParamId id) const { return values_[id] != 0.0f; }

  // Value of parameter `id` (any index); false when out of the table.
  bool get(uint8_t id, float& value) const;
  // Refuses (and leaves the value unchanged) when id is unknown (kNoSuchItem),
  // the value is not finite (kNotFinite) or breaks the row's range or check, maps a
  // second wheel onto one motor output or makes theta_min_rad >= theta_max_rad
  // (kOutOfRange).
  Status set(uint8_t id, float value);
  // Would `value` be accepted for `id` on its own (range and row check)?
  static Status validate(uint8_t id, float value);
  // A parameter that `value` for `id` would contradict, kParamCount when none:
  // another wheel on the same motor output, theta_min_rad >= theta_max_rad, or a
  // settle band narrower than the hinge encoder's step (2 pi / enc_cpr; such a
  // band may never be entered).
  uint8_t conflict(uint8_t id, float value) const;
  // Index of another wheel mapped to the same (controller, channel) as `code`
  // would be if given to wheel parameter `id`; kParamCount when none.
  uint8_t wheel_map_clash(uint8_t id, float code) const;

  void reset_defaults();
  // Always leaves valid, consistent values in force; with kMerged, `merge` (if given)
  // says how many values were kept, reset and new.
  ParamLoad load(const Eeprom& eeprom, ParamMerge* merge = nullptr);
  Status save(Eeprom& eeprom) const;     // kOutOfRange when the EEPROM is too small

  // Bumped on every change of a value (set, load, reset) so users of derived
  // data (geometry, wheel map) know when to refresh it.
  uint16_t generation() const { return generation_; }

 private:
  ParamLoad load_by_index(const Eeprom& eeprom, const uint8_t head[kParamImageHeader]);
  ParamLoad load_records(const Eeprom& eeprom, const uint8_t head[kParamImageHeader], ParamMerge& merge);
  bool consistent() const;
  uint8_t reset_inconsistent();

  float values_[kParamCount];
  uint16_t generation_ = 0;
};

// Decoded wheel map entry (kCheckWheelMap): Roboclaw index 0..7 (address
// 0x80 + index), channel 0 (M1) or 1 (M2), sign +1/-1.
// sign 0: the wheel is not driven (code 0).
struct WheelRoute {
  uint8_t controller;
  uint8_t channel;
  int8_t sign;
};
bool decode_wheel_map(float code, WheelRoute& out);
// Hinge order digits (kCheckOrder) to three hinge indices 0..2.
bool decode_hinge_order(float code, uint8_t order[3]);

}  // namespace htetro
