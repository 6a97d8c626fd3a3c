"""``param restore`` checks every entry before it sets anything and applies all or nothing; after a flash
the values that fit the new table are kept and what was kept, reset and new is listed."""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import pytest

from _support import require, sim_available
from htetro import Robot
from htetro._param_file import (
    FORMAT,
    ParamFileError,
    keep_after_flash,
    read_dump,
    restore,
    snapshot,
    write_dump,
)
from htetro._params import ParamSpec
from htetro.cli import SIMULATED_NOTE, main
from htetro.errors import OutOfRangeError

ROOT = Path(__file__).resolve().parents[2]
SIM = ["--port", "sim", "--sim-speed", "10"]
needs_sim = require(sim_available(), "the simulated robot cannot start")


@pytest.fixture(scope="module")
def robot() -> Iterator[Any]:
    if not sim_available():
        pytest.skip("the simulated robot cannot start")
    with Robot.connect("sim", speed=10.0) as r:
        yield r


def _file(tmp_path: Path, params: Any, **extra: Any) -> Path:
    path = tmp_path / "params.json"
    path.write_text(json.dumps({"format": FORMAT, "params": params, **extra}))
    return path


def _error_lines(capsys: pytest.CaptureFixture[str]) -> list[str]:
    err = capsys.readouterr().err
    assert "Traceback" not in err
    lines = [ln for ln in err.splitlines() if ln.strip() and ln != SIMULATED_NOTE]
    assert lines and lines[0].startswith("htetro: error: ")
    return lines


# ---- files that are no dump: one line, exit 1, never a traceback or a hang ----

@pytest.mark.parametrize(("content", "says"), [
    (b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\xff\xfe", "not a text file"),
    (b"{\"format\": \"htetro-params/1\", \"params\": {}}", "holds no parameters"),
    (b"[" * 100000 + b"]" * 100000, "nested too deeply"),
    (b"{\"format\": \"htetro-params/1\", \"params\": [1, 2]}", "not an htetro parameter dump"),
    (b"{\"format\": \"htetro-params/1\", \"params\": {\"settle_ms\": 1}", "not JSON"),
    (b"", "not JSON"),
], ids=["binary", "empty-params", "deep-nesting", "params-list", "truncated", "empty-file"])
def test_a_file_that_is_no_dump_is_one_line(tmp_path: Path, content: bytes, says: str) -> None:
    path = tmp_path / "f.json"
    path.write_bytes(content)
    with pytest.raises(ParamFileError, match=says) as exc:
        read_dump(path)
    assert "\n" not in str(exc.value)


def test_param_restore_of_dev_zero_ends_with_one_line() -> None:
    cmd = [sys.executable, "-m", "htetro.cli", "--port", "sim", "param", "restore", "/dev/zero"]
    out = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=60, check=False)
    assert out.returncode == 1
    assert "Traceback" not in out.stderr
    assert "not a text file" in out.stderr or "larger than" in out.stderr


# ---- entries: every problem named, nothing applied ----

@needs_sim
def test_every_bad_entry_is_named_on_its_own_line_and_nothing_is_set(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = _file(tmp_path, {
        "settle_ms": {"value": 1500},              # good on its own: must not be applied
        "no_such_param": {"value": 1},
        "enc1_zero": {"min": 0},                   # no value
        "enc2_zero": {"value": {"nested": 1}},
        "enc3_zero": 5,                            # not an object
        "loop_period_ms": {"value": 5},            # below its minimum
        "overrun_limit": {"value": 2.5},           # not an integer
        "enc1_dir": {"value": 0},                  # a sign
        "hinge_order": {"value": 122},
        "pid1_kp": {"value": "fast"},
        "wheel_b1w1": {"value": 2},                # b1w2's output, which stays
    })
    assert main([*SIM, "param", "restore", str(path)]) == 1
    lines = _error_lines(capsys)
    assert "10 problems, nothing applied" in lines[0]
    problems = lines[1:]
    assert len(problems) == 10
    for name in ("no_such_param", "enc1_zero", "enc2_zero", "enc3_zero", "loop_period_ms", "overrun_limit",
                 "enc1_dir", "hinge_order", "pid1_kp", "wheel_b1w1"):
        assert sum(line.strip().startswith(f"{name}:") for line in problems) == 1, (name, problems)


@needs_sim
def test_a_rejected_file_leaves_every_value_as_it_was(robot: Any, tmp_path: Path) -> None:
    before = snapshot(robot)["params"]
    dump = read_dump(_file(tmp_path, {"settle_ms": {"value": 1234}, "enc2_zero": {"value": 77},
                                      "theta_min_rad": {"value": 3.0}, "theta_max_rad": {"value": 2.0}}))
    with pytest.raises(ParamFileError, match="theta_min_rad"):
        restore(robot, dump)
    after = snapshot(robot)["params"]
    assert {n: s["value"] for n, s in after.items()} == {n: s["value"] for n, s in before.items()}


@needs_sim
def test_a_good_file_applies_in_an_order_that_never_contradicts(robot: Any, tmp_path: Path) -> None:
    """A wheel swap, a hinge window moved past its old bound and a finer encoder with a narrower band:
    each set alone in file order would be refused by the firmware."""
    dump = read_dump(_file(tmp_path, {
        "wheel_b1w1": {"value": -2}, "wheel_b1w2": {"value": 1},
        "theta_min_rad": {"value": 3.15}, "theta_max_rad": {"value": 3.18},
        "settle_band_rad": {"value": 0.004}, "enc_cpr": {"value": 4096},
    }))
    try:
        result = restore(robot, dump, save=False)
        assert set(result.written) == {"wheel_b1w1", "wheel_b1w2", "theta_min_rad", "theta_max_rad",
                                       "settle_band_rad", "enc_cpr"}
        assert robot.params["wheel_b1w1"] == -2 and robot.params["wheel_b1w2"] == 1
        assert robot.params["enc_cpr"] == 4096
        assert robot.params["theta_min_rad"] == pytest.approx(3.15)
    finally:
        robot.params.reset()
        robot.params.specs(refresh=True)


@dataclass
class _Info:
    firmware_version: str = "0.0.0"
    build_id: int = 1
    param_table_hash: int = 0xABCD


class _RefusingParams:
    """A table that refuses the n-th set, to see the values already set put back."""

    def __init__(self, specs: dict[str, ParamSpec], refuse_at: int) -> None:
        self._specs = dict(specs)
        self.sets: list[tuple[str, Any]] = []
        self._refuse_at = refuse_at
        self.saved = False

    def specs(self, refresh: bool = False) -> dict[str, ParamSpec]:
        return self._specs

    def set(self, name: str, value: Any) -> Any:
        self.sets.append((name, value))
        if len(self.sets) == self._refuse_at:
            raise OutOfRangeError("param", 3)
        self._specs[name] = replace(self._specs[name], value=value)
        return value

    def save(self) -> None:
        self.saved = True


def _spec(name: str, index: int, value: float, lo: float = 0, hi: float = 10000) -> ParamSpec:
    return ParamSpec(name=name, index=index, type="INT", unit="x", min=lo, max=hi, default=0, value=value)


def test_a_refusal_half_way_puts_back_what_was_set() -> None:
    specs = {n: _spec(n, i, 10) for i, n in enumerate(["alpha", "beta", "gamma"])}
    params = _RefusingParams(specs, refuse_at=3)
    robot = type("R", (), {"info": _Info(), "params": params})()
    dump = {"format": FORMAT, "params": {"alpha": {"value": 1}, "beta": {"value": 2}, "gamma": {"value": 3}}}
    with pytest.raises(ParamFileError, match="already set were put back, nothing applied"):
        restore(robot, dump)
    assert {n: s.value for n, s in params.specs().items()} == {"alpha": 10, "beta": 10, "gamma": 10}
    assert params.sets[-2:] == [("alpha", 10.0), ("beta", 10.0)] or set(params.sets[-2:]) == {
        ("alpha", 10.0), ("beta", 10.0)}
    assert not params.saved


# ---- around a flash: kept, reset, new ----

@needs_sim
def test_after_a_flash_values_that_fit_are_kept_the_rest_reset_and_the_new_listed(robot: Any) -> None:
    before = snapshot(robot)
    before["param_table_hash"] = "00001234"             # the old firmware had another table
    before["params"]["settle_ms"]["value"] = 1500        # set on the old firmware, not saved: put back
    before["params"]["loop_period_ms"]["value"] = 5      # the old table allowed it, this one does not
    before["params"]["old_param"] = {"type": "FLOAT", "value": 1.0}
    del before["params"]["enc1_zero"]                   # the old firmware had no enc1_zero
    try:
        keep = keep_after_flash(robot, before)
        assert keep.written == ["settle_ms"]
        assert "settle_ms" in keep.kept and "enc2_zero" in keep.kept
        assert keep.reset == ["loop_period_ms"]
        assert keep.new == ["enc1_zero"]
        assert keep.gone == ["old_param"]
        assert robot.params["settle_ms"] == 1500 and robot.params["loop_period_ms"] == 66
    finally:
        robot.params.reset()
        robot.params.save()
        robot.params.specs(refresh=True)


def test_a_dump_round_trips(tmp_path: Path) -> None:
    dump = {"format": FORMAT, "params": {"settle_ms": {"value": 1500}}}
    write_dump(tmp_path / "d.json", dump)
    assert read_dump(tmp_path / "d.json") == dump
