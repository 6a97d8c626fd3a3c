"""Typed argparse ``type=`` functions for the CLI's numbers, and a parser whose errors are one line.

Every number a command sends to the robot or waits on is checked here, while the command line is
parsed: NaN, infinities, values beyond the wire type (a float32 field cannot carry 1e39) and values
outside what the option means (a negative timeout) are refused with a sentence naming the option,
before anything is opened or sent. Use them in any command::

    sp.add_argument("angle", type=wire_f32)              # any finite float32
    sp.add_argument("--wait-timeout", type=seconds)      # 0 < s <= MAX_SECONDS
    sp.add_argument("--for", type=seconds_or_zero)       # 0 <= s <= MAX_SECONDS
    sp.add_argument("--every", type=count)               # 1 <= n <= MAX_COUNT
"""

from __future__ import annotations

import argparse
import math
import sys
from typing import NoReturn

from ._checks import F32_MAX, MAX_SECONDS

__all__ = ["MAX_SECONDS", "OneLineParser", "angle_deg", "baud", "count", "param_value", "seconds",
           "seconds_or_zero", "sim_speed", "wire_f32"]

MAX_SIM_SPEED = 1000.0  # simulated seconds per wall second
MAX_COUNT = 1_000_000
MAX_BAUD = 10_000_000
EXIT_USAGE = 2


class OneLineParser(argparse.ArgumentParser):
    """argparse with usage errors as one line on stderr (exit 2), naming the command's --help."""

    def error(self, message: str) -> NoReturn:
        sys.stderr.write(f"{self.prog}: error: {message} (see '{self.prog} --help')\n")
        sys.exit(EXIT_USAGE)


def _number(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if math.isnan(value):
        raise argparse.ArgumentTypeError(f"{text!r} is not a number (NaN)")
    if math.isinf(value):
        raise argparse.ArgumentTypeError(f"{text!r} is not finite")
    return value


def wire_f32(text: str) -> float:
    """A finite number that a float32 field carries (|x| <= 3.4e38)."""
    value = _number(text)
    if abs(value) > F32_MAX:
        raise argparse.ArgumentTypeError(f"{text!r} is too large for the robot (|x| <= {F32_MAX:.4g})")
    return value


def angle_deg(text: str) -> float:
    """A hinge angle in degrees (finite; its value in radians fits a float32; the firmware checks
    the range)."""
    return wire_f32(text)


def seconds(text: str) -> float:
    """A positive duration in seconds, at most MAX_SECONDS."""
    value = seconds_or_zero(text)
    if value == 0:
        raise argparse.ArgumentTypeError(f"{text!r}: a time limit must be more than 0 seconds")
    return value


def seconds_or_zero(text: str) -> float:
    """A duration in seconds, 0 .. MAX_SECONDS."""
    value = _number(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"{text!r}: a duration cannot be negative")
    if value > MAX_SECONDS:
        raise argparse.ArgumentTypeError(f"{text!r}: at most {MAX_SECONDS:g} seconds")
    return value


def sim_speed(text: str) -> float:
    """A clock ratio of the simulated robot: more than 0, at most MAX_SIM_SPEED."""
    value = _number(text)
    if not 0 < value <= MAX_SIM_SPEED:
        raise argparse.ArgumentTypeError(
            f"{text!r}: the simulation speed is a factor in (0, {MAX_SIM_SPEED:g}]")
    return value


def _integer(text: str, low: int, high: int, what: str) -> int:
    try:
        value = int(text, 10)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if not low <= value <= high:
        raise argparse.ArgumentTypeError(f"{text!r}: {what} is {low} .. {high}")
    return value


def count(text: str) -> int:
    """A whole number 1 .. MAX_COUNT (every N-th frame, a number of repeats)."""
    return _integer(text, 1, MAX_COUNT, "a count")


def baud(text: str) -> int:
    """A baud rate 1 .. MAX_BAUD."""
    return _integer(text, 1, MAX_BAUD, "a baud rate")


def param_value(text: str) -> str:
    """A parameter value as typed: a boolean word or a finite float32 number (the parameter's type,
    known once connected, decides which)."""
    if text.strip().lower() in ("true", "false", "on", "off", "yes", "no"):
        return text
    wire_f32(text)
    return text
