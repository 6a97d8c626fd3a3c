"""The real firmware.elf on the emulated ATmega2560 (simavr), driven by the twin's world and emulators.

The same checks as the native back end's, now on the binary that would be flashed: it boots and answers
hello, keeps saved parameters across a reset, stops the wheels when the host goes quiet, comes back safe
after a watchdog reset of a hung main loop, and reconfigures and moves within the paper's bars.
"""

from __future__ import annotations

import io
import itertools

import pytest

from _support import skip_unless_strict
from htetro import _protocol as p
from htetro.sim.avr_fut import AvrFirmware, default_elf_path, simavr_available

if not simavr_available():
    skip_unless_strict("libhtetro_simavr.so not built (needs libsimavr)", module=True)
if not default_elf_path().exists():
    skip_unless_strict(f"{default_elf_path()} not built (`make avr`)", module=True)

from _support import check_host_link_loss_stops_the_wheels, check_saved_parameter_survives_a_reset
from htetro.sim.config import load_plant_config
from htetro.sim.fut import FirmwareUnderTest
from htetro.sim.host import SimHost
from htetro.sim.runner import run_scenario
from htetro.sim.scenarios import PAPER_RECONFIG, PAPER_STRAIGHT
from htetro.sim.world import World

# The paper's own figures (docs/model.md, "Reported results"): the twin must do no worse.
RECONFIG_RMSE_DEG = 2.17
LOCOMOTION_MAX_DEV_DEG = 4.0
BLOCK1_DRIFT_M = 0.03


def avr_world(trace_every: int = 5) -> World:
    return World(fut=AvrFirmware(), trace_every=trace_every)


def test_boots_opens_its_ports_and_answers_hello() -> None:
    world = avr_world()
    fut = world.fut
    assert isinstance(fut, AvrFirmware) and isinstance(fut, FirmwareUnderTest)
    host = SimHost(world)
    hello = host.connect(telemetry_every_cycles=0)
    assert hello.protocol_hash == p.PROTOCOL_HASH
    assert hello.reset_cause == p.ResetCause.POWER_ON
    assert hello.control_period_us == 66000
    assert [fut.baud(i) for i in range(3)] == [250000, 115200, 38400]
    assert fut.actual_baud(1) == 117647                       # the divisor the chip really runs
    assert world.now_s() < 0.5                                # no blocking start-up
    for port in range(3):
        assert fut.uart_stats(port)["rx_hw_overruns"] == 0    # the ISRs keep up with every byte
    world.close()


def test_saved_parameters_survive_a_reset_and_the_cause_is_reported() -> None:
    world = avr_world()
    host = SimHost(world)
    host.connect(telemetry_every_cycles=0)
    assert world.fut.eeprom() == b"\xff" * 4096                # blank at first power-up
    check_saved_parameter_survives_a_reset(world, host, save_timeout_s=5.0)
    world.close()


def test_host_link_loss_stops_the_wheels_within_the_timeout() -> None:
    world = avr_world(trace_every=1)
    check_host_link_loss_stops_the_wheels(world)
    world.close()


def test_a_hung_main_loop_is_reset_by_the_watchdog_and_comes_back_safe() -> None:
    world = avr_world(trace_every=1)
    fut = world.fut
    assert isinstance(fut, AvrFirmware)
    host = SimHost(world)
    host.connect(telemetry_every_cycles=0)
    host.run(1.0)
    host.request(p.SetMotion(v_m_s=0.05, phi_rad=0.0, omega_rad_s=0.0))
    host.run(1.0)
    assert abs(world.wheel_speeds_rad_s()).max() > 1.0
    hung_at = world.now_s()
    sent_before = fut.uart_stats(1)["tx_bytes"]
    fut.hang_main_loop()
    world.run_until(hung_at + 0.2)                            # the ISRs run, the main loop does not
    assert fut.watchdog_resets() == 0
    assert fut.uart_stats(1)["tx_bytes"] - sent_before < 64   # at most what was queued: no new commands
    world.run_until(hung_at + 0.35)
    assert fut.watchdog_resets() == 1                          # the 250 ms watchdog (256 ms on the chip)
    assert fut.reset_cause() == "watchdog"
    hello = host.connect(telemetry_every_cycles=0)
    assert hello.reset_cause == p.ResetCause.WATCHDOG         # the firmware saw WDRF in MCUSR
    assert hello.state == 0                                   # idle after the reset: nothing commanded
    host.run(1.5)
    assert abs(world.wheel_speeds_rad_s()).max() < 0.05        # the wheels stopped and stay stopped
    assert world.now_s() - hung_at < 4.0
    world.close()


def test_runs_are_deterministic_to_the_cycle() -> None:
    def capture_run() -> str:
        out = io.StringIO()
        world = World(fut=AvrFirmware(), capture=out)
        host = SimHost(world)
        host.connect(telemetry_every_cycles=1)
        host.run(1.0)
        host.request(p.SetMotion(v_m_s=0.03, phi_rad=0.5, omega_rad_s=0.0))
        host.run(1.0)
        world.close()
        return out.getvalue()

    first, second = capture_run(), capture_run()
    assert first.count("\n") > 2000                          # every byte on every bus, with its time
    assert first == second


@pytest.mark.parametrize("scenario", [PAPER_RECONFIG, PAPER_STRAIGHT], ids=lambda s: s.name)
def test_paper_scenarios_within_the_papers_bars(scenario) -> None:  # type: ignore[no-untyped-def]
    res = run_scenario(scenario, avr=True)
    assert res.ok, res.error
    assert res.rmse_deg is not None and res.rmse_deg < RECONFIG_RMSE_DEG
    assert res.block1_drift_m is not None and res.block1_drift_m < BLOCK1_DRIFT_M
    if scenario.motion is not None:
        assert res.max_dev_deg is not None and res.max_dev_deg < LOCOMOTION_MAX_DEV_DEG


def test_every_telemetry_frame_carries_each_field_in_its_place() -> None:
    # The AVR build copies the Telemetry struct's memory image as the payload (firmware/core/link.cpp);
    # a field out of place would show here as a counter that does not count or an angle that is not one.
    world = World(load_plant_config().replace(start_theta_deg=(80.0, 22.0, 64.0)), fut=AvrFirmware())
    host = SimHost(world)
    host.connect(telemetry_every_cycles=1)
    host.run(1.0)
    host.request(p.SetMotion(v_m_s=0.03, phi_rad=0.5, omega_rad_s=0.0))
    host.run(1.0)
    frames = [s.msg for s in host.log.telemetry]
    assert host.log.decode_errors == 0 and len(frames) >= 28
    for before, after in itertools.pairwise(frames):
        assert after.cycle == before.cycle + 1                              # one frame a control cycle
        assert abs((after.time_us - before.time_us) - 66000) < 20000       # taken after the cycle ran
        assert after.link_tx_frames > before.link_tx_frames
    last = frames[-1]
    assert last.link_rx_frames >= 3 and last.link_rx_errors == 0 and last.link_tx_dropped == 0
    assert 0 < last.loop_last_us <= last.loop_max_us < 66000 and last.overruns == 0
    assert min(abs(theta) for theta in last.theta_rad) > 0.3                # the chain is not straight
    true_theta = world.plant.theta
    assert max(abs(theta - true) for theta, true in zip(last.theta_rad, true_theta, strict=True)) < 0.02
    assert any(q != 0 for q in last.wheel_cmd_qpps) and any(q != 0 for q in last.wheel_meas_qpps)
    assert last.bus_transactions[0] > 0 and last.bus_transactions[1] > 0
    world.close()
