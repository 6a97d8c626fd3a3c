#!/usr/bin/env python3
"""Generate the firmware header and the Python codec from protocol/htetro.json.

    python3 protocol/generate.py            # rewrite the generated files
    python3 protocol/generate.py --check    # exit 1 if a generated file is out of date

Outputs (committed): firmware/core/protocol_gen.h, host/htetro/_protocol.py and the reference part
of protocol/README.md.
The protocol hash is the CRC-32 (zlib) of the canonical JSON of the definition with every "doc" key
removed, so rewording a description keeps two builds compatible while any change to an id, a field, a
type or an enum value does not.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import zlib
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
DEFINITION = ROOT / "protocol" / "htetro.json"
CPP_OUT = ROOT / "firmware" / "core" / "protocol_gen.h"
PY_OUT = ROOT / "host" / "htetro" / "_protocol.py"
README = ROOT / "protocol" / "README.md"

# type -> (bytes, C++ type, struct code, Python type)
TYPES: dict[str, tuple[int, str, str, str]] = {
    "u8": (1, "uint8_t", "B", "int"),
    "i8": (1, "int8_t", "b", "int"),
    "u16": (2, "uint16_t", "H", "int"),
    "i16": (2, "int16_t", "h", "int"),
    "u32": (4, "uint32_t", "I", "int"),
    "i32": (4, "int32_t", "i", "int"),
    "f32": (4, "float", "f", "float"),
    "char": (1, "char", "s", "str"),
}
KINDS = ("command", "query", "reply", "report")
FROM_FIRMWARE_BIT = 0x80
FRAME_HEADER_BYTES = 2  # seq, id
FRAME_CRC_BYTES = 2
COBS_BLOCK = 254


def strip_docs(node: Any) -> Any:
    if isinstance(node, dict):
        return {k: strip_docs(v) for k, v in node.items() if k != "doc"}
    if isinstance(node, list):
        return [strip_docs(v) for v in node]
    return node


def protocol_hash(definition: dict[str, Any]) -> int:
    canonical = json.dumps(strip_docs(definition), sort_keys=True, separators=(",", ":"))
    return zlib.crc32(canonical.encode("utf-8")) & 0xFFFFFFFF


def camel(name: str) -> str:
    return "".join(part.capitalize() for part in name.lower().split("_"))


def kconst(name: str) -> str:
    return "k" + camel(name)


def field_bytes(field: dict[str, Any]) -> int:
    return TYPES[field["type"]][0] * int(field.get("count", 1))


def payload_bytes(msg: dict[str, Any]) -> int:
    return sum(field_bytes(f) for f in msg["fields"])


def encoded_frame_bytes(payload: int) -> int:
    """Bytes on the wire for a payload of this size: COBS of seq+id+payload+crc, plus the 0x00."""
    raw = FRAME_HEADER_BYTES + payload + FRAME_CRC_BYTES
    return raw + raw // COBS_BLOCK + 1 + 1


def validate(d: dict[str, Any]) -> None:
    ids: set[int] = set()
    names: set[str] = set()
    enums = d["enums"]
    for ename, e in enums.items():
        if not re.fullmatch(r"[A-Z][A-Za-z0-9]*", ename):
            raise SystemExit(f"enum name {ename!r} must be CamelCase")
        seen: set[int] = set()
        for v in e["values"]:
            if v["value"] in seen:
                raise SystemExit(f"enum {ename}: value {v['value']} used twice")
            seen.add(v["value"])
            if not re.fullmatch(r"[A-Z][A-Z0-9_]*", v["name"]):
                raise SystemExit(f"enum {ename}: name {v['name']!r} must be UPPER_CASE")
    for m in d["messages"]:
        if m["id"] in ids or m["name"] in names:
            raise SystemExit(f"message {m['name']} (id {m['id']}) defined twice")
        ids.add(m["id"])
        names.add(m["name"])
        if m["kind"] not in KINDS:
            raise SystemExit(f"message {m['name']}: kind must be one of {KINDS}")
        from_fw = m["kind"] in ("reply", "report")
        if bool(m["id"] & FROM_FIRMWARE_BIT) != from_fw or not 0 < m["id"] < 256:
            raise SystemExit(f"message {m['name']}: firmware messages have ids 0x80.., host ones 0x01..0x7F")
        if from_fw == ("reply" in m):
            raise SystemExit(f"message {m['name']}: host messages name their reply, firmware ones do not")
        if m["kind"] == "reply" and (not m["fields"] or m["fields"][0]["name"] != "re_seq"):
            raise SystemExit(f"message {m['name']}: a reply starts with re_seq")
        for f in m["fields"]:
            if f["type"] not in TYPES:
                raise SystemExit(f"{m['name']}.{f['name']}: unknown type {f['type']}")
            if "enum" in f and f["enum"] not in enums:
                raise SystemExit(f"{m['name']}.{f['name']}: unknown enum {f['enum']}")
        if payload_bytes(m) > d["max_payload"]:
            raise SystemExit(f"message {m['name']}: {payload_bytes(m)} bytes > max_payload")
    for m in d["messages"]:
        if "reply" in m and m["reply"] not in names:
            raise SystemExit(f"message {m['name']}: unknown reply {m['reply']}")


# ----------------------------------------------------------------------------------------------- C++


def cpp_enum(ename: str, e: dict[str, Any]) -> list[str]:
    out = [f"// {e.get('doc', '')}".rstrip()]
    underlying = "uint8_t" if e.get("flags") else TYPES[e["type"]][1]
    suffix = "  // values are bit numbers" if e.get("flags") else ""
    out.append(f"enum class {ename} : {underlying} {{{suffix}")
    for v in e["values"]:
        out.append(f"  {kconst(v['name'])} = {v['value']},  // {v.get('doc', '')}".rstrip())
    out.append("};")
    if e.get("flags"):
        out.append(f"constexpr uint32_t mask_of({ename} bit) {{ return 1ul << static_cast<uint8_t>(bit); }}")
    return out


def cpp_field_decl(f: dict[str, Any]) -> str:
    ctype = TYPES[f["type"]][1]
    unit = f" [{f['unit']}]" if "unit" in f else ""
    doc = f.get("doc", "")
    comment = f"  //{unit} {doc}".rstrip() if (unit or doc) else ""
    if "count" in f:
        return f"  {ctype} {f['name']}[{f['count']}] = {{}};{comment}"
    return f"  {ctype} {f['name']} = 0;{comment}"


def cpp_put(f: dict[str, Any], ref: str) -> str:
    t = f["type"]
    if t == "char":
        return f"put_u8(s, static_cast<uint8_t>({ref}))"
    return f"put_{t}(s, {ref})"


def cpp_get(f: dict[str, Any], ref: str) -> str:
    t = f["type"]
    if t == "char":
        return f"{ref} = static_cast<char>(r.u8());"
    return f"{ref} = r.{t}();"


def cpp_message(m: dict[str, Any]) -> list[str]:
    sname = camel(m["name"])
    n = payload_bytes(m)
    out = [f"// {m['kind']} 0x{m['id']:02X}: {m.get('doc', '')}".rstrip()]
    out.append(f"struct {sname} {{")
    out.append(f"  static constexpr MsgId id() {{ return MsgId::{kconst(m['name'])}; }}")
    out.append(f"  enum : uint8_t {{ kPayloadBytes = {n} }};")
    out += [cpp_field_decl(f) for f in m["fields"]]
    out.append("};")
    sparam = "s" if m["fields"] else "/*s*/"
    mparam = "m" if m["fields"] else "/*m*/"
    out.append(f"inline void encode(const {sname}& {mparam}, Sink& {sparam}) {{")
    for f in m["fields"]:
        if "count" in f:
            ref = "m." + f["name"] + "[i]"
            out.append(f"  for (uint8_t i = 0; i < {f['count']}; ++i) {cpp_put(f, ref)};")
        else:
            out.append(f"  {cpp_put(f, 'm.' + f['name'])};")
    out.append("}")
    pparam = "p" if m["fields"] else "/*p*/"
    out.append(f"inline bool decode(const uint8_t* {pparam}, size_t n, {sname}& {mparam}) {{")
    out.append(f"  if (n != {sname}::kPayloadBytes) return false;")
    if m["fields"]:
        out.append("  Reader r(p);")
        for f in m["fields"]:
            if "count" in f:
                ref = "m." + f["name"] + "[i]"
                out.append(f"  for (uint8_t i = 0; i < {f['count']}; ++i) {cpp_get(f, ref)}")
            else:
                out.append(f"  {cpp_get(f, 'm.' + f['name'])}")
    out.append("  return true;")
    out.append("}")
    return out


def cpp_reflection(msgs: list[dict[str, Any]]) -> list[str]:
    out = [
        "// Field-by-field access for tests and tools (templates: nothing of this reaches the AVR",
        "// image unless used). v.scalar(name, ref), v.array(name, ptr, count), v.text(name, ptr, count).",
    ]
    for m in msgs:
        sname = camel(m["name"])
        if not m["fields"]:
            out.append(f"template <class V> void visit_fields({sname}& /*m*/, V& /*v*/) {{}}")
            continue
        out.append(f"template <class V> void visit_fields({sname}& m, V& v) {{")
        for f in m["fields"]:
            if f["type"] == "char":
                out.append(f'  v.text("{f["name"]}", m.{f["name"]}, {f["count"]});')
            elif "count" in f:
                out.append(f'  v.array("{f["name"]}", m.{f["name"]}, {f["count"]});')
            else:
                out.append(f'  v.scalar("{f["name"]}", m.{f["name"]});')
        out.append("}")
    out += [
        "",
        "// Calls f(message) with a default-constructed message of the type named by id; false if none.",
        "template <class F> bool with_message_type(uint8_t id, F&& f) {",
        "  switch (id) {",
    ]
    for m in msgs:
        out.append(f"    case 0x{m['id']:02X}: {{ {camel(m['name'])} m; f(m); return true; }}")
    out += ["    default: return false;", "  }", "}", ""]
    return out


CPP_PRIMITIVES = """\
// Byte sink the encoders write a payload into (the link streams it through CRC and COBS, no copy).
class Sink {
 public:
  virtual void put(uint8_t byte) = 0;
 protected:
  ~Sink() = default;
};

inline void put_u8(Sink& s, uint8_t v) { s.put(v); }
inline void put_i8(Sink& s, int8_t v) { s.put(static_cast<uint8_t>(v)); }
inline void put_u16(Sink& s, uint16_t v) {
  s.put(static_cast<uint8_t>(v));
  s.put(static_cast<uint8_t>(v >> 8));
}
inline void put_i16(Sink& s, int16_t v) { put_u16(s, static_cast<uint16_t>(v)); }
inline void put_u32(Sink& s, uint32_t v) {
  put_u16(s, static_cast<uint16_t>(v));
  put_u16(s, static_cast<uint16_t>(v >> 16));
}
inline void put_i32(Sink& s, int32_t v) { put_u32(s, static_cast<uint32_t>(v)); }
inline void put_f32(Sink& s, float v) {
  static_assert(sizeof(float) == 4, "the wire carries IEEE-754 binary32");
  uint32_t bits;
  memcpy(&bits, &v, sizeof bits);
  put_u32(s, bits);
}

// Little-endian reader over a payload whose length the caller has checked.
class Reader {
 public:
  explicit Reader(const uint8_t* p) : p_(p) {}
  uint8_t u8() { return *p_++; }
  int8_t i8() { return static_cast<int8_t>(u8()); }
  uint16_t u16() {
    const uint16_t lo = u8();
    return static_cast<uint16_t>(lo | (static_cast<uint16_t>(u8()) << 8));
  }
  int16_t i16() { return static_cast<int16_t>(u16()); }
  uint32_t u32() {
    const uint32_t lo = u16();
    return lo | (static_cast<uint32_t>(u16()) << 16);
  }
  int32_t i32() { return static_cast<int32_t>(u32()); }
  float f32() {
    const uint32_t bits = u32();
    float v;
    memcpy(&v, &bits, sizeof v);
    return v;
  }
 private:
  const uint8_t* p_;
};
"""


def gen_cpp(d: dict[str, Any], h: int) -> str:
    msgs = d["messages"]
    max_reply = max(payload_bytes(m) for m in msgs if m["kind"] == "reply")
    max_any = max(payload_bytes(m) for m in msgs)
    out = [
        "// GENERATED by protocol/generate.py from protocol/htetro.json. Do not edit: edit the",
        "// definition and run `python3 protocol/generate.py`. A test fails if this file is stale.",
        "#pragma once",
        "",
        "#include <stddef.h>",
        "#include <stdint.h>",
        "#include <string.h>",
        "",
        "namespace htetro {",
        "namespace proto {",
        "",
        f"constexpr uint32_t kProtocolHash = 0x{h:08X}ul;",
        f"constexpr uint8_t kProtocolVersion = {d['version']};",
        f"// Largest payload the firmware accepts or sends; the largest defined message has {max_any}.",
        f"constexpr uint8_t kMaxPayload = {d['max_payload']};",
        f"constexpr uint8_t kFrameHeaderBytes = {FRAME_HEADER_BYTES};  // seq, msg id",
        f"constexpr uint8_t kFrameCrcBytes = {FRAME_CRC_BYTES};     // CRC-16/CCITT-FALSE, big-endian",
        f"constexpr uint8_t kFromFirmwareBit = 0x{FROM_FIRMWARE_BIT:02X};  // set in firmware message ids",
        "// Wire bytes of a frame with an n-byte payload: COBS adds 1 + 1 per 254, then the 0x00 delimiter.",
        "constexpr size_t encoded_frame_bytes(size_t payload_bytes) {",
        "  return (kFrameHeaderBytes + payload_bytes + kFrameCrcBytes) +",
        f"         (kFrameHeaderBytes + payload_bytes + kFrameCrcBytes) / {COBS_BLOCK} + 2;",
        "}",
        "constexpr size_t kMaxEncodedFrame = encoded_frame_bytes(kMaxPayload);",
        "// The largest reply: the link keeps TX room for one before it runs a command.",
        f"constexpr uint8_t kMaxReplyPayload = {max_reply};",
        "",
    ]
    for ename, e in d["enums"].items():
        out += [*cpp_enum(ename, e), ""]
    out.append("enum class MsgId : uint8_t {")
    for m in msgs:
        out.append(f"  {kconst(m['name'])} = 0x{m['id']:02X},  // {m['kind']}")
    out.append("};")
    out.append("")
    out.append(CPP_PRIMITIVES)
    for m in msgs:
        out += [*cpp_message(m), ""]
    out += cpp_reflection(msgs)
    out += ["}  // namespace proto", "}  // namespace htetro", ""]
    return "\n".join(out)


# -------------------------------------------------------------------------------------------- Python


def py_annotation(f: dict[str, Any]) -> str:
    base = TYPES[f["type"]][3]
    if f["type"] == "char":
        return "str"
    if "count" in f:
        return f"tuple[{base}, ...]"
    return base


def py_default(f: dict[str, Any]) -> str:
    if f["type"] == "char":
        return '""'
    zero = "0.0" if f["type"] == "f32" else "0"
    if "count" in f:
        count = int(f["count"])
        return "(" + ", ".join([zero] * count) + ("," if count == 1 else "") + ")"
    return zero


def py_format(m: dict[str, Any]) -> str:
    fmt = "<"
    for f in m["fields"]:
        code = TYPES[f["type"]][2]
        count = int(f.get("count", 1))
        if f["type"] == "char":
            fmt += f"{count}s"
        else:
            fmt += f"{count}{code}" if count > 1 else code
    return fmt


def py_wrap(text: str, indent: str, width: int = 108) -> list[str]:
    words = text.split()
    lines: list[str] = []
    line = ""
    for w in words:
        if len(indent) + len(line) + len(w) + 1 > width:
            lines.append(indent + line.rstrip())
            line = ""
        line += w + " "
    if line:
        lines.append(indent + line.rstrip())
    return lines


def py_enum(ename: str, e: dict[str, Any]) -> list[str]:
    out = [f"class {ename}(enum.IntEnum):"]
    doc = e.get("doc", "")
    if e.get("flags"):
        doc += " Values are bit numbers: mask = 1 << value."
    out += [f'    """{doc}"""', ""]
    for v in e["values"]:
        out.append(f"    {v['name']} = {v['value']}")
    out += ["", ""]
    return out


def py_message(m: dict[str, Any]) -> list[str]:
    cname = camel(m["name"])
    out = ["@dataclass", f"class {cname}(Message):"]
    out += py_wrap(f'"""{m["kind"]} 0x{m["id"]:02X}. {m.get("doc", "")}'.rstrip() + '"""', "    ")
    out += [
        "",
        f"    ID: ClassVar[int] = 0x{m['id']:02X}",
        f'    NAME: ClassVar[str] = "{m["name"]}"',
        f'    KIND: ClassVar[str] = "{m["kind"]}"',
        f"    REPLY: ClassVar[str | None] = {m.get('reply')!r}".replace("'", '"'),
        f'    FORMAT: ClassVar[struct.Struct] = struct.Struct("{py_format(m)}")',
        "    FIELDS: ClassVar[tuple[FieldSpec, ...]] = (" + ("" if m["fields"] else ")"),
    ]
    for f in m["fields"]:
        unit = repr(f.get("unit", "")).replace("'", '"')
        enum_name = repr(f.get("enum")).replace("'", '"')
        out.append(
            f'        FieldSpec("{f["name"]}", "{f["type"]}", {int(f.get("count", 0))}, {unit}, {enum_name}),'
        )
    if m["fields"]:
        out.append("    )")
    if m["fields"]:
        out.append("")
    for f in m["fields"]:
        out.append(f"    {f['name']}: {py_annotation(f)} = {py_default(f)}")
    out += ["", ""]
    return out


PY_RUNTIME = '''\
class ProtocolError(ValueError):
    """A payload that does not decode as the message its id names."""


@dataclass(frozen=True)
class FieldSpec:
    name: str
    type: str
    count: int  # 0 for a scalar
    unit: str
    enum: str | None


class Message:
    """Base of every generated message: encode() gives the payload, decode() reads one."""

    ID: ClassVar[int]
    NAME: ClassVar[str]
    KIND: ClassVar[str]
    REPLY: ClassVar[str | None]
    FORMAT: ClassVar[struct.Struct]
    FIELDS: ClassVar[tuple[FieldSpec, ...]]

    def encode(self) -> bytes:
        values: list[Any] = []
        for f in self.FIELDS:
            v = getattr(self, f.name)
            if f.type == "char":
                raw = v.encode("ascii")
                if len(raw) > f.count:
                    raise ProtocolError(f"{self.NAME}.{f.name}: longer than {f.count} characters")
                values.append(raw)
            elif f.count:
                if len(v) != f.count:
                    raise ProtocolError(f"{self.NAME}.{f.name}: needs {f.count} values, got {len(v)}")
                values.extend(v)
            else:
                values.append(v)
        try:
            return self.FORMAT.pack(*values)
        except struct.error as exc:
            raise ProtocolError(f"{self.NAME}: {exc}") from None

    @classmethod
    def decode(cls, payload: bytes) -> Message:
        if len(payload) != cls.FORMAT.size:
            raise ProtocolError(f"{cls.NAME}: payload is {len(payload)} bytes, expected {cls.FORMAT.size}")
        flat = cls.FORMAT.unpack(payload)
        kwargs: dict[str, Any] = {}
        i = 0
        for f in cls.FIELDS:
            if f.type == "char":
                kwargs[f.name] = flat[i].split(b"\\0", 1)[0].decode("ascii", "replace")
                i += 1
            elif f.count:
                kwargs[f.name] = tuple(flat[i : i + f.count])
                i += f.count
            else:
                kwargs[f.name] = flat[i]
                i += 1
        return cls(**kwargs)

    def to_dict(self) -> dict[str, Any]:
        """Field values, with enum fields given by name (flags as a list of names)."""
        out: dict[str, Any] = {}
        for f in self.FIELDS:
            v = getattr(self, f.name)
            if f.enum is not None and not f.count:
                v = enum_name(f.enum, v)
            out[f.name] = list(v) if isinstance(v, tuple) else v
        return out


def enum_name(enum_type: str, value: int) -> str | list[str]:
    """The name of an enum value, or for the fault mask the names of its set bits."""
    cls = ENUMS[enum_type]
    if enum_type in FLAG_ENUMS:
        return flag_names(cls, value)
    try:
        return cls(value).name
    except ValueError:
        return f"{enum_type}({value})"


def flag_names(cls: type[enum.IntEnum], mask: int) -> list[str]:
    names = [b.name for b in cls if mask & (1 << b.value)]
    known = sum(1 << b.value for b in cls)
    names += [f"BIT{i}" for i in range(32) if mask & ~known & (1 << i)]
    return names


def describe(enum_type: str, value: int) -> str:
    """The definition's sentence for an enum value (empty when there is none)."""
    return DESCRIPTIONS.get(enum_type, {}).get(int(value), "")


def decode_payload(msg_id: int, payload: bytes) -> Message:
    cls = MESSAGES.get(msg_id)
    if cls is None:
        raise ProtocolError(f"unknown message id 0x{msg_id:02X}")
    return cls.decode(payload)


def encoded_frame_bytes(payload_bytes: int) -> int:
    """Wire bytes of a frame with this payload: COBS overhead plus the 0x00 delimiter."""
    raw = FRAME_HEADER_BYTES + payload_bytes + FRAME_CRC_BYTES
    return raw + raw // 254 + 2
'''


def gen_py(d: dict[str, Any], h: int) -> str:
    out = [
        '"""Protocol codec: GENERATED by protocol/generate.py from protocol/htetro.json. Do not edit.',
        "",
        "Edit the definition and run `python3 protocol/generate.py`; a test fails if this file is stale.",
        '"""',
        "",
        "# ruff: noqa: E501",
        "from __future__ import annotations",
        "",
        "import enum",
        "import struct",
        "from dataclasses import dataclass",
        "from typing import Any, ClassVar",
        "",
        f"PROTOCOL_HASH = 0x{h:08X}",
        f"PROTOCOL_VERSION = {d['version']}",
        f"MAX_PAYLOAD = {d['max_payload']}",
        f"FRAME_HEADER_BYTES = {FRAME_HEADER_BYTES}",
        f"FRAME_CRC_BYTES = {FRAME_CRC_BYTES}",
        f"FROM_FIRMWARE_BIT = 0x{FROM_FIRMWARE_BIT:02X}",
        "",
        "",
    ]
    for ename, e in d["enums"].items():
        out += py_enum(ename, e)
    out.append("class MsgId(enum.IntEnum):")
    out += ['    """Message ids; firmware-to-host ids have bit 7 set."""', ""]
    for m in d["messages"]:
        out.append(f"    {m['name'].upper()} = 0x{m['id']:02X}")
    out += ["", ""]
    out.append("DESCRIPTIONS: dict[str, dict[int, str]] = {")
    for ename, e in d["enums"].items():
        out.append(f'    "{ename}": {{')
        for v in e["values"]:
            out.append(f"        {v['value']}: {json.dumps(v.get('doc', ''))},")
        out.append("    },")
    out += ["}", ""]
    out.append("ENUMS: dict[str, type[enum.IntEnum]] = {")
    out += [f'    "{n}": {n},' for n in d["enums"]]
    out.append("}")
    flags = ", ".join(f'"{n}"' for n, e in d["enums"].items() if e.get("flags"))
    out += [f"FLAG_ENUMS = frozenset({{{flags}}})", "", ""]
    out.append(PY_RUNTIME)
    out.append("")
    for m in d["messages"]:
        out += py_message(m)
    names = ", ".join(camel(m["name"]) for m in d["messages"])
    out.append(f"MESSAGES: dict[int, type[Message]] = {{cls.ID: cls for cls in ({names})}}")
    out.append("BY_NAME: dict[str, type[Message]] = {cls.NAME: cls for cls in MESSAGES.values()}")
    out.append("")
    return "\n".join(out)


def md_field(f: dict[str, Any]) -> str:
    t = f["type"] + (f"[{f['count']}]" if "count" in f else "")
    extra = []
    if "enum" in f:
        extra.append(f"`{f['enum']}`")
    if "unit" in f:
        extra.append(f["unit"])
    if f.get("doc"):
        extra.append(f["doc"])
    return f"`{f['name']}` {t}" + (f" ({'; '.join(extra)})" if extra else "")


def gen_md_reference(d: dict[str, Any], h: int) -> str:
    out = [
        BEGIN_REF,
        "",
        "## Reference (generated from htetro.json)",
        "",
        f"Protocol hash **0x{h:08X}**, version {d['version']}, max payload {d['max_payload']} bytes.",
        "",
        "### Messages",
        "",
        "| id | message | kind | answer | bytes | fields |",
        "|---|---|---|---|---|---|",
    ]
    for m in d["messages"]:
        fields = "<br>".join(md_field(f) for f in m["fields"]) or "-"
        doc = m.get("doc", "")
        out.append(
            f"| 0x{m['id']:02X} | `{m['name']}`<br>{doc} | {m['kind']} | {m.get('reply', '-')} | "
            f"{payload_bytes(m)} | {fields} |"
        )
    out.append("")
    for ename, e in d["enums"].items():
        kind = "bit" if e.get("flags") else "value"
        out += [f"### {ename}", "", e.get("doc", ""), "", f"| {kind} | name | meaning |", "|---|---|---|"]
        out += [f"| {v['value']} | `{v['name']}` | {v.get('doc', '')} |" for v in e["values"]]
        out.append("")
    out.append(END_REF)
    return "\n".join(out)


BEGIN_REF = "<!-- BEGIN GENERATED REFERENCE -->"
END_REF = "<!-- END GENERATED REFERENCE -->"


def gen_readme(d: dict[str, Any], h: int) -> str:
    text = README.read_text(encoding="utf-8")
    start, end = text.index(BEGIN_REF), text.index(END_REF) + len(END_REF)
    return text[:start] + gen_md_reference(d, h) + text[end:]


def render() -> dict[Path, str]:
    definition = json.loads(DEFINITION.read_text(encoding="utf-8"))
    validate(definition)
    h = protocol_hash(definition)
    return {
        CPP_OUT: gen_cpp(definition, h),
        PY_OUT: gen_py(definition, h),
        README: gen_readme(definition, h),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="fail if a generated file differs")
    args = ap.parse_args(argv)
    stale = []
    for path, text in render().items():
        current = path.read_text(encoding="utf-8") if path.exists() else None
        if current == text:
            continue
        if args.check:
            stale.append(path.relative_to(ROOT))
        else:
            path.write_text(text, encoding="utf-8")
            print(f"generated {path.relative_to(ROOT)}")
    if stale:
        names = ", ".join(map(str, stale))
        print(f"out of date (run python3 protocol/generate.py): {names}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
