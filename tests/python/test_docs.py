"""The repository stands on its own: its docs and comments cite only files inside it."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

from _support import ROOT

# Text files under version control that may cite documents (sources, docs, build files).
_SUFFIXES = {".py", ".md", ".cpp", ".h", ".c", ".toml", ".txt", ".cmake", ".json", ".sh", ".ini", ".cfg"}
# A relative path that climbs (../), resolved from the citing file: it must stay inside the checkout.
_CLIMB = re.compile(r"(?<![\w}/.$)-])((?:\.\./)+[\w.-]+)")
# A Markdown document cited by a path: it must be one of the repository's own. Outputs the project writes
# itself (the demo's report, in the folder its user picks) are not files of the checkout.
_MD_REF = re.compile(r"(?<![\w/.:-])((?:\./)?[\w.-]+(?:/[\w.-]+)*/[\w.-]+\.md)\b")
_WRITTEN_BY_THE_PROJECT = ("demo-out/", "DIR/")
_DOC_REF = re.compile(r"(?<![\w/.-])((?:docs|protocol)/[\w.-]+\.md)")


def _tracked_text_files() -> list[str]:
    out = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    names = [n for n in out.splitlines()
             if Path(n).suffix in _SUFFIXES or n.endswith("Makefile") or n.startswith(".ci/")]
    return [n for n in names if (ROOT / n).is_file()]


def _outside_references(name: str, text: str, home_dirs: list[str]) -> list[str]:
    """What in ``text`` (the tracked file ``name``) points outside the repository."""
    found = [f"{name}: {m.group(1)}" for m in _CLIMB.finditer(text)
             if not ((ROOT / name).parent / m.group(1)).resolve().is_relative_to(ROOT)]
    found += [f"{name}: {m.group(1)}" for m in _MD_REF.finditer(text)
              if not m.group(1).startswith(_WRITTEN_BY_THE_PROJECT)
              and not (ROOT / m.group(1)).is_file() and not ((ROOT / name).parent / m.group(1)).is_file()]
    found += [f"{name}: {d}" for d in home_dirs if d in text]
    return found


def _checkout_home_dirs() -> list[str]:
    """The folders this checkout lives in (its parent and theirs, not /): no file may name them."""
    return [str(p).rstrip("/") + "/" for p in ROOT.parents if p != p.parent]


def test_no_file_points_outside_the_repository() -> None:
    files = _tracked_text_files()
    assert len(files) > 50  # the listing worked
    home = _checkout_home_dirs()
    this = "tests/python/test_docs.py"  # its own samples of what is forbidden
    texts = {name: (ROOT / name).read_text(encoding="utf-8", errors="replace")
             for name in files if name != this}
    offenders = [hit for name, text in texts.items() for hit in _outside_references(name, text, home)]
    assert offenders == []


def test_the_outside_check_sees_what_it_forbids() -> None:
    home = [str(ROOT.parent) + "/"]
    for bad in ("see ../../notes/model.md", "see ../../notes", "see other/notes/model.md", f"see {home[0]}x"):
        assert _outside_references("host/x.py", bad, home), bad
    fine = "see docs/model.md, ../README.md, ${DIR}/../lib, demo-out/report.md, https://x.org/a/b.md\n"
    assert _outside_references("host/x.py", fine, home) == []


def test_every_cited_document_exists() -> None:
    cited: dict[str, str] = {}
    for name in _tracked_text_files():
        for m in _DOC_REF.finditer((ROOT / name).read_text(encoding="utf-8", errors="replace")):
            cited.setdefault(m.group(1), name)
    assert {"docs/model.md", "docs/hardware.md"} <= set(cited)
    missing = {doc: by for doc, by in cited.items() if not (ROOT / doc).is_file()}
    assert missing == {}
