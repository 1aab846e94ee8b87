"""The linter and the type checker pass: they run with the rest of the suite, so CI runs them too."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from tests.helpers import ROOT

FOLDERS = ["contracts", "runtime", "agent", "plant", "netem", "models", "orchestrator"]


def test_ruff() -> None:
    out = subprocess.run([sys.executable, "-m", "ruff", "check", "."], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stdout + out.stderr


def test_mypy(tmp_path: Path) -> None:
    """The folders are installed as etswarm.<folder> (pyproject's package-dir); mypy cannot follow an
    editable install's import hook, so it reads them through a tree of links with that layout."""
    tree = tmp_path / "etswarm"
    tree.mkdir()
    for folder in FOLDERS:
        (tree / folder).symlink_to(ROOT / folder, target_is_directory=True)
    env = {**os.environ, "MYPYPATH": str(tmp_path)}
    out = subprocess.run([sys.executable, "-m", "mypy", "--config-file", str(ROOT / "pyproject.toml"), "--namespace-packages",
                          "--explicit-package-bases", "-p", "etswarm"],
                         cwd=tmp_path, capture_output=True, text=True, timeout=600, env=env)
    assert out.returncode == 0, out.stdout + out.stderr
