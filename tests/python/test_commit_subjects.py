"""Commit subjects are at most 72 characters, the detail in the body.

The rule holds from commit 7301430 on: the history published before it is not rewritten (its
subjects run to hundreds of characters). New commits are checked as they are made by the commit-msg
hook tools/setup.sh installs (tools/install_hooks.sh, tools/commit-msg), and here over `git log`,
which also catches a commit made without the hook.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

from _support import skip_unless_strict

ROOT = Path(__file__).resolve().parents[2]
RULE_SINCE = "7301430"  # the last commit before the rule; published history is kept as it is
LIMIT = 72


def _git(*args: str, cwd: Path = ROOT, check: bool = True) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True, check=check)


def test_every_commit_since_the_rule_has_a_subject_of_at_most_72_characters() -> None:
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        skip_unless_strict("not a git checkout")
    if _git("cat-file", "-e", f"{RULE_SINCE}^{{commit}}", check=False).returncode != 0:
        skip_unless_strict(f"commit {RULE_SINCE} is not in this clone (shallow?)")
    log = _git("log", "--format=%h %s", f"{RULE_SINCE}..HEAD").stdout.splitlines()
    long = [line for line in log if len(line.split(" ", 1)[1]) > LIMIT]
    assert long == [], f"commit subjects over {LIMIT} characters: {long}"


@pytest.fixture()
def clone(tmp_path: Path) -> Path:
    """A fresh repository holding the project's tools/, with the hooks installed as setup does."""
    if shutil.which("git") is None:
        skip_unless_strict("git is not installed")
    repo = tmp_path / "repo"
    (repo / "tools").mkdir(parents=True)
    for name in ("commit-msg", "install_hooks.sh"):
        shutil.copy2(ROOT / "tools" / name, repo / "tools" / name)
    _git("init", "-q", cwd=repo)
    _git("config", "user.name", "test", cwd=repo)
    _git("config", "user.email", "test@example.org", cwd=repo)
    out = subprocess.run([str(repo / "tools/install_hooks.sh")], cwd=repo, capture_output=True, text=True,
                         check=True)
    assert "commit-msg" in out.stdout
    return repo


def _commit(repo: Path, message: str) -> subprocess.CompletedProcess[str]:
    (repo / "file.txt").write_text(message)
    _git("add", "file.txt", cwd=repo)
    env = {**os.environ, "LC_ALL": "C.UTF-8"}
    return subprocess.run(["git", "commit", "-q", "-m", message], cwd=repo, capture_output=True, text=True,
                          env=env, check=False)


def test_the_installed_hook_refuses_a_long_subject_and_takes_a_long_body(clone: Path) -> None:
    refused = _commit(clone, "x" * (LIMIT + 1))
    assert refused.returncode != 0
    assert f"subject is {LIMIT + 1} characters" in refused.stderr
    assert _git("rev-list", "--all", cwd=clone).stdout == ""  # nothing was committed
    taken = _commit(clone, "y" * LIMIT + "\n\n" + "a body line far longer than the subject " * 5)
    assert taken.returncode == 0, taken.stderr
    assert _git("log", "-1", "--format=%s", cwd=clone).stdout.strip() == "y" * LIMIT


def test_installing_again_keeps_the_hook_and_leaves_a_foreign_hook_alone(clone: Path) -> None:
    subprocess.run([str(clone / "tools/install_hooks.sh")], cwd=clone, check=True, capture_output=True)
    assert _commit(clone, "z" * (LIMIT + 5)).returncode != 0  # still installed, still refusing
    hook = Path(_git("rev-parse", "--git-path", "hooks", cwd=clone).stdout.strip())
    if not hook.is_absolute():
        hook = clone / hook
    (hook / "commit-msg").write_text("#!/bin/sh\nexit 0\n")
    out = subprocess.run([str(clone / "tools/install_hooks.sh")], cwd=clone, capture_output=True, text=True,
                         check=True)
    assert "left alone" in out.stderr
    assert (hook / "commit-msg").read_text() == "#!/bin/sh\nexit 0\n"
