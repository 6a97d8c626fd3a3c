"""Morph while moving on the digital twin: the firmware's own code (native back end) against the plant.

With ``morph_moving`` = 1 a shape set while the robot moves is reached on the move (LKM at the measured
shape + RKM of every hinge's PID rate). Everything measured here comes from the plant's true state:
the hinges end within the paper's reconfiguration bar of the target, block 1 keeps its commanded speed
and stays on the commanded straight line, no two blocks ever overlap, and a shape that cannot be reached
safely is refused while the robot keeps moving in its present shape.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pytest

from _support import require
from htetro import _protocol as p
from htetro import native
from htetro.sim.avr_fut import default_elf_path, simavr_available
from htetro.sim.config import load_plant_config
from htetro.sim.host import SimHost, SimHostError
from htetro.sim.plant import rigid_motion
from htetro.sim.world import World

PAPER_RECONFIG_RMSE_DEG = 2.17   # the paper's reconfiguration RMSE (docs/model.md, "Reported results")
V_M_S = 0.04                     # block 1's commanded speed, straight ahead
SPEED_WINDOW_S = 0.5             # block-1 speed is measured over this window
SPEED_TOLERANCE = 0.2            # |speed - V| / V allowed in every window: "never stops"
PATH_TOLERANCE_M = 0.03          # block 1 against the rigid motion from the start of the motion
SETTLE_TIMEOUT_S = 60.0
BOOT_WAIT_S = 1.0
MOVE_BEFORE_S = 2.0              # moving in the start shape before the new shape is sent
MOVE_AFTER_S = 3.0               # still moving after the morph settled


@dataclass
class Record:
    t_s: list[float] = field(default_factory=list)
    theta_rad: list[np.ndarray] = field(default_factory=list)
    block1_xy: list[np.ndarray] = field(default_factory=list)
    collided: bool = False


class MovingRobot:
    """A simulated robot moving straight at V in ``start_deg``, with a record of its true state."""

    def __init__(self, start_deg: tuple[float, float, float], *, avr: bool = False,
                 controller: str | None = None) -> None:
        self.world = World(load_plant_config().replace(start_theta_deg=start_deg), avr=avr)
        self.host = SimHost(self.world)
        self.host.connect(telemetry_every_cycles=3)
        self.host.run(BOOT_WAIT_S)
        if controller is not None:
            self.host.set_param("controller", {"paper": 0.0, "fast": 1.0}[controller])
        self._set_param("morph_moving", 1.0)
        # As a scenario runs: the start shape, settled, then the motion.
        settled = self.host.settled_count
        self.host.request(p.SetShape(theta_rad=tuple(math.radians(v) for v in start_deg)))
        self.host.run(SETTLE_TIMEOUT_S, until=lambda: self.host.settled_count > settled)
        assert self.host.settled_count > settled, "the start shape did not settle"
        self.rec = Record()
        self.pose0 = self.world.plant.pose.copy()
        self.host.request(p.SetMotion(v_m_s=V_M_S, phi_rad=0.0, omega_rad_s=0.0))
        self.t0_s = self.world.now_s()
        self.n_events = len(self.host.log.events)
        self.n_telemetry = len(self.host.log.telemetry)
        self._every = max(1, round(0.05 / self.world.cfg.plant_step_s))
        self._steps = 0
        self.world.step_hooks.append(self._watch)

    def _set_param(self, name: str, value: float) -> None:
        first = self.host.request(p.ParamInfoReq(index=0))
        assert isinstance(first, p.ParamInfo)
        for i in range(first.count):
            info = self.host.request(p.ParamInfoReq(index=i))
            assert isinstance(info, p.ParamInfo)
            if info.name == name:
                answer = self.host.request(p.ParamSet(index=i, value=value))
                assert isinstance(answer, p.ParamValue) and answer.value == value
                return
        raise AssertionError(f"no parameter {name}")

    def _watch(self) -> None:  # after every plant step
        self._steps += 1
        if self._steps % self._every:
            return
        plant = self.world.plant
        self.rec.t_s.append(self.world.now_s())
        self.rec.theta_rad.append(plant.theta.copy())
        self.rec.block1_xy.append(plant.pose[:2].copy())
        if native.collides(plant.theta):
            self.rec.collided = True

    def shape(self, deg: tuple[float, float, float]) -> None:
        self.host.request(p.SetShape(theta_rad=tuple(math.radians(v) for v in deg)))

    def events(self, code: p.EventCode) -> list[p.Event]:
        return [e for _, e in self.host.log.events[self.n_events:] if e.code == code]

    def states(self) -> set[int]:
        return {s.msg.state for s in self.host.log.telemetry[self.n_telemetry:] if s.t_s > self.t0_s + 0.2}

    def speeds_m_s(self) -> np.ndarray:
        """Block 1's speed over every SPEED_WINDOW_S window after a first window of acceleration."""
        t = np.array(self.rec.t_s)
        xy = np.array(self.rec.block1_xy)
        lag = max(1, round(SPEED_WINDOW_S / float(np.median(np.diff(t)))))
        v = np.hypot(*(xy[lag:] - xy[:-lag]).T) / (t[lag:] - t[:-lag])
        return v[t[:-lag] >= self.t0_s + SPEED_WINDOW_S]

    def path_error_m(self) -> float:
        """Largest distance of block 1's centre from the commanded rigid motion from the start."""
        worst = 0.0
        for t, xy in zip(self.rec.t_s, self.rec.block1_xy, strict=True):
            want = rigid_motion(self.pose0, V_M_S, 0.0, 0.0, t - self.t0_s)
            worst = max(worst, float(np.hypot(*(xy - want[:2]))))
        return worst

    def close(self) -> None:
        self.host.request(p.Stop())
        self.world.close()


def rmse_deg(theta_rad: np.ndarray, target_deg: tuple[float, float, float]) -> float:
    return float(np.sqrt(np.mean((np.degrees(theta_rad) - np.array(target_deg)) ** 2)))


def morph_on_the_move(target: tuple[float, float, float], *, avr: bool = False) -> MovingRobot:
    """From I moving at V: set ``target`` mid-motion, run until settled and on; checks what must hold."""
    robot = MovingRobot((0.0, 0.0, 0.0), avr=avr)
    try:
        robot.host.run(MOVE_BEFORE_S)
        settled = robot.host.settled_count
        robot.shape(target)
        robot.host.run(SETTLE_TIMEOUT_S, until=lambda: robot.host.settled_count > settled)
        assert robot.host.settled_count > settled, "the morph did not settle"
        at_settle = rmse_deg(robot.world.plant.theta, target)
        robot.host.run(MOVE_AFTER_S)
        final = rmse_deg(robot.world.plant.theta, target)
        speeds = robot.speeds_m_s()
        path = robot.path_error_m()
        print(f"morph I->{list(target)} at {V_M_S} m/s: rmse at settle {at_settle:.2f} deg, at end "
              f"{final:.2f} deg, block-1 speed {speeds.min():.4f}..{speeds.max():.4f} m/s, "
              f"path error {path:.4f} m")
        assert at_settle <= PAPER_RECONFIG_RMSE_DEG
        assert final <= PAPER_RECONFIG_RMSE_DEG
        assert np.all(np.abs(speeds - V_M_S) <= SPEED_TOLERANCE * V_M_S), "block 1 slowed or stopped"
        assert path <= PATH_TOLERANCE_M
        assert not robot.rec.collided
        assert robot.states() == {p.RobotState.LOCOMOTING}
        assert robot.events(p.EventCode.LOCOMOTION_ABORTED) == []
    finally:
        robot.close()
    return robot


def test_I_to_35_20_90_while_moving_at_0_04() -> None:
    robot = morph_on_the_move((35.0, 20.0, 90.0))
    # The hinges moved while block 1 kept going (not a stop, reconfigure, go).
    thetas = np.degrees(np.array(robot.rec.theta_rad))
    assert thetas[0, 2] < 5.0 and thetas[-1, 2] > 85.0


@require(simavr_available() and default_elf_path().exists(),
         "needs libhtetro_simavr.so and build/avr/firmware.elf (`make avr`)")
def test_the_avr_binary_morphs_while_moving() -> None:
    robot = morph_on_the_move((0.0, 0.0, 30.0), avr=True)
    thetas = np.degrees(np.array(robot.rec.theta_rad))
    assert thetas[0, 2] < 5.0 and thetas[-1, 2] > 28.0


def test_colliding_target_while_moving_is_refused_and_the_robot_keeps_moving() -> None:
    robot = MovingRobot((0.0, 0.0, 0.0))
    try:
        robot.host.run(MOVE_BEFORE_S)
        with pytest.raises(SimHostError, match=p.describe("NackReason", p.NackReason.COLLISION)):
            robot.shape((0.0, 180.0, 180.0))  # blocks 1 and 4 would overlap
        robot.host.run(MOVE_BEFORE_S)
        assert rmse_deg(robot.world.plant.theta, (0.0, 0.0, 0.0)) <= PAPER_RECONFIG_RMSE_DEG
        speeds = robot.speeds_m_s()
        assert np.all(np.abs(speeds - V_M_S) <= SPEED_TOLERANCE * V_M_S)
        assert robot.path_error_m() <= PATH_TOLERANCE_M
        assert robot.states() == {p.RobotState.LOCOMOTING}
    finally:
        robot.close()


def test_paper_colliding_path_while_moving_is_refused_between_cycles_and_the_shape_held() -> None:
    # From [45,45,180] the target [90,180,90] is clear but the straight line to it is not; the paper's
    # controller has no other path.
    start = (45.0, 45.0, 180.0)
    robot = MovingRobot(start, controller="paper")
    try:
        robot.host.run(MOVE_BEFORE_S)
        robot.shape((90.0, 180.0, 90.0))   # acked: the path is checked between cycles
        robot.host.run(MOVE_BEFORE_S)
        refused = robot.events(p.EventCode.SHAPE_REFUSED)
        assert [e.arg0 for e in refused] == [p.NackReason.COLLISION]
        assert rmse_deg(robot.world.plant.theta, start) <= PAPER_RECONFIG_RMSE_DEG
        speeds = robot.speeds_m_s()
        assert np.all(np.abs(speeds - V_M_S) <= SPEED_TOLERANCE * V_M_S)
        assert robot.states() == {p.RobotState.LOCOMOTING}
        assert not robot.rec.collided
    finally:
        robot.close()


def test_fast_plans_around_a_colliding_straight_line_while_moving() -> None:
    # From [60,165,75] the straight line to [15,165,0] collides; under the fast controller the path
    # through the corner [60,165,0] (hinge 3 first) is clear by 2.5 cm, and the robot reaches the
    # target on the move without any two blocks ever overlapping.
    start = (60.0, 165.0, 75.0)
    target = (15.0, 165.0, 0.0)
    robot = MovingRobot(start, controller="fast")
    try:
        robot.host.run(MOVE_BEFORE_S)
        settled = robot.host.settled_count
        robot.shape(target)
        robot.host.run(SETTLE_TIMEOUT_S, until=lambda: robot.host.settled_count > settled)
        assert robot.host.settled_count > settled, "the morph did not settle"
        assert robot.events(p.EventCode.SHAPE_REFUSED) == []
        assert robot.events(p.EventCode.LOCOMOTION_ABORTED) == []
        assert rmse_deg(robot.world.plant.theta, target) <= 1.0
        assert robot.states() == {p.RobotState.LOCOMOTING}
        assert not robot.rec.collided
    finally:
        robot.close()
