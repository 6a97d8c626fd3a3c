"""``htetro sim serve``: the simulated robot's USB port as a TCP socket.

    htetro sim serve [--listen 127.0.0.1:5760] [--realtime] [--avr [--bootloader [--erased]]] [--capture FILE]
                     [--truth FILE] [--plant FILE] [--seed N]

Every command of the CLI then works against it: ``htetro --port socket://127.0.0.1:5760 shape 35 20 90``.
One client at a time: another one is refused at once and told which client is connected. The robot keeps
running between clients (like unplugging the USB cable without the DTR reset), so the firmware's own
host-timeout failsafe stops the wheels when a client vanishes.

Simulated time follows the wall clock. With ``--realtime`` it is held to it strictly: time lost to a busy
machine is made up (and the lag reported). Without it, time lost is dropped and the pace stays even.

``--avr --bootloader`` puts the Mega's stock stk500v2 bootloader in front of the firmware and serves it
from one thread, RFC 2217 included, so that avrdude can flash it as a real board
(:mod:`htetro.sim.serve_paced`).

``--truth FILE`` writes the plant's truth (block 1's true pose, the true hinge angles) as CSV, a row per
control cycle, with the header ``t_s,x_m,y_m,heading_rad,theta1_deg,theta2_deg,theta3_deg``
(:mod:`htetro.sim.truth`).
"""

from __future__ import annotations

import argparse
import contextlib
import signal
import socket
import sys
import threading
from collections.abc import Sequence
from typing import IO

from .config import ConfigError, load_plant_config, sample_plants
from .port import SimSerialPort
from .serve_paced import PacedServer
from .truth import TruthRecorder
from .world import LIVE_TRACE_SAMPLES, World

DEFAULT_LISTEN = "127.0.0.1:5760"
_READ_TIMEOUT_S = 0.02


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="htetro sim serve", formatter_class=argparse.RawDescriptionHelpFormatter,
        description="The simulated robot's USB port as a TCP socket: every command of this CLI works\n"
                    "against it (htetro --port socket://HOST:PORT ...). One client at a time; simulated\n"
                    "time follows the wall clock.",
        epilog="examples:\n"
               "  htetro sim serve --listen 127.0.0.1:5760 &\n"
               "  htetro sim serve --realtime --capture bus.txt     # every byte on every port, timed\n"
               "  htetro sim serve --avr --bootloader --erased --listen 127.0.0.1:5761 &")
    ap.add_argument("--listen", default=DEFAULT_LISTEN, help="HOST:PORT to listen on (default %(default)s)")
    ap.add_argument("--realtime", action="store_true", help="hold simulated time strictly to the wall clock")
    ap.add_argument("--avr", action="store_true",
                    help="run firmware.elf in simavr instead of the native build")
    ap.add_argument("--bootloader", nargs="?", const="", default=None, metavar="HEX",
                    help="with --avr: the stk500v2 bootloader (default: the Arduino core's) runs first "
                         "at every reset; flash it with avrdude or 'htetro --port socket://... flash'")
    ap.add_argument("--erased", action="store_true",
                    help="with --bootloader: start with an empty application section")
    ap.add_argument("--capture", default=None, help="write every byte on every port with its time to FILE")
    ap.add_argument("--truth", default=None, metavar="FILE",
                    help="the plant's true pose and hinge angles to FILE (CSV, a row per control cycle)")
    ap.add_argument("--plant", default=None,
                    help=f"plant file (TOML) or a sample: {', '.join(sample_plants())}")
    ap.add_argument("--seed", type=int, default=None, help="seed for the plant's disturbances")
    return ap


def parse_listen(text: str) -> tuple[str, int]:
    host, sep, port_s = text.rpartition(":")
    if not sep or not host:
        raise ValueError(f"--listen {text!r}: expected HOST:PORT, e.g. {DEFAULT_LISTEN}")
    try:
        port = int(port_s)
    except ValueError:
        raise ValueError(f"--listen {text!r}: port {port_s!r} is not a number") from None
    if not 0 <= port <= 65535:
        raise ValueError(f"--listen {text!r}: port {port} is outside 0..65535")
    return host.strip("[]"), port


class Server:
    """Bridges one TCP client at a time to a SimSerialPort. A client that connects while another is
    bridged is refused at once: it gets one line naming the connected client, then the connection
    closes; none of its bytes reach the robot."""

    def __init__(self, port: SimSerialPort, sock: socket.socket) -> None:
        self.port = port
        self.sock = sock
        self._stop = threading.Event()
        self.clients = 0
        self.refused = 0
        self._bridge_thread: threading.Thread | None = None
        self._current: str | None = None

    @property
    def address(self) -> tuple[str, int]:
        host, port = self.sock.getsockname()[:2]
        return host, port

    def serve_forever(self) -> None:
        self.sock.settimeout(0.2)
        try:
            while not self._stop.is_set():
                try:
                    conn, peer = self.sock.accept()
                except TimeoutError:
                    continue
                except OSError:
                    if self._stop.is_set():
                        return
                    raise
                name = f"{peer[0]}:{peer[1]}"
                busy = self._bridge_thread
                if busy is not None and busy.is_alive():
                    self._refuse(conn, name)
                    continue
                self.clients += 1
                self._current = name
                print(f"htetro sim: client {name} connected", file=sys.stderr)
                self._bridge_thread = threading.Thread(target=self._serve_client, args=(conn, name),
                                                       name="htetro-sim-client", daemon=True)
                self._bridge_thread.start()
        finally:
            busy = self._bridge_thread
            if busy is not None:
                busy.join(timeout=2.0)

    def _refuse(self, conn: socket.socket, name: str) -> None:
        self.refused += 1
        line = f"htetro sim serve: busy: client {self._current} is connected (one client at a time)\n"
        print(f"htetro sim: refused client {name}: {self._current} is connected", file=sys.stderr)
        threading.Thread(target=_say_and_close, args=(conn, line), name="htetro-sim-refuse",
                         daemon=True).start()

    def _serve_client(self, conn: socket.socket, name: str) -> None:
        self._bridge(conn)
        print(f"htetro sim: client {name} left", file=sys.stderr)

    def _bridge(self, conn: socket.socket) -> None:
        done = threading.Event()
        self.port.reset_input_buffer()  # bytes from before the client are not for it

        def upstream() -> None:  # client -> robot
            try:
                while not done.is_set():
                    data = conn.recv(4096)
                    if not data:
                        break
                    self.port.write(data)
            except OSError:
                pass
            finally:
                done.set()

        with contextlib.suppress(OSError):  # a serial line: small frames go out at once, not batched
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        t = threading.Thread(target=upstream, name="htetro-sim-upstream", daemon=True)
        t.start()
        try:
            while not done.is_set() and not self._stop.is_set():
                # Wait (up to the port's timeout) for the first byte only, then take all that came
                # with it: asking for a full buffer would sit out the timeout on every reply.
                data = self.port.read(1)
                if data:
                    waiting = self.port.in_waiting
                    if waiting:
                        data += self.port.read(waiting)
                    conn.sendall(data)
        except OSError:
            pass
        finally:
            done.set()
            with contextlib.suppress(OSError):
                conn.shutdown(socket.SHUT_RDWR)
            conn.close()
            t.join(timeout=1.0)

    def stop(self) -> None:
        self._stop.set()
        with contextlib.suppress(OSError):
            self.sock.close()


def _say_and_close(conn: socket.socket, line: str, first_bytes_s: float = 0.5, linger_s: float = 2.0) -> None:
    """Tell a refused client why, and close. The line goes out once the client has sent its first
    bytes (or after ``first_bytes_s``): pyserial's socket:// discards whatever arrives while it opens.
    Then our side ends and what the client still sends is read and dropped until it closes (closing
    with its bytes unread would reset the connection and lose the line on the way)."""
    with contextlib.suppress(OSError):
        conn.settimeout(first_bytes_s)
        with contextlib.suppress(TimeoutError):
            conn.recv(4096)
        conn.sendall(line.encode("ascii"))
        conn.shutdown(socket.SHUT_WR)
        conn.settimeout(linger_s)
        while conn.recv(4096):
            pass
    conn.close()


def _listening_socket(listen: str) -> socket.socket:
    """A TCP socket listening on ``listen`` (HOST:PORT) for one client, or OSError in one line."""
    host, port_no = parse_listen(listen)
    sock = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, port_no))
    except OSError as exc:
        sock.close()
        raise OSError(f"cannot listen on {listen}: {exc.strerror}") from None
    sock.listen(1)
    return sock


def open_server(listen: str, *, realtime: bool = False, avr: bool = False, capture: IO[str] | None = None,
                plant: str | None = None, seed: int | None = None) -> Server:
    cfg = load_plant_config(plant) if seed is None else load_plant_config(plant, seed=seed)
    sock = _listening_socket(listen)
    sim = SimSerialPort(cfg=cfg, avr=avr, speed=1.0, catch_up=realtime, timeout=_READ_TIMEOUT_S,
                        capture=capture)
    return Server(sim, sock)


def open_paced_server(listen: str, *, bootloader: str = "", erased: bool = False,
                      capture: IO[str] | None = None, plant: str | None = None,
                      seed: int | None = None) -> PacedServer:
    from .avr_fut import AvrFirmware, default_bootloader_path

    cfg = load_plant_config(plant) if seed is None else load_plant_config(plant, seed=seed)
    fut = AvrFirmware(bootloader=bootloader or default_bootloader_path(), erased=erased)
    try:
        sock = _listening_socket(listen)
    except OSError:
        fut.close()
        raise
    return PacedServer(World(cfg, fut=fut, capture=capture, trace_limit=LIVE_TRACE_SAMPLES), sock)


def _stop_on_sigterm() -> None:
    """A SIGTERM (a service manager, a test's terminate()) ends the server as Ctrl-C does: the capture and
    truth files are flushed and closed."""
    def handler(_signum: int, _frame: object) -> None:
        raise KeyboardInterrupt

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, handler)


def main(args: Sequence[str] | argparse.Namespace | None = None) -> int:
    if isinstance(args, argparse.Namespace):
        ns = build_parser().parse_args([])
        for k, v in vars(args).items():
            setattr(ns, k, v)
    else:
        ns = build_parser().parse_args(list(args) if args is not None else None)
    capture: IO[str] | None = None
    truth: IO[str] | None = None
    try:
        if ns.capture:
            capture = open(ns.capture, "w")  # noqa: SIM115 - lives as long as the server
        if ns.truth:
            truth = open(ns.truth, "w")  # noqa: SIM115 - lives as long as the server
        if ns.bootloader is not None or ns.erased:
            if not ns.avr or ns.bootloader is None:
                raise ValueError("--bootloader needs --avr, and --erased needs --bootloader")
            paced = open_paced_server(ns.listen, bootloader=ns.bootloader, erased=ns.erased, capture=capture,
                                      plant=ns.plant, seed=ns.seed)
            recorder = TruthRecorder(paced.world, truth) if truth is not None else None
            return _serve_paced(paced, capture, erased=ns.erased, truth=(recorder, truth))
        server = open_server(ns.listen, realtime=ns.realtime, avr=ns.avr, capture=capture, plant=ns.plant,
                             seed=ns.seed)
        recorder = TruthRecorder(server.port.world, truth) if truth is not None else None
    except (ValueError, OSError, ConfigError, ImportError, RuntimeError) as exc:
        print(f"htetro sim serve: {exc}", file=sys.stderr)
        for f in (capture, truth):
            if f:
                f.close()
        return 2
    _stop_on_sigterm()
    host, port = server.address
    mode = "realtime" if ns.realtime else "wall-clock paced"
    print(f"htetro sim: simulated robot ({'avr' if ns.avr else 'native'} firmware, {mode}) on "
          f"socket://{host}:{port}  (Ctrl-C to stop)", file=sys.stderr)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        server.stop()
        server.port.close()
        _close_truth(recorder, truth)
        if capture:
            capture.close()
    return 0


def _close_truth(recorder: TruthRecorder | None, out: IO[str] | None) -> None:
    """The truth file's last rows flushed and the file closed, once the world stands still."""
    if recorder is not None:
        recorder.close()
    if out is not None:
        out.close()


def _serve_paced(server: PacedServer, capture: IO[str] | None, *, erased: bool,
                 truth: tuple[TruthRecorder | None, IO[str] | None] = (None, None)) -> int:
    _stop_on_sigterm()
    host, port = server.address
    app = "an erased application" if erased else "firmware.elf"
    print(f"htetro sim: simulated robot (avr firmware behind the stk500v2 bootloader, {app}, realtime) on "
          f"socket://{host}:{port} and rfc2217://{host}:{port}  (Ctrl-C to stop)", file=sys.stderr)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        server.close()
        _close_truth(*truth)
        if capture:
            capture.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
