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

uint32_t param_key(uint8_t id) {
  ParamInfo row;
  if (!param_info(id, row)) return 0;
  uint32_t hash = 2166136261u;  // FNV-1a, 32 bits: the table's names are far from a collision
  for (uint8_t i = 0; i < sizeof row.name && row.name[i] != '\0'; ++i) {
    hash = (hash ^ static_cast<uint8_t>(row.name[i])) * 16777619u;
  }
  return hash;
}

namespace {

float float_le(const uint8_t b[4]) {
  const uint32_t bits = static_cast<uint32_t>(b[0]) | static_cast<uint32_t>(b[1]) << 8 |
                        static_cast<uint32_t>(b[2]) << 16 | static_cast<uint32_t>(b[3]) << 24;
  float v;
  memcpy(&v, &bits, sizeof v);
  return v;
}

// CRC-16/CCITT-FALSE over `len` bytes of the EEPROM from `addr`, compared with the two that follow.
bool image_crc_ok(const Eeprom& eeprom, uint16_t addr, uint16_t len) {
  uint16_t crc = kCrcCcittFalseInit;
  for (uint16_t i = 0; i < len; ++i) crc = crc16_1021_byte(crc, eeprom.read(static_cast<uint16_t>(addr + i)));
  const uint16_t end = static_cast<uint16_t>(addr + len);
  const uint16_t stored = static_cast<uint16_t>(eeprom.read(end) << 8 | eeprom.read(static_cast<uint16_t>(end + 1)));
  return stored == crc;
}

}  // namespace

bool Params::consistent() const {
  bool ok = values_[kThetaMinRad] < values_[kThetaMaxRad] &&
            conflict(kSettleBandRad, values_[kSettleBandRad]) == kParamCount;
  for (uint8_t w = kWheelMapB1W1; w < kWheelMapB1W1 + 16; ++w) ok = ok && conflict(w, values_[w]) == kParamCount;
  return ok;
}

// After a merge: each group of values that contradict each other back to its defaults (which agree),
// the rest kept. Returns how many values that changed.
uint8_t Params::reset_inconsistent() {
  uint8_t reset = 0;
  const auto to_default = [&](uint8_t id) {
    const float def = default_of(id);
    if (values_[id] != def) ++reset;
    values_[id] = def;
  };
  if (values_[kThetaMinRad] >= values_[kThetaMaxRad]) {
    to_default(kThetaMinRad);
    to_default(kThetaMaxRad);
  }
  if (conflict(kSettleBandRad, values_[kSettleBandRad]) != kParamCount) to_default(kSettleBandRad);
  if (conflict(kSettleBandRad, values_[kSettleBandRad]) != kParamCount) to_default(kEncCpr);
  bool clash = false;
  for (uint8_t w = kWheelMapB1W1; w < kWheelMapB1W1 + 16; ++w) clash = clash || conflict(w, values_[w]) != kParamCount;
  if (clash) {
    for (uint8_t w = kWheelMapB1W1; w < kWheelMapB1W1 + 16; ++w) to_default(w);
  }
  return reset;
}

// Image (layout 2): magic(2, big-endian) version(1) count(1) table hash(2), then `count` records
// key(4, big-endian) type(1) value(4, little-endian IEEE-754), CRC-16/CCITT-FALSE over all of it
// (2, big-endian). Layout 1 (values by index, no keys) is still read when its table is this one.
ParamLoad Params::load(const Eeprom& eeprom, ParamMerge* merge) {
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
  if (head[2] == 1) return load_by_index(eeprom, head);
  if (head[2] != kParamLayoutVersion) return ParamLoad::kOldVersion;
  ParamMerge counts;
  const ParamLoad result = load_records(eeprom, head, counts);
  if (result != ParamLoad::kLoaded && result != ParamLoad::kMerged) reset_defaults();
  if (merge != nullptr) *merge = counts;
  ++generation_;
  return result;
}

ParamLoad Params::load_by_index(const Eeprom& eeprom, const uint8_t head[kParamImageHeader]) {
  const uint16_t hash = static_cast<uint16_t>(head[4] << 8 | head[5]);
  if (hash != param_table_hash()) return ParamLoad::kOldVersion;  // no names: nothing to match by
  if (head[3] != kParamCount) return ParamLoad::kCorrupt;
  const uint16_t values_len = static_cast<uint16_t>(kParamImageHeader + 4u * kParamCount);
  if (!image_crc_ok(eeprom, kParamImageAddr, values_len)) return ParamLoad::kCorrupt;
  float loaded[kParamCount];
  uint16_t addr = kParamImageAddr + kParamImageHeader;
  for (uint8_t id = 0; id < kParamCount; ++id, addr = static_cast<uint16_t>(addr + 4)) {
    uint8_t b[4];
    for (uint8_t k = 0; k < 4; ++k) b[k] = eeprom.read(static_cast<uint16_t>(addr + k));
    loaded[id] = float_le(b);
    if (validate(id, loaded[id]) != Status::kOk) return ParamLoad::kCorrupt;
  }
  memcpy(values_, loaded, sizeof(values_));
  if (!consistent()) {
    reset_defaults();
    return ParamLoad::kCorrupt;
  }
  ++generation_;
  return ParamLoad::kLoaded;
}

// Every record checked under the CRC before any value is taken. The same table (hash and count)
// must load whole, as before; another table's records are matched by key, each kept if it fits.
ParamLoad Params::load_records(const Eeprom& eeprom, const uint8_t head[kParamImageHeader], ParamMerge& merge) {
  const uint8_t count = head[3];
  const uint16_t size = param_image_size(count);
  if (kParamImageAddr + static_cast<uint32_t>(size) > eeprom.size()) return ParamLoad::kCorrupt;
  if (!image_crc_ok(eeprom, kParamImageAddr, static_cast<uint16_t>(size - 2))) return ParamLoad::kCorrupt;
  const bool same_table = count == kParamCount &&
                          static_cast<uint16_t>(head[4] << 8 | head[5]) == param_table_hash();
  uint8_t found[(kParamCount + 7) / 8] = {};
  uint8_t next = 0;  // a table changes by rows added or removed: the next record is most likely the next row
  for (uint8_t i = 0; i < count; ++i) {
    uint8_t rec[kParamRecordSize];
    for (uint8_t k = 0; k < kParamRecordSize; ++k) rec[k] = eeprom.read(static_cast<uint16_t>(param_record_addr(i) + k));
    const uint32_t key = static_cast<uint32_t>(rec[0]) << 24 | static_cast<uint32_t>(rec[1]) << 16 |
                         static_cast<uint32_t>(rec[2]) << 8 | rec[3];
    uint8_t id = kParamCount;
    for (uint8_t n = 0; id == kParamCount && n < kParamCount; ++n) {
      const uint8_t j = static_cast<uint8_t>((next + n) % kParamCount);
      if (param_key(j) == key) id = j;
    }
    if (same_table && id != i) return ParamLoad::kCorrupt;
    if (id == kParamCount) continue;  // a parameter this firmware no longer has
    next = static_cast<uint8_t>(id + 1);
    const uint8_t bit = static_cast<uint8_t>(1u << (id & 7));
    if (found[id >> 3] & bit) return ParamLoad::kCorrupt;  // one key twice
    found[id >> 3] = static_cast<uint8_t>(found[id >> 3] | bit);
    const float value = float_le(rec + kParamRecordValue);
    if (validate(id, value) == Status::kOk) {
      values_[id] = value;
      ++merge.kept;
    } else if (same_table) {
      return ParamLoad::kCorrupt;
    } else {
      ++merge.reset;
    }
  }
  if (same_table) {
    merge = ParamMerge{};
    return consistent() ? ParamLoad::kLoaded : ParamLoad::kCorrupt;
  }
  const uint8_t reset = reset_inconsistent();
  merge.kept = static_cast<uint8_t>(merge.kept - reset);
  merge.reset = static_cast<uint8_t>(merge.reset + reset);
  for (uint8_t id = 0; id < kParamCount; ++id) {
    if (!(found[id >> 3] & (1u << (id & 7)))) ++merge.added;
  }
  return ParamLoad::kMerged;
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
  ParamInfo row;
  for (uint8_t id = 0; id < kParamCount; ++id) {
    copy_row(id, row);
    const uint32_t key = param_key(id);
    put_u16(eeprom, addr, static_cast<uint16_t>(key >> 16), crc);
    put_u16(eeprom, static_cast<uint16_t>(addr + 2), static_cast<uint16_t>(key), crc);
    addr = static_cast<uint16_t>(addr + 4);
    eeprom.update(addr++, static_cast<uint8_t>(row.type));
    crc = crc16_1021_byte(crc, static_cast<uint8_t>(row.type));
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
