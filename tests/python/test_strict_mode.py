"""CI's strict mode: with HTETRO_STRICT=1 a missing prerequisite fails the run instead of skipping it
(pytest through _support.py and conftest.py, and the Makefile's fuzz target)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from _support import ROOT

_HERE = Path(__file__).resolve().parent

SAMPLE = '''
import pytest
from _support import require, skip_unless_strict

def test_helper():
    skip_unless_strict("libsimavr is missing")

@require(False, "the ELF is missing")
def test_marker():
    pass

def test_plain_skip():
    pytest.skip("clang is missing")

def test_passes():
    pass
'''

MODULE_SKIP = '''
from _support import skip_unless_strict
skip_unless_strict("the native library is missing", module=True)

def test_never_runs():
    pass
'''


def _run_pytest(tmp_path: Path, source: str, strict: bool) -> subprocess.CompletedProcess[str]:
    test = tmp_path / "test_sample.py"
    test.write_text(source)
    shutil.copy(_HERE / "conftest.py", tmp_path / "conftest.py")
    env = {k: v for k, v in os.environ.items() if k != "HTETRO_STRICT"}
    env["PYTHONPATH"] = os.pathsep.join([str(_HERE), env.get("PYTHONPATH", "")])
    if strict:
        env["HTETRO_STRICT"] = "1"
    return subprocess.run([sys.executable, "-m", "pytest", "-q", "-rA", "-p", "no:cacheprovider", str(test)],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)


def test_without_strict_mode_missing_tools_skip(tmp_path: Path) -> None:
    r = _run_pytest(tmp_path, SAMPLE, strict=False)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "1 passed, 3 skipped" in r.stdout


def test_in_strict_mode_every_skip_fails(tmp_path: Path) -> None:
    r = _run_pytest(tmp_path, SAMPLE, strict=True)
    assert r.returncode == 1, r.stdout + r.stderr
    # the marker fails in setup (an error), the two skips inside the tests fail
    assert "2 failed, 1 passed, 1 error" in r.stdout
    assert "HTETRO_STRICT=1 and libsimavr is missing" in r.stdout


def test_in_strict_mode_a_skipped_module_fails(tmp_path: Path) -> None:
    relaxed = _run_pytest(tmp_path, MODULE_SKIP, strict=False)
    assert "1 skipped" in relaxed.stdout and relaxed.returncode in (0, 5)  # 5: nothing else to run
    r = _run_pytest(tmp_path, MODULE_SKIP, strict=True)
    assert r.returncode not in (0, 5), r.stdout + r.stderr
    assert "1 error" in r.stdout and "the native library is missing" in r.stdout


def _make_fuzz(strict: bool) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k not in ("HTETRO_STRICT", "MAKEFLAGS")}
    if strict:
        env["HTETRO_STRICT"] = "1"
    # -o native: do not rebuild; CLANGXX names a compiler that is not there.
    return subprocess.run(["make", "-s", "-o", "native", "fuzz", "CLANGXX=htetro-no-such-clang++"],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)


@pytest.mark.skipif(shutil.which("make") is None, reason="no make")
def test_the_fuzz_target_fails_without_clang_only_in_strict_mode() -> None:
    relaxed = _make_fuzz(strict=False)
    assert relaxed.returncode == 0 and "skipped" in relaxed.stdout, relaxed.stdout + relaxed.stderr
    strict = _make_fuzz(strict=True)
    assert strict.returncode != 0
    assert "HTETRO_STRICT=1" in strict.stderr
