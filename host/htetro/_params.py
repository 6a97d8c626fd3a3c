"""``Robot.params``: the firmware's parameter table by name, over any request function."""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Iterator, MutableMapping
from dataclasses import asdict, dataclass, replace
from typing import Any

from . import _protocol as p
from ._checks import finite_f32
from ._session import Requester, expect
from .errors import LinkTimeout, NoSuchParameter, OutOfRangeError

# A description is read again this many times when its answer is lost (each try has the link's own
# retransmissions): on a line that loses one byte in a hundred, half the 59-byte param_info answers.
READ_ATTEMPTS = 3
# Descriptions (names, types, limits; values go stale) of every table read whole in this process,
# by the firmware's param_table_hash: a second connect to the same firmware reads none of them.
_TABLES: dict[int, dict[str, ParamSpec]] = {}
_TABLES_LOCK = threading.Lock()

SAVE_TIMEOUT_S = 10.0  # ~1 KB image at 3.4 ms a byte, with room


@dataclass(frozen=True)
class ParamSpec:
    name: str
    index: int
    type: str  # FLOAT, INT or BOOL
    unit: str
    min: float
    max: float
    default: float | int | bool
    value: float | int | bool

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _f32(value: float) -> float:
    """The shortest decimal that is the same float32 (0.09, not 0.09000000357627869)."""
    return float(f"{value:.7g}") if math.isfinite(value) else value


def _typed(type_code: int, value: float) -> float | int | bool:
    if type_code == p.ParamType.INT:
        return round(value)
    if type_code == p.ParamType.BOOL:
        return value != 0.0
    return _f32(value)


class Params(MutableMapping[str, float | int | bool]):
    """The firmware's parameter table by name. Reads and writes go to the robot each time;
    ``set`` returns the value now in force, as the firmware answered it. ``specs()`` / ``info()``
    describe the table as read once (``specs(refresh=True)`` after a reset or load).

    Descriptions are read lazily: a name is found by reading descriptions in index order only up to
    it (or from the descriptions of the same table, by its hash, read before in this process), so a
    connect reads a few, not the whole table; a lost answer is asked again (READ_ATTEMPTS)."""

    def __init__(self, request: Requester, param_count: Callable[[], int], *,
                 on_set: Callable[[str, float | int | bool], None] | None = None,
                 table_hash: Callable[[], int] | None = None) -> None:
        self._request = request
        self._param_count = param_count
        self._on_set = on_set
        self._table_hash = table_hash
        self._known: dict[str, ParamSpec] = {}  # read in this session, by name
        self._next_index = 0  # the lazy scan's next description to read
        self._lock = threading.Lock()

    def specs(self, refresh: bool = False) -> dict[str, ParamSpec]:
        with self._lock:
            if refresh:
                self._known, self._next_index = {}, 0
            count = self._param_count()
            while self._next_index < count:
                self._read_next()
            self._remember_table()
            return dict(self._known)

    def _read_next(self) -> ParamSpec:
        i = self._next_index
        for attempt in range(READ_ATTEMPTS):
            try:
                m = expect(self._request(p.ParamInfoReq(index=i)), p.ParamInfo)
                break
            except LinkTimeout:
                if attempt == READ_ATTEMPTS - 1:
                    raise
        spec = ParamSpec(
            name=m.name, index=i, type=p.ParamType(m.type).name, unit=m.unit,
            min=_f32(m.min_value), max=_f32(m.max_value),
            default=_typed(m.type, m.default_value),
            value=_typed(m.type, m.value),
        )
        self._known[spec.name] = spec
        self._next_index = i + 1
        return spec

    def _remember_table(self) -> None:
        if self._table_hash is not None:
            with _TABLES_LOCK:
                _TABLES[self._table_hash()] = dict(self._known)

    def _find(self, name: str) -> ParamSpec | None:
        """The description of ``name`` (None: no such parameter), reading no more than needed."""
        with self._lock:
            if name in self._known:
                return self._known[name]
            if self._table_hash is not None:
                with _TABLES_LOCK:
                    table = _TABLES.get(self._table_hash())
                if table is not None:
                    return table.get(name)
            count = self._param_count()
            while self._next_index < count:
                if self._read_next().name == name:
                    return self._known[name]
            self._remember_table()
            return None

    def info(self, name: str) -> ParamSpec:
        return self._spec(name)

    def __getitem__(self, name: str) -> float | int | bool:
        spec = self._spec(name)
        m = expect(self._request(p.ParamGet(index=spec.index)), p.ParamValue)
        return _typed(m.type, m.value)

    def get_value(self, name: str, default: float | None) -> float | int | bool | None:
        """The value of ``name``, or ``default`` if this firmware has no such parameter."""
        try:
            return self[name]
        except NoSuchParameter:
            return default

    def set(self, name: str, value: float | int | bool) -> float | int | bool:
        v = finite_f32(f"parameter {name}", value)  # refused before anything is sent
        spec = self._spec(name)
        try:
            m = expect(self._request(p.ParamSet(index=spec.index, value=v)), p.ParamValue)
        except OutOfRangeError as exc:
            exc.args = (f"{name} = {value} refused: {_why_refused(name, v, spec)}",)
            raise
        in_force = _typed(m.type, m.value)
        with self._lock:
            if name in self._known:
                self._known[name] = replace(spec, value=in_force)
        if self._on_set is not None:
            self._on_set(name, in_force)
        return in_force

    def __setitem__(self, name: str, value: float | int | bool) -> None:
        self.set(name, value)

    def __delitem__(self, name: str) -> None:
        raise TypeError("parameters cannot be deleted; use reset() for the defaults")

    def __iter__(self) -> Iterator[str]:
        return iter(self.specs())

    def __len__(self) -> int:
        return len(self.specs())

    def save(self) -> None:
        # The first save after a table change rewrites the whole image, 3.4 ms an EEPROM byte.
        self._request(p.ParamSave(), timeout_s=SAVE_TIMEOUT_S)

    def load(self) -> None:
        self._request(p.ParamLoad())

    def reset(self) -> None:
        self._request(p.ParamReset())

    def _spec(self, name: str) -> ParamSpec:
        spec = self._find(name)
        if spec is None:  # every description has been read to know it: the hint costs nothing more
            specs = self.specs()
            close = [n for n in specs if name.lower() in n.lower()][:3]
            hint = f" (did you mean {', '.join(close)}?)" if close else ""
            err = NoSuchParameter("param", p.NackReason.NO_SUCH_ITEM)
            err.args = (f"no parameter named {name!r}{hint}",)
            raise err
        return spec


def _why_refused(name: str, value: float, spec: ParamSpec) -> str:
    """The firmware's reason for an out-of-range refusal, as far as the table tells it."""
    if not spec.min <= value <= spec.max:
        return f"allowed {spec.min:g} .. {spec.max:g} {spec.unit}"
    if name.startswith("wheel_b"):
        return "another wheel is mapped to that motor output (unmap it first with code 0)"
    if name in ("settle_band_rad", "enc_cpr"):
        return "the settle band would be narrower than the hinge encoder step 2*pi/enc_cpr"
    if name in ("theta_min_rad", "theta_max_rad"):
        return "theta_min_rad must stay below theta_max_rad"
    return f"not a valid {spec.unit} value"
