"""The README's measured tables are the benches' committed JSON (bench/results/), written by
tools/readme_figures.py: a README edited by hand, or a JSON refreshed without rewriting the README,
fails here."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from _support import ROOT, load_script

figures = load_script("tools/readme_figures.py")


def test_the_readme_says_what_the_committed_bench_output_says() -> None:
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert figures.disagreements(readme, figures.render()) == [], "run python3 tools/readme_figures.py"


def test_every_block_names_the_bench_command_and_the_time_it_measures() -> None:
    blocks = figures.render()
    assert set(blocks) == set(figures.SOURCES)
    for name, text in blocks.items():
        json_file, command = figures.SOURCES[name]
        assert (ROOT / "bench" / "results" / json_file).is_file()
        assert " ".join(command.split()[:2]) in " ".join(text.split())  # the bench that wrote it
        assert "1 deg band" in text or "firmware's clock" in text, name  # which time it is


def test_a_figure_edited_by_hand_is_caught(tmp_path: Path) -> None:
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    blocks = figures.render()
    rows = blocks["controller-plants"].splitlines()
    row = next(line for line in rows if line.startswith("| default | fast"))
    edited = readme.replace(row, row.replace("100 %", "99 %", 1))
    assert edited != readme
    assert figures.disagreements(edited, blocks) == ["controller-plants"]
    without = readme.replace("<!-- figures: coverage-twin -->", "")
    assert "coverage-twin" in figures.disagreements(without, blocks)


def test_a_refreshed_bench_output_changes_the_readme(tmp_path: Path) -> None:
    results = tmp_path / "results"
    shutil.copytree(ROOT / "bench" / "results", results)
    data = json.loads((results / "random_changes.json").read_text())
    (by_ctl,) = data["results"].values()
    (r,) = by_ctl.values()
    r["time_over_bound"]["bound < 1 s"]["over_1_3"] += 1
    (results / "random_changes.json").write_text(json.dumps(data))
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert figures.disagreements(readme, figures.render(results)) == ["random-changes"]
    updated, missing = figures.update(readme, figures.render(results))
    assert missing == [] and figures.disagreements(updated, figures.render(results)) == []
