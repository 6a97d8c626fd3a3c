"""protocol/generate.py: its validation refuses broken definitions with one clear line, and --check
tells a stale generated file from a fresh one."""

from __future__ import annotations

import copy
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "protocol"))
from protogen import emit_py  # noqa: E402
from protogen.parse import DefinitionError, encoded_frame_bytes, validate  # noqa: E402

sys.path.pop(0)

DEFINITION: dict[str, Any] = json.loads((ROOT / "protocol" / "htetro.json").read_text())


def message(d: dict[str, Any], name: str) -> dict[str, Any]:
    return next(m for m in d["messages"] if m["name"] == name)


def broken(change: Any) -> dict[str, Any]:
    d = copy.deepcopy(DEFINITION)
    change(d)
    return d


def test_the_definition_in_the_repository_is_valid() -> None:
    validate(copy.deepcopy(DEFINITION))


@pytest.mark.parametrize(
    ("change", "complaint"),
    [
        # A char field without a count had no size (and crashed the C++ emitter).
        (lambda d: message(d, "param_info")["fields"][-1].pop("count"),
         r"param_info\.unit: a char field needs a count"),
        # An enum field whose type differs from its enum's (a u32 fault mask read as u8 would truncate).
        (lambda d: message(d, "heartbeat")["fields"][2].update(type="u8"),
         r"heartbeat\.faults: type u8 differs from enum FaultBit's type u32"),
        (lambda d: message(d, "hello")["fields"][-4].update(type="u16"), r"hello\.state: type u16 differs"),
        # max_payload must keep a frame inside one COBS block (the firmware's in-place encoder).
        (lambda d: d.update(max_payload=250), r"max_payload: 250 bytes make a 255-byte frame"),
        (lambda d: d.update(max_payload=300), r"max_payload: must be 1\.\.255"),
        (lambda d: d["framing"]["crc"].update(xorout=0), r"xorout: must be non-zero"),
        (lambda d: d["framing"]["crc"].update(poly=0x8005), r"framing\.crc\.poly"),
        (lambda d: d["framing"].update(length_byte=False), r"length_byte: must be true"),
        (lambda d: d["enums"]["OdomFlag"]["values"].append({"name": "BIG", "value": 8}),
         r"enum OdomFlag: bit number 8 of BIG does not fit u8"),
        (lambda d: d["enums"]["RobotState"]["values"].append({"name": "IDLE", "value": 9}),
         r"enum RobotState: name IDLE used twice"),
        (lambda d: message(d, "ack")["fields"].append({"name": "msg_id", "type": "u8"}),
         r"ack\.msg_id: field defined twice"),
        (lambda d: message(d, "telemetry")["fields"].append({"name": "pad", "type": "u8", "count": 40}),
         r"telemetry: 229 bytes > max_payload 200"),
        (lambda d: message(d, "stop").update(id=0x90), r"stop: firmware messages have ids 0x80"),
        (lambda d: message(d, "stop").update(reply="nothing"), r"stop: unknown reply nothing"),
    ],
)
def test_a_broken_definition_is_refused_with_what_and_where(change: Any, complaint: str) -> None:
    with pytest.raises(DefinitionError, match=complaint):
        validate(broken(change))


def test_the_command_line_prints_one_line_and_fails_on_a_broken_definition(tmp_path: Path) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(broken(lambda d: message(d, "param_info")["fields"][-1].pop("count"))))
    result = subprocess.run([sys.executable, str(ROOT / "protocol" / "generate.py"), "--check",
                             "--definition", str(bad)], capture_output=True, text=True, check=False)
    assert result.returncode == 2
    assert result.stderr.strip().count("\n") == 0
    assert "param_info.unit: a char field needs a count" in result.stderr
    assert "Traceback" not in result.stderr


def test_check_fails_when_the_definition_changed_and_names_the_stale_files(tmp_path: Path) -> None:
    changed = tmp_path / "changed.json"
    changed.write_text(json.dumps(broken(lambda d: message(d, "stop").update(id=0x7E))))
    result = subprocess.run([sys.executable, str(ROOT / "protocol" / "generate.py"), "--check",
                             "--definition", str(changed)], capture_output=True, text=True, check=False)
    assert result.returncode == 1
    assert "firmware/core/protocol_gen.h" in result.stderr and "host/htetro/_protocol.py" in result.stderr


def test_the_frame_size_arithmetic_matches_a_real_encoding() -> None:
    sys.path.insert(0, str(ROOT / "host"))
    from htetro import _protocol as p
    from htetro._link import encode_frame

    for cls in p.MESSAGES.values():
        assert len(encode_frame(1, cls())) == encoded_frame_bytes(cls.FORMAT.size) == p.encoded_frame_bytes(
            cls.FORMAT.size)


def test_the_emitted_codec_uses_the_runtime_module_not_a_copy() -> None:
    text = emit_py.emit(DEFINITION, 0)
    assert "from ._protocol_runtime import" in text
    assert "class Message" not in text
