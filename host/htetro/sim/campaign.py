"""Campaigns on the twin: many runs (plant x scenario x seed x controller) on every core or a Dask cluster.

A :class:`Run` is everything one run depends on (the plant, the scenario, the seed, the firmware
parameters); :func:`run_one` is a pure function of it: the plant's randomness comes only from the
seed, the firmware and the emulators run on simulated time, so a run gives the same row wherever and
whenever it runs, and a sweep the same results for any number of workers, in process, in a pool or on
a cluster. :func:`execute` runs a list of runs and yields ``(index, outcome)`` as they finish.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from multiprocessing import get_context
from typing import Any

from .config import PlantConfig
from .runner import CaseResult, run_scenario
from .scenarios import Scenario

_DEFAULT_RATE_DEG_S = 5.16  # the firmware's rate_max_rad_s default, 0.09 rad/s
CONTROLLERS = ("paper", "fast")  # the firmware's `controller` parameter, by value
# Spread over runs is from the twin alone: one BLAS thread per worker keeps a core per worker.
_SINGLE_THREAD_ENV = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


class CampaignError(RuntimeError):
    """A campaign that cannot run as asked (bad settings, a missing extra); one clear line."""


@dataclass(frozen=True)
class Run:
    """One run of a campaign: a pure function of these fields."""

    plant_name: str
    plant: PlantConfig           # seed already applied
    scenario: Scenario
    controller: str              # "paper", "fast", or "default" (a firmware without the choice)
    params: tuple[tuple[str, float], ...] = ()  # firmware parameters, set by name after connecting
    avr: bool = False            # firmware.elf in simavr instead of the native build
    set_controller: bool = True  # False: ``controller`` only names the firmware's default, nothing is set

    @property
    def seed(self) -> int:
        return self.plant.seed

    def settings(self) -> dict[str, float]:
        out = dict(self.params)
        if self.set_controller and self.controller in CONTROLLERS:
            out["controller"] = float(CONTROLLERS.index(self.controller))
        return out

    def key(self) -> str:
        """Names the run and everything it depends on: a resumed sweep reruns a run whose plant file,
        scenario or settings changed, and only that one."""
        spec = {"plant": _plant_dict(self.plant), "scenario": self.scenario.to_json(),
                "settings": sorted(self.settings().items()), **({"avr": True} if self.avr else {})}
        digest = hashlib.sha256(json.dumps(spec, sort_keys=True).encode()).hexdigest()[:16]
        return f"{self.plant_name}|{self.scenario.name}|seed {self.seed}|{self.controller}|{digest}"


def _plant_dict(cfg: PlantConfig) -> dict[str, Any]:
    return {f.name: getattr(cfg, f.name) for f in dataclasses.fields(cfg) if f.compare}


@dataclass
class Outcome:
    """What a worker sends back: the row (deterministic) and, if asked, the whole CaseResult."""

    row: dict[str, Any]
    cpu_s: float
    wall_s: float
    result: CaseResult | None = field(default=None, repr=False)


def run_one(run: Run, keep_result: bool = False) -> Outcome:
    """One run, from nothing but ``run``: safe in any process."""
    cpu0, wall0 = time.process_time(), time.perf_counter()
    res = run_scenario(run.scenario, run.plant, avr=run.avr, params=run.settings())
    cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
    return Outcome(result_row(run, res), cpu, wall, res if keep_result else None)


def _run_plain(run: Run) -> Outcome:
    return run_one(run, keep_result=False)


def _run_keep(run: Run) -> Outcome:
    return run_one(run, keep_result=True)


def result_row(run: Run, res: CaseResult) -> dict[str, Any]:
    """One row of results.csv / results.json: the run's coordinates, then the case's report."""
    report = res.report()
    row: dict[str, Any] = {"plant": run.plant_name, "scenario": run.scenario.name, "kind": run.scenario.kind,
                           "seed": run.seed, "controller": run.controller,
                           "settings": ";".join(f"{k}={v:g}" for k, v in sorted(run.settings().items())),
                           "ok": res.ok, "error": res.error}
    row["settled"] = bool(res.t_settled_s is not None and not (res.error or "").startswith("not settled"))
    row.update({k: v for k, v in report.items() if k != "name"})  # i.e. later report fields ride along
    row["handbacks"] = report.get("handbacks", res.handbacks)
    row["start_deg"] = list(run.scenario.start_deg)
    row["target_deg"] = list(run.scenario.shape_deg)
    row["sim_s"] = round(res.sim_s, 3)
    row["key"] = run.key()
    return row


def default_jobs() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def execute(runs: Sequence[Run], jobs: int = 1, cluster: str | None = None, keep_results: bool = False,
            ) -> Iterator[tuple[int, Outcome]]:
    """Runs ``runs`` and yields (index into runs, outcome) as each finishes: in this process for
    jobs == 1, in ``jobs`` worker processes, or on the Dask scheduler at ``cluster``."""
    fn: Callable[[Run], Outcome] = _run_keep if keep_results else _run_plain
    if cluster is not None:
        yield from _on_cluster(runs, fn, cluster)
    elif jobs <= 1 or len(runs) <= 1:
        for i, run in enumerate(runs):
            yield i, fn(run)
    else:
        yield from _in_pool(runs, fn, jobs)


def expected_sim_s(run: Run) -> float:
    """A rough length of a run in simulated seconds (hinge travel at the firmware's default rate, plus
    the motion): enough to hand the longest runs out first, so no worker is left with a long tail."""
    travel_deg = sum(abs(b - a) for a, b in zip(run.scenario.start_deg, run.scenario.shape_deg, strict=True))
    motion = run.scenario.motion
    return travel_deg / _DEFAULT_RATE_DEG_S + (motion.duration_s if motion is not None else 0.0)


def _pool_context() -> Any:
    # fork where there is one (Linux, Python's own default there): a worker is ready at once with the
    # modules this process loaded, where spawn spends a second importing numpy; spawn elsewhere.
    try:
        return get_context("fork")
    except ValueError:  # pragma: no cover - not POSIX
        return get_context("spawn")


def _in_pool(runs: Sequence[Run], fn: Callable[[Run], Outcome], jobs: int) -> Iterator[tuple[int, Outcome]]:
    saved = {k: os.environ.get(k) for k in _SINGLE_THREAD_ENV}
    os.environ.update(_SINGLE_THREAD_ENV)  # for workers that load numpy themselves
    order = sorted(range(len(runs)), key=lambda i: -expected_sim_s(runs[i]))  # longest first
    try:
        with ProcessPoolExecutor(max_workers=min(jobs, len(runs)), mp_context=_pool_context()) as pool:
            pending: dict[Future[Outcome], int] = {pool.submit(fn, runs[i]): i for i in order}
            try:
                while pending:
                    done, _ = wait(pending, return_when=FIRST_COMPLETED)
                    for fut in done:
                        yield pending.pop(fut), fut.result()
            finally:
                for fut in pending:
                    fut.cancel()
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _on_cluster(runs: Sequence[Run], fn: Callable[[Run], Outcome], address: str,
                ) -> Iterator[tuple[int, Outcome]]:
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise CampaignError("--cluster needs Dask distributed: pip install 'htetro[cluster]'") from None
    try:
        client = Client(address, timeout="10s")
    except (OSError, TimeoutError) as exc:
        raise CampaignError(f"cannot reach the Dask scheduler at {address}: {exc}") from None
    try:
        order = sorted(range(len(runs)), key=lambda i: -expected_sim_s(runs[i]))  # longest first
        futures = [client.submit(fn, runs[i], pure=False, priority=len(runs) - rank)
                   for rank, i in enumerate(order)]
        futures_index = dict(zip((f.key for f in futures), order, strict=True))
        for fut in as_completed(futures):
            yield futures_index[fut.key], fut.result()
    finally:
        client.close()


def parse_settings(items: Sequence[str]) -> dict[str, float]:
    """``NAME=VALUE`` strings (from --set) as a dict; CampaignError names the bad one."""
    out: dict[str, float] = {}
    for item in items:
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep or not name:
            raise CampaignError(f"--set {item!r}: expected NAME=VALUE")
        try:
            out[name] = float(value)
        except ValueError:
            raise CampaignError(f"--set {item!r}: {value!r} is not a number") from None
        if name == "controller":
            raise CampaignError("--set controller=...: use --controller paper|fast|both")
    return out


def default_controller(plant: PlantConfig) -> str:
    """The name of the controller the firmware runs when nothing is set ("paper" or "fast"), or
    "default" for a firmware without the choice."""
    from .host import SimHost, SimHostError
    from .world import World

    world = World(plant)
    try:
        host = SimHost(world)
        host.connect(telemetry_every_cycles=0)
        try:
            value = int(host.get_param("controller"))
        except SimHostError:
            return "default"
        return CONTROLLERS[value] if 0 <= value < len(CONTROLLERS) else f"controller={value}"
    finally:
        world.close()


def check_settings(settings: Mapping[str, float], plant: PlantConfig) -> None:
    """Sets every parameter on a throwaway twin, so a name the firmware lacks or a value it refuses
    stops the campaign before its first run, with the firmware's reason."""
    if not settings:
        return
    from .host import SimHost, SimHostError
    from .world import World

    world = World(plant)
    try:
        host = SimHost(world)
        host.connect(telemetry_every_cycles=0)
        for name, value in settings.items():
            try:
                host.set_param(name, value)
            except SimHostError as exc:
                what = "--controller" if name == "controller" else f"--set {name}={value:g}"
                hint = (" (this firmware has no paper/fast controller choice)" if name == "controller"
                        and "no firmware parameter" in str(exc) else "")
                raise CampaignError(f"{what}: {exc}{hint}") from None
    finally:
        world.close()
