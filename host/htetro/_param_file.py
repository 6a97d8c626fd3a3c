"""Parameter files: ``htetro param dump FILE`` / ``param restore FILE``, and the save/restore around a flash.

A dump is JSON: the firmware that wrote it (version, build id), its parameter table hash, and every
parameter with its type, unit, range, default and value. Restoring into a firmware with the same table
hash sets every value that differs and saves them to EEPROM. With another table (a firmware whose
parameters were added, removed or changed) nothing is written: the differences are reported, so that
no value lands on a parameter that now means something else.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .errors import HtetroError

FORMAT = "htetro-params/1"


class ParamFileError(HtetroError):
    """A parameter file that cannot be read, or that does not fit this firmware's table."""


@dataclass
class Restore:
    table_matches: bool
    written: list[str] = field(default_factory=list)        # names set (then saved)
    added: list[str] = field(default_factory=list)          # in the firmware, not in the file
    removed: list[str] = field(default_factory=list)        # in the file, not in the firmware
    changed: list[str] = field(default_factory=list)        # in both, with another type/range/default/unit

    def differences(self) -> str:
        parts = []
        for label, names in (("new", self.added), ("gone", self.removed), ("changed", self.changed)):
            if names:
                parts.append(f"{label}: {', '.join(names)}")
        return "; ".join(parts) or "the table hash differs but every parameter reads the same"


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
    try:
        dump = json.loads(Path(path).read_text())
    except OSError as exc:
        raise ParamFileError(f"cannot read {path}: {exc.strerror}") from None
    except json.JSONDecodeError as exc:
        raise ParamFileError(f"{path}: not JSON ({exc.msg}, line {exc.lineno})") from None
    if not isinstance(dump, dict) or dump.get("format") != FORMAT or not isinstance(dump.get("params"), dict):
        raise ParamFileError(f"{path}: not an htetro parameter dump (format {FORMAT})")
    return dump


def _same_spec(a: dict[str, Any], b: dict[str, Any]) -> bool:
    return all(a.get(k) == b.get(k) for k in ("type", "unit", "min", "max", "default", "index"))


def compare(dump: dict[str, Any], now: dict[str, Any]) -> Restore:
    old, new = dump["params"], now["params"]
    result = Restore(table_matches=dump.get("param_table_hash") == now.get("param_table_hash"))
    result.added = sorted(set(new) - set(old))
    result.removed = sorted(set(old) - set(new))
    result.changed = sorted(n for n in set(old) & set(new) if not _same_spec(old[n], new[n]))
    return result


def restore(robot: Any, dump: dict[str, Any], *, save: bool = True) -> Restore:
    """Write the dump's values that differ from the robot's, if its table is this firmware's."""
    now = snapshot(robot)
    result = compare(dump, now)
    if not result.table_matches:
        return result
    for name, spec in sorted(dump["params"].items(), key=lambda kv: kv[1].get("index", 0)):
        if now["params"][name]["value"] != spec["value"]:
            robot.params.set(name, spec["value"])
            result.written.append(name)
    if save and result.written:
        robot.params.save()
    return result
