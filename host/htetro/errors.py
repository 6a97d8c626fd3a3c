"""Exceptions raised by :class:`htetro.Robot` and the CLI. All derive from :class:`HtetroError`.

A refusal by the firmware raises a :class:`NackError` subclass that carries the firmware's numbered
reason (``reason``, a :class:`htetro._protocol.NackReason`) and its sentence from the protocol definition.
"""

from __future__ import annotations

from . import _protocol as p


class HtetroError(Exception):
    """Base of every error of the htetro package."""


class PortError(HtetroError):
    """The serial port (or URL) could not be opened, or went away."""


class LinkTimeout(HtetroError, TimeoutError):
    """The firmware did not answer in time (after the retransmissions)."""


class ProtocolMismatch(HtetroError):
    """Host and firmware were built from different protocol definitions."""

    def __init__(self, host_hash: int, firmware_hash: int) -> None:
        super().__init__(
            f"protocol mismatch: this host speaks protocol {host_hash:08x}, the firmware "
            f"{firmware_hash:08x}; update the host package or flash matching firmware"
        )
        self.host_hash = host_hash
        self.firmware_hash = firmware_hash


class FaultError(HtetroError):
    """The robot is in FAULT or ESTOP (or entered it while we waited)."""

    def __init__(self, state: str, faults: list[str]) -> None:
        what = ", ".join(faults) if faults else "no fault bit set"
        super().__init__(f"robot in {state}: {what} (run 'clear' once the cause is fixed)")
        self.state = state
        self.faults = faults


class NackError(HtetroError):
    """The firmware refused a command; it had no effect."""

    def __init__(self, command: str, reason: int, detail: int = 0) -> None:
        self.command = command
        self.reason_code = int(reason)
        try:
            self.reason: p.NackReason | None = p.NackReason(reason)
            name = self.reason.name
        except ValueError:
            self.reason = None
            name = f"reason {reason}"
        self.detail = detail
        text = p.describe("NackReason", reason) or "no description"
        super().__init__(f"{command} refused: {name} ({text})")


class RequestAborted(HtetroError):
    """The request was abandoned before its answer came, because an e-stop went out ahead of it.
    The firmware may or may not have run it; the robot is in ESTOP either way."""


class AbortedNack(NackError, RequestAborted):
    """``htetro daemon`` abandoned the command for another client's e-stop (nack ABORTED)."""


class OutOfRangeError(NackError):
    """An angle, rate or parameter value outside its limits."""


class CollisionError(NackError):
    """The target shape, or the path to it, makes blocks overlap."""


class BusyError(NackError):
    """Not possible in the robot's present state."""


class FaultedError(NackError):
    """The robot is in FAULT or ESTOP: clear it first."""


class NoSuchParameter(NackError, KeyError):
    """Unknown parameter."""

    def __str__(self) -> str:  # KeyError would quote the message
        return Exception.__str__(self)


class StorageError(NackError):
    """The EEPROM parameter image failed its check."""


_BY_REASON: dict[int, type[NackError]] = {
    p.NackReason.NOT_FINITE: OutOfRangeError,
    p.NackReason.OUT_OF_RANGE: OutOfRangeError,
    p.NackReason.COLLISION: CollisionError,
    p.NackReason.BUSY: BusyError,
    p.NackReason.FAULTED: FaultedError,
    p.NackReason.NO_SUCH_ITEM: NoSuchParameter,
    p.NackReason.STORAGE_CORRUPT: StorageError,
    p.NackReason.ABORTED: AbortedNack,
}


def nack_error(command: str, reason: int, detail: int = 0) -> NackError:
    """The most specific exception for a nack reason."""
    return _BY_REASON.get(int(reason), NackError)(command, reason, detail)


class InvalidArgument(HtetroError, ValueError):
    """A bad value given by the caller, refused before anything was sent."""


class SettleTimeout(HtetroError, TimeoutError):
    """The robot did not reach the target shape in the time allowed (it keeps trying)."""


class UnexpectedReply(HtetroError):
    """The firmware answered a request with a reply of another kind (a firmware or link bug)."""


class StopFailed(HtetroError):
    """A stop was refused or not answered: the robot may still be moving (its host-timeout failsafe
    stops it, since the keepalive is held after a failed stop)."""


class CallbackFailed(HtetroError):
    """A callback given to :meth:`htetro.Robot.on_event` raised; it was removed and logged."""
