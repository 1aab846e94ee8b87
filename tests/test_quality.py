"""The linter and the type checker pass: they run with the rest of the suite, so CI runs them too."""
from __future__ import annotations

import subprocess
import sys

from tests.helpers import ROOT

PACKAGES = ["contracts", "agent", "plant", "netem", "orchestrator"]


def test_ruff() -> None:
    out = subprocess.run([sys.executable, "-m", "ruff", "check", "."], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stdout + out.stderr


def test_mypy() -> None:
    out = subprocess.run([sys.executable, "-m", "mypy", *PACKAGES], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stdout + out.stderr
