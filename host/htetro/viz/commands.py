"""Commands from a view (a Foxglove panel, the dashboard's buttons) carried out through ``Robot``.

A command is a JSON object; ``command`` names it:

    {"command": "shape", "angles_deg": [35, 20, 90]}     # returns once the firmware accepted it
    {"command": "move", "v": 0.045, "phi": -0.785, "omega": 0, "duration_s": 10}   # duration optional
    {"command": "stop"}  {"command": "estop"}  {"command": "clear"}
    {"command": "reset_pose", "x": 0, "y": 0, "heading": 0}

The checks are the ``Robot`` API's and the firmware's (finite numbers, range, self-collision of the
target and of the path to it): a refused command raises :class:`CommandRefused` with the reason,
and changes nothing on the robot.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Mapping
from typing import Any

from ..errors import HtetroError

COMMANDS = ("shape", "move", "stop", "estop", "clear", "reset_pose")


class CommandRefused(Exception):
    """The command was malformed or the robot refused it; nothing was changed."""


def _number(req: Mapping[str, Any], key: str, default: float | None = None) -> float:
    value = req.get(key, default)
    if value is None:
        raise CommandRefused(f"'{req.get('command')}' needs '{key}' (a number)")
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise CommandRefused(f"'{key}' must be a number, got {value!r}")
    try:
        number = float(value)
    except OverflowError:  # an integer past float range
        raise CommandRefused(f"'{key}' is too large: {value!r}") from None
    if not math.isfinite(number):
        raise CommandRefused(f"'{key}' must be a finite number, got {value!r}")
    return number


class Commands:
    """Runs view commands on ``robot``. ``on_done(request, result_or_error)`` is told of each one
    (the views log them as events). Safe to call from several threads."""

    def __init__(self, robot: Any, on_done: Callable[[Mapping[str, Any], str], None] | None = None) -> None:
        self.robot = robot
        self.on_done = on_done
        self._timer: threading.Timer | None = None
        self._lock = threading.Lock()

    def run(self, request: Any) -> dict[str, Any]:
        """Carry out one command; returns ``{"ok": True, "command": ..., ...}`` or raises
        :class:`CommandRefused`."""
        try:
            result = self._run(request)
        except CommandRefused as exc:
            self._tell(request, f"refused: {exc}")
            raise
        self._tell(request, "ok")
        return result

    def _tell(self, request: Any, outcome: str) -> None:
        if self.on_done is not None and isinstance(request, Mapping):
            self.on_done(request, outcome)

    def _run(self, req: Any) -> dict[str, Any]:
        if not isinstance(req, Mapping):
            raise CommandRefused(f"a command is a JSON object with a 'command' field, got {req!r}")
        name = req.get("command")
        if name not in COMMANDS:
            raise CommandRefused(f"unknown command {name!r}: one of {', '.join(COMMANDS)}")
        try:
            return {"ok": True, "command": name, **self._dispatch(str(name), req)}
        except HtetroError as exc:
            raise CommandRefused(str(exc)) from exc

    def _dispatch(self, name: str, req: Mapping[str, Any]) -> dict[str, Any]:
        robot = self.robot
        if name == "shape":
            angles = req.get("angles_deg")
            if not isinstance(angles, list | tuple) or len(angles) != 3:
                raise CommandRefused(
                    f"'shape' needs 'angles_deg': three hinge angles in degrees, got {angles!r}")
            values = [_number({"a": a}, "a") for a in angles]
            self._cancel_timer()
            robot.reconfigure(values, wait=False)
            return {"angles_deg": values}
        if name == "move":
            v, phi, omega = (_number(req, k) for k in ("v", "phi", "omega"))
            duration = req.get("duration_s")
            if duration is not None:
                duration = _number(req, "duration_s")
                if duration < 0:
                    raise CommandRefused(f"'duration_s' must not be negative, got {duration:g}")
            self._cancel_timer()
            robot.move(v, phi, omega)
            if duration is not None:
                self._stop_after(duration)
            return {"v": v, "phi": phi, "omega": omega, "duration_s": duration}
        if name == "reset_pose":
            x, y, heading = (_number(req, k, 0.0) for k in ("x", "y", "heading"))
            robot.reset_pose(x, y, heading)
            return {"pose": [x, y, heading]}
        # stop, estop, clear: a timed move ends here too
        self._cancel_timer()
        getattr(robot, name)()
        return {}

    def _stop_after(self, duration_s: float) -> None:
        def stop() -> None:
            try:
                self.robot.stop()
                self._tell({"command": "stop", "after": "move duration"}, "ok")
            except HtetroError as exc:
                self._tell({"command": "stop", "after": "move duration"}, f"refused: {exc}")

        with self._lock:
            self._timer = threading.Timer(duration_s, stop)
            self._timer.daemon = True
            self._timer.start()

    def _cancel_timer(self) -> None:
        with self._lock:
            if self._timer is not None:
                self._timer.cancel()
                self._timer = None

    def close(self) -> None:
        self._cancel_timer()
