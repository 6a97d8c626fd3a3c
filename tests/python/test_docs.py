"""The repository stands on its own: its docs and comments cite only files inside it."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

from _support import ROOT

# Text files under version control that may cite documents (sources, docs, build files).
_SUFFIXES = {".py", ".md", ".cpp", ".h", ".c", ".toml", ".txt", ".cmake", ".json", ".sh", ".ini", ".cfg"}
_OUTSIDE = re.compile(r"\.\./shared|shared/docs|shared/seed|/work/")
_DOC_REF = re.compile(r"(?<![\w/.-])((?:docs|protocol)/[\w.-]+\.md)")


def _tracked_text_files() -> list[str]:
    out = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    names = [n for n in out.splitlines()
             if Path(n).suffix in _SUFFIXES or n.endswith("Makefile") or n.startswith(".ci/")]
    return [n for n in names if (ROOT / n).is_file()]


def test_the_model_and_hardware_documents_are_in_the_repository() -> None:
    for name in ("docs/model.md", "docs/hardware.md"):
        text = (ROOT / name).read_text(encoding="utf-8")
        assert len(text) > 2000, name
    model = (ROOT / "docs/model.md").read_text(encoding="utf-8")
    for needle in ("eq. 5", "(6)", "eq. 7", "eq. 8", "(9-11)", "frame fix", "Reported results"):
        assert needle in model, needle


def test_no_file_points_outside_the_repository() -> None:
    files = _tracked_text_files()
    assert len(files) > 50  # the listing worked
    this = "tests/python/test_docs.py"
    offenders = [f"{name}: {m.group(0)}" for name in files if name != this
                 for m in _OUTSIDE.finditer((ROOT / name).read_text(encoding="utf-8", errors="replace"))]
    assert offenders == []


def test_every_cited_document_exists() -> None:
    cited: dict[str, str] = {}
    for name in _tracked_text_files():
        for m in _DOC_REF.finditer((ROOT / name).read_text(encoding="utf-8", errors="replace")):
            cited.setdefault(m.group(1), name)
    assert {"docs/model.md", "docs/hardware.md"} <= set(cited)
    missing = {doc: by for doc, by in cited.items() if not (ROOT / doc).is_file()}
    assert missing == {}
