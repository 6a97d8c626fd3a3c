// Parameter table in flash, validation and the EEPROM image.
#include "params.h"

#include <math.h>
#include <string.h>

#include "board_limits.h"
#include "crc.h"
#include "float_bits.h"
#include "progmem.h"

namespace htetro {
namespace {

#define HTETRO_PARAM_ROW(id, name, type, check, def, lo, hi, unit) \
  {name, unit, ParamType::type, check, static_cast<float>(def), static_cast<float>(lo), \
   static_cast<float>(hi)},
const ParamInfo kTable[kParamCount] HTETRO_PROGMEM = {HTETRO_PARAM_TABLE(HTETRO_PARAM_ROW)};
#undef HTETRO_PARAM_ROW

// Rows are read byte by byte so the same code works from AVR flash and from RAM.
void copy_row(uint8_t id, ParamInfo& out) {
  const uint8_t* src = reinterpret_cast<const uint8_t*>(&kTable[id]);
  uint8_t* dst = reinterpret_cast<uint8_t*>(&out);
  for (size_t i = 0; i < sizeof(ParamInfo); ++i) dst[i] = htetro_flash_u8(src + i);
}

float default_of(uint8_t id) {
  return htetro_flash_float(&kTable[id].def);
}

bool is_integral(float v) { return static_cast<float>(floorf(v)) == v; }

bool check_order(float v) {
  uint8_t order[3];
  return decode_hinge_order(v, order);
}

bool check_roboclaw_baud(float v) {
  constexpr uint32_t kMaxErrorPermille = 25;  // 2.5 %
  const uint32_t baud = static_cast<uint32_t>(v);
  switch (baud) {
    case 2400: case 9600: case 19200: case 38400: case 57600: case 115200: case 230400: case 460800:
      return board::uart_makes(baud, kMaxErrorPermille);
    default: return false;
  }
}

bool check_extra(uint8_t check, float v) {
  switch (check) {
    case kCheckSign: return v == 1.0f || v == -1.0f;
    case kCheckOrder: return check_order(v);
    case kCheckWheelMap: {
      WheelRoute r;
      return decode_wheel_map(v, r);
    }
    case kCheckRoboclawBaud: return check_roboclaw_baud(v);
    default: return true;
  }
}

void put_u16(Eeprom& e, uint16_t addr, uint16_t v, uint16_t& crc) {
  const uint8_t b[2] = {static_cast<uint8_t>(v >> 8), static_cast<uint8_t>(v)};
  e.update(addr, b[0]);
  e.update(static_cast<uint16_t>(addr + 1), b[1]);
  crc = crc16_1021(crc, b, 2);
}

uint16_t crc_float_le(uint16_t crc, float v) {
  const uint32_t bits = fbits::bits_of(v);
  for (uint8_t k = 0; k < 4; ++k) crc = crc16_1021_byte(crc, static_cast<uint8_t>(bits >> (8 * k)));
  return crc;
}

}  // namespace

bool param_info(uint8_t id, ParamInfo& out) {
  if (id >= kParamCount) return false;
  copy_row(id, out);
  return true;
}

uint8_t param_find(const char* name) {
  ParamInfo row;
  for (uint8_t id = 0; id < kParamCount; ++id) {
    copy_row(id, row);
    if (strncmp(row.name, name, sizeof(row.name)) == 0) return id;
  }
  return kParamCount;
}

// Field by field, never the struct's bytes: the padding before the floats differs between the AVR
// (none) and a 64-bit host (2 bytes of whatever), and one table must give one hash on every build.
uint16_t param_table_hash() {
  uint16_t crc = kCrcCcittFalseInit;
  ParamInfo row;
  for (uint8_t id = 0; id < kParamCount; ++id) {
    copy_row(id, row);
    crc = crc16_1021(crc, reinterpret_cast<const uint8_t*>(row.name), sizeof row.name);
    crc = crc16_1021(crc, reinterpret_cast<const uint8_t*>(row.unit), sizeof row.unit);
    crc = crc16_1021_byte(crc, static_cast<uint8_t>(row.type));
    crc = crc16_1021_byte(crc, row.check);
    crc = crc_float_le(crc, row.def);
    crc = crc_float_le(crc, row.min);
    crc = crc_float_le(crc, row.max);
  }
  return crc;
}

bool decode_wheel_map(float code, WheelRoute& out) {
  if (!isfinite(code) || !is_integral(code)) return false;
  if (code == 0.0f) {
    out = WheelRoute{0, 0, 0};
    return true;
  }
  const int32_t c = static_cast<int32_t>(fabsf(code));  // exact: integral and <= 72
  const int32_t controller = c / 10;
  const int32_t channel = c % 10;
  if (controller > 7 || channel < 1 || channel > 2) return false;
  out.controller = static_cast<uint8_t>(controller);
  out.channel = static_cast<uint8_t>(channel - 1);
  out.sign = code < 0.0f ? -1 : 1;
  return true;
}

bool decode_hinge_order(float code, uint8_t order[3]) {
  if (!isfinite(code) || !is_integral(code) || code < 100.0f || code > 999.0f) return false;
  int32_t c = static_cast<int32_t>(code);
  uint8_t seen = 0;
  for (int8_t i = 2; i >= 0; --i) {
    const int32_t digit = c % 10;
    c /= 10;
    if (digit < 1 || digit > 3) return false;
    seen = static_cast<uint8_t>(seen | (1u << digit));
    order[i] = static_cast<uint8_t>(digit - 1);
  }
  return seen == 0x0E;  // digits 1, 2 and 3 each exactly once
}

int32_t Params::get_int(ParamId id) const {
  const float v = values_[id];
  return static_cast<int32_t>(v < 0.0f ? v - 0.5f : v + 0.5f);
}

bool Params::get(uint8_t id, float& value) const {
  if (id >= kParamCount) return false;
  value = values_[id];
  return true;
}

Status Params::validate(uint8_t id, float value) {
  if (id >= kParamCount) return Status::kNoSuchItem;
  if (!isfinite(value)) return Status::kNotFinite;
  ParamInfo row;
  copy_row(id, row);
  if (value < row.min || value > row.max) return Status::kOutOfRange;
  if (row.type != ParamType::kFloat && !is_integral(value)) return Status::kOutOfRange;
  if (!check_extra(row.check, value)) return Status::kOutOfRange;
  return Status::kOk;
}

uint8_t Params::wheel_map_clash(uint8_t id, float code) const {
  if (code == 0.0f) return kParamCount;
  for (uint8_t w = kWheelMapB1W1; w < kWheelMapB1W1 + 16; ++w) {
    if (w != id && fabsf(values_[w]) == fabsf(code)) return w;
  }
  return kParamCount;
}

uint8_t Params::conflict(uint8_t id, float value) const {
  if (id >= kWheelMapB1W1 && id < kWheelMapB1W1 + 16) return wheel_map_clash(id, value);
  // The hinge window stays a window: move the bound on the side it grows first.
  if (id == kThetaMinRad && value >= values_[kThetaMaxRad]) return kThetaMaxRad;
  if (id == kThetaMaxRad && value <= values_[kThetaMinRad]) return kThetaMinRad;
  if (id != kSettleBandRad && id != kEncCpr) return kParamCount;
  const float band_rad = id == kSettleBandRad ? value : values_[kSettleBandRad];
  const float cpr = id == kEncCpr ? value : values_[kEncCpr];
  // A relative tolerance: a band of exactly one step (2 pi / 360 = 0.01745) passes.
  if (band_rad * cpr >= 2.0f * kPi * (1.0f - 1.0e-4f)) return kParamCount;
  return id == kSettleBandRad ? static_cast<uint8_t>(kEncCpr) : static_cast<uint8_t>(kSettleBandRad);
}

Status Params::set(uint8_t id, float value) {
  const Status s = validate(id, value);
  if (s != Status::kOk) return s;
  // Two wheels on one motor output (unmap one first, code 0), a hinge window that
  // is no window, or a settle band below the encoder step (widen the band first).
  if (conflict(id, value) != kParamCount) return Status::kOutOfRange;
  if (values_[id] != value) {
    values_[id] = value;
    ++generation_;
  }
  return Status::kOk;
}

void Params::reset_defaults() {
  for (uint8_t id = 0; id < kParamCount; ++id) values_[id] = default_of(id);
  ++generation_;
}

// Image: magic(2, big-endian) version(1) count(1) table hash(2) values(4 each,
// little-endian IEEE-754) CRC-16/CCITT-FALSE over all of it (2, big-endian).
ParamLoad Params::load(const Eeprom& eeprom) {
  reset_defaults();
  if (eeprom.size() < kParamImageAddr + kParamImageSize) return ParamLoad::kTooSmall;
  uint8_t head[kParamImageHeader];
  bool blank = true;
  for (uint16_t i = 0; i < kParamImageHeader; ++i) {
    head[i] = eeprom.read(static_cast<uint16_t>(kParamImageAddr + i));
    blank = blank && head[i] == 0xFF;
  }
  if (blank) return ParamLoad::kBlank;
  const uint16_t magic = static_cast<uint16_t>(head[0] << 8 | head[1]);
  if (magic != kParamMagic) return ParamLoad::kCorrupt;
  const uint16_t hash = static_cast<uint16_t>(head[4] << 8 | head[5]);
  if (head[2] != kParamLayoutVersion || hash != param_table_hash()) return ParamLoad::kOldVersion;
  if (head[3] != kParamCount) return ParamLoad::kCorrupt;

  uint16_t crc = crc16_1021(kCrcCcittFalseInit, head, kParamImageHeader);
  float loaded[kParamCount];
  uint16_t addr = kParamImageAddr + kParamImageHeader;
  for (uint8_t id = 0; id < kParamCount; ++id) {
    uint8_t b[4];
    for (uint8_t k = 0; k < 4; ++k) b[k] = eeprom.read(addr++);
    crc = crc16_1021(crc, b, 4);
    const uint32_t bits = static_cast<uint32_t>(b[0]) | static_cast<uint32_t>(b[1]) << 8 |
                          static_cast<uint32_t>(b[2]) << 16 | static_cast<uint32_t>(b[3]) << 24;
    memcpy(&loaded[id], &bits, sizeof(float));
  }
  const uint16_t stored = static_cast<uint16_t>(eeprom.read(addr) << 8 | eeprom.read(addr + 1));
  if (stored != crc) return ParamLoad::kCorrupt;
  for (uint8_t id = 0; id < kParamCount; ++id) {
    if (validate(id, loaded[id]) != Status::kOk) return ParamLoad::kCorrupt;
  }
  memcpy(values_, loaded, sizeof(values_));
  bool consistent = values_[kThetaMinRad] < values_[kThetaMaxRad] &&
                    conflict(kSettleBandRad, values_[kSettleBandRad]) == kParamCount;
  for (uint8_t w = kWheelMapB1W1; w < kWheelMapB1W1 + 16; ++w) {
    consistent = consistent && conflict(w, values_[w]) == kParamCount;
  }
  if (!consistent) {
    reset_defaults();
    return ParamLoad::kCorrupt;
  }
  ++generation_;
  return ParamLoad::kLoaded;
}

Status Params::save(Eeprom& eeprom) const {
  if (eeprom.size() < kParamImageAddr + kParamImageSize) return Status::kOutOfRange;
  uint16_t crc = kCrcCcittFalseInit;
  uint16_t addr = kParamImageAddr;
  put_u16(eeprom, addr, kParamMagic, crc);
  addr += 2;
  const uint8_t vc[2] = {kParamLayoutVersion, kParamCount};
  for (uint8_t k = 0; k < 2; ++k) eeprom.update(addr++, vc[k]);
  crc = crc16_1021(crc, vc, 2);
  put_u16(eeprom, addr, param_table_hash(), crc);
  addr += 2;
  for (uint8_t id = 0; id < kParamCount; ++id) {
    const uint32_t bits = fbits::bits_of(values_[id]);
    for (uint8_t k = 0; k < 4; ++k) {
      const uint8_t b = static_cast<uint8_t>(bits >> (8 * k));
      eeprom.update(addr++, b);
      crc = crc16_1021_byte(crc, b);
    }
  }
  eeprom.update(addr, static_cast<uint8_t>(crc >> 8));
  eeprom.update(static_cast<uint16_t>(addr + 1), static_cast<uint8_t>(crc));
  return Status::kOk;
}

}  // namespace htetro
