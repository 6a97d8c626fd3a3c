"""tests/vectors/controller_fast.json (read by the native fast-controller tests) is what the Python
reference says today: regenerated in memory by tools/gen_controller_vectors.py and compared."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_the_committed_controller_vectors_are_the_reference_s() -> None:
    result = subprocess.run([sys.executable, str(ROOT / "tools" / "gen_controller_vectors.py"), "--check"],
                            capture_output=True, text=True, check=False)
    assert result.returncode == 0, result.stderr


def test_the_vectors_cover_the_direct_line_and_a_detour() -> None:
    import json

    lines = (ROOT / "tests" / "vectors" / "controller_fast.json").read_text().splitlines()
    cases = [json.loads(line) for line in lines[1:]]
    plans = [c["corners"] for c in cases if c["kind"] == "plan"]
    assert [7] in plans and any(p is not None and len(p) > 1 for p in plans)
    assert sum(c["kind"] == "wheel_limit" for c in cases) >= 10
