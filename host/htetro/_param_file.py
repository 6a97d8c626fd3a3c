"""Parameter files: ``htetro param dump FILE`` / ``param restore FILE``, and the save/restore around a flash.

A dump is JSON: the firmware that wrote it (version, build id), its parameter table hash, and every
parameter with its type, unit, range, default and value. Parameters are matched by name, which is their
identity (the firmware keys its EEPROM records by a hash of it too).

``param restore`` checks every entry of the file against this firmware's table before it sets anything:
a name it does not have, a missing or non-number value, one of the wrong type, out of range, or a set of
values that contradict each other (two wheels on one motor output, an empty hinge window, a settle band
below the encoder step) is a problem, each named on a line of its own, and nothing is applied. When all
fit, the values that differ are set in an order that never passes through a contradiction, then saved;
if the firmware still refuses one, the values already set are put back (all or nothing).

Around ``htetro flash`` the old firmware's values are read first; the new firmware keeps in its EEPROM
every value whose parameter it still has and that still fits (params.h), and the values read before the
flash that fit and differ (set but not saved) are put back. What was kept, reset to a default and new is
listed.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .errors import HtetroError

FORMAT = "htetro-params/1"
MAX_FILE_BYTES = 1 << 20   # a dump of the table is ~30 KB: anything past 1 MB is not one (and /dev/zero ends)
WHEEL_PREFIX = "wheel_b"
SIGN_PARAMS_SUFFIXES = ("_side", "_dir")
ORDER_PARAM = "hinge_order"
STEP_TOLERANCE = 1.0e-4    # as the firmware: a settle band of exactly one encoder step passes


class ParamFileError(HtetroError):
    """A parameter file that cannot be read, or whose entries do not fit this firmware's table."""


@dataclass
class Restore:
    table_matches: bool
    written: list[str] = field(default_factory=list)        # names set (then saved)
    added: list[str] = field(default_factory=list)          # in the firmware, not in the file
    removed: list[str] = field(default_factory=list)        # in the file, not in the firmware
    changed: list[str] = field(default_factory=list)        # in both, with another type/range/default/unit
    problems: list[str] = field(default_factory=list)       # one line each; non-empty: nothing applied

    def differences(self) -> str:
        parts = []
        for label, names in (("new", self.added), ("gone", self.removed), ("changed", self.changed)):
            if names:
                parts.append(f"{label}: {', '.join(names)}")
        return "; ".join(parts) or "the table hash differs but every parameter reads the same"


@dataclass
class FlashKeep:
    """What a flash did to the parameters: by name, against the values read before it."""
    kept: list[str] = field(default_factory=list)       # the same value as before (EEPROM or put back)
    reset: list[str] = field(default_factory=list)      # value before did not fit the new table: default now
    new: list[str] = field(default_factory=list)        # parameters the old firmware did not have
    gone: list[str] = field(default_factory=list)       # parameters the new firmware does not have
    written: list[str] = field(default_factory=list)    # put back by the host (then saved)

    def to_dict(self) -> dict[str, list[str]]:
        return {"kept": self.kept, "reset": self.reset, "new": self.new, "gone": self.gone,
                "written": self.written}


def snapshot(robot: Any) -> dict[str, Any]:
    """The robot's parameter table and values, as a dump holds them."""
    info = robot.info
    specs = robot.params.specs(refresh=True)
    return {
        "format": FORMAT,
        "firmware": info.firmware_version,
        "build_id": f"{info.build_id:08x}",
        "param_table_hash": f"{info.param_table_hash:08x}",
        "params": {name: {k: v for k, v in s.to_dict().items() if k != "name"} for name, s in specs.items()},
    }


def write_dump(path: str | os.PathLike[str], dump: dict[str, Any]) -> None:
    Path(path).write_text(json.dumps(dump, indent=1, sort_keys=True) + "\n")


def read_dump(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The file as a dump, or one line saying why it is none (never more than MAX_FILE_BYTES read)."""
    try:
        with open(path, "rb") as f:
            raw = f.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise ParamFileError(f"cannot read {path}: {exc.strerror}") from None
    if len(raw) > MAX_FILE_BYTES:
        raise ParamFileError(f"{path}: larger than {MAX_FILE_BYTES >> 20} MB, not an htetro parameter dump")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ParamFileError(f"{path}: not a text file (byte {exc.start} is not UTF-8)") from None
    if "\0" in text:
        raise ParamFileError(f"{path}: not a text file (it holds NUL bytes)")
    try:
        dump = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ParamFileError(f"{path}: not JSON ({exc.msg}, line {exc.lineno})") from None
    except RecursionError:
        raise ParamFileError(f"{path}: nested too deeply to be a parameter dump") from None
    if not isinstance(dump, dict) or dump.get("format") != FORMAT or not isinstance(dump.get("params"), dict):
        raise ParamFileError(f"{path}: not an htetro parameter dump (format {FORMAT})")
    if not dump["params"]:
        raise ParamFileError(f"{path}: the dump holds no parameters")
    return dump


def _same_spec(a: Any, b: dict[str, Any]) -> bool:
    return isinstance(a, dict) and all(a.get(k) == b.get(k) for k in ("type", "unit", "min", "max", "default",
                                                                        "index"))


def compare(dump: dict[str, Any], now: dict[str, Any]) -> Restore:
    old, new = dump["params"], now["params"]
    result = Restore(table_matches=dump.get("param_table_hash") == now.get("param_table_hash"))
    result.added = sorted(set(new) - set(old))
    result.removed = sorted(set(old) - set(new))
    result.changed = sorted(n for n in set(old) & set(new) if not _same_spec(old[n], new[n]))
    return result


# ---------------------------------------------------------------- checking entries against the table


def _entry_value(name: str, entry: Any) -> tuple[float | int | bool | None, str | None]:
    """The entry's value, or why it has none a parameter could take."""
    if not isinstance(entry, dict):
        return None, f"{name}: expected an object with a \"value\", found {type(entry).__name__}"
    if "value" not in entry:
        return None, f"{name}: no \"value\""
    value = entry["value"]
    if isinstance(value, bool) or (isinstance(value, (int, float)) and math.isfinite(value)):
        return value, None
    if isinstance(value, float):
        return None, f"{name}: value {value} is not finite"
    return None, f"{name}: value must be a number, found {type(value).__name__}"


def _check_one(name: str, value: float | int | bool, spec: dict[str, Any]) -> str | None:
    """Why `value` does not fit `spec` on its own (type, range, the row's check); None when it does."""
    kind = spec["type"]
    v = float(value)
    if kind == "BOOL":
        if v not in (0.0, 1.0):
            return f"{name}: {value!r} is not a boolean (true/false, 0/1)"
        return None
    if kind == "INT" and v != math.floor(v):
        return f"{name}: {value!r} is not an integer"
    if not spec["min"] <= v <= spec["max"]:
        return f"{name}: {value!r} is outside {spec['min']:g} .. {spec['max']:g} {spec['unit']}"
    if name.endswith(SIGN_PARAMS_SUFFIXES) and v not in (-1.0, 1.0):
        return f"{name}: {value!r} must be -1 or +1"
    if name == ORDER_PARAM and sorted(str(int(v))) != ["1", "2", "3"]:
        return f"{name}: {value!r} is not an order of the hinges 1, 2, 3 (e.g. 123, 312)"
    if name.startswith(WHEEL_PREFIX) and v != 0.0:
        code = abs(int(v))
        if code // 10 > 7 or code % 10 not in (1, 2):
            return (f"{name}: {value!r} is no motor output "
                    "(sign * (10 * controller 0..7 + channel 1..2), 0 = none)")
    return None


def _check_together(final: dict[str, float], changed: Iterable[str] = ()) -> list[str]:
    """The contradictions between values that each fit (the firmware's Params::conflict), each named
    by a value of `changed` where one is involved."""
    problems = []
    outputs: dict[float, str] = {}
    moved = set(changed)
    for name in sorted((n for n in final if n.startswith(WHEEL_PREFIX)), key=lambda n: (n in moved, n)):
        code = abs(final[name])
        if code == 0.0:
            continue
        if code in outputs:
            problems.append(f"{name}: motor output {int(code)} is also {outputs[code]}'s")
        outputs[code] = name
    lo, hi = final.get("theta_min_rad"), final.get("theta_max_rad")
    if lo is not None and hi is not None and lo >= hi:
        problems.append(f"theta_min_rad: {lo:g} is not below theta_max_rad {hi:g}")
    band, cpr = final.get("settle_band_rad"), final.get("enc_cpr")
    if band is not None and cpr is not None and band * cpr < 2.0 * math.pi * (1.0 - STEP_TOLERANCE):
        problems.append(f"settle_band_rad: {band:g} rad is narrower than one encoder step (2 pi / enc_cpr "
                        f"{cpr:g})")
    return problems


def _group(name: str) -> str:
    """The values a contradiction is between (_check_together names the first of its group)."""
    if name.startswith(WHEEL_PREFIX):
        return "wheels"
    if name in ("theta_min_rad", "theta_max_rad"):
        return "window"
    if name in ("settle_band_rad", "enc_cpr"):
        return "band"
    return name


def check_entries(dump: dict[str, Any], now: dict[str, Any], *, skip_gone: bool = False,
                  skip_unfit: bool = False) -> tuple[dict[str, float | int | bool], list[str], list[str]]:
    """The dump's values this firmware takes, the problems (one line each) and the names left out.

    `skip_gone` leaves out names the firmware lacks, `skip_unfit` values that do not fit their row
    (after a flash both are expected); otherwise each is a problem."""
    specs = now["params"]
    wanted: dict[str, float | int | bool] = {}
    problems: list[str] = []
    left_out: list[str] = []
    for name in sorted(dump["params"], key=str):
        if not isinstance(name, str) or name not in specs:
            if skip_gone:
                left_out.append(str(name))
            else:
                problems.append(f"{name}: no such parameter in this firmware")
            continue
        value, why = _entry_value(name, dump["params"][name])
        if why is None and value is not None:
            why = _check_one(name, value, specs[name])
        if why is not None:
            if skip_unfit:
                left_out.append(name)
            else:
                problems.append(why)
            continue
        assert value is not None
        wanted[name] = value
    current = {n: float(s["value"]) for n, s in specs.items()}
    together = _check_together({**current, **{n: float(v) for n, v in wanted.items()}}, wanted)
    if together and skip_unfit:
        # After a flash: a group that contradicts itself keeps what the new firmware has.
        for name in [n for n in wanted if _group(n) in {_group(line.split(":", 1)[0]) for line in together}]:
            del wanted[name]
            left_out.append(name)
        together = _check_together({**current, **{n: float(v) for n, v in wanted.items()}})
    problems.extend(together)
    return wanted, problems, left_out


# ---------------------------------------------------------------- applying, all or nothing


Value = float | int | bool


def _order(changes: dict[str, Value], current: dict[str, float]) -> list[tuple[str, Value]]:
    """The sets that take `current` to `current | changes` without a contradiction on the way: every
    wheel that moves unmapped first (a swap would otherwise clash), then the rest, the hinge window
    and the settle band on the side that widens first."""
    steps: list[tuple[str, float | int | bool]] = []
    for name in sorted(changes):
        if name.startswith(WHEEL_PREFIX) and current.get(name, 0.0) != 0.0:
            steps.append((name, 0))
    rest = dict(changes)
    first = []
    lo, hi = rest.get("theta_min_rad"), rest.get("theta_max_rad")
    if lo is not None and hi is not None:
        first.append("theta_max_rad" if lo >= current["theta_max_rad"] else "theta_min_rad")
    if "settle_band_rad" in rest and "enc_cpr" in rest:
        step_rad = 2.0 * math.pi * (1.0 - STEP_TOLERANCE)
        narrower = float(rest["settle_band_rad"]) * current["enc_cpr"] < step_rad
        first.append("enc_cpr" if narrower else "settle_band_rad")
    steps.extend((n, rest.pop(n)) for n in first)
    steps.extend(sorted(rest.items()))
    return steps


def _apply(robot: Any, changes: dict[str, float | int | bool], current: dict[str, float]) -> list[str]:
    """Set `changes`; on a refusal put every value already set back and raise. The names set."""
    state = dict(current)
    done: list[str] = []
    try:
        for name, value in _order(changes, state):
            robot.params.set(name, value)
            state[name] = float(value)
            if name not in done:
                done.append(name)
    except HtetroError as exc:
        try:
            for name, value in _order({n: current[n] for n in done}, state):
                robot.params.set(name, value)
                state[name] = float(value)
        except HtetroError as again:
            raise ParamFileError(f"the firmware refused a value ({exc}) and putting the earlier values back "
                                 f"failed too ({again}): check with `htetro param list`") from None
        raise ParamFileError(f"the firmware refused a value ({exc}); the {len(done)} already set were put "
                             "back, nothing applied") from None
    return sorted(changes)


def apply_values(robot: Any, changes: dict[str, Value]) -> list[str]:
    """Set `changes` by name, all or nothing: a refusal puts back what was set and raises
    ParamFileError. The names whose value changed."""
    current = {n: float(s.value) for n, s in robot.params.specs(refresh=True).items()}
    return _apply(robot, {n: v for n, v in changes.items() if current.get(n) != float(v)}, current)


def _changes(wanted: dict[str, float | int | bool], now: dict[str, Any]) -> dict[str, float | int | bool]:
    return {n: v for n, v in wanted.items() if float(now["params"][n]["value"]) != float(v)}


def _problems_error(problems: Iterable[str], where: str) -> ParamFileError:
    lines = list(problems)
    return ParamFileError(f"{where}: {len(lines)} problem{'s' if len(lines) != 1 else ''}, nothing applied\n"
                          + "\n".join(f"  {line}" for line in lines))


def restore(robot: Any, dump: dict[str, Any], *, save: bool = True, where: str = "param restore") -> Restore:
    """Check every entry of `dump` against the robot's table, then set those that differ and save,
    all or nothing. Raises ParamFileError with one line per problem."""
    now = snapshot(robot)
    result = compare(dump, now)
    wanted, problems, _ = check_entries(dump, now)
    if problems:
        raise _problems_error(problems, where)
    current = {n: float(s["value"]) for n, s in now["params"].items()}
    result.written = _apply(robot, _changes(wanted, now), current)
    if save and result.written:
        robot.params.save()
    return result


def keep_after_flash(robot: Any, before: dict[str, Any]) -> FlashKeep:
    """After a flash: put back the values read before it that fit the new table and differ (set but
    not saved, or lost), save, and say what was kept, reset and new."""
    now = snapshot(robot)
    wanted, problems, _ = check_entries(before, now, skip_gone=True, skip_unfit=True)
    keep = FlashKeep()
    old, new = before["params"], now["params"]
    keep.new = sorted(set(new) - set(old))
    keep.gone = sorted(set(old) - set(new))
    current = {n: float(s["value"]) for n, s in new.items()}
    if not problems:
        keep.written = _apply(robot, _changes(wanted, now), current)
    table_changed = before.get("param_table_hash") != now.get("param_table_hash")
    if keep.written or table_changed:
        robot.params.save()  # the EEPROM image in the new table's layout from now on
    after = {n: s.value for n, s in robot.params.specs(refresh=True).items()}
    for name in sorted(set(old) & set(new)):
        value, why = _entry_value(name, old[name])
        if why is None and value is not None and float(after[name]) == float(value):
            keep.kept.append(name)
        else:
            keep.reset.append(name)
    return keep
