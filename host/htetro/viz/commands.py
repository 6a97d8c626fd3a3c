"""Commands from a view (a Foxglove panel, the dashboard's buttons) carried out through ``Robot``.

A command is a JSON object; ``command`` names it:

    {"command": "shape", "angles_deg": [35, 20, 90]}     # returns once the firmware accepted it
    {"command": "move", "v": 0.045, "phi": -0.785, "omega": 0, "duration_s": 10}   # 0 < s <= 600, optional
    {"command": "stop"}  {"command": "estop"}  {"command": "clear"}
    {"command": "reset_pose", "x": 0, "y": 0, "heading": 0}

The checks are the ``Robot`` API's and the firmware's (finite numbers, range, self-collision of the
target and of the path to it): a refused command raises :class:`CommandRefused` with the reason,
and changes nothing on the robot.
"""

from __future__ import annotations

import logging
import math
import queue
import threading
from collections.abc import Callable, Mapping
from typing import Any

from ..errors import HtetroError

COMMANDS = ("shape", "move", "stop", "estop", "clear", "reset_pose")
URGENT = ("stop", "estop")
MAX_MOVE_S = 600.0  # a view's timed move; a longer one is refused, not truncated

_log = logging.getLogger("htetro.viz")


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
    (the views log them as events). Safe to call from several threads.

    A timed move ends ``duration_s`` after it was accepted unless a later move, stop or e-stop
    replaced it first (a shape does not: the robot morphs on the move, and the move still ends on
    time). Each accepted move, stop and e-stop starts a new *motion* (a generation number), and a
    timer stops only the motion it belongs to. Moves and shapes are sent one at a time
    (``_motion_lock``); stop and e-stop never take that lock, so they never wait behind one: they
    end the present motion and go straight to the robot. A move or shape whose send overlapped a
    stop or e-stop is followed by that stop or e-stop again once its send returns, so the link's
    order of the two cannot leave the robot moving.

    The firmware is told the duration and ends the move itself, host or no host; the timer is the
    host's backstop for the move's end and what tells the view; a move is limited to MAX_MOVE_S.
    """

    def __init__(self, robot: Any, on_done: Callable[[Mapping[str, Any], str], None] | None = None, *,
                 read_only: bool = False) -> None:
        self.robot = robot
        self.on_done = on_done
        self.read_only = read_only
        self.error: BaseException | None = None  # the last unexpected failure (also logged)
        self._state = threading.Lock()  # guards the fields below; never held across a robot call
        self._motion = 0  # generation of the present motion
        self._urgent = "stop"  # the last urgent command, to repeat after a send that overlapped it
        self._timer: threading.Timer | None = None
        self._motion_lock = threading.Lock()  # one motion command on its way at a time
        self._closed = False

    def run(self, request: Any) -> dict[str, Any]:
        """Carry out one command; returns ``{"ok": True, "command": ..., ...}`` or raises
        :class:`CommandRefused`. An unexpected error (a bug, not a refusal) is told and logged,
        then raised."""
        try:
            result = self._run(request)
        except CommandRefused as exc:
            self._tell(request, f"refused: {exc}")
            raise
        except Exception as exc:
            self._failed(request, exc)
            raise
        self._tell(request, "ok")
        return result

    def _tell(self, request: Any, outcome: str) -> None:
        if self.on_done is not None and isinstance(request, Mapping):
            try:
                self.on_done(request, outcome)
            except Exception:  # a view's log that fails must not hide the outcome
                _log.exception("telling the outcome of %r failed", request)

    def _failed(self, request: Any, exc: BaseException) -> None:
        self.error = exc
        _log.error("view command %r failed: %s", request, exc, exc_info=exc)
        self._tell(request, f"failed: {type(exc).__name__}: {exc}")

    def _run(self, req: Any) -> dict[str, Any]:
        if not isinstance(req, Mapping):
            raise CommandRefused(f"a command is a JSON object with a 'command' field, got {req!r}")
        name = req.get("command")
        if name not in COMMANDS:
            raise CommandRefused(f"unknown command {name!r}: one of {', '.join(COMMANDS)}")
        if self.read_only:
            raise CommandRefused(f"'{name}' refused: this view is read-only")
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
            self._motion_command(lambda: robot.reconfigure(values, wait=False), is_move=False)
            return {"angles_deg": values}
        if name == "move":
            v, phi, omega = (_number(req, k) for k in ("v", "phi", "omega"))
            duration = None if req.get("duration_s") is None else _duration(req)
            # The firmware times the move itself (it ends even if this host dies); the timer here
            # is the backstop that also tells the view the move ended.
            self._motion_command(lambda: robot.move(v, phi, omega, duration, wait=False), duration)
            return {"v": v, "phi": phi, "omega": omega, "duration_s": duration}
        if name == "reset_pose":
            x, y, heading = (_number(req, k, 0.0) for k in ("x", "y", "heading"))
            robot.reset_pose(x, y, heading)
            return {"pose": [x, y, heading]}
        if name in URGENT:  # never behind a motion command: it ends the present motion at once
            self._new_motion(urgent=name)
        getattr(robot, name)()
        return {}

    # ---------------------------------------------------------------------------------- motion

    def _new_motion(self, urgent: str | None = None) -> int:
        """Start a new motion (the timer of the last one is cancelled); its generation."""
        with self._state:
            self._motion += 1
            if urgent is not None:
                self._urgent = urgent
            if self._timer is not None:
                self._timer.cancel()
                self._timer = None
            return self._motion

    def _motion_command(self, send: Callable[[], Any], duration_s: float | None = None, *,
                        is_move: bool = True) -> None:
        """Send a move (it replaces the present motion and its timer, if it is accepted) or a shape
        (``is_move=False``: the robot morphs on the move, so a timed move's timer runs on)."""
        with self._motion_lock:
            with self._state:
                before = self._motion
            send()  # refused: raises, and the present motion (and its timer) is untouched
            with self._state:
                overlapped = self._motion != before  # a stop or e-stop came during the send
                urgent = self._urgent
            if not overlapped and is_move:
                self._start_motion(duration_s)
        if overlapped:  # the link may have carried the stop first: make sure it is the last word
            getattr(self.robot, urgent)()

    def _start_motion(self, duration_s: float | None) -> None:
        motion = self._new_motion()
        if duration_s is None:
            return
        with self._state:
            if self._motion != motion or self._closed:
                return
            self._timer = threading.Timer(duration_s, self._timed_stop, args=(motion,))
            self._timer.name = "htetro-view-move-timer"
            self._timer.daemon = True
            self._timer.start()

    def _timed_stop(self, motion: int) -> None:
        after = {"command": "stop", "after": "move duration"}
        try:
            with self._motion_lock:
                with self._state:
                    if self._motion != motion:
                        return  # replaced by a later command meanwhile
                    self._motion += 1
                    self._timer = None
                self.robot.stop()
            self._tell(after, "ok")
        except HtetroError as exc:
            self._tell(after, f"refused: {exc}")
        except Exception as exc:
            self._failed(after, exc)

    def close(self) -> None:
        with self._state:
            self._closed = True
        self._new_motion()


def _duration(req: Mapping[str, Any]) -> float:
    duration = _number(req, "duration_s")
    if not 0 < duration <= MAX_MOVE_S:
        raise CommandRefused(f"'duration_s' must be more than 0 and at most {MAX_MOVE_S:g} s, "
                             f"got {req.get('duration_s')!r}")
    return duration


class CommandQueue:
    """Commands that arrive as messages (a Foxglove client channel, MQTT), run in order on a worker
    thread, with stop and e-stop beside the queue:

    - at most ``depth`` commands wait; the next are refused (``refused`` is told once per burst,
      so a flood of refusals cannot flood the sender too);
    - a stop or e-stop discards what is queued (a stop means stop, not "stop, then the moves queued
      before it") and runs at once on its own thread, repeats coalesced (an e-stop first);
    - a command's refusal or failure is told (``refused``) and the worker goes on with the next;
      if the worker itself ever ends, :meth:`submit` refuses instead of queueing commands that
      would never run.

    ``refused(why, told)`` and ``note(text)`` are the sender's channels for problems and for news;
    ``told`` is True for a command's own refusal or failure, which ``commands.on_done`` was told of
    already.
    """

    def __init__(self, commands: Commands, refused: Callable[[str, bool], None],
                 note: Callable[[str], None] | None = None, depth: int = 64,
                 name: str = "htetro-commands") -> None:
        self.commands = commands
        self.depth = depth
        self._refused = refused
        self._note = note or (lambda text: None)
        self._queue: queue.Queue[tuple[int, Any]] = queue.Queue(maxsize=depth)
        self._epoch = 0  # bumped by every stop and e-stop: what was queued before is discarded
        self._epoch_lock = threading.Lock()
        self._overflow = 0  # commands refused since the queue filled
        self._urgent = threading.Condition()
        self._urgent_pending: set[str] = set()
        self._closed = threading.Event()
        self.worker_error: BaseException | None = None
        self._worker = threading.Thread(target=self._guarded, args=(self._work,), name=name, daemon=True)
        self._urgent_worker = threading.Thread(target=self._guarded, args=(self._work_urgent,),
                                               name=f"{name}-urgent", daemon=True)
        self._worker.start()
        self._urgent_worker.start()

    def submit(self, request: Any) -> None:
        name = request.get("command") if isinstance(request, Mapping) else None
        if name in URGENT:
            self.discard(str(name))
            with self._urgent:
                self._urgent_pending.add(str(name))  # a stop already waiting covers another
                self._urgent.notify()
            return
        if not self._worker.is_alive():
            self._refused(f"the command worker has stopped ({self.worker_error!r}): command not run", False)
            return
        with self._epoch_lock:
            try:
                self._queue.put_nowait((self._epoch, request))
            except queue.Full:
                self._overflow += 1
                first = self._overflow == 1
            else:
                self._tell_overflow()
                return
        if first:
            self._refused(f"{self.depth} commands are waiting already: {name!r} and the commands after it "
                          "are refused until the queue has room", False)

    def discard(self, why: str) -> int:
        """Drop what is queued (a stop or e-stop arrived); how many were dropped."""
        with self._epoch_lock:
            self._epoch += 1
            n = 0
            while True:
                try:
                    self._queue.get_nowait()
                except queue.Empty:
                    break
                n += 1
            self._tell_overflow()
        if n:
            self._note(f"{why}: {n} queued commands discarded")
        return n

    def _tell_overflow(self) -> None:
        n, self._overflow = self._overflow, 0
        if n:
            self._note(f"{n} commands refused: the queue was full")

    def _guarded(self, work: Callable[[], None]) -> None:
        try:
            work()
        except BaseException as exc:
            self.worker_error = exc
            _log.critical("a command worker stopped: %r", exc, exc_info=exc)
            try:
                self._refused(f"the command worker stopped ({exc!r}): commands are refused from now on",
                              False)
            except Exception:
                _log.exception("telling that the command worker stopped failed")

    def _work(self) -> None:
        while not self._closed.is_set():
            try:
                epoch, request = self._queue.get(timeout=0.2)
            except queue.Empty:
                continue
            with self._epoch_lock:
                stale = epoch != self._epoch
            if not stale:  # dequeued before a stop came: discarded all the same
                self.run(request)

    def _work_urgent(self) -> None:
        while True:
            with self._urgent:
                self._urgent.wait_for(lambda: bool(self._urgent_pending) or self._closed.is_set())
                if self._closed.is_set():
                    return
                name = "estop" if "estop" in self._urgent_pending else "stop"
                self._urgent_pending.discard(name)
            self.run({"command": name})

    def run(self, request: Any) -> None:
        """Run one command now; its refusal or failure goes to ``refused`` (never lost, never fatal
        to the worker)."""
        try:
            self.commands.run(request)
        except CommandRefused as exc:
            self._refused(str(exc), True)
        except Exception as exc:  # a bug or a dead port: Commands logged it; the next command runs
            self._refused(f"{type(exc).__name__}: {exc}", True)

    def close(self) -> None:
        self._closed.set()
        with self._urgent:
            self._urgent.notify_all()
