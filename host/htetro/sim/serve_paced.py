"""``htetro sim serve --avr --bootloader``: the emulated Mega with its stk500v2 bootloader on a TCP port.

Unlike :mod:`htetro.sim.serve` (a clock thread and a socket thread) this is one thread: the world runs
to the wall clock in steps of at most a millisecond and the socket is looked at between them, so
avrdude's request/answer exchanges with the bootloader see the latency of a USB serial adapter, not of
two threads trading the GIL. Simulated time is held to the wall clock (the bootloader's timeout is
counted in CPU cycles, avrdude's in wall seconds); time lost to a busy machine is dropped.

The socket speaks two dialects, told apart by the client's first byte:

- raw bytes (``socket://HOST:PORT`` in pyserial, ``net:HOST:PORT`` in avrdude): the USB serial line's
  data, no control lines;
- RFC 2217 (``rfc2217://HOST:PORT``; a Telnet client's first byte is IAC, 0xFF): data plus the control
  lines. DTR wired as on the Mega: its 100 nF capacitor turns DTR being asserted into a reset pulse, so
  opening the port or avrdude's ``-c wiring`` DTR toggle resets the board into its bootloader.
  ``htetro flash`` and the ``pio run -t upload`` hook pulse DTR this way, then upload with ``net:``.

One client at a time; the board keeps running between clients.
"""

from __future__ import annotations

import contextlib
import select
import socket
import sys
import time
from typing import Any

from serial import rfc2217

from .world import World

STEP_S = 0.001       # at most this much simulated time between two looks at the socket
MAX_LAG_S = 0.05     # behind the wall clock by more than this: drop the rest (a busy machine)
IAC = 0xFF


class SerialLines:
    """The serial port as RFC 2217's server side sees it: line settings and control lines.

    Only DTR acts: asserting it resets the MCU (``external``), as the Mega's auto-reset capacitor does.
    The line settings are taken and reported back (the emulated UART runs at whatever the firmware
    programmed; a client at another rate would only see garbage on a real board)."""

    def __init__(self, world: World) -> None:
        self.world = world
        self.name = "htetro-sim"
        self.baudrate = 115200
        self.bytesize = 8
        self.parity = "N"
        self.stopbits = 1
        self.rtscts = False
        self.xonxoff = False
        self.rts = False
        self.break_condition = False
        self.cts = True
        self.dsr = True
        self.ri = False
        self.cd = True
        self._dtr = False
        self.dtr_resets = 0

    @property
    def dtr(self) -> bool:
        return self._dtr

    @dtr.setter
    def dtr(self, on: bool) -> None:
        if on and not self._dtr:
            self.world.fut.reset("external")
            self.dtr_resets += 1
        self._dtr = bool(on)

    def reset_input_buffer(self) -> None:
        pass

    def reset_output_buffer(self) -> None:
        self.world.take_host()


class _Connection:
    """What rfc2217.PortManager writes its Telnet answers to."""

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock

    def write(self, data: bytes) -> None:
        self.sock.sendall(data)


class PacedServer:
    def __init__(self, world: World, sock: socket.socket, *, log: Any = None) -> None:
        self.world = world
        self.sock = sock
        self.lines = SerialLines(world)
        self.clients = 0
        self._stop = False
        self._log = log if log is not None else sys.stderr
        self._conn: socket.socket | None = None
        self._rfc: rfc2217.PortManager | None = None
        self._decided = False

    @property
    def address(self) -> tuple[str, int]:
        host, port = self.sock.getsockname()[:2]
        return host, port

    def stop(self) -> None:
        self._stop = True

    # ---- client ----
    def _accept(self) -> None:
        conn, peer = self.sock.accept()
        with contextlib.suppress(OSError):
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        conn.setblocking(False)
        self._conn, self._rfc, self._decided = conn, None, False
        self.clients += 1
        self.world.take_host()  # bytes from before the client are not for it
        print(f"htetro sim: client {peer[0]}:{peer[1]} connected", file=self._log)

    def _drop(self) -> None:
        if self._conn is None:
            return
        with contextlib.suppress(OSError):
            self._conn.close()
        self._conn, self._rfc = None, None
        self.lines._dtr = False  # the port is closed: DTR is no longer asserted
        print("htetro sim: client left", file=self._log)

    def _receive(self) -> None:
        assert self._conn is not None
        try:
            data = self._conn.recv(4096)
        except BlockingIOError:
            return
        except OSError:
            data = b""
        if not data:
            self._drop()
            return
        if not self._decided:
            self._decided = True
            if data[0] == IAC:
                self._rfc = rfc2217.PortManager(self.lines, _Connection(self._conn))
        if self._rfc is not None:
            data = b"".join(self._rfc.filter(data))
        if data:
            self.world.write_host(data)

    def _send(self, data: bytes) -> None:
        if self._conn is None or not data:
            return
        if self._rfc is not None:
            data = b"".join(self._rfc.escape(data))
        self._conn.setblocking(True)
        try:
            self._conn.sendall(data)
        except OSError:
            self._drop()
            return
        if self._conn is not None:
            self._conn.setblocking(False)

    # ---- the one loop ----
    def serve_forever(self) -> None:
        world = self.world
        wall0, sim0 = time.monotonic(), world.now_s()
        while not self._stop:
            due = sim0 + (time.monotonic() - wall0)
            now = world.now_s()
            if due - now > MAX_LAG_S:  # the machine could not keep up: go on from here
                wall0, sim0 = time.monotonic(), now
                due = now
            if due > now:
                world.run_until(min(due, now + STEP_S))
            self._send(world.take_host())
            ahead = (world.now_s() - sim0) - (time.monotonic() - wall0)
            waiting = [self._conn] if self._conn is not None else [self.sock]
            try:
                ready, _, _ = select.select(waiting, [], [], max(0.0, min(ahead, STEP_S)))
            except (OSError, ValueError):
                if self._stop:
                    return
                raise
            for r in ready:
                if r is self.sock:
                    self._accept()
                else:
                    self._receive()

    def close(self) -> None:
        self._drop()
        with contextlib.suppress(OSError):
            self.sock.close()
        self.world.close()
