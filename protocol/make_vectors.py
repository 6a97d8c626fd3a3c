#!/usr/bin/env python3
"""Write protocol/vectors/frames.json: messages with their payload and wire bytes.

The native tests (tests/native/test_protocol_vectors.cpp) and pytest (tests/python/test_protocol.py)
both check their codec against this file, so C++ and Python cannot drift apart. Regenerate only on
purpose, after a protocol change: ``python3 protocol/make_vectors.py``.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "host"))

from htetro import _protocol as p  # noqa: E402
from htetro._link import encode_frame  # noqa: E402

OUT = ROOT / "protocol" / "vectors" / "frames.json"

# (name, seq, message). Values chosen to exercise every type, sign, zero bytes (COBS) and 0xFF.
CASES: list[tuple[str, int, p.Message]] = [
    ("hello_req", 1, p.HelloReq(protocol_hash=p.PROTOCOL_HASH)),
    ("set_shape_paper_case", 7, p.SetShape(theta_rad=(math.radians(35), math.radians(20), math.radians(90)))),
    ("set_shape_zero", 0, p.SetShape(theta_rad=(0.0, 0.0, 0.0))),
    ("set_motion", 200, p.SetMotion(v_m_s=0.045, phi_rad=-math.pi / 4, omega_rad_s=0.0)),
    ("stop", 255, p.Stop()),
    ("estop", 3, p.Estop()),
    ("clear_fault", 4, p.ClearFault()),
    ("host_heartbeat", 5, p.HostHeartbeat()),
    ("telemetry_subscribe", 6, p.TelemetrySubscribe(period_cycles=1)),
    ("reset_pose", 14, p.ResetPose(x_m=0.5, y_m=-2.0, heading_rad=math.pi / 2)),
    ("param_info_req", 8, p.ParamInfoReq(index=12)),
    ("param_get", 9, p.ParamGet(index=0)),
    ("param_set", 10, p.ParamSet(index=3, value=-1.5)),
    ("param_save", 11, p.ParamSave()),
    ("param_load", 12, p.ParamLoad()),
    ("param_reset", 13, p.ParamReset()),
    (
        "hello",
        1,
        p.Hello(
            re_seq=1, protocol_hash=p.PROTOCOL_HASH, fw_version=(0, 1, 0), build_id=0xDEADBEEF,
            param_table_hash=0x01020304, reset_cause=p.ResetCause.EXTERNAL, state=p.RobotState.IDLE,
            param_count=40, max_payload=p.MAX_PAYLOAD, control_period_us=66000,
        ),
    ),
    ("ack", 1, p.Ack(re_seq=7, msg_id=p.MsgId.SET_SHAPE)),
    ("nack_collision", 1, p.Nack(re_seq=7, msg_id=p.MsgId.SET_SHAPE, reason=p.NackReason.COLLISION)),
    (
        "param_info",
        3,
        p.ParamInfo(
            re_seq=8, index=12, count=40, type=p.ParamType.FLOAT, value=0.09, default_value=0.09,
            min_value=0.0, max_value=0.5, name="hinge_rate_max", unit="rad/s",
        ),
    ),
    ("param_value_int", 4, p.ParamValue(re_seq=9, index=0, type=p.ParamType.INT, value=66000.0)),
    (
        "telemetry",
        5,
        p.Telemetry(
            time_us=0xFFFFFF00, cycle=1234, state=p.RobotState.LOCOMOTING,
            faults=(1 << p.FaultBit.ROBOCLAW_83_MISSING) | (1 << p.FaultBit.LOOP_OVERRUN),
            theta_rad=(0.61, 0.35, 1.57), theta_target_rad=(0.6108652, 0.3490659, 1.5707964),
            block1_twist_cmd=(0.0318, -0.0318, 0.154),
            odom_x_m=1.25, odom_y_m=-0.4375, odom_heading_rad=-3.0,
            odom_flags=(1 << p.OdomFlag.VALID) | (1 << p.OdomFlag.GAP),
            wheel_cmd_qpps=tuple(range(-8000, 8000, 1000)),
            wheel_meas_qpps=tuple((-1) ** i * (i * 333) for i in range(16)),
            loop_last_us=12345, loop_max_us=70001, overruns=2,
            bus_transactions=(100000, 3000), bus_crc_errors=(1, 0), bus_timeouts=(2, 255),
            link_rx_frames=77, link_rx_errors=1, link_rx_duplicates=2, link_tx_frames=5000,
            link_tx_dropped=0, link_rx_overruns=0,
        ),
    ),
    (
        "heartbeat",
        6,
        p.Heartbeat(time_us=1000000, state=p.RobotState.FAULT, faults=1 << p.FaultBit.HINGE2_STALE),
    ),
    (
        "event",
        7,
        p.Event(time_us=42, code=p.EventCode.FAULT_RAISED, level=p.EventLevel.ERROR, arg0=9, arg1=-1),
    ),
]


def plain(value: Any) -> Any:
    if isinstance(value, tuple):
        return [plain(v) for v in value]
    if isinstance(value, float):
        # Store the float32 the wire carries, so both sides compare exactly.
        import struct

        return struct.unpack("<f", struct.pack("<f", value))[0]
    return int(value) if isinstance(value, int) else value


def main() -> int:
    vectors = []
    for name, seq, msg in CASES:
        vectors.append(
            {
                "name": name,
                "message": msg.NAME,
                "id": msg.ID,
                "seq": seq,
                "fields": {f.name: plain(getattr(msg, f.name)) for f in msg.FIELDS},
                "payload": msg.encode().hex(),
                "frame": encode_frame(seq, msg).hex(),
            }
        )
    doc = {
        "doc": "Frames of protocol/htetro.json: fields -> payload -> wire bytes (COBS, CRC, 0x00).",
        "protocol_hash": p.PROTOCOL_HASH,
        "vectors": vectors,
    }
    OUT.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    print(f"wrote {OUT.relative_to(ROOT)} ({len(vectors)} vectors)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
