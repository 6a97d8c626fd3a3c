"""Scenarios of the twin: the paper's experiments built in, or a JSON file of one's own.

A scenario starts the plant at ``start_deg``, commands the shape ``shape_deg`` and, once the firmware
reports it settled, optionally the motion ``(v, phi, omega)`` for ``duration_s``. JSON form (a list)::

    [{"name": "turn", "start_deg": [0, 0, 0], "shape_deg": [45, 45, 180],
      "motion": {"v": 0.0, "phi": 0.0, "omega": 0.154, "duration_s": 10}}]

``motion`` may be null (a pure reconfiguration). Hinge angles are degrees in [0, 180]; ``v`` m/s,
``phi`` rad (direction in block 1's frame), ``omega`` rad/s, ``duration_s`` in (0, 600].
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

THETA_RANGE_DEG = (0.0, 180.0)
MAX_V_M_S = 0.2         # the firmware's v_max_m_s default
MAX_OMEGA_RAD_S = 1.0   # the firmware's w_max_rad_s default
MAX_DURATION_S = 600.0


class ScenarioError(ValueError):
    """A scenario file that cannot be run; the message says which entry and field, and why."""


@dataclass(frozen=True)
class Motion:
    v: float
    phi: float
    omega: float
    duration_s: float


@dataclass(frozen=True)
class Scenario:
    name: str
    start_deg: tuple[float, float, float]
    shape_deg: tuple[float, float, float]
    motion: Motion | None = None

    @property
    def kind(self) -> str:
        return "reconfiguration" if self.motion is None else "locomotion"

    def to_json(self) -> dict[str, Any]:
        m = self.motion
        return {"name": self.name, "start_deg": list(self.start_deg), "shape_deg": list(self.shape_deg),
                "motion": None if m is None else {"v": m.v, "phi": m.phi, "omega": m.omega,
                                                  "duration_s": m.duration_s}}


def _r(*t: float) -> tuple[float, float, float]:
    return (float(t[0]), float(t[1]), float(t[2]))


# The paper's first test: from the I shape to [35, 20, 90] (its Figs. 6-7).
PAPER_RECONFIG = Scenario("reconfig I->[35,20,90]", _r(0, 0, 0), _r(35, 20, 90))

# Ten heterogeneous reconfigurations (the paper gives only their overall RMSE, 2.17 deg): the paper's
# own, the other two test shapes, tetrominoes and mixed shapes; every one and its hinge-by-hinge path
# collision free with the default hinge sides.
RECONFIG_CASES: tuple[Scenario, ...] = (
    PAPER_RECONFIG,
    Scenario("reconfig I->[90,90,90]", _r(0, 0, 0), _r(90, 90, 90)),
    Scenario("reconfig I->S[0,90,180]", _r(0, 0, 0), _r(0, 90, 180)),
    Scenario("reconfig [35,20,90]->[80,22,64]", _r(35, 20, 90), _r(80, 22, 64)),
    Scenario("reconfig I->[45,45,180]", _r(0, 0, 0), _r(45, 45, 180)),
    Scenario("reconfig [90,90,90]->I", _r(90, 90, 90), _r(0, 0, 0)),
    Scenario("reconfig I->O[0,180,0]", _r(0, 0, 0), _r(0, 180, 0)),
    Scenario("reconfig [80,22,64]->[20,60,120]", _r(80, 22, 64), _r(20, 60, 120)),
    Scenario("reconfig I->[60,30,150]", _r(0, 0, 0), _r(60, 30, 150)),
    Scenario("reconfig S->[90,90,90]", _r(0, 90, 180), _r(90, 90, 90)),
)

# The paper's two locomotion tests (Figs. 8-10), then eight more shapes and motions. As in the paper,
# the robot first reconfigures from the I shape, then moves once the firmware reports the shape settled.
I_SHAPE = _r(0, 0, 0)
PAPER_TURN = Scenario("turn [45,45,180] w=0.154", I_SHAPE, _r(45, 45, 180),
                      Motion(0.0, 0.0, 0.154, 10.0))
PAPER_STRAIGHT = Scenario("straight [80,22,64] V=0.045 phi=-pi/4", I_SHAPE, _r(80, 22, 64),
                          Motion(0.045, -math.pi / 4, 0.0, 10.0))
LOCOMOTION_CASES: tuple[Scenario, ...] = (
    PAPER_TURN,
    PAPER_STRAIGHT,
    Scenario("straight I V=0.05", I_SHAPE, _r(0, 0, 0), Motion(0.05, 0.0, 0.0, 10.0)),
    Scenario("sideways [35,20,90]", I_SHAPE, _r(35, 20, 90), Motion(0.04, math.pi / 2, 0.0, 10.0)),
    Scenario("turn [90,90,90] w=-0.1", I_SHAPE, _r(90, 90, 90), Motion(0.0, 0.0, -0.1, 10.0)),
    Scenario("arc S", I_SHAPE, _r(0, 90, 180), Motion(0.03, math.pi / 4, 0.05, 10.0)),
    Scenario("back O", I_SHAPE, _r(0, 180, 0), Motion(0.05, math.pi, 0.0, 10.0)),
    Scenario("arc [60,30,150]", I_SHAPE, _r(60, 30, 150), Motion(0.04, -math.pi / 2, -0.05, 10.0)),
    Scenario("turn [20,60,120] w=0.154", I_SHAPE, _r(20, 60, 120), Motion(0.0, 0.0, 0.154, 10.0)),
    Scenario("diagonal Z", I_SHAPE, _r(90, 180, 90), Motion(0.045, 0.5, 0.0, 10.0)),
)

PAPER_SET: tuple[Scenario, ...] = RECONFIG_CASES + LOCOMOTION_CASES


def _number(entry: str, field: str, value: Any, lo: float, hi: float) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ScenarioError(f"{entry}: {field} must be a finite number, got {value!r}")
    if not lo <= value <= hi:
        raise ScenarioError(f"{entry}: {field} = {value} is outside [{lo:g}, {hi:g}]")
    return float(value)


def _angles(entry: str, field: str, value: Any) -> tuple[float, float, float]:
    if not isinstance(value, list) or len(value) != 3:
        raise ScenarioError(f"{entry}: {field} must be a list of three hinge angles in degrees, "
                            f"got {value!r}")
    lo, hi = THETA_RANGE_DEG
    a = [_number(entry, f"{field}[{i}]", v, lo, hi) for i, v in enumerate(value)]
    return (a[0], a[1], a[2])


def parse_scenarios(data: Any, source: str = "<scenarios>") -> list[Scenario]:
    if not isinstance(data, list) or not data:
        raise ScenarioError(f"{source}: expected a non-empty JSON list of scenarios")
    out: list[Scenario] = []
    names: set[str] = set()
    for i, item in enumerate(data):
        entry = f"{source}: scenario {i}"
        if not isinstance(item, dict):
            raise ScenarioError(f"{entry}: expected an object, got {type(item).__name__}")
        unknown = sorted(set(item) - {"name", "start_deg", "shape_deg", "motion"})
        if unknown:
            raise ScenarioError(f"{entry}: unknown field(s) {', '.join(unknown)}")
        for key in ("name", "start_deg", "shape_deg"):
            if key not in item:
                raise ScenarioError(f"{entry}: missing field {key!r}")
        name = item["name"]
        if not isinstance(name, str) or not name.strip():
            raise ScenarioError(f"{entry}: name must be a non-empty string")
        entry = f"{source}: scenario {i} ({name!r})"
        if name in names:
            raise ScenarioError(f"{entry}: duplicate name")
        names.add(name)
        start = _angles(entry, "start_deg", item["start_deg"])
        shape = _angles(entry, "shape_deg", item["shape_deg"])
        motion = None
        m = item.get("motion")
        if m is not None:
            if not isinstance(m, dict):
                raise ScenarioError(f"{entry}: motion must be an object or null")
            extra = sorted(set(m) - {"v", "phi", "omega", "duration_s"})
            missing = [k for k in ("v", "phi", "omega", "duration_s") if k not in m]
            if extra or missing:
                raise ScenarioError(f"{entry}: motion needs exactly v, phi, omega, duration_s"
                                    + (f"; unknown {', '.join(extra)}" if extra else "")
                                    + (f"; missing {', '.join(missing)}" if missing else ""))
            motion = Motion(_number(entry, "motion.v", m["v"], -MAX_V_M_S, MAX_V_M_S),
                            _number(entry, "motion.phi", m["phi"], -2 * math.pi, 2 * math.pi),
                            _number(entry, "motion.omega", m["omega"], -MAX_OMEGA_RAD_S, MAX_OMEGA_RAD_S),
                            _number(entry, "motion.duration_s", m["duration_s"], 1e-3, MAX_DURATION_S))
        out.append(Scenario(name, start, shape, motion))
    return out


# Sample scenario files shipped with the package (data/scenarios/NAME.json): --scenarios NAME takes one.
SAMPLE_SCENARIOS_DIR = Path(__file__).resolve().parent.parent / "data" / "scenarios"


def sample_scenarios() -> list[str]:
    """The names of the packaged scenario files."""
    return sorted(p.stem for p in SAMPLE_SCENARIOS_DIR.glob("*.json"))


def load_scenarios(path: str | Path) -> list[Scenario]:
    file = Path(path)
    if not file.exists() and (SAMPLE_SCENARIOS_DIR / f"{path}.json").is_file():
        file = SAMPLE_SCENARIOS_DIR / f"{path}.json"
    try:
        text = file.read_text()
    except OSError as exc:
        raise ScenarioError(f"cannot read scenario file {file}: {exc.strerror}") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ScenarioError(f"{file}: not valid JSON: {exc.msg} at line {exc.lineno}") from None
    return parse_scenarios(data, str(file))
