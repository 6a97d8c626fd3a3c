"""``htetro scan [--json]`` (issue 22 item 4): every Roboclaw address and every hinge encoder, through the
firmware's bus scan, on twins with a controller missing, one reporting error bits and an encoder
unplugged."""

from __future__ import annotations

import json

import pytest

from _support import require_sim_module

sim = require_sim_module()

from htetro import Robot  # noqa: E402
from htetro.cli import main  # noqa: E402
from htetro.sim.config import load_plant_config  # noqa: E402
from htetro.sim.port import SimSerialPort  # noqa: E402

ROBOCLAW_KEYS = ["address", "present", "version", "battery_v", "error", "temp_c", "currents_a"]


def test_scan_json_lists_every_address_with_what_the_bus_says(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--port", "sim", "--sim-speed", "10", "--json", "scan"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert list(out) == ["roboclaws", "encoders", "simulated"] and out["simulated"] is True
    assert [r["address"] for r in out["roboclaws"]] == list(range(0x80, 0x88))
    for r in out["roboclaws"]:
        assert list(r) == ROBOCLAW_KEYS
        assert r["present"] is True and r["version"] == "USB Roboclaw 2x7a v4.1.34"
        assert r["battery_v"] == 7.4 and r["error"] == 0 and r["temp_c"] == 25.0
        assert len(r["currents_a"]) == 2
    assert [e["address"] for e in out["encoders"]] == [1, 2, 3]
    for e in out["encoders"]:
        assert list(e) == ["address", "present", "angle_deg"]
        assert e["present"] is True and e["angle_deg"] == pytest.approx(0.0, abs=0.6)


def test_scan_finds_the_missing_and_the_erroring_ones_and_says_what_to_check() -> None:
    # 0x87 unplugged, 0x82 reporting an M1 driver fault, hinge 3's encoder unplugged, the robot folded
    cfg = load_plant_config(rc_error_address=0x82, rc_error_bits=0x40, start_theta_deg=(45.0, 30.0, 10.0),
                            seed=3)
    port = SimSerialPort(cfg=cfg, speed=10.0, timeout=0.02)
    port.world.roboclaws.silent.add(0x87)
    port.world.encoders.silent.add(3)
    with Robot.connect("sim", serial_port=port, wait_ready=False) as robot:
        report = robot.scan()
    d = report.to_dict()
    text = report.text()
    assert [r["present"] for r in d["roboclaws"]] == [True] * 7 + [False]
    assert d["roboclaws"][7] == {"address": 0x87, "present": False, "version": None, "battery_v": None,
                                 "error": None, "temp_c": None, "currents_a": None}
    assert d["roboclaws"][2]["error"] == 0x40
    assert [e["present"] for e in d["encoders"]] == [True, True, False]
    assert d["encoders"][0]["angle_deg"] == pytest.approx(45.0, abs=1.0)
    assert d["encoders"][1]["angle_deg"] == pytest.approx(30.0, abs=1.0)
    missing = [ln for ln in text.splitlines() if "MISSING" in ln]
    assert len(missing) == 2
    assert "0x87" in missing[0] and "multi-unit" in missing[0] and "pull-up" in missing[0]
    assert "hinge 3" in missing[1] and "enc3_addr" in missing[1]
    assert "errors 0x0040" in text
