"""Runs a coverage plan through the :class:`htetro.Robot` API, closing the loop on a pluggable pose source.

Moves are followed by feedback on the host: every telemetry frame the executor takes block 1's pose from
its :class:`PoseSource`, and commands the rigid-body motion (``Robot.move``) that drives along the
planned segment, pulls the cross-track error back and holds the lattice heading. Shape changes go through
``Robot.reconfigure`` (the firmware checks and follows the straight line in angle space, ``simultaneous``
on), quarter turns are rotations about block 1 under the same feedback.

When the robot leaves its segment by more than ``deviation_m``, makes no progress, or a step is refused
(a nack, a fault), it stops and the planner plans what is left from where the robot is (with what it
believes it has covered), up to ``max_replans`` times.

Pose sources: :class:`OdometryPose` (the firmware's wheel odometry from telemetry, ``Robot.pose``),
:class:`FusedPose` (odometry corrected by an absolute fix source, e.g. the twin's :class:`TwinPoseSensor`
or a localisation system; fixes carry their own time, so latency is accounted for), :class:`TruthPose`
(the plant's truth, for measuring the planner apart from the localisation).
"""

from __future__ import annotations

import contextlib
import math
import threading
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from ..errors import FaultError, HtetroError, LinkTimeout, NackError, SettleTimeout
from .edges import squares_overlap
from .footprint import RobotGeometry
from .mapfile import FREE, OCCUPIED, OccupancyMap
from .planner import Plan, PlanError, Planner, Start, Step
from .zones import block_windows, footprint_overlaps

Pose = tuple[float, float, float]


def _wrap(a: float) -> float:
    return math.remainder(a, 2.0 * math.pi)


# ------------------------------------------------------------------------------------ pose sources


class PoseSource(Protocol):
    name: str

    def update(self, t_s: float, odom: Pose | None) -> None:
        """Called with every telemetry frame: the firmware's time and its odometry pose (or None)."""

    def pose(self) -> Pose | None:
        """Block 1's present pose in the map's world frame, or None when unknown."""


class OdometryPose:
    """The firmware's odometry (``Robot.pose``), set to the start pose with ``reset_pose`` first."""

    name = "odometry"

    def __init__(self) -> None:
        self._pose: Pose | None = None

    def update(self, t_s: float, odom: Pose | None) -> None:
        self._pose = odom

    def pose(self) -> Pose | None:
        return self._pose


class FixSource(Protocol):
    def latest(self, now_s: float) -> tuple[float, Pose] | None:
        """The newest absolute fix available at ``now_s``: (the time it was measured, pose)."""


class FusedPose:
    """Odometry corrected by absolute fixes: pose = C(odometry), C a rigid correction. Each new fix is
    compared with the corrected odometry *at the time the fix was measured* (looked up in a short
    history, so the fix's latency does not count as error) and a share ``gain`` of the difference goes
    into C: noise of single fixes is smoothed, odometry drift is taken out within a few fixes."""

    name = "fused"

    def __init__(self, fixes: FixSource, gain: float = 0.3, history_s: float = 3.0) -> None:
        self.fixes = fixes
        self.gain = gain
        self._hist: deque[tuple[float, Pose]] = deque()
        self._history_s = history_s
        self._corr = (0.0, 0.0, 0.0)  # dx, dy, dpsi: pose = R(dpsi) odom + (dx, dy)
        self._have_fix = False
        self._last_fix_t = -math.inf
        self._now: Pose | None = None

    def _apply(self, odom: Pose) -> Pose:
        dx, dy, dp = self._corr
        c, s = math.cos(dp), math.sin(dp)
        return (c * odom[0] - s * odom[1] + dx, s * odom[0] + c * odom[1] + dy, _wrap(odom[2] + dp))

    def update(self, t_s: float, odom: Pose | None) -> None:
        if odom is None:
            return
        self._hist.append((t_s, odom))
        while self._hist and self._hist[0][0] < t_s - self._history_s:
            self._hist.popleft()
        self._now = odom
        fix = self.fixes.latest(t_s)
        if fix is None or fix[0] <= self._last_fix_t:
            return
        self._last_fix_t = fix[0]
        then = min(self._hist, key=lambda h: abs(h[0] - fix[0]))[1]
        k = 1.0 if not self._have_fix else self.gain
        self._have_fix = True
        before = self._apply(then)
        # The heading share turns the correction about the robot (not the frame's origin, which would
        # swing a robot far from it sideways), then the position share moves it.
        dp = self._corr[2] + k * _wrap(fix[1][2] - before[2])
        c, s = math.cos(dp), math.sin(dp)
        dx = before[0] - (c * then[0] - s * then[1]) + k * (fix[1][0] - before[0])
        dy = before[1] - (s * then[0] + c * then[1]) + k * (fix[1][1] - before[1])
        self._corr = (dx, dy, dp)

    def pose(self) -> Pose | None:
        return None if self._now is None else self._apply(self._now)


class TwinPoseSensor:
    """An external localisation on the twin: the plant's true pose of block 1 sampled at ``rate_hz``, with
    Gaussian noise and delivered ``latency_s`` after it was measured (a seeded random stream)."""

    def __init__(self, world: Any, rate_hz: float = 5.0, noise_m: float = 0.01, noise_deg: float = 1.0,
                 latency_s: float = 0.1, seed: int = 0) -> None:
        self.world = world
        self.period_s = 1.0 / rate_hz
        self.noise_m = noise_m
        self.noise_rad = math.radians(noise_deg)
        self.latency_s = latency_s
        self._rng = np.random.default_rng(seed + 7919)
        self._next_s = 0.0
        self._readings: deque[tuple[float, Pose]] = deque(maxlen=64)
        self._lock = threading.Lock()
        world.step_hooks.append(self._on_step)

    def _on_step(self) -> None:
        t = self.world.now_s()
        if t + 1e-9 < self._next_s:
            return
        self._next_s = t + self.period_s
        x, y, h = self.world.plant.pose.tolist()
        n = self._rng.normal(0.0, 1.0, 3)
        with self._lock:
            self._readings.append((t, (x + n[0] * self.noise_m, y + n[1] * self.noise_m,
                                       _wrap(h + n[2] * self.noise_rad))))

    def latest(self, now_s: float) -> tuple[float, Pose] | None:
        with self._lock:
            for t, p in reversed(self._readings):
                if t + self.latency_s <= now_s:
                    return (t, p)
        return None


class TruthPose:
    """The plant's true pose (the twin only): for measuring the planner and executor apart from the
    localisation."""

    name = "truth"

    def __init__(self, world: Any) -> None:
        self.world = world

    def update(self, t_s: float, odom: Pose | None) -> None:
        pass

    def pose(self) -> Pose | None:
        x, y, h = self.world.plant.pose.tolist()
        return (x, y, h)


class TwinPacer:
    """Keeps the twin from running ahead of the host: the simulated clock does not pass the time the host
    last acted on a frame plus ``max_lag_s`` (the port's ``pace_limit``). A host starved of CPU on a loaded
    machine would otherwise see the robot drive on for seconds between its looks, which no real robot
    does; a real host's lag is a frame or two."""

    def __init__(self, world: Any, port: Any, max_lag_s: float = 0.15, in_call_s: float = 1.0) -> None:
        self.world = world
        self.max_lag_s = max_lag_s
        self.in_call_s = in_call_s
        self.active = False
        self.calls = 0  # robot calls in flight: they need robot time to be answered
        self._mark = 0.0
        port.pace_limit = self._limit

    def mark(self, t_s: float) -> None:
        """The host has acted on the robot's state as of robot time ``t_s`` (a telemetry frame's time;
        the world's own clock is only read in the sim thread)."""
        self._mark = max(self._mark, t_s)

    def _limit(self) -> float:
        if not self.active:
            return math.inf
        return self._mark + (self.in_call_s if self.calls else self.max_lag_s)

    @contextlib.contextmanager
    def call(self) -> Any:
        self.calls += 1
        try:
            yield
        finally:
            self.calls -= 1


# ------------------------------------------------------------------------------------ truth record


class TruthRecorder:
    """What the plant really did (the twin): block 1's pose and hinge angles, the covered cells (a free
    cell whose centre a block's square passed over) and the wall contacts (an occupied cell whose square
    overlaps a block's square by any amount, :func:`squares_overlap`), sampled every plant step."""

    def __init__(self, world: Any, occ: OccupancyMap, every_s: float = 0.1) -> None:
        self.world = world
        self.occ = occ
        self.rows: list[tuple[float, float, float, float, float, float, float]] = []
        self.covered = np.zeros((occ.height, occ.width), dtype=bool)
        self.touched = np.zeros((occ.height, occ.width), dtype=bool)
        self.contact_events = 0
        self.t0 = 0.0
        self._every_s = every_s
        self._next_row = 0.0
        self._last: tuple[float, ...] | None = None
        self._half = world.cfg.block_size_m / 2.0
        self._in_contact = False
        self.active = False
        world.step_hooks.append(self._on_step)

    def start(self) -> None:
        self.t0 = self.world.now_s()
        self.active = True
        self._next_row = self.t0

    def _on_step(self) -> None:
        if not self.active:
            return
        plant = self.world.plant
        t = self.world.now_s()
        x, y, h = plant.pose.tolist()
        th = plant.theta.tolist()
        if t + 1e-9 >= self._next_row:
            self._next_row += self._every_s
            self.rows.append((t - self.t0, x, y, h, *(math.degrees(v) for v in th)))  # type: ignore[arg-type]
        key = (x, y, h, *th)
        if self._last is not None and max(abs(a - b) for a, b in zip(key, self._last, strict=True)) < 0.002:
            return
        self._last = key
        cp = plant.chain()
        hit = self._stamp(cp.centres, cp.headings)
        if hit and not self._in_contact:
            self.contact_events += 1
        self._in_contact = hit

    def _stamp(self, centres: NDArray[np.float64], headings: NDArray[np.float64]) -> bool:
        occ = self.occ
        res = occ.resolution_m
        g = occ.world_to_grid_many(np.asarray(centres, dtype=np.float64))
        hd = np.asarray(headings) - occ.origin[2]
        half = self._half
        reach = half * math.sqrt(2.0)
        n = math.ceil(reach / res) + 1
        hit = False
        for (gx, gy), a in zip(g, hd, strict=True):
            ci, cj = int(gx // res), int(gy // res)
            i0, i1 = max(0, ci - n), min(occ.width, ci + n + 1)
            j0, j1 = max(0, cj - n), min(occ.height, cj + n + 1)
            if i0 >= i1 or j0 >= j1:
                continue
            xs = (np.arange(i0, i1) + 0.5) * res - gx
            ys = (np.arange(j0, j1) + 0.5) * res - gy
            dx, dy = np.meshgrid(xs, ys)
            c, s = math.cos(a), math.sin(a)
            inside = (np.abs(c * dx + s * dy) <= half) & (np.abs(-s * dx + c * dy) <= half)
            win = occ.state[j0:j1, i0:i1]
            self.covered[j0:j1, i0:i1] |= inside & (win == FREE)
            touch = squares_overlap(dx, dy, c, s, half, res / 2.0) & (win == OCCUPIED)
            if touch.any():
                self.touched[j0:j1, i0:i1] |= touch
                hit = True
        # Parts of a block off the map are outside any free cell: nothing to mark.
        return hit


# ------------------------------------------------------------------------------------------ executor


@dataclass
class ExecOptions:
    speed_m_s: float = 0.08
    turn_rate_rad_s: float = 0.12
    cross_gain: float = 1.5          # 1/s: cross-track error to sideways speed
    heading_gain: float = 1.5        # 1/s: heading error to turn rate
    arrive_m: float = 0.01           # a move ends within this of its end point
    arrive_rad: float = math.radians(0.7)
    deviation_m: float = 0.06        # off the segment by more than this: stop and re-plan
    stall_s: float = 8.0             # no progress for this long (robot time): stop and re-plan
    max_replans: int = 20
    reconfigure_timeout_s: float = 600.0  # robot (firmware) time


@dataclass
class RunResult:
    steps_done: int = 0
    replans: int = 0
    replan_reasons: list[str] = field(default_factory=list)
    shape_changes: int = 0
    rotations: int = 0
    path_length_m: float = 0.0
    time_s: float = 0.0
    believed_covered: NDArray[np.bool_] | None = None
    believed_rows: list[tuple[float, ...]] = field(default_factory=list)
    finished: bool = False
    error: str | None = None
    plans: list[dict[str, Any]] = field(default_factory=list)
    no_go_stops: int = 0


class _Deviation(Exception):
    def __init__(self, why: str) -> None:
        super().__init__(why)
        self.why = why


class Executor:
    """Runs plans on a connected robot; re-plans what is left when a step cannot be completed."""

    def __init__(self, robot: Any, planner: Planner, mode: str, pose_source: PoseSource,
                 options: ExecOptions | None = None,
                 progress: Callable[[dict[str, Any]], None] | None = None,
                 hold: Callable[[], contextlib.AbstractContextManager[Any]] | None = None,
                 on_frame: Callable[[float], None] | None = None,
                 in_call: Callable[[], contextlib.AbstractContextManager[Any]] | None = None,
                 forbidden: NDArray[np.bool_] | None = None,
                 observer: Callable[[Any], None] | None = None,
                 on_plan: Callable[[Plan], None] | None = None) -> None:
        # observer: every telemetry frame (a recording); on_plan: every plan, the first and re-plans
        self.observer = observer
        self.on_plan = on_plan
        # forbidden: no-go cells (zones.py): the run stops and re-plans when a block is believed over one
        self.forbidden = forbidden if forbidden is not None and forbidden.any() else None
        self._was_over_no_go = False
        # on_frame: called whenever the executor acts (a frame handled, a command sent) -- the twin's pacer
        self.on_frame = on_frame
        self.robot = robot if on_frame is None else _Marking(robot, on_frame,
                                                             in_call or contextlib.nullcontext)
        # Around planning: the twin's simulated time stands still meanwhile (a real robot just waits).
        self.hold = hold or contextlib.nullcontext
        self.planner = planner
        self.mode = mode
        self.pose_source = pose_source
        self.o = options or ExecOptions()
        self.progress = progress
        self.occ = planner.map
        self.geometry: RobotGeometry = planner.geometry
        self.result = RunResult(believed_covered=np.zeros((self.occ.height, self.occ.width), dtype=bool))
        self._t0: float | None = None
        self._t_now = 0.0
        self._last_pose: Pose | None = None
        self._theta_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self._plan: Plan | None = None
        self._target_cells = 1
        self._last_cmd: tuple[float, float, float, float] | None = None

    # ---- telemetry and belief ----
    def _tick(self, t: Any) -> Pose | None:
        if self.on_frame is not None:
            self.on_frame(t.time_s)
        if self.observer is not None:
            self.observer(t)
        if self._t0 is None:
            self._t0 = t.time_s
        self._t_now = t.time_s
        self._theta_deg = tuple(t.theta_deg)  # type: ignore[assignment]
        self.pose_source.update(t.time_s, t.pose)
        pose = self.pose_source.pose()
        if pose is not None:
            if self._last_pose is not None:
                last = self._last_pose
                self.result.path_length_m += math.hypot(pose[0] - last[0], pose[1] - last[1])
            self._last_pose = pose
            self.result.believed_rows.append((t.time_s - self._t0, *pose, *self._theta_deg))
            self._believe(pose)
        return pose

    def _believe(self, pose: Pose) -> None:
        assert self.result.believed_covered is not None
        blocks = self.geometry.blocks(self._theta_deg, pose[2])
        blocks[:, 0] += pose[0]
        blocks[:, 1] += pose[1]
        half = self.geometry.block_size_m / 2.0
        for w in block_windows(self.occ, blocks, half):
            c, s = math.cos(w.angle_rad), math.sin(w.angle_rad)
            inside = (np.abs(c * w.dx + s * w.dy) <= half) & (np.abs(-s * w.dx + c * w.dy) <= half)
            self.result.believed_covered[w.rows, w.cols] |= inside & self.occ.free[w.rows, w.cols]

    def _report_progress(self, step_i: int, n_steps: int) -> None:
        if self.progress is None or self._plan is None:
            return
        assert self.result.believed_covered is not None
        cov = int((self.result.believed_covered & self._plan.reachable_any).sum())
        self.progress({"fraction": cov / max(1, self._target_cells), "step": step_i, "steps": n_steps,
                       "t_s": self._t_now - (self._t0 or 0.0), "replans": self.result.replans})

    # ---- running ----
    def run(self, start: Start) -> RunResult:
        r = self.result
        t = self.robot.status()
        self._tick(t)
        cur = start
        while True:
            try:
                with self.hold():
                    plan = self.planner.plan(cur, self.mode, covered=r.believed_covered,
                                             escape=r.replans > 0)
            except PlanError as exc:
                r.error = f"re-planning failed: {exc}" if r.replans else str(exc)
                break
            self._plan = plan
            self._target_cells = max(1, int(plan.reachable_any.sum()))
            r.plans.append(plan.summary())
            if self.on_plan is not None:
                self.on_plan(plan)
            try:
                self._run_steps(plan.steps)
                r.finished = True
                break
            except _Deviation as dev:
                with contextlib.suppress(HtetroError):
                    self.robot.stop()
                if r.replans >= self.o.max_replans:
                    r.error = f"gave up after {r.replans} re-plans (last: {dev.why})"
                    break
                r.replans += 1
                r.replan_reasons.append(dev.why)
                if not self._recover():
                    r.error = f"the robot stays in FAULT after: {dev.why}"
                    break
                pose = self._settle_pose()
                if pose is None:
                    r.error = "no pose to re-plan from"
                    break
                cur = Start(pose[0], pose[1], pose[2], _rounded(self._theta_deg))
        with contextlib.suppress(HtetroError):
            self.robot.stop()
        r.time_s = self._t_now - (self._t0 or self._t_now)
        return r

    def _recover(self) -> bool:
        """Out of FAULT/ESTOP (clear) after a deviation; False when the fault persists."""
        for _ in range(3):
            try:
                t = self.robot.status()
            except HtetroError:
                continue
            self._tick(t)
            if t.state not in ("FAULT", "ESTOP"):
                return True
            with contextlib.suppress(HtetroError):
                self.robot.clear()
        try:
            return bool(self.robot.status().state not in ("FAULT", "ESTOP"))
        except HtetroError:
            return False

    def _settle_pose(self) -> Pose | None:
        pose = None
        for _ in range(3):  # a few frames after the stop
            pose = self._tick(self.robot.status())
        return pose

    def _run_steps(self, steps: list[Step]) -> None:
        prev: tuple[float, float] | None = None
        for k, st in enumerate(steps):
            self._report_progress(k, len(steps))
            if st.kind == "move":
                self._move(st, prev)
            elif st.kind == "rotate":
                self._rotate(st)
                self.result.rotations += 1
            elif st.kind == "reconfigure":
                self._reconfigure(st)
                self.result.shape_changes += 1
            self.result.steps_done += 1
            prev = (st.x_m, st.y_m)
        self._report_progress(len(steps), len(steps))

    def _poses(self) -> Iterator[tuple[Any, Pose]]:
        """Each fresh frame with the pose it gives (frames without a pose are passed over); a robot
        that faults or is e-stopped ends the step as a deviation."""
        for t in self._frames():
            p = self._tick(t)
            if t.state in ("FAULT", "ESTOP"):
                raise _Deviation(f"robot in {t.state}: {', '.join(t.faults)}")
            if p is not None and self.forbidden is not None:
                # entering is what stops the run; a re-plan that starts over one may drive out of it
                over, was = self._over_no_go(p), self._was_over_no_go
                self._was_over_no_go = over
                if over and not was:
                    self.result.no_go_stops += 1
                    raise _Deviation(f"a block over a no-go zone at ({p[0]:.2f}, {p[1]:.2f})")
            if p is not None:
                yield t, p

    def _over_no_go(self, pose: Pose) -> bool:
        assert self.forbidden is not None
        blocks = self.geometry.blocks(self._theta_deg, pose[2])
        blocks[:, 0] += pose[0]
        blocks[:, 1] += pose[1]
        return footprint_overlaps(self.occ, self.forbidden, blocks, self.geometry.block_size_m / 2.0)

    def _frames(self) -> Any:
        """Telemetry frames, skipping any that a newer one has overtaken (acting on a stale pose when the
        host falls behind is what makes a robot overshoot)."""
        for t in self.robot.telemetry(timeout=5.0):
            latest = self.robot.latest()
            if latest is not None and latest.time_s > t.time_s:
                continue
            yield t

    def _move(self, st: Step, prev: tuple[float, float] | None) -> None:
        o = self.o
        pose = self._last_pose
        if pose is None:
            raise _Deviation("no pose")
        x0, y0 = prev if prev is not None else (pose[0], pose[1])
        x1, y1 = st.x_m, st.y_m
        seg = math.hypot(x1 - x0, y1 - y0)
        if seg < 1e-6:
            ux, uy = 0.0, 0.0
        else:
            ux, uy = (x1 - x0) / seg, (y1 - y0) / seg
        best_s = -math.inf
        best_t = self._t_now
        try:
            for t, p in self._poses():
                ex, ey = p[0] - x0, p[1] - y0
                s = ex * ux + ey * uy
                cross = -ex * uy + ey * ux
                to_end = math.hypot(x1 - p[0], y1 - p[1])
                if to_end <= o.arrive_m or (seg > 0 and s >= seg and abs(cross) < o.arrive_m * 2):
                    return
                if abs(cross) > o.deviation_m and seg > 0:
                    raise _Deviation(f"{abs(cross) * 100:.1f} cm off the segment to ({x1:.2f}, {y1:.2f})")
                if s > best_s + 0.002:
                    best_s, best_t = s, t.time_s
                elif t.time_s - best_t > o.stall_s:
                    raise _Deviation(f"no progress for {o.stall_s:g} s towards ({x1:.2f}, {y1:.2f})")
                # along the segment (slowing down near its end), back onto it across, heading held
                if seg > 0:
                    along = max(0.0, min(o.speed_m_s, 0.8 * (seg - s) + 0.01))
                    vx = along * ux + o.cross_gain * (-cross) * (-uy)
                    vy = along * uy + o.cross_gain * (-cross) * ux
                else:
                    vx, vy = (x1 - p[0]) * 1.0, (y1 - p[1]) * 1.0
                if s > seg:  # overshoot: straight to the end point
                    vx, vy = (x1 - p[0]) * 1.0, (y1 - p[1]) * 1.0
                v = math.hypot(vx, vy)
                if v > o.speed_m_s:
                    vx, vy, v = vx * o.speed_m_s / v, vy * o.speed_m_s / v, o.speed_m_s
                omega = _clip(o.heading_gain * _wrap(st.heading_rad - p[2]), o.turn_rate_rad_s)
                phi = math.atan2(vy, vx) - p[2]
                self._command(v, phi, omega)
        finally:
            self._stop()

    def _rotate(self, st: Step) -> None:
        o = self.o
        pose = self._last_pose
        if pose is None:
            raise _Deviation("no pose")
        hx, hy = st.x_m, st.y_m
        best_e = math.inf
        best_t = self._t_now
        try:
            for t, p in self._poses():
                err = _wrap(st.heading_rad - p[2])
                if abs(err) <= o.arrive_rad:
                    return
                off = math.hypot(p[0] - hx, p[1] - hy)
                if off > o.deviation_m:
                    raise _Deviation(f"block 1 moved {off * 100:.1f} cm while turning")
                if abs(err) < best_e - 1e-3:
                    best_e, best_t = abs(err), t.time_s
                elif t.time_s - best_t > o.stall_s:
                    raise _Deviation("no progress turning")
                omega = _clip(1.2 * err, o.turn_rate_rad_s)
                if abs(omega) < 0.02:
                    omega = math.copysign(0.02, err)
                vx, vy = (hx - p[0]) * 1.0, (hy - p[1]) * 1.0
                v = min(math.hypot(vx, vy), 0.03)
                phi = math.atan2(vy, vx) - p[2] if v > 0 else 0.0
                self._command(v, phi, omega)
        finally:
            self._stop()

    def _reconfigure(self, st: Step) -> None:
        try:
            self.robot.reconfigure(list(st.shape_deg), wait=True, timeout=self.o.reconfigure_timeout_s,
                                   progress=self._tick)
        except NackError as exc:
            self.planner.ban(self._theta_deg, st.shape_deg)
            raise _Deviation(f"shape {list(st.shape_deg)} refused: {exc}") from exc
        except (FaultError, SettleTimeout) as exc:
            with contextlib.suppress(HtetroError):
                self.robot.clear()
            raise _Deviation(f"shape {list(st.shape_deg)} not reached: {exc}") from exc
        except HtetroError as exc:
            raise _Deviation(f"shape {list(st.shape_deg)} not acknowledged: {exc}") from exc
        self._tick(self.robot.status())

    def _command(self, v: float, phi: float, omega: float) -> None:
        # A new motion only when it differs from the last one sent (or that one is getting old): each
        # is a request the firmware acknowledges, and the link's round trip is the loop's lag.
        vx, vy = v * math.cos(phi), v * math.sin(phi)
        last = self._last_cmd
        if last is not None:
            lvx, lvy, lom, lt = last
            if (math.hypot(vx - lvx, vy - lvy) < 0.002 and abs(omega - lom) < 0.004
                    and self._t_now - lt < 0.5):
                return
        self._last_cmd = (vx, vy, omega, self._t_now)
        try:
            try:
                self.robot.move(v, _wrap(phi), omega)
            except LinkTimeout:
                self.robot.move(v, _wrap(phi), omega)  # once more: the link recovers from a lost frame
        except NackError as exc:
            t = self.robot.latest()
            faults = f" ({t.state}: {', '.join(t.faults)})" if t is not None and t.faults else ""
            raise _Deviation(f"motion refused: {exc}{faults}") from exc
        except HtetroError as exc:  # e.g. a link timeout: stop, look again, re-plan
            raise _Deviation(f"motion not acknowledged: {exc}") from exc

    def _stop(self) -> None:
        self._last_cmd = None
        with contextlib.suppress(HtetroError):
            self.robot.stop()


class _Marking:
    """The robot, with a call to ``mark`` before every command, which runs inside ``in_call`` (waiting on
    the robot is acting on it, and its answer needs robot time)."""

    def __init__(self, robot: Any, mark: Callable[[float], None],
                 in_call: Callable[[], contextlib.AbstractContextManager[Any]]) -> None:
        self._robot = robot
        self._mark = mark
        self._in_call = in_call

    def __getattr__(self, name: str) -> Any:
        attr = getattr(self._robot, name)
        if not callable(attr):
            return attr
        mark = self._mark
        robot = self._robot
        in_call = self._in_call

        def call(*args: Any, **kw: Any) -> Any:
            t = robot.latest()
            if t is not None:
                mark(t.time_s)
            with in_call():
                return attr(*args, **kw)

        return call


def _clip(v: float, lim: float) -> float:
    return max(-lim, min(lim, v))


def _rounded(theta_deg: tuple[float, ...]) -> tuple[float, float, float]:
    return tuple(round(float(a), 1) for a in theta_deg)  # type: ignore[return-value]

