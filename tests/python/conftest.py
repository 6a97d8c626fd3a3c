"""Strict mode for CI (see _support.py): ``require`` marks and any skip turn into failures."""

from __future__ import annotations

from collections.abc import Generator
from typing import Any

import pytest

from _support import skip_unless_strict, strict


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "htetro_require(ok, reason): needs a tool or build product")


def pytest_runtest_setup(item: pytest.Item) -> None:
    for mark in item.iter_markers("htetro_require"):
        ok, reason = mark.args
        if not ok:
            skip_unless_strict(reason)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[Any]) -> Generator[None, Any, None]:
    # A skip that did not come through skip_unless_strict (a plain pytest.skip or skipif) still
    # fails a strict run: CI must not pass by running less than it says.
    outcome = yield
    report = outcome.get_result()
    if strict() and report.skipped and not hasattr(report, "wasxfail"):
        report.outcome = "failed"
        report.longrepr = f"HTETRO_STRICT=1 and the test was skipped: {report.longrepr}"


@pytest.hookimpl(hookwrapper=True)
def pytest_make_collect_report(collector: pytest.Collector) -> Generator[None, Any, None]:
    outcome = yield
    report = outcome.get_result()
    if strict() and report.skipped:
        report.outcome = "failed"
        report.longrepr = f"HTETRO_STRICT=1 and the module was skipped: {report.longrepr}"
