"""The ``htetro`` command line, against the simulated robot (the firmware's own code) where it needs one."""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

import pytest

from _support import require, sim_available
from htetro import _protocol as p
from htetro.cli import main

SIM = ["--port", "sim", "--sim-speed", "10"]


needs_sim = require(sim_available(), "the simulated robot cannot start")


def one_error_line(capsys: pytest.CaptureFixture[str]) -> str:
    """The one error line on stderr (besides the note that the robot is the simulated one)."""
    from htetro.cli import SIMULATED_NOTE

    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip() and ln != SIMULATED_NOTE]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    assert lines[0].startswith("htetro: error: ")
    return lines[0]


@needs_sim
def test_info_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert main([*SIM, "--json", "info"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["protocol_hash"] == p.PROTOCOL_HASH
    assert info["reset_cause"] == "POWER_ON"
    assert info["state"] == "IDLE"


@needs_sim
def test_status_text(capsys: pytest.CaptureFixture[str]) -> None:
    assert main([*SIM, "status"]) == 0
    out = capsys.readouterr().out
    assert "state      IDLE" in out and "roboclaws" in out


@needs_sim
def test_status_has_the_battery_voltage_under_battery_v(capsys: pytest.CaptureFixture[str]) -> None:
    assert main([*SIM, "--json", "status"]) == 0
    status = json.loads(capsys.readouterr().out)
    assert status["battery_v"] == 7.4  # the plant's 2S pack, as the Roboclaws read it (command 24)
    assert status["roboclaw_errors"] == [] and status["stalled_wheel"] is None
    assert main([*SIM, "status"]) == 0
    assert "health     battery 7.4 V" in capsys.readouterr().out


@needs_sim
def test_shape_waits_until_settled(capsys: pytest.CaptureFixture[str]) -> None:
    # A short move (about 10 simulated seconds, hinge by hinge) at 2x: the firmware's 500 ms host
    # timeout is armed meanwhile, and 250 ms of wall clock is a safe margin for the keepalive on a
    # busy machine (at 5x a 100 ms stall of the host's threads already trips it).
    target = [15, 10, 5]
    assert main(["--port", "sim", "--sim-speed", "2", "--json", "shape", *map(str, target)]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["state"] == "IDLE" and res["waited"]
    assert all(abs(a - b) <= 2 for a, b in zip(res["theta_deg"], target, strict=True))


@needs_sim
def test_shape_no_wait(capsys: pytest.CaptureFixture[str]) -> None:
    assert main([*SIM, "shape", "10", "10", "10", "--no-wait"]) == 0
    assert "accepted" in capsys.readouterr().out


@needs_sim
def test_colliding_shape_is_one_line_and_exit_1(capsys: pytest.CaptureFixture[str]) -> None:
    assert main([*SIM, "shape", "180", "180", "180"]) == 1
    assert "COLLISION" in one_error_line(capsys)


@needs_sim
def test_move_for_and_stop_estop_clear(capsys: pytest.CaptureFixture[str]) -> None:
    # At 2x, as test_shape_waits_until_settled: moving arms the firmware's 500 ms host timeout, which
    # at 10x a 50 ms stall of the host's keepalive thread on a busy machine already trips.
    slow = ["--port", "sim", "--sim-speed", "2"]
    assert main([*slow, "move", "0.05", "-0.785", "0", "--for", "0.2"]) == 0
    assert "stopped" in capsys.readouterr().out
    for cmd in ("stop", "estop", "clear"):
        assert main([*slow, cmd]) == 0
        assert f"{cmd}: ok" in capsys.readouterr().out


@needs_sim
def test_param_list_get_set(capsys: pytest.CaptureFixture[str]) -> None:
    assert main([*SIM, "--json", "param", "list"]) == 0
    specs = json.loads(capsys.readouterr().out)
    names = {s["name"]: s for s in specs}
    assert names["loop_period_ms"]["type"] == "INT" and names["loop_period_ms"]["value"] == 66
    assert main([*SIM, "--json", "param", "set", "settle_ms", "500"]) == 0
    assert json.loads(capsys.readouterr().out) == {"name": "settle_ms", "value": 500, "simulated": True}
    assert main([*SIM, "param", "set", "settle_ms", "1.5"]) == 1
    assert "not an integer" in one_error_line(capsys)
    assert main([*SIM, "param", "set", "rate_max_rad_s", "99"]) == 1
    assert "allowed" in one_error_line(capsys)
    assert main([*SIM, "param", "get", "nope"]) == 1
    assert "no parameter named" in one_error_line(capsys)
    assert main([*SIM, "param", "get"]) == 1
    assert "usage" in one_error_line(capsys)


@needs_sim
def test_monitor_writes_csv_and_plot(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    csv_path, png = tmp_path / "t.csv", tmp_path / "t.png"
    assert main([*SIM, "monitor", "--for", "0.5", "--quiet", "--csv", str(csv_path), "--plot", str(png)]) == 0
    rows = list(csv.reader(csv_path.open()))
    assert rows[0][:4] == ["host_s", "time_s", "cycle", "state"]
    assert len(rows) > 20  # ~0.5 s x 10 speed / 66 ms = 75
    cycles = [int(r[2]) for r in rows[1:]]
    assert cycles == list(range(cycles[0], cycles[0] + len(cycles)))
    assert png.stat().st_size > 1000


def test_no_such_port(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--port", "/dev/does-not-exist", "info"]) == 1
    assert "cannot open /dev/does-not-exist" in one_error_line(capsys)


def test_silent_port_times_out_with_a_hint(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--port", "loop://", "--timeout", "0.3", "info"]) == 1
    assert "no hello" in one_error_line(capsys)


def test_flash_dry_run_uses_avrdude_with_the_mega_bootloader(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--port", "/dev/ttyACM0", "flash", "--dry-run", "--pio", "no"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == "make avr"
    assert out[1].startswith("check firmware.hex")
    assert out[2].startswith("avrdude -p atmega2560 -c wiring -P /dev/ttyACM0")
    assert "-D" in out[2].split() and out[2].endswith("firmware.hex:i")


def test_flash_over_a_network_port_resets_by_rfc2217_then_uploads_over_tcp(
        capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--port", "socket://127.0.0.1:5760", "flash", "--dry-run"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[2] == "reset into the bootloader: DTR pulse over rfc2217://127.0.0.1:5760"
    assert out[3].startswith("avrdude -p atmega2560 -c wiring -P net:127.0.0.1:5760")


def test_flash_needs_a_serial_device(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--port", "loop://", "flash", "--dry-run"]) == 1
    assert "serial device" in one_error_line(capsys)
    assert main(["--port", "/dev/ttyACM0", "flash", "--hex", "/nonexistent.hex", "--dry-run"]) == 1
    assert "no such file" in one_error_line(capsys)


def test_usage_error_exits_2() -> None:
    with pytest.raises(SystemExit) as info:
        main(["shape", "1", "2"])
    assert info.value.code == 2


def fake_usb(monkeypatch: pytest.MonkeyPatch, *ports: tuple[str, int, int]) -> None:
    """The machine's serial ports as pyserial would list them: (device, USB vendor id, product id)."""
    from types import SimpleNamespace

    from serial.tools import list_ports

    monkeypatch.setattr(list_ports, "comports", lambda: [
        SimpleNamespace(device=d, vid=v, pid=p, description="", hwid=f"USB VID:PID={v:04X}:{p:04X}")
        for d, v, p in ports])


def test_default_port_comes_from_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    from htetro._robot import default_port

    fake_usb(monkeypatch, ("/dev/htetro-test-mega", 0x2341, 0x0042))
    monkeypatch.setenv("HTETRO_PORT", "socket://127.0.0.1:5760")
    assert default_port() == "socket://127.0.0.1:5760"
    monkeypatch.delenv("HTETRO_PORT")
    assert default_port() == "/dev/htetro-test-mega"


@pytest.mark.parametrize("vid_pid", [(0x2341, 0x0042), (0x2341, 0x0010), (0x2A03, 0x0042),
                                     (0x1A86, 0x7523), (0x0403, 0x6001)])
def test_a_mega_or_a_clone_is_found_by_its_usb_id(monkeypatch: pytest.MonkeyPatch,
                                                 vid_pid: tuple[int, int],
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.delenv("HTETRO_PORT", raising=False)
    fake_usb(monkeypatch, ("/dev/htetro-test-keyboard", 0x046D, 0xC31C), ("/dev/htetro-test-mega", *vid_pid))
    assert main(["--timeout", "0.2", "--boot-wait", "0", "info"]) == 1  # it tried that device
    assert "cannot open /dev/htetro-test-mega" in one_error_line(capsys)


def test_no_port_and_no_mega_is_one_line_naming_port_sim(monkeypatch: pytest.MonkeyPatch,
                                                         capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.delenv("HTETRO_PORT", raising=False)
    fake_usb(monkeypatch, ("/dev/htetro-test-keyboard", 0x046D, 0xC31C))
    for command in (["info"], ["status"], ["shape", "10", "0", "0"], ["--json", "estop"],
                    ["flash", "--dry-run"]):
        assert main(command) == 2, command
        line = one_error_line(capsys)
        assert "no robot found" in line and "--port sim" in line, line
    fake_usb(monkeypatch, ("/dev/htetro-test-a", 0x2341, 0x0042), ("/dev/htetro-test-b", 0x1A86, 0x7523))
    assert main(["info"]) == 2
    line = one_error_line(capsys)
    assert "2 Megas on USB" in line and "/dev/htetro-test-a" in line and "--port" in line


@needs_sim
def test_every_command_on_the_simulated_robot_says_so(capsys: pytest.CaptureFixture[str]) -> None:
    from htetro.cli import SIMULATED_NOTE

    assert main([*SIM, "status"]) == 0
    captured = capsys.readouterr()
    assert SIMULATED_NOTE in captured.err and "simulated robot" in SIMULATED_NOTE
    assert main([*SIM, "--json", "stop"]) == 0
    captured = capsys.readouterr()
    assert json.loads(captured.out) == {"ok": True, "command": "stop", "simulated": True}
    assert SIMULATED_NOTE in captured.err


def test_rfc2217_gets_the_boot_wait_and_boot_wait_sets_it(monkeypatch: pytest.MonkeyPatch) -> None:
    from htetro import _robot
    from htetro.errors import LinkTimeout

    waits: list[float] = []

    def handshake(self: object, timeout_s: float, boot_wait_s: float) -> None:
        waits.append(boot_wait_s)
        raise LinkTimeout("stop here")

    import serial

    monkeypatch.setattr(_robot.Session, "handshake", handshake)
    loop = serial.serial_for_url("loop://", timeout=0.01)
    cases = (("rfc2217://127.0.0.1:1", None, 2.5), ("socket://127.0.0.1:1", None, 0.0),
             ("/dev/ttyACM0", None, 2.5), ("rfc2217://127.0.0.1:1", 4.0, 4.0))
    for url, boot_wait, expected in cases:
        with pytest.raises(LinkTimeout):
            _robot.Robot.connect(url, serial_port=loop, boot_wait_s=boot_wait)
        assert waits[-1] == expected, url
        loop = serial.serial_for_url("loop://", timeout=0.01)


@needs_sim
def test_commands_work_over_a_socket_to_sim_serve(capsys: pytest.CaptureFixture[str]) -> None:
    import os
    import socket
    import subprocess
    import sys
    import time

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    host_dir = Path(__file__).resolve().parents[2] / "host"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(host_dir), os.environ.get("PYTHONPATH", "")]))
    cmd = [sys.executable, "-m", "htetro.cli", "sim", "serve", "--listen", f"127.0.0.1:{port}"]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            try:
                socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
                break
            except OSError:
                time.sleep(0.1)
        time.sleep(0.3)
        url = f"socket://127.0.0.1:{port}"
        assert main(["--port", url, "--json", "status"]) == 0
        assert json.loads(capsys.readouterr().out)["state"] == "IDLE"
        assert main(["--port", url, "shape", "180", "180", "180"]) == 1
        assert "COLLISION" in one_error_line(capsys)
        assert main(["--port", url, "shape", "30", "10", "10", "--no-wait"]) == 0
        capsys.readouterr()
        # the robot kept running between clients: the target is still there
        assert main(["--port", url, "--json", "status"]) == 0
        target = json.loads(capsys.readouterr().out)["target_deg"]
        assert [round(a) for a in target] == [30, 10, 10]
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def test_demo_and_sim_serve_get_their_own_options(monkeypatch: pytest.MonkeyPatch) -> None:
    import importlib
    import types

    seen: dict[str, list[str]] = {}
    for module, key in (("htetro.sim.demo", "demo"), ("htetro.sim.serve", "serve")):
        fake = types.ModuleType(module)
        fake.main = lambda argv, key=key, **_: seen.setdefault(key, list(argv)) and 0  # type: ignore[attr-defined]
        monkeypatch.setitem(sys.modules, module, fake)
    monkeypatch.setattr(importlib, "import_module", lambda name: sys.modules[name])
    assert main(["--json", "demo", "--out", "d", "--seed", "3", "--help"]) == 0
    assert seen["demo"] == ["--out", "d", "--seed", "3", "--help"]
    assert main(["--port", "sim", "sim", "serve", "--listen", "127.0.0.1:0", "--realtime"]) == 0
    assert seen["serve"] == ["--listen", "127.0.0.1:0", "--realtime"]


def test_flash_with_platformio_uses_the_mega_env(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--port", "/dev/ttyACM0", "flash", "--dry-run", "--pio", "yes"]) == 0
    assert capsys.readouterr().out.strip() == "pio run -e mega -t upload --upload-port /dev/ttyACM0"


def test_ports_lists_as_json(capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    # Not the machine's own ports (there may be none, which made an all() over them vacuous): two
    # ports as pyserial describes them, listed sorted by device.
    from types import SimpleNamespace

    from serial.tools import list_ports

    mega = "Arduino Mega 2560"
    fake = [SimpleNamespace(device="/dev/htetro-test-B", description=mega, hwid="USB VID:PID=2341:0042"),
            SimpleNamespace(device="/dev/htetro-test-A", description=mega, hwid="USB VID:PID=2341:0010")]
    monkeypatch.setattr(list_ports, "comports", lambda: fake)
    assert main(["--json", "ports"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["device"] for r in rows] == ["/dev/htetro-test-A", "/dev/htetro-test-B"]
    assert rows[0]["description"] == "Arduino Mega 2560" and rows[0]["hwid"].endswith("2341:0010")
    assert main(["ports"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines == [f"/dev/htetro-test-A\t{mega}", f"/dev/htetro-test-B\t{mega}"]
    monkeypatch.setattr(list_ports, "comports", lambda: [])
    assert main(["ports"]) == 0
    assert "no serial ports found" in capsys.readouterr().out


def write_hex(path: Path, flat: bytes) -> None:
    """``flat`` (from address 0) as Intel HEX: 16-byte data records, extended linear addresses."""
    lines = []

    def record(kind: int, addr: int, data: bytes) -> str:
        raw = bytes([len(data), addr >> 8 & 0xFF, addr & 0xFF, kind]) + data
        return f":{raw.hex().upper()}{(-sum(raw)) & 0xFF:02X}"

    for at in range(0, len(flat), 16):
        if at % 0x10000 == 0:
            lines.append(record(4, 0, (at >> 16).to_bytes(2, "big")))
        lines.append(record(0, at & 0xFFFF, flat[at:at + 16]))
    path.write_text("\n".join([*lines, ":00000001FF"]) + "\n")


def test_flash_refuses_an_image_built_for_the_atmega1280(tmp_path: Path,
                                                         capsys: pytest.CaptureFixture[str]) -> None:
    from _support import ROOT, skip_unless_strict
    from htetro._hexfile import CHIP_MARKER, read_hex

    built = ROOT / "build/avr/firmware.hex"
    if not built.is_file():
        skip_unless_strict("build/avr/firmware.hex not built (`make avr`)")
    flat = read_hex(built).flat()
    assert CHIP_MARKER + b"atmega2560\0" in flat  # the build says which chip it is for
    # An ATmega1280 image: the same 57 vectors (the 2560's check of old let it through).
    mega1280 = tmp_path / "mega1280.hex"
    write_hex(mega1280, flat.replace(CHIP_MARKER + b"atmega2560", CHIP_MARKER + b"atmega1280"))
    unmarked = tmp_path / "unmarked.hex"
    write_hex(unmarked, flat.replace(CHIP_MARKER, b"x" * len(CHIP_MARKER)))
    same = tmp_path / "same.hex"
    write_hex(same, flat)
    # the image is checked before the board is touched: a closed port is never reached
    port = ["--port", "socket://127.0.0.1:9", "flash", "--no-params", "--pio", "no", "--hex"]
    assert main([*port, str(mega1280)]) == 1
    line = one_error_line(capsys)
    assert "refusing to flash" in line and "built for the atmega1280" in line
    assert main([*port, str(unmarked)]) == 1
    assert "no htetro chip marker" in one_error_line(capsys)
    assert main([*port, str(same)]) == 1
    assert "cannot reset the board" in one_error_line(capsys)  # the check passed: it went on to the reset
