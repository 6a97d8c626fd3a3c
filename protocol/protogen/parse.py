"""Read protocol/htetro.json, validate it, and derive what every emitter needs (sizes, names, hash).

Every error is a ``DefinitionError`` naming the message, field or enum at fault; the generator's
command line prints it as one line and exits non-zero.
"""

from __future__ import annotations

import json
import re
import zlib
from pathlib import Path
from typing import Any

Definition = dict[str, Any]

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
INTEGER_TYPES = ("u8", "i8", "u16", "i16", "u32", "i32")
UNSIGNED_TYPES = ("u8", "u16", "u32")
KINDS = ("command", "query", "reply", "report")
FROM_FIRMWARE_BIT = 0x80
FRAME_HEADER_BYTES = 3  # payload length, seq, msg id
FRAME_CRC_BYTES = 2
COBS_BLOCK = 254  # data bytes a COBS code byte can cover
# The frame check the firmware's table-driven CRC can compute: polynomial 0x1021, MSB first.
FRAME_CRC_POLY = 0x1021


class DefinitionError(ValueError):
    """htetro.json breaks a rule of the protocol (the message says which and where)."""


def load(path: Path) -> Definition:
    try:
        definition: Definition = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise DefinitionError(f"{path.name}: not valid JSON ({exc})") from None
    validate(definition)
    return definition


def strip_docs(node: Any) -> Any:
    if isinstance(node, dict):
        return {k: strip_docs(v) for k, v in node.items() if k != "doc"}
    if isinstance(node, list):
        return [strip_docs(v) for v in node]
    return node


def protocol_hash(definition: Definition) -> int:
    """CRC-32 (zlib) of the canonical JSON without "doc" keys: rewording keeps builds compatible."""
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


def raw_frame_bytes(payload: int) -> int:
    return FRAME_HEADER_BYTES + payload + FRAME_CRC_BYTES


def encoded_frame_bytes(payload: int) -> int:
    """Bytes on the wire for a payload of this size: COBS of the raw frame, plus the 0x00."""
    raw = raw_frame_bytes(payload)
    return raw + raw // COBS_BLOCK + 1 + 1


def max_reply_payload(d: Definition) -> int:
    return max(payload_bytes(m) for m in d["messages"] if m["kind"] == "reply")


def max_host_payload(d: Definition) -> int:
    """The largest payload the host sends (commands and queries): what the firmware's receiver keeps."""
    return max(payload_bytes(m) for m in d["messages"] if m["kind"] in ("command", "query"))


def max_defined_payload(d: Definition) -> int:
    return max(payload_bytes(m) for m in d["messages"])


# ------------------------------------------------------------------------------------ validation


def _fail(text: str) -> None:
    raise DefinitionError(text)


def _validate_framing(d: Definition) -> None:
    for key in ("version", "max_payload", "framing", "enums", "messages"):
        if key not in d:
            _fail(f"definition: missing key {key!r}")
    if not isinstance(d["version"], int) or not 0 < d["version"] < 256:
        _fail("definition: version must be an integer 1..255 (it travels as u8)")
    crc = d["framing"].get("crc", {})
    for key in ("poly", "init", "xorout"):
        if not isinstance(crc.get(key), int) or not 0 <= crc[key] <= 0xFFFF:
            _fail(f"framing.crc.{key}: must be a 16-bit integer")
    if crc["poly"] != FRAME_CRC_POLY:
        _fail(f"framing.crc.poly: the firmware's CRC table is for 0x{FRAME_CRC_POLY:04X} only")
    if crc["xorout"] == 0:
        # Without a final XOR a frame followed by a 0x00 passes its own CRC (issue: one byte longer).
        _fail("framing.crc.xorout: must be non-zero, or an appended 0x00 passes the check")
    if d["framing"].get("length_byte") is not True:
        _fail("framing.length_byte: must be true (the payload length is covered by the CRC)")
    max_payload = d["max_payload"]
    if not isinstance(max_payload, int) or not 0 < max_payload < 256:
        _fail("max_payload: must be 1..255 (the length byte is a u8)")
    if raw_frame_bytes(max_payload) >= COBS_BLOCK:
        _fail(
            f"max_payload: {max_payload} bytes make a {raw_frame_bytes(max_payload)}-byte frame; a frame "
            f"must fit one COBS block (< {COBS_BLOCK} bytes) for the firmware's in-place encoder"
        )


def _validate_enums(d: Definition) -> None:
    for ename, e in d["enums"].items():
        if not re.fullmatch(r"[A-Z][A-Za-z0-9]*", ename):
            _fail(f"enum name {ename!r} must be CamelCase")
        if e.get("type") not in INTEGER_TYPES:
            _fail(f"enum {ename}: type must be one of {INTEGER_TYPES}")
        if not e.get("values"):
            _fail(f"enum {ename}: has no values")
        bits = 8 * TYPES[e["type"]][0]
        seen: set[int] = set()
        names: set[str] = set()
        for v in e["values"]:
            if not re.fullmatch(r"[A-Z][A-Z0-9_]*", v["name"]):
                _fail(f"enum {ename}: name {v['name']!r} must be UPPER_CASE")
            if v["name"] in names:
                _fail(f"enum {ename}: name {v['name']} used twice")
            if v["value"] in seen:
                _fail(f"enum {ename}: value {v['value']} used twice")
            names.add(v["name"])
            seen.add(v["value"])
            limit = bits if e.get("flags") else 2**bits
            if not isinstance(v["value"], int) or not 0 <= v["value"] < limit:
                what = "bit number" if e.get("flags") else "value"
                _fail(f"enum {ename}: {what} {v['value']} of {v['name']} does not fit {e['type']}")


def _validate_field(d: Definition, m: dict[str, Any], f: dict[str, Any]) -> None:
    where = f"{m['name']}.{f.get('name', '?')}"
    if not re.fullmatch(r"[a-z][a-z0-9_]*", f.get("name", "")):
        _fail(f"{where}: field name must be snake_case")
    if f.get("type") not in TYPES:
        _fail(f"{where}: unknown type {f.get('type')}")
    if "count" in f and (not isinstance(f["count"], int) or not 0 < f["count"] < 256):
        _fail(f"{where}: count must be an integer 1..255")
    if f["type"] == "char" and "count" not in f:
        _fail(f"{where}: a char field needs a count (it is a fixed-size, NUL-padded string)")
    if "enum" in f:
        enums = d["enums"]
        if f["enum"] not in enums:
            _fail(f"{where}: unknown enum {f['enum']}")
        e = enums[f["enum"]]
        # An array field indexed by an enum (BusIndex) carries counters, not enum values.
        if "count" not in f and f["type"] != e["type"]:
            _fail(f"{where}: type {f['type']} differs from enum {f['enum']}'s type {e['type']}")
        if "count" in f and len(e["values"]) != f["count"]:
            _fail(f"{where}: {f['count']} elements but enum {f['enum']} has {len(e['values'])} values")


def _validate_messages(d: Definition) -> None:
    ids: set[int] = set()
    names: set[str] = set()
    for m in d["messages"]:
        if m["id"] in ids or m["name"] in names:
            _fail(f"message {m['name']} (id {m['id']}) defined twice")
        ids.add(m["id"])
        names.add(m["name"])
        if m["kind"] not in KINDS:
            _fail(f"message {m['name']}: kind must be one of {KINDS}")
        from_fw = m["kind"] in ("reply", "report")
        good_id = isinstance(m["id"], int) and 0 < m["id"] < 256
        if not good_id or bool(m["id"] & FROM_FIRMWARE_BIT) != from_fw:
            _fail(f"message {m['name']}: firmware messages have ids 0x80.., host ones 0x01..0x7F")
        if from_fw == ("reply" in m):
            _fail(f"message {m['name']}: host messages name their reply, firmware ones do not")
        if m["kind"] == "reply" and (not m["fields"] or m["fields"][0]["name"] != "re_seq"):
            _fail(f"message {m['name']}: a reply starts with re_seq")
        field_names: set[str] = set()
        for f in m["fields"]:
            _validate_field(d, m, f)
            if f["name"] in field_names:
                _fail(f"{m['name']}.{f['name']}: field defined twice")
            field_names.add(f["name"])
        if payload_bytes(m) > d["max_payload"]:
            _fail(f"message {m['name']}: {payload_bytes(m)} bytes > max_payload {d['max_payload']}")
    for m in d["messages"]:
        if "reply" in m and m["reply"] not in names:
            _fail(f"message {m['name']}: unknown reply {m['reply']}")


def validate(d: Definition) -> None:
    _validate_framing(d)
    _validate_enums(d)
    _validate_messages(d)
