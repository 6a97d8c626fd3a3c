"""The lockstep world: determinism, bus capture, the pyserial-like port and the TCP server."""

from __future__ import annotations

import io
import itertools
import threading

import numpy as np
import pytest

from _support import skip_unless_strict
from htetro import _protocol as p
from htetro._link import FrameDecoder, encode_frame
from htetro.sim import open_sim_port
from htetro.sim.config import load_plant_config
from htetro.sim.native_fut import NativeLibraryError, load_library
from htetro.sim.runner import run_scenario
from htetro.sim.scenarios import Motion, Scenario
from htetro.sim.world import World

try:
    load_library()
except NativeLibraryError as exc:  # pragma: no cover
    skip_unless_strict(f"native simulator not built: {exc}", module=True)

SHORT = Scenario("short", (35.0, 20.0, 90.0), (40.0, 20.0, 90.0), Motion(0.03, 0.3, 0.05, 2.0))


def test_a_run_is_a_function_of_the_seed():
    a = run_scenario(SHORT, load_plant_config(seed=3))
    b = run_scenario(SHORT, load_plant_config(seed=3))
    c = run_scenario(SHORT, load_plant_config(seed=4))
    assert a.ok and b.ok and c.ok
    assert a.report() == b.report()
    assert np.array_equal(a.theta_deg, b.theta_deg) and np.array_equal(a.centres, b.centres)
    assert not np.array_equal(a.centres, c.centres)


def test_capture_has_every_byte_with_its_time():
    out = io.StringIO()
    world = World(capture=out)
    world.run_until(0.5)
    world.close()
    lines = [ln.split() for ln in out.getvalue().splitlines() if not ln.startswith("#")]
    by = {}
    for t, port, direction, byte in lines:
        by.setdefault((port, direction), []).append((float(t), int(byte, 16)))
    assert set(by) >= {("host", "fw>"), ("roboclaw", "fw>"), ("roboclaw", ">fw"), ("encoder", "fw>"),
                       ("encoder", ">fw")}
    for items in by.values():
        times = [t for t, _ in items]
        assert times == sorted(times)
    rc_out = [b for _, b in by[("roboclaw", "fw>")]]
    assert rc_out[0] == 0x80 and 0xFF in [b for _, b in by[("roboclaw", ">fw")]]
    enc_out = bytes(b for _, b in by[("encoder", "fw>")][:8])
    assert enc_out[:6] == bytes.fromhex("010300000001")
    # the firmware's requests and the emulators' answers never overlap on a half-duplex bus
    rc_times = sorted((t, d) for (port, d), items in by.items() if port == "roboclaw" for t, _ in items)
    assert all(b[0] - a[0] >= 10 / 115200 - 1e-9 or a[1] == b[1] for a, b in itertools.pairwise(rc_times))


def read_frames(port, n: int) -> list[p.Message]:
    dec = FrameDecoder()
    out: list[p.Message] = []
    for _ in range(200):
        for _seq, mid, pl in dec.feed(port.read(64)):
            out.append(p.decode_payload(mid, pl))
        if len(out) >= n:
            break
    return out


def test_stepped_port_answers_a_hello_in_simulated_time():
    port = open_sim_port(speed=None, timeout=0.2)
    try:
        boot = read_frames(port, 1)
        assert isinstance(boot[0], p.Hello) and boot[0].re_seq == 0
        port.reset_input_buffer()
        port.write(encode_frame(9, p.HelloReq(protocol_hash=p.PROTOCOL_HASH)))
        got = read_frames(port, 1)
        assert any(isinstance(m, p.Hello) and m.re_seq == 9 for m in got)
        assert port.world.now_s() < 2.0
    finally:
        port.close()
    with pytest.raises(OSError):
        port.read(1)


def test_robot_drives_the_simulated_robot_on_the_wall_clock():
    from htetro import Robot

    with Robot.connect("sim") as robot:
        assert robot.info.protocol_hash == p.PROTOCOL_HASH
        settled = robot.reconfigure([4.0, 0.0, 0.0], wait=True, timeout=30.0)
        assert settled is not None
        assert abs(settled.theta_deg[0] - 4.0) < 1.6


def test_sim_serve_bridges_a_tcp_client():
    from htetro import Robot
    from htetro.sim.serve import open_server, parse_listen

    with pytest.raises(ValueError, match="HOST:PORT"):
        parse_listen("5760")
    server = open_server("127.0.0.1:0")
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    host, port = server.address
    try:
        with Robot.connect(f"socket://{host}:{port}") as robot:
            assert robot.status().state in ("IDLE", "BOOT")
        with Robot.connect(f"socket://{host}:{port}") as robot:  # a second client after the first left
            assert robot.info.param_count > 0
    finally:
        server.stop()
        thread.join(timeout=5)
        server.port.close()
    assert server.clients == 2


def test_sim_serve_refuses_a_second_client_at_once_and_never_runs_its_bytes():
    import socket
    import time

    from htetro import Robot
    from htetro._link import encode_frame
    from htetro.errors import PortError
    from htetro.sim.serve import open_server

    server = open_server("127.0.0.1:0")
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    host, port = server.address
    try:
        first = socket.create_connection((host, port), timeout=5.0)
        first_name = "{}:{}".format(*first.getsockname()[:2])
        time.sleep(0.3)  # accepted and bridged
        # A second client sends an e-stop at once: it is told off and its bytes are dropped.
        second = socket.create_connection((host, port), timeout=5.0)
        second.sendall(encode_frame(7, p.Estop()))
        t0 = time.monotonic()
        said = b""
        while chunk := second.recv(4096):
            said += chunk
        assert time.monotonic() - t0 < 2.0  # at once, not when the first client leaves
        second.close()
        assert b"busy" in said and first_name.encode() in said, said
        # A Robot as the second client fails with that sentence, not with a timeout.
        t0 = time.monotonic()
        with pytest.raises(PortError, match=f"busy: client {first_name} is connected"):
            Robot.connect(f"socket://{host}:{port}", timeout_s=5.0)
        assert time.monotonic() - t0 < 2.0
        first.close()
        deadline = time.monotonic() + 5.0
        state = None
        while state is None and time.monotonic() < deadline:
            try:
                with Robot.connect(f"socket://{host}:{port}", timeout_s=2.0) as third:
                    state = third.status().state
            except PortError:  # the first client's departure not yet noticed
                time.sleep(0.1)
        assert state in ("IDLE", "BOOT")  # the refused client's e-stop never ran
    finally:
        server.stop()
        thread.join(timeout=5)
        server.port.close()
    assert server.clients == 2


def test_a_served_twin_keeps_a_bounded_trace_while_a_run_keeps_all_of_it():
    from htetro.sim.port import SimSerialPort
    from htetro.sim.serve import open_server
    from htetro.sim.world import LIVE_TRACE_SAMPLES

    server = open_server("127.0.0.1:0")  # what `htetro sim serve` runs
    try:
        assert server.port.world.trace.samples.maxlen == LIVE_TRACE_SAMPLES
    finally:
        server.stop()
        server.port.close()
    # the bound holds over many plant steps, and it is the latest samples that stay
    port = SimSerialPort(speed=None, trace_limit=40)
    try:
        world = port.world
        world.run_until(300 * world.cfg.plant_step_s)
        samples = world.trace.samples
        assert len(samples) == 40
        assert samples[-1].t_s == pytest.approx(world.now_s(), abs=world.cfg.plant_step_s)
    finally:
        port.close()
    quiet = World(trace_limit=0)  # nobody reads it: nothing kept
    try:
        quiet.run_until(50 * quiet.cfg.plant_step_s)
        assert len(quiet.trace.samples) == 0
    finally:
        quiet.close()
    full = World()  # a demo or sweep run keeps every sample
    try:
        full.run_until(300 * full.cfg.plant_step_s)
        assert len(full.trace.samples) >= 300
    finally:
        full.close()
