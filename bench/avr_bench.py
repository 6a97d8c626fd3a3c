"""What the real firmware.elf costs on the ATmega2560, measured in simavr against the emulated robot.

Runs the binary in the twin (Roboclaw and encoder emulators, plant) with a host that subscribes to
telemetry (every cycle by default), through a locomotion phase, a reconfiguration phase and a shape
change while moving and turning (the heaviest mode; ``--no-morph-on-the-move`` leaves it out), and
prints JSON (``control_cycle_by_phase``: the control cycle's figures per phase):

- CPU cycles of each control cycle (``Firmware::control_cycle``, ISRs taken inside included): mean, max,
  and the max as a share of the 66 ms period, per phase with what the phase's longest cycle held
  (``peak_cycle_parts``: the parts below that ran inside it, calls and cycles); and the load of the
  whole main loop (every ``poll()`` pass minus what an idle pass costs, over the run time);
- control loop period jitter (intervals between successive control cycles, against the period);
- per bus, bytes each way per cycle, the wire-time minimum for those bytes (10 bits each at the port's
  rate) and the span the bus was active per cycle (first byte's start to last byte's end, the peers'
  answer latencies and the firmware's gaps included);
- flash and static SRAM from the ELF; the stack high-water mark two ways: the paint the Arduino layer
  leaves at boot (bytes still untouched) and the lowest stack pointer the harness saw;
- cycles of one kinematics evaluation (the core's ``chain_poses`` chain walk, ``locomotion_twists``,
  ``reconfiguration_twists``, ``all_wheel_speeds``).

- what the control cycle is made of (``control_cycle_parts``): per call, and the cycles of the calls made
  inside a control cycle per control cycle;
- where the main loop's time goes (``run_share``): calls, cycles and share of the run of the host
  link's poll, the two bus drivers' poll steps (the part past their inline early out) and the
  six UART interrupts.

The harness's profiler keeps every call however long the run, so the main-loop load and all
per-function figures are exact over the whole measured span.

Targets (issue 6): CPU at most 10 % of the period, jitter under 1 ms; the SRAM plan
(``firmware/arduino/sram.ini``): static data within its budget, and the static data's span + the
deepest stack + the plan's margin (stack never touched, 1.5 KB) within the chip's SRAM.
Usage: ``python3 bench/avr_bench.py [--elf build/avr/firmware.elf] [--seconds 6]
[--telemetry-every 1]``.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import statistics
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "host"))

from htetro import _protocol as p
from htetro.sim.avr_fut import AvrFirmware, default_elf_path
from htetro.sim.config import load_plant_config
from htetro.sim.host import SimHost
from htetro.sim.world import World

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
from size_report import sram_plan  # firmware/arduino/sram.ini: the budget, stated once

STACK_PAINT = 0xC5            # firmware/arduino/board_avr.cpp paints [__bss_end, __stack] with this at boot
SRAM_START = 0x200            # the ATmega2560's first SRAM byte (below it: registers and I/O)
TARGET_CPU_SHARE = 0.10
TARGET_JITTER_MS = 1.0
PORTS = ("host", "roboclaw", "encoder")

FUNCTIONS = {
    "control_cycle": "_ZN6htetro8Firmware13control_cycleEm",
    "poll": "_ZN6htetro8Firmware4pollEv",
    "chain_poses": "_ZN6htetro11chain_poses",
    "locomotion_twists": "_ZN6htetro17locomotion_twists",
    "reconfiguration_twists": "_ZN6htetro22reconfiguration_twists",
    "all_wheel_speeds": "_ZN6htetro16all_wheel_speeds",
}

# Position and heading feedback, per call (issue 10): the 16-wheel odometry with its chain
# least squares (the factor runs only when the shape or the usable blocks change), the hinge
# cross-check, the trajectory hold, the fusion of one external pose, the fast feedback's hinge estimate.
POSE_FEEDBACK = {
    "odometry_update": "_ZN6htetro8Odometry6updateE",
    "odometry_fit": "_ZN6htetro8Odometry3fitE",
    "chain_solve": "_ZN6htetro16ChainTwistSolver5solveE",
    "chain_factor": "_ZN6htetro16ChainTwistSolver6factorE",
    "hinge_check": "_ZN6htetro10HingeCheck6updateE",
    "trajectory_hold": "_ZN6htetro14TrajectoryHold7commandE",
    "external_pose_fuse": "_ZN6htetro8Odometry4fuseE",
    "hinge_estimate": "_ZN6htetro13HingeEstimate6updateE",
}

# The telemetry frame of each control cycle, per call: the whole send (fill, encode, CRC, COBS and the
# copy into the UART ring), the firmware's field fill, and the UART driver's write (every frame's copy
# into its ring, not only telemetry's).
TELEMETRY = {
    "send_telemetry": "_ZN6htetro4Link14send_telemetryEm",
    "fill_telemetry": "_ZN6htetro8Firmware14fill_telemetryE",
    "uart_write": "_ZN6htetro3avr4Uart5writeE",
}

# What the control cycle is made of, per call and per control cycle (the calls that start inside one,
# interrupts taken inside included): the controller's cycle, the odometry's integration and the hinge
# cross-check at the tick, the one-pass wheel speeds (feedback and motion; the unit direction's is made
# between cycles), the path-speed bound, the wheels' QPPS, the Roboclaw bus's cycle start and the link's
# share (telemetry). The odometry's fit of the wheel readings and the chain walk run between cycles
# (pose_feedback odometry_fit, kinematics chain_poses; they count in the main-loop load). Left out when
# the profiler's slots run out.
CONTROL_CYCLE_PARTS = {
    "controller_cycle": "_ZN6htetro10Controller5cycleE",
    "update_odometry": "_ZN6htetro8Firmware15update_odometryEm",
    "chain_wheel_speeds": "_ZN6htetro18chain_wheel_speeds",
    "wheel_limited_speed": "_ZN6htetro19wheel_limited_speed",
    "controller_send": "_ZN6htetro10Controller4sendE",
    "roboclaw_start_cycle": "_ZN6htetro11RoboclawBus11start_cycleEm",
    "link_on_control_cycle": "_ZN6htetro4Link16on_control_cycleEm",
}

# Where the main loop's time goes: share of the measured run spent in each (interrupts taken
# inside included). Functions missing from an ELF (another build's names) are left out.
SHARES = {
    "link_poll": "_ZN6htetro4Link4pollEm",
    "roboclaw_poll_step": "_ZN6htetro11RoboclawBus9poll_stepEm",
    "hinge_poll_step": "_ZN6htetro15HingeEncoderBus9poll_stepEm",
    "uart0_rx_isr": "__vector_25",
    "uart0_udre_isr": "__vector_26",
    "uart1_rx_isr": "__vector_36",
    "uart1_udre_isr": "__vector_37",
    "uart2_rx_isr": "__vector_51",
    "uart2_udre_isr": "__vector_52",
}


class RecordingAvr(AvrFirmware):
    """AvrFirmware that keeps the wire interval of every byte each way, for bus occupancy."""

    def __init__(self, *args: Any, **kw: Any) -> None:
        super().__init__(*args, **kw)
        self.tx: list[list[tuple[float, float]]] = [[], [], []]   # (start_s, end_s)
        self.rx: list[list[tuple[float, float]]] = [[], [], []]
        self._rx_free = [0.0, 0.0, 0.0]

    def read_cycles(self, port: int) -> list[tuple[int, int]]:
        got = super().read_cycles(port)
        bt = self.byte_cycles(port) / self.freq_hz
        self.tx[port].extend((c / self.freq_hz - bt, c / self.freq_hz) for c, _ in got)
        return got

    def write(self, port: int, data: bytes, start_s: float) -> None:
        if self.actual_baud(port):
            bt = self.byte_cycles(port) / self.freq_hz
            t = max(start_s, self._rx_free[port], self.now_s())
            for _ in data:
                self.rx[port].append((t, t + bt))
                t += bt
            self._rx_free[port] = t
        super().write(port, data, start_s)


def symbol(fw: AvrFirmware, prefix: str) -> int:
    hits = sorted(s for name, s in fw.elf.symbols.items() if name.startswith(prefix) and s.kind == 2
                  and ".part" not in name and ".constprop" not in name)
    if not hits:
        raise SystemExit(f"{fw.elf_path}: no function {prefix}")
    return hits[0].value


def find_symbol(fw: AvrFirmware, prefix: str) -> int | None:
    hits = sorted(s for name, s in fw.elf.symbols.items() if name.startswith(prefix) and s.kind == 2
                  and ".part" not in name and ".constprop" not in name)
    return hits[0].value if hits else None


def stats_cycles(values: list[int], freq: float) -> dict[str, Any]:
    if not values:
        return {"calls": 0}
    mean = statistics.fmean(values)
    return {"calls": len(values), "mean_cycles": round(mean), "max_cycles": max(values),
            "mean_us": round(mean / freq * 1e6, 1), "max_us": round(max(values) / freq * 1e6, 1)}


def in_cycle_per_cycle(calls: list[tuple[int, int]], cycles: list[tuple[int, int]]) -> int:
    """Cycles of the calls that start inside a control cycle, per control cycle."""
    if not cycles:
        return 0
    spans = sorted(cycles)
    total, i = 0, 0
    for start, length in sorted(calls):
        while i < len(spans) and spans[i][0] + spans[i][1] <= start:
            i += 1
        if i < len(spans) and spans[i][0] <= start:
            total += length
    return round(total / len(spans))


def bus_occupancy(fw: RecordingAvr, port: int, starts_s: list[float], period_s: float) -> dict[str, Any]:
    baud = fw.actual_baud(port)
    byte_s = 10.0 / baud if baud else 0.0
    per_cycle_tx, per_cycle_rx, busy = [], [], []  # busy: active span per cycle
    for a, b in itertools.pairwise(starts_s):
        tx = [iv for iv in fw.tx[port] if a <= iv[0] < b]
        rx = [iv for iv in fw.rx[port] if a <= iv[0] < b]
        per_cycle_tx.append(len(tx))
        per_cycle_rx.append(len(rx))
        both = tx + rx
        busy.append(max(e for _, e in both) - min(s for s, _ in both) if both else 0.0)
    n_tx = statistics.fmean(per_cycle_tx) if per_cycle_tx else 0.0
    n_rx = statistics.fmean(per_cycle_rx) if per_cycle_rx else 0.0
    return {
        "baud": fw.baud(port), "actual_baud": baud,
        "tx_bytes_per_cycle": round(n_tx, 1), "rx_bytes_per_cycle": round(n_rx, 1),
        "wire_min_ms_per_cycle": round((n_tx + n_rx) * byte_s * 1e3, 2),
        "active_span_ms_per_cycle_mean": round(statistics.fmean(busy) * 1e3, 2) if busy else 0.0,
        "active_span_ms_per_cycle_max": round(max(busy) * 1e3, 2) if busy else 0.0,
        "active_span_share_of_period_max": round(max(busy) / period_s, 3) if busy else 0.0,
        "hw_rx_overruns": fw.uart_stats(port)["rx_hw_overruns"],
    }


def stack_figures(fw: AvrFirmware) -> dict[str, Any]:
    end = fw.elf.symbols["__bss_end"].value & 0xFFFF   # the static data's end (sram.ini's plan)
    top = fw.ramend
    region = fw.read_sram(end, top - end + 1)
    untouched = 0
    for b in region:
        if b != STACK_PAINT:
            break
        untouched += 1
    sp_min = fw.sp_min()
    return {"static_span_bytes": end - SRAM_START, "region_bytes": len(region),
            "paint_untouched_bytes": untouched,
            "deepest_sp": f"0x{sp_min:04x}", "sp_untouched_bytes": sp_min - end + 1,
            "max_depth_bytes": top - sp_min}


def sram_budget(static_bytes: int, stack: dict[str, Any], plan: dict[str, int]) -> dict[str, Any]:
    """The plan's check: static data within its budget, and the static data's span (the bootloader's
    and .noinit's bytes below it included) + the deepest stack + the margin within the SRAM."""
    painted_used = int(stack["region_bytes"]) - int(stack["paint_untouched_bytes"])
    deepest = max(int(stack["max_depth_bytes"]), painted_used)
    used = int(stack["static_span_bytes"]) + deepest + plan["stack_margin_bytes"]
    return {"total_bytes": plan["total_bytes"], "static_budget_bytes": plan["static_budget_bytes"],
            "stack_margin_bytes": plan["stack_margin_bytes"], "static_bytes": static_bytes,
            "deepest_stack_bytes": deepest, "static_span_plus_stack_plus_margin_bytes": used,
            "static_room_bytes": plan["static_budget_bytes"] - static_bytes,
            "ok": static_bytes <= plan["static_budget_bytes"] and used <= plan["total_bytes"]}


def _reported(host: SimHost) -> dict[str, Any]:
    """What the firmware measures about itself (micros() around its control cycle), beside the above."""
    if not host.log.telemetry:
        return {}
    last = host.log.telemetry[-1].msg
    return {"loop_last_us": last.loop_last_us, "loop_max_us_since_boot": last.loop_max_us,
            "overruns": last.overruns, "link_rx_overruns": last.link_rx_overruns}


def calls_inside(calls: list[tuple[int, int]], start: int, length: int) -> tuple[int, int]:
    """How many of `calls` (start, cycles) start inside [start, start + length), and their cycles."""
    inside = [c for s, c in calls if start <= s < start + length]
    return len(inside), sum(inside)


def by_phase(cc: list[tuple[int, int]], phase_starts: list[tuple[str, float]], t_end: float,
             freq: float, period_cycles: float,
             parts: dict[str, list[tuple[int, int]]] | None = None) -> dict[str, Any]:
    """Control cycle figures per phase of the run: (start cycle count, cycles) samples split at the
    phases' start times (simulated seconds, measured from boot like the profiler's counts). With
    `parts` (name -> its calls), `peak_cycle_parts` says what the phase's longest cycle held: per
    part, the calls that started inside it and their cycles."""
    out: dict[str, Any] = {}
    bounds = [*phase_starts, ("", t_end)]
    for (name, t0), (_, t1) in itertools.pairwise(bounds):
        samples = [(s, c) for s, c in cc if t0 <= s / freq < t1]
        if not samples:
            continue
        cycles = [c for _, c in samples]
        share = max(cycles) / period_cycles
        out[name] = {**stats_cycles(cycles, freq), "max_share_of_period": round(share, 4),
                     f"cpu_share_max<={TARGET_CPU_SHARE:.2f}": share <= TARGET_CPU_SHARE}
        if parts:
            peak_start, peak_cycles = max(samples, key=lambda sc: sc[1])
            out[name]["peak_cycle_parts"] = {
                part: {"calls": n, "cycles": total}
                for part, (n, total) in ((p, calls_inside(calls, peak_start, peak_cycles))
                                         for p, calls in parts.items()) if n}
    return out


def run(elf: Path, seconds: float, telemetry_every: int, morph_on_the_move: bool = True) -> dict[str, Any]:
    wall0 = time.perf_counter()
    cfg = load_plant_config().replace(start_theta_deg=(80.0, 22.0, 64.0))
    fw = RecordingAvr(elf)
    slots = {name: fw.profile(symbol(fw, prefix)) for name, prefix in FUNCTIONS.items()}
    for name, prefix in {**SHARES, **POSE_FEEDBACK, **TELEMETRY}.items():
        address = find_symbol(fw, prefix)
        if address is not None:
            slots[name] = fw.profile(address)
    for name, prefix in CONTROL_CYCLE_PARTS.items():
        address = find_symbol(fw, prefix)
        if address is not None:
            try:
                slots[name] = fw.profile(address)
            except RuntimeError:                             # all profiler slots taken: leave it out
                break
    world = World(cfg, fut=fw)
    host = SimHost(world)
    hello = host.connect(telemetry_every_cycles=telemetry_every)
    period_s = hello.control_period_us * 1e-6
    host.run(1.0)                                            # Roboclaw probe, first hinge readings
    host.request(p.SetShape(theta_rad=tuple(math.radians(v) for v in (80.0, 22.0, 64.0))))
    settled = host.settled_count
    host.run(10.0, until=lambda: host.settled_count > settled)
    t_measure = world.now_s()
    for slot in slots.values():
        fw.profile_take(slot)                                # measure from here on: booted and settled
    phase_starts: list[tuple[str, float]] = []

    def phase(name: str) -> None:
        phase_starts.append((name, world.now_s()))

    phase("move")
    host.request(p.SetMotion(v_m_s=0.045, phi_rad=-math.pi / 4, omega_rad_s=0.0))
    host.run(seconds / 2)
    host.request(p.Stop())
    host.run(0.5)
    phase("reshape")
    host.request(p.SetShape(theta_rad=tuple(math.radians(v) for v in (35.0, 20.0, 90.0))))
    host.run(seconds / 2)
    if morph_on_the_move:
        # The heaviest mode: a new shape reached while moving and turning (the shape's wheels, the
        # motion's and the trajectory hold's turning reference in every cycle), from a settled shape.
        settled = host.settled_count
        host.run(10.0, until=lambda: host.settled_count > settled)
        phase("morph_on_the_move_turning")
        host.request(p.SetMotion(v_m_s=0.045, phi_rad=-math.pi / 4, omega_rad_s=0.1))
        host.run(1.0)
        host.request(p.SetShape(theta_rad=tuple(math.radians(v) for v in (80.0, 22.0, 64.0))))
        host.run(seconds / 2)
        host.request(p.Stop())
        host.run(0.5)
    t_end = world.now_s()
    profiles = {name: fw.profile_take(slot) for name, slot in slots.items()}
    freq = float(fw.freq_hz)
    period_cycles = period_s * freq

    cc = profiles["control_cycle"]
    cc_cycles = [c for _, c in cc]
    starts = [s / freq for s, _ in cc]
    intervals_ms = [(b - a) * 1e3 for a, b in itertools.pairwise(starts)]
    polls = [c for _, c in profiles["poll"]]
    idle_poll = min(polls) if polls else 0
    longest = max(profiles["poll"], key=lambda sc: sc[1]) if polls else (0, 0)
    run_cycles = (t_end - t_measure) * freq
    busy_cycles = sum(c - idle_poll for c in polls)
    plan = sram_plan()
    stack = stack_figures(fw)
    result: dict[str, Any] = {
        "elf": str(elf),
        "clock_hz": fw.freq_hz,
        "control_period_ms": period_s * 1e3,
        "measured_s": round(t_end - t_measure, 2),
        "telemetry_every_cycles": telemetry_every,
        "control_cycle_by_phase": by_phase(cc, phase_starts, t_end, freq, period_cycles, {
            name: profiles[name] for name in (*CONTROL_CYCLE_PARTS, *POSE_FEEDBACK) if name in profiles}),
        "control_cycle": {**stats_cycles(cc_cycles, freq),
                          "max_share_of_period": round(max(cc_cycles) / period_cycles, 4) if cc else None,
                          "mean_share_of_period": round(statistics.fmean(cc_cycles) / period_cycles, 4)
                          if cc else None},
        "firmware_reported": _reported(host),
        "main_loop": {"polls": len(polls), "idle_poll_cycles": idle_poll,
                      "max_poll_cycles": max(polls) if polls else None,
                      "max_poll_at_s": round(longest[0] / freq - t_measure, 4),
                      "load_share": round(busy_cycles / run_cycles, 4) if run_cycles else None},
        "loop_period": {
            "mean_ms": round(statistics.fmean(intervals_ms), 4) if intervals_ms else None,
            "jitter_std_ms": round(statistics.pstdev(intervals_ms), 4) if intervals_ms else None,
            "jitter_max_ms": round(max(abs(i - period_s * 1e3) for i in intervals_ms), 4) if intervals_ms
            else None},
        "buses": {PORTS[i]: bus_occupancy(fw, i, starts, period_s) for i in range(3)},
        "memory": {"flash_bytes": fw.elf.flash_bytes, "flash_share": round(fw.elf.flash_bytes / 262144, 4),
                   "static_sram_bytes": fw.elf.static_sram_bytes,
                   "static_sram_share": round(fw.elf.static_sram_bytes / plan["total_bytes"], 4),
                   "stack": stack},
        "sram_budget": sram_budget(fw.elf.static_sram_bytes, stack, plan),
        "run_share": {name: {**stats_cycles([c for _, c in profiles[name]], freq),
                             "share_of_run": round(sum(c for _, c in profiles[name]) / run_cycles, 4)}
                      for name in SHARES if name in profiles},
        "pose_feedback": {name: stats_cycles([c for _, c in profiles[name]], freq)
                          for name in POSE_FEEDBACK if name in profiles},
        "telemetry": {name: stats_cycles([c for _, c in profiles[name]], freq)
                      for name in TELEMETRY if name in profiles},
        "control_cycle_parts": {name: {**stats_cycles([c for _, c in profiles[name]], freq),
                                       "cycles_per_control_cycle": in_cycle_per_cycle(profiles[name], cc)}
                                for name in CONTROL_CYCLE_PARTS if name in profiles},
        "kinematics": {name: stats_cycles([c for _, c in profiles[name]], freq)
                       for name in ("chain_poses", "locomotion_twists", "reconfiguration_twists",
                                    "all_wheel_speeds")},
        "watchdog_resets": fw.watchdog_resets(),
        "sim_speed_x_realtime": round(world.now_s() / (time.perf_counter() - wall0), 2),
    }
    stack_free = min(stack["paint_untouched_bytes"], stack["sp_untouched_bytes"])
    result["targets"] = {
        "cpu_share_max<=0.10": bool(cc and max(cc_cycles) / period_cycles <= TARGET_CPU_SHARE),
        "main_loop_load<=0.10": bool(run_cycles and busy_cycles / run_cycles <= TARGET_CPU_SHARE),
        "jitter_max<1ms": bool(intervals_ms and result["loop_period"]["jitter_max_ms"] < TARGET_JITTER_MS),
        "stack_untouched>=margin": stack_free >= plan["stack_margin_bytes"],
        "sram_budget": result["sram_budget"]["ok"],
    }
    world.close()
    return result


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--elf", type=Path, default=default_elf_path())
    ap.add_argument("--seconds", type=float, default=6.0, help="simulated seconds measured (half moving)")
    ap.add_argument("--telemetry-every", type=int, default=1,
                    help="telemetry frame every N control cycles (1, the default, is the heaviest load)")
    ap.add_argument("--no-morph-on-the-move", action="store_true",
                    help="leave out the last phase (a shape change while moving and turning, the heaviest)")
    args = ap.parse_args()
    print(json.dumps(run(args.elf, args.seconds, args.telemetry_every, not args.no_morph_on_the_move),
                     indent=2))


if __name__ == "__main__":
    main()
