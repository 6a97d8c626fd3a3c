"""Emit the generated reference part of protocol/README.md (between its two markers)."""

from __future__ import annotations

from typing import Any

from .parse import Definition, payload_bytes

BEGIN_REF = "<!-- BEGIN GENERATED REFERENCE -->"
END_REF = "<!-- END GENERATED REFERENCE -->"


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


def reference(d: Definition, h: int) -> str:
    crc = d["framing"]["crc"]
    out = [
        BEGIN_REF,
        "",
        "## Reference (generated from htetro.json)",
        "",
        f"Protocol hash **0x{h:08X}**, version {d['version']}, max payload {d['max_payload']} bytes, "
        f"frame check {crc.get('name', 'CRC-16')} (poly 0x{crc['poly']:04X}, init 0x{crc['init']:04X}, "
        f"final XOR 0x{crc['xorout']:04X}).",
        "",
        "### Messages",
        "",
        "| id | message | kind | answer | bytes | fields |",
        "|---|---|---|---|---|---|",
    ]
    for m in d["messages"]:
        fields = "<br>".join(md_field(f) for f in m["fields"]) or "-"
        out.append(
            f"| 0x{m['id']:02X} | `{m['name']}`<br>{m.get('doc', '')} | {m['kind']} | "
            f"{m.get('reply', '-')} | {payload_bytes(m)} | {fields} |"
        )
    out.append("")
    for ename, e in d["enums"].items():
        kind = "bit" if e.get("flags") else "value"
        out += [f"### {ename}", "", e.get("doc", ""), "", f"| {kind} | name | meaning |", "|---|---|---|"]
        out += [f"| {v['value']} | `{v['name']}` | {v.get('doc', '')} |" for v in e["values"]]
        out.append("")
    out.append(END_REF)
    return "\n".join(out)


def emit(readme_text: str, d: Definition, h: int) -> str:
    """The README with its reference part replaced."""
    if BEGIN_REF not in readme_text or END_REF not in readme_text:
        raise ValueError(f"protocol/README.md: markers {BEGIN_REF} / {END_REF} missing")
    start, end = readme_text.index(BEGIN_REF), readme_text.index(END_REF) + len(END_REF)
    return readme_text[:start] + reference(d, h) + readme_text[end:]
