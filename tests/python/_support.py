"""Helpers shared by several test files: the native (hts_*) and simavr back ends' checks (the same
firmware behaviour, asserted the same way whichever back end runs the firmware under the world) and
the kinematics vector generator as a module, and the strict mode of CI.

Strict mode (``HTETRO_STRICT=1``, set by ``.ci/run``): a test that would skip because something it
needs is missing (libsimavr, the ELF, clang, PlatformIO, avr-gcc...) fails instead, so CI cannot go
green by testing less. On a developer's laptop (no HTETRO_STRICT) those tests skip as usual.
"""

from __future__ import annotations

import importlib.util
import math
import os
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING, Any, NoReturn

import pytest

from htetro import _protocol as p

if TYPE_CHECKING:
    from htetro.sim.host import SimHost
    from htetro.sim.world import World

ROOT = Path(__file__).resolve().parents[2]


def strict() -> bool:
    """Whether missing prerequisites fail the run (CI) instead of skipping (a laptop)."""
    return os.environ.get("HTETRO_STRICT", "").strip() not in ("", "0")


def skip_unless_strict(reason: str, *, module: bool = False) -> NoReturn:
    """Skip (``module=True``: the whole module) because ``reason`` is missing; in strict mode fail."""
    if strict():
        pytest.fail(f"HTETRO_STRICT=1 and {reason}", pytrace=False)
    pytest.skip(reason, allow_module_level=module)


def require(ok: bool, reason: str) -> Any:
    """A decorator for a test that needs ``ok``: skip without it, or fail in strict mode (the
    strict-mode counterpart of ``pytest.mark.skipif(not ok, reason=...)``)."""
    return pytest.mark.htetro_require(ok, reason)


def import_or_skip(module: str, reason: str) -> ModuleType:
    """``pytest.importorskip`` that fails in strict mode."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        skip_unless_strict(f"{reason} ({exc})", module=True)


def require_sim_module() -> ModuleType:
    """``htetro.sim``, for a test module that needs the simulated robot: the whole module skips
    (fails in strict mode) when it cannot be imported or cannot start (native library not built)."""
    sim = import_or_skip("htetro.sim", "the simulated robot (htetro.sim) is not available")
    try:
        sim.open_sim_port(speed=None, timeout=0.01).close()
    except Exception as exc:  # the native library is not built
        skip_unless_strict(f"the simulated robot cannot start: {exc}", module=True)
    return sim


def sim_available() -> bool:
    """Whether the in-process simulated robot starts (the native library is built and loads)."""
    try:
        from htetro.sim import open_sim_port

        open_sim_port(speed=None, timeout=0.01).close()
        return True
    except Exception:
        return False


def load_script(relative_path: str) -> ModuleType:
    """A script of the repository (a bench, a generator: not part of the package), imported by path."""
    path = ROOT / relative_path
    spec = importlib.util.spec_from_file_location(path.stem, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def kinematics_generator() -> ModuleType:
    """tools/gen_kinematics_vectors.py, imported."""
    return load_script("tools/gen_kinematics_vectors.py")


def param_index(host: SimHost, name: str) -> int:
    first = host.request(p.ParamInfoReq(index=0))
    assert isinstance(first, p.ParamInfo)
    for i in range(first.count):
        info = host.request(p.ParamInfoReq(index=i))
        assert isinstance(info, p.ParamInfo)
        if info.name == name:
            return i
    raise AssertionError(f"no parameter {name}")


def check_saved_parameter_survives_a_reset(world: World, host: SimHost, save_timeout_s: float) -> None:
    """From a connected host and a blank EEPROM: a saved settle_ms is still in force after an
    external reset, the image is unchanged, and the new hello reports the cause."""
    idx = param_index(host, "settle_ms")
    answer = host.request(p.ParamSet(index=idx, value=1500.0))
    assert isinstance(answer, p.ParamValue) and answer.value == 1500.0
    host.request(p.ParamSave(), timeout_s=save_timeout_s)
    image = world.fut.eeprom()
    assert image != b"\xff" * len(image)
    world.fut.reset("external")
    host.run(0.3)
    hello = host.connect(telemetry_every_cycles=0)
    assert hello.reset_cause == p.ResetCause.EXTERNAL
    value = host.request(p.ParamGet(index=idx))
    assert isinstance(value, p.ParamValue) and value.value == 1500.0
    assert world.fut.eeprom() == image


def check_host_link_loss_stops_the_wheels(world: World) -> None:
    """On a fresh world traced every cycle: moving at 0.05 m/s, the wheels stop within the host
    timeout once the heartbeats stop."""
    from htetro.sim.host import SimHost

    host = SimHost(world)
    host.connect(telemetry_every_cycles=0)
    host.run(1.0)
    host.request(p.SetMotion(v_m_s=0.05, phi_rad=0.0, omega_rad_s=0.0))
    host.run(2.0)
    assert abs(world.wheel_speeds_rad_s()).max() > 1.0
    lost_at = world.now_s()
    world.run_until(lost_at + 1.0)  # the host goes quiet: no heartbeats
    assert abs(world.wheel_speeds_rad_s()).max() < 0.05
    # and it stopped because of the host timeout, not on its own: the wheels ran past 0.3 s
    samples = [s for s in world.trace.samples if s.t_s > lost_at + 0.3]
    moved = math.hypot(*(samples[0].pose[:2] - world.trace.samples[-1].pose[:2]))
    assert moved < 0.05
