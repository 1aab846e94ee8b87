"""The shape the runtime promises: contracts/ is pure, roles never ask which clock runs them, the
sample protocol is written once (runtime/protocol.py), and nothing depends on the orchestrator."""
from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

from tests.helpers import ROOT

IO_MODULES = {"zenoh", "rerun", "matplotlib", "socket", "subprocess", "threading", "queue", "argparse", "os", "signal", "ctypes"}


def imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    names = {alias.name for node in ast.walk(tree) if isinstance(node, ast.Import) for alias in node.names}
    names |= {node.module for node in ast.walk(tree) if isinstance(node, ast.ImportFrom) and node.module}
    return names


def test_contracts_import_no_middleware_no_io_and_no_role() -> None:
    for path in (ROOT / "contracts").glob("*.py"):
        for name in imports(path):
            top = name.split(".")[0]
            assert top not in IO_MODULES, f"{path.name} imports {name}"
            assert not name.startswith("etswarm.") or name.startswith("etswarm.contracts"), f"{path.name} imports {name}"
    code = ("import sys, pkgutil, importlib, etswarm.contracts as c\n"
            "for m in pkgutil.iter_modules(c.__path__): importlib.import_module('etswarm.contracts.' + m.name)\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('zenoh', 'rerun', 'matplotlib')"
            " or (m.startswith('etswarm.') and not m.startswith('etswarm.contracts'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.strip() == "[]", out.stdout + out.stderr


def test_no_role_module_branches_on_the_name_of_a_clock() -> None:
    for path in [ROOT / "agent" / "host.py", ROOT / "plant" / "role.py", ROOT / "netem" / "role.py", ROOT / "netem" / "network.py"]:
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.Compare):
                consts = [c.value for c in ast.walk(node) if isinstance(c, ast.Constant)]
                assert not {"virtual", "wall", "event"} & set(consts), f"{path.name}:{node.lineno} compares with a clock name"


def test_the_sample_protocol_is_written_once() -> None:
    """Only runtime/protocol.py makes the lock-step markers (Round, Routed) or waits for events."""
    for path in [*ROOT.glob("agent/*.py"), *ROOT.glob("plant/*.py"), *ROOT.glob("netem/*.py"), *ROOT.glob("orchestrator/*.py")]:
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Name):
                assert node.func.id not in ("Round", "Routed"), f"{path.relative_to(ROOT)}:{node.lineno} builds a protocol marker"
            if path.parent.name in ("agent", "plant", "netem"):  # a role's program is its clock's: it never waits itself
                assert not isinstance(node, (ast.Yield, ast.YieldFrom)), f"{path.relative_to(ROOT)}:{node.lineno} runs a protocol loop"


def test_nothing_but_the_cli_side_depends_on_the_orchestrator() -> None:
    for folder in ("contracts", "runtime", "agent", "plant", "netem", "models"):
        for path in (ROOT / folder).glob("*.py"):
            assert not any(name.startswith("etswarm.orchestrator") for name in imports(path)), f"{folder}/{path.name}"
