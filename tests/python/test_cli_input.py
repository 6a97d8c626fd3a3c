"""Bad numbers on the command line: one line on stderr, a non-zero exit, no traceback, no hang -- and
nothing opened or sent. A property test runs the CLI on generated argv and never sees a traceback;
``htetro monitor`` without --plot keeps its memory flat."""

from __future__ import annotations

import argparse
import math
import threading
import tracemalloc
from collections.abc import Iterator
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from htetro import _protocol as p
from htetro import cli
from htetro._checks import F32_MAX, finite_f32
from htetro._cli_args import MAX_SECONDS, MAX_SIM_SPEED

BAD_NUMBERS = ["nan", "NaN", "inf", "-inf", "1e39", "-1e39", "1e300", "1e400", "-1e400", "abc", ""]
BAD_DURATIONS = [*BAD_NUMBERS, "-1", "1e8"]

# (argv with {} where the bad value goes); none of them may reach the robot.
NUMBER_SLOTS = [
    ["shape", "{}", "20", "90"],
    ["shape", "35", "{}", "90"],
    ["shape", "35", "20", "{}"],
    ["move", "{}", "0", "0", "--for", "1"],
    ["move", "0.01", "{}", "0", "--for", "1"],
    ["move", "0.01", "0", "{}", "--for", "1"],
    ["reset-pose", "{}"],
    ["reset-pose", "0", "{}"],
    ["reset-pose", "0", "0", "{}"],
    ["param", "set", "settle_ms", "{}"],
]
DURATION_SLOTS = [
    ["--timeout", "{}", "info"],
    ["shape", "35", "20", "90", "--wait-timeout", "{}"],
    ["move", "0.01", "0", "0", "--for", "{}"],
    ["monitor", "--for", "{}"],
]
OTHER_SLOTS = [
    (["--sim-speed", "{}", "info"], [*BAD_NUMBERS, "0", "-1", "1e6"]),
    (["monitor", "--every", "{}", "--for", "1"], ["0", "-1", "nan", "1.5", "1e3", "10000000"]),
    (["--baud", "{}", "info"], ["0", "-9600", "1e400", "9600.5", str(10**100)]),
]

CASES = (
    [(slot, bad) for slot in NUMBER_SLOTS for bad in BAD_NUMBERS]
    + [(slot, bad) for slot in DURATION_SLOTS for bad in BAD_DURATIONS]
    + [(slot, bad) for slot, values in OTHER_SLOTS for bad in values]
)


class Reached(Exception):
    """The CLI got as far as connecting: parsing accepted the arguments."""

    def __init__(self, args: argparse.Namespace) -> None:
        super().__init__("connect")
        self.parsed = args


def _refuse_to_connect(args: argparse.Namespace) -> Any:
    raise Reached(args)


def _run(argv: list[str], timeout_s: float = 20.0) -> tuple[Any, BaseException | None]:
    """main(argv) on a thread, so a hang fails the test instead of stalling it."""
    out: dict[str, Any] = {}

    def target() -> None:
        try:
            out["code"] = cli.main(argv)
        except BaseException as exc:  # the test inspects whatever escapes
            out["exc"] = exc

    t = threading.Thread(target=target, daemon=True)
    t.start()
    t.join(timeout_s)
    assert not t.is_alive(), f"htetro {' '.join(argv)} hangs"
    return out.get("code"), out.get("exc")


@pytest.mark.parametrize(("slot", "bad"), CASES, ids=[f"{' '.join(s)}={b}" for s, b in CASES])
def test_a_bad_number_is_one_line_non_zero_and_nothing_is_sent(
    slot: list[str], bad: str, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(cli, "_connect", _refuse_to_connect)
    argv = ["--port", "sim"] + [bad if tok == "{}" else tok for tok in slot]
    code, exc = _run(argv)
    assert not isinstance(exc, Reached), f"{argv} was accepted"
    assert isinstance(exc, SystemExit) and exc.code == 2, (code, exc)
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith("htetro") and ": error: " in lines[0]


def test_a_usage_error_names_the_option_on_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    _, exc = _run(["--port", "sim", "shape", "35", "1e39", "90"])
    assert isinstance(exc, SystemExit) and exc.code == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "'1e39' is too large" in err and "t2" in err


def test_good_numbers_still_parse(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(cli, "_connect", _refuse_to_connect)
    _, exc = _run(["--timeout", "2.5", "--sim-speed", "20", "move", "-0.045", "-0.785", "1e-3", "--for", "0"])
    assert isinstance(exc, Reached)
    a = exc.parsed
    assert (a.v, a.phi, a.omega, a.duration, a.timeout, a.sim_speed) == (-0.045, -0.785, 1e-3, 0.0, 2.5, 20.0)


# ------------------------------------------------------------------------------ property test

_NUMBER_TEXT = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.floats(width=32).map(repr),
    st.integers(min_value=-(10**40), max_value=10**40).map(str),
    st.sampled_from(["nan", "-nan", "inf", "+inf", "-inf", "1e39", "1e400", "-0", "0x10", "1_0", " 1",
                     "", "--", "-", "abc", "1e-400", "3.4028235e38", "3.4028236e38", "infinity"]),
)
_SHAPE = st.tuples(st.just("shape"), _NUMBER_TEXT, _NUMBER_TEXT, _NUMBER_TEXT).map(list)
_MOVE = st.tuples(st.just("move"), _NUMBER_TEXT, _NUMBER_TEXT, _NUMBER_TEXT,
                  st.one_of(st.just([]), _NUMBER_TEXT.map(lambda x: ["--for", x]))).map(
    lambda t: [*t[:4], *t[4]])
_POSE = st.lists(_NUMBER_TEXT, max_size=4).map(lambda xs: ["reset-pose", *xs])
_PARAM = st.tuples(st.sampled_from(["set", "get", "list", "frob"]),
                   st.sampled_from(["settle_ms", "simultaneous"]), _NUMBER_TEXT).map(lambda t: ["param", *t])
_MONITOR = st.lists(st.tuples(st.sampled_from(["--for", "--every"]), _NUMBER_TEXT), max_size=2).map(
    lambda opts: ["monitor", "--quiet", *[x for pair in opts for x in pair]])
_GLOBAL = st.lists(st.tuples(st.sampled_from(["--timeout", "--sim-speed", "--baud"]), _NUMBER_TEXT),
                   max_size=2)
_ARGV = st.tuples(_GLOBAL, st.one_of(_SHAPE, _MOVE, _POSE, _PARAM, _MONITOR,
                                     st.lists(_NUMBER_TEXT, max_size=3))).map(
    lambda t: ["--port", "sim", *[x for pair in t[0] for x in pair], *t[1]])


def _check_accepted(a: argparse.Namespace) -> None:
    """Everything that parsed can be encoded and waited on."""
    assert 0 < a.timeout <= MAX_SECONDS
    assert a.sim_speed is None or 0 < a.sim_speed <= MAX_SIM_SPEED
    if a.command == "shape":
        p.SetShape(theta_rad=tuple(math.radians(x) for x in (a.t1, a.t2, a.t3))).encode()
        assert 0 < a.wait_timeout <= MAX_SECONDS
    elif a.command == "move":
        p.SetMotion(v_m_s=a.v, phi_rad=a.phi, omega_rad_s=a.omega).encode()
        assert a.duration is None or 0 <= a.duration <= MAX_SECONDS
    elif a.command == "reset-pose":
        p.ResetPose(x_m=a.x, y_m=a.y, heading_rad=a.heading).encode()
    elif a.command == "monitor":
        assert a.duration is None or 0 <= a.duration <= MAX_SECONDS
        assert isinstance(a.every, int) and a.every >= 1
    elif a.command == "param" and a.value is not None and a.value.strip().lower() not in (
            "true", "false", "on", "off", "yes", "no"):
        assert abs(finite_f32("value", a.value)) <= F32_MAX


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(argv=_ARGV)
def test_the_cli_parser_never_shows_a_traceback(argv: list[str], monkeypatch: pytest.MonkeyPatch,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setattr(cli, "_connect", _refuse_to_connect)
    try:
        cli.main(argv)
    except Reached as reached:
        _check_accepted(reached.parsed)
    except SystemExit as exc:
        assert exc.code == 2, argv
        err = capsys.readouterr().err
        assert len([ln for ln in err.splitlines() if ln.strip()]) == 1 and "Traceback" not in err, err
    capsys.readouterr()


# ---------------------------------------------------------------------------------- memory


class _FramesRobot:
    """Stands in for a connected robot: ``n`` telemetry frames as fast as the monitor takes them."""

    def __init__(self, n: int) -> None:
        self.n = n
        raw = p.Telemetry()
        from htetro._reports import Telemetry

        self.frame = Telemetry.from_message(raw, 0.0)

    def __enter__(self) -> _FramesRobot:
        return self

    def __exit__(self, *exc: object) -> None:
        pass

    def on_event(self, fn: Any) -> None:
        pass

    def telemetry(self, every: int = 1) -> Iterator[Any]:
        for _ in range(self.n):
            yield self.frame


def _monitor_peak_bytes(monkeypatch: pytest.MonkeyPatch, frames: int, extra: list[str]) -> int:
    monkeypatch.setattr(cli, "_connect", lambda args: _FramesRobot(frames))
    tracemalloc.start()
    try:
        base, _ = tracemalloc.get_traced_memory()
        tracemalloc.reset_peak()
        assert cli.main(["--port", "sim", "monitor", "--quiet", *extra]) == 0
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return peak - base


def test_monitor_without_plot_keeps_memory_flat(monkeypatch: pytest.MonkeyPatch) -> None:
    # Its peak does not grow with the number of frames (before: every row kept, ~2.6 kB a frame).
    short = _monitor_peak_bytes(monkeypatch, 500, [])
    long = _monitor_peak_bytes(monkeypatch, 5000, [])
    assert long - short < 64 * 1024, (short, long)
