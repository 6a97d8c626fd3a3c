"""The hand-written part of the Python codec: the message base class and the enum helpers.

``_protocol.py`` is generated from protocol/htetro.json and builds on this module; keeping it a real
module lets ruff and mypy check it. Nothing here knows a message or an enum of the protocol.
"""

from __future__ import annotations

import builtins
import struct
from dataclasses import dataclass
from enum import IntEnum
from typing import Any, ClassVar


class ProtocolError(ValueError):
    """A payload that does not decode as the message its id names."""


@dataclass(frozen=True)
class FieldSpec:
    name: str
    type: str
    count: int  # 0 for a scalar
    unit: str
    enum: str | None  # name of the field's enum in the definition
    enum_type: builtins.type[IntEnum] | None = None  # (the field "type" shadows the builtin)
    flags: bool = False  # the enum's values are bit numbers of a mask


class Message:
    """Base of every generated message: encode() gives the payload, decode() reads one."""

    ID: ClassVar[int]
    NAME: ClassVar[str]
    KIND: ClassVar[str]
    REPLY: ClassVar[str | None]
    FORMAT: ClassVar[struct.Struct]
    FIELDS: ClassVar[tuple[FieldSpec, ...]]

    def encode(self) -> bytes:
        values: list[Any] = []
        for f in self.FIELDS:
            v = getattr(self, f.name)
            if f.type == "char":
                raw = v.encode("ascii")
                if len(raw) > f.count:
                    raise ProtocolError(f"{self.NAME}.{f.name}: longer than {f.count} characters")
                values.append(raw)
            elif f.count:
                if len(v) != f.count:
                    raise ProtocolError(f"{self.NAME}.{f.name}: needs {f.count} values, got {len(v)}")
                values.extend(v)
            else:
                values.append(v)
        try:
            return self.FORMAT.pack(*values)
        except struct.error as exc:
            raise ProtocolError(f"{self.NAME}: {exc}") from None

    @classmethod
    def decode(cls, payload: bytes) -> Message:
        if len(payload) != cls.FORMAT.size:
            raise ProtocolError(f"{cls.NAME}: payload is {len(payload)} bytes, expected {cls.FORMAT.size}")
        flat = cls.FORMAT.unpack(payload)
        kwargs: dict[str, Any] = {}
        i = 0
        for f in cls.FIELDS:
            if f.type == "char":
                kwargs[f.name] = flat[i].split(b"\0", 1)[0].decode("ascii", "replace")
                i += 1
            elif f.count:
                kwargs[f.name] = tuple(flat[i : i + f.count])
                i += f.count
            else:
                kwargs[f.name] = flat[i]
                i += 1
        return cls(**kwargs)

    def to_dict(self) -> dict[str, Any]:
        """Field values, with enum fields given by name (flags as a list of names)."""
        out: dict[str, Any] = {}
        for f in self.FIELDS:
            v = getattr(self, f.name)
            if f.enum_type is not None and not f.count:
                v = value_name(f.enum_type, v, flags=f.flags)
            out[f.name] = list(v) if isinstance(v, tuple) else v
        return out


def value_name(cls: type[IntEnum], value: int, *, flags: bool) -> str | list[str]:
    """The name of an enum value (``Enum(7)`` when unknown), or of the set bits of a flag mask."""
    if flags:
        return flag_names(cls, value)
    try:
        return cls(value).name
    except ValueError:
        return f"{cls.__name__}({value})"


def flag_names(cls: type[IntEnum], mask: int) -> list[str]:
    """Names of the set bits of a mask whose bit numbers are the enum's values (``BITn`` if unknown)."""
    names = [b.name for b in cls if mask & (1 << b.value)]
    known = sum(1 << b.value for b in cls)
    names += [f"BIT{i}" for i in range(32) if mask & ~known & (1 << i)]
    return names
