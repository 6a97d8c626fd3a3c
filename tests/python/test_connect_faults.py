"""``Robot.connect`` on a bad line (issue 18 item 6): it reads parameter descriptions lazily and asks
again for a lost one, so it survives a line that corrupts one byte in a hundred. The figure over a
TCP proxy and ``htetro sim serve`` is bench/connect_faults_bench.py's."""

from __future__ import annotations

import random
from typing import Any

import pytest

from _support import require_sim_module
from htetro import _params
from htetro import _protocol as p
from htetro.linkcore import FrameDecoder

sim = require_sim_module()

from htetro import Robot  # noqa: E402

SPEED = 10.0


class FaultyLine:
    """The simulated robot's port with each byte, both ways, flipped in one bit with probability
    ``rate``; counts the param_info requests the host sent."""

    def __init__(self, inner: Any, rate: float, seed: int) -> None:
        self.inner = inner
        self.timeout = inner.timeout
        self.rate = rate
        self._rng = random.Random(seed)
        self._decoder = FrameDecoder()
        self.info_requests = 0

    def _damage(self, data: bytes) -> bytes:
        rng = self._rng
        return bytes(b ^ (1 << rng.randrange(8)) if rng.random() < self.rate else b for b in data)

    @property
    def in_waiting(self) -> int:
        return int(self.inner.in_waiting)

    def read(self, size: int = 1) -> bytes:
        return self._damage(bytes(self.inner.read(size)))

    def write(self, data: bytes) -> int:
        self.info_requests += sum(1 for _s, mid, _pl in self._decoder.feed(data) if mid == p.ParamInfoReq.ID)
        return int(self.inner.write(self._damage(data)) or 0)

    def close(self) -> None:
        self.inner.close()


def _connect(rate: float, seed: int) -> tuple[Robot, FaultyLine]:
    line = FaultyLine(sim.open_sim_port(speed=SPEED, timeout=0.05), rate, seed)
    return Robot.connect("sim", serial_port=line, speed=SPEED, timeout_s=10.0), line


def test_connect_reads_descriptions_only_up_to_the_one_it_needs_and_none_the_second_time(
        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(_params, "_TABLES", {})
    robot, line = _connect(0.0, 1)
    try:
        index = robot.params.info("host_timeout_ms").index
        assert line.info_requests == index + 1 < robot.info.param_count
        assert len(robot.params.specs()) == robot.info.param_count  # the whole table on demand
    finally:
        robot.close()
    robot, line = _connect(0.0, 2)  # the same table (by its hash): nothing to read
    try:
        assert robot.params["host_timeout_ms"] == 500
        assert line.info_requests == 0
    finally:
        robot.close()


def test_five_connects_in_a_row_survive_one_byte_in_a_hundred_corrupted(
        monkeypatch: pytest.MonkeyPatch) -> None:
    # Before: every connect read all descriptions with one 2 s try each and failed 5 of 8 times.
    monkeypatch.setattr(_params, "_TABLES", {})
    for seed in range(5):
        _params._TABLES.clear()  # a cold start each time: the lazy scan on the bad line
        robot, _line = _connect(0.01, seed)
        try:
            assert robot.info.param_count > 0
            assert robot.params["host_timeout_ms"] == 500
        finally:
            robot.close()
