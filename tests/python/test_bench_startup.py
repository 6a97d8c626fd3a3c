"""bench/link_bench.py waits for `htetro sim serve` to say it is ready, however long that takes."""

from __future__ import annotations

import subprocess
import sys
from types import ModuleType

import pytest

from _support import load_script


def link_bench() -> ModuleType:
    return load_script("bench/link_bench.py")


def fake_server(script: str) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-c", "import sys, time\n" + script],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def test_a_slow_server_is_waited_for_and_its_own_port_taken():
    bench = link_bench()
    proc = fake_server("print('loading', file=sys.stderr); time.sleep(1.0)\n"
                       "print('htetro sim: simulated robot (native firmware, wall-clock paced) on "
                       "socket://127.0.0.1:40123  (Ctrl-C to stop)', file=sys.stderr)\n"
                       "time.sleep(60)")
    try:
        assert bench.wait_until_ready(proc, timeout_s=120.0) == "socket://127.0.0.1:40123"
    finally:
        proc.kill()
        proc.wait()


def test_a_server_that_dies_or_never_gets_ready_is_one_clear_error_not_a_connect():
    bench = link_bench()
    dead = fake_server("print('htetro sim serve: cannot listen', file=sys.stderr); sys.exit(2)")
    with pytest.raises(SystemExit, match=r"exited \(code 2\) before it was ready: htetro sim serve: cannot"):
        bench.wait_until_ready(dead, timeout_s=120.0)
    silent = fake_server("time.sleep(120)")
    with pytest.raises(SystemExit, match="not ready within"):
        bench.wait_until_ready(silent, timeout_s=0.3)
    assert silent.poll() is not None  # and it was not left running
