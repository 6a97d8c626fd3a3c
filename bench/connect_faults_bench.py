#!/usr/bin/env python3
"""Connects through a line that corrupts bytes, as JSON: how many of N ``Robot.connect`` calls succeed
through a TCP proxy that flips one bit of each byte, both ways, with probability ``--rate``, in front
of ``htetro sim serve`` (the native firmware behind a 250000 baud line, at real time).

    PYTHONPATH=host python3 bench/connect_faults_bench.py [--connects 20] [--rate 0.01] [--seed 1]
                                                          [--port socket://HOST:PORT]

Each connect starts cold, as a new CLI process does (no parameter descriptions known), says hello,
subscribes, reads ``host_timeout_ms`` and closes. Without --port the bench starts the server itself.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.util
import json
import random
import socket
import statistics
import sys
import threading
import time
from pathlib import Path
from types import ModuleType
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "host"))

from htetro import Robot, _params  # noqa: E402
from htetro.errors import HtetroError  # noqa: E402


def _link_bench() -> ModuleType:
    spec = importlib.util.spec_from_file_location("link_bench", ROOT / "bench" / "link_bench.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


class FaultProxy:
    """127.0.0.1:<port> -> upstream, flipping a random bit of a byte with probability ``rate``."""

    def __init__(self, upstream: tuple[str, int], rate: float, seed: int) -> None:
        self.upstream = upstream
        self.rate = rate
        self._rng = random.Random(seed)
        self._rng_lock = threading.Lock()
        self.flipped = 0
        self.bytes = 0
        self._server = socket.create_server(("127.0.0.1", 0))
        self.port = self._server.getsockname()[1]
        threading.Thread(target=self._accept, name="fault-proxy", daemon=True).start()

    def _damage(self, data: bytes) -> bytes:
        with self._rng_lock:
            out = bytearray(data)
            for i in range(len(out)):
                if self._rng.random() < self.rate:
                    out[i] ^= 1 << self._rng.randrange(8)
                    self.flipped += 1
            self.bytes += len(out)
        return bytes(out)

    def _accept(self) -> None:
        while True:
            try:
                client, _ = self._server.accept()
            except OSError:
                return
            server = socket.create_connection(self.upstream)
            for a, b in ((client, server), (server, client)):
                threading.Thread(target=self._pump, args=(a, b), daemon=True).start()

    def _pump(self, src: socket.socket, dst: socket.socket) -> None:
        with contextlib.suppress(OSError):
            while data := src.recv(4096):
                dst.sendall(self._damage(data))
        for s in (src, dst):
            with contextlib.suppress(OSError):
                s.shutdown(socket.SHUT_RDWR)
            s.close()

    def close(self) -> None:
        self._server.close()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--connects", type=int, default=20)
    ap.add_argument("--rate", type=float, default=0.01)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--port", default=None, help="socket://HOST:PORT of a running 'htetro sim serve'")
    ns = ap.parse_args(argv)
    proc = None
    url = ns.port
    if url is None:
        proc, url = _link_bench().start_server()
    host, port = url.removeprefix("socket://").rsplit(":", 1)
    proxy = FaultProxy((host, int(port)), ns.rate, ns.seed)
    times: list[float] = []
    failures: list[str] = []
    try:
        for _ in range(ns.connects):
            _params._TABLES.clear()  # cold, like a new process
            t0 = time.monotonic()
            try:
                with Robot.connect(f"socket://127.0.0.1:{proxy.port}", timeout_s=10.0) as robot:
                    robot.params["host_timeout_ms"]
                times.append(time.monotonic() - t0)
            except HtetroError as exc:
                failures.append(str(exc))
            time.sleep(0.2)  # the server notices the closed connection
    finally:
        proxy.close()
        if proc is not None:
            proc.terminate()
            proc.wait(10)
    report: dict[str, Any] = {
        "bench": "connect_faults",
        "byte_fault_rate": ns.rate,
        "connects": ns.connects,
        "succeeded": len(times),
        "bytes_through_proxy": proxy.bytes,
        "bytes_flipped": proxy.flipped,
        "connect_median_s": round(statistics.median(times), 3) if times else None,
        "connect_max_s": round(max(times), 3) if times else None,
        "failures": failures,
    }
    print(json.dumps(report, indent=2))
    return 0 if not failures else 1


if __name__ == "__main__":
    sys.exit(main())
