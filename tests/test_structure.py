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


def _clock_branches(source: str, names: set[str]) -> list[int]:
    """Lines of `source` that compare with, match on or look up a clock's name, or ask a clock its name."""
    lines = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, (ast.Compare, ast.Match, ast.Dict)) or (isinstance(node, ast.Call) and ast.unparse(node.func).endswith(".get")):
            if names & {c.value for c in ast.walk(node) if isinstance(c, ast.Constant) and isinstance(c.value, str)}:
                lines.append(node.lineno)
        if isinstance(node, ast.Attribute) and node.attr == "name" and "clock" in ast.unparse(node.value):
            lines.append(node.lineno)
    return lines


def test_no_role_module_branches_on_the_name_of_a_clock() -> None:
    """Issue 25.5: a role asks its clock (runtime/protocol.py) for its program and never which clock it
    is: no module of agent/, plant/ or netem/ compares anything with a clock's name, for every clock
    there is (runtime/protocol.py CLOCKS), nor asks a clock's `name`."""
    from etswarm.runtime.protocol import CLOCKS

    names = set(CLOCKS)
    assert names >= {"virtual", "wall", "event"}
    caught = "if self.clock.name == 'event':\n    pass\nmatch c:\n    case 'wall':\n        pass\nx = {'virtual': 1}.get(k)\nself.clock.name\n"
    assert sorted(set(_clock_branches(caught, names))) == [1, 3, 6, 7]  # the check sees each way of asking
    for path in [*ROOT.glob("agent/*.py"), *ROOT.glob("plant/*.py"), *ROOT.glob("netem/*.py")]:
        assert not _clock_branches(path.read_text(), names), f"{path.relative_to(ROOT)}:{_clock_branches(path.read_text(), names)} branches on a clock name"


def test_the_sample_protocol_is_written_once() -> None:
    """Only runtime/protocol.py makes the lock-step markers (Round, Routed) or waits for events."""
    for path in [*ROOT.glob("agent/*.py"), *ROOT.glob("plant/*.py"), *ROOT.glob("netem/*.py"), *ROOT.glob("orchestrator/**/*.py")]:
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


MODEL_PACKAGES = ("consensus", "average", "formation", "arm", "directed")
# What still reaches into a model package from outside it, each a named debt (issue 29 moves the
# subcommands that are one model's tools into its package): any other such import fails this test, and so
# does an entry here that is no longer true (the list only shrinks).
REACHING_IN = {
    ("models/average/model.py", "etswarm.models.consensus.bank"),  # average consensus reuses the follower bank
    ("models/average/model.py", "etswarm.models.consensus.model"),  # ... and the [trigger] table of the linear model
    ("models/average/model.py", "etswarm.models.consensus.triggers"),  # ... and its rules' capabilities
    ("models/average/model.py", "etswarm.models.consensus.literature_rules"),  # ... time_decay, whose conditions it checks
    ("models/average/held_rules.py", "etswarm.models.consensus.literature_rules"),  # the held DFJ variants: the rule kit
    ("models/average/held_rules.py", "etswarm.models.consensus.triggers"),  # ... and the estimate rule they are
    ("models/average/exchange.py", "etswarm.models.consensus.conditions"),  # lambda_n of the Laplacian
    ("models/average/model.py", "etswarm.models.consensus.conditions"),
    # the directed model is the linear one on a digraph: the same follower bank, [dynamics] and [trigger]
    # tables, continuous / periodic rules, theorem conditions and rounding of designed numbers
    ("models/directed/model.py", "etswarm.models.consensus.bank"),
    ("models/directed/model.py", "etswarm.models.consensus.model"),
    ("models/directed/model.py", "etswarm.models.consensus.triggers"),
    ("models/directed/model.py", "etswarm.models.consensus.conditions"),
    ("models/directed/model.py", "etswarm.models.consensus.design"),
}


def test_each_model_is_one_package_that_nothing_outside_it_imports() -> None:
    """models/<name>/ holds a model whole (docs/models.md); the roles, the runtime, the contracts and the
    orchestrator reach it only through the model interface and the `etswarm.models` entry points."""
    assert not [p.name for p in (ROOT / "models").glob("*.py") if p.name != "__init__.py"], "a model module outside a model package"
    found = set()
    for path in [*ROOT.glob("*/*.py"), *ROOT.glob("*/*/*.py"), *ROOT.glob("*/*/*/*.py")]:
        rel = path.relative_to(ROOT).as_posix()
        if rel.split("/")[0] in ("tests", "bench", "scripts", "examples", "docs"):
            continue
        for name in imports(path):
            for pkg in MODEL_PACKAGES:
                if name.startswith(f"etswarm.models.{pkg}") and not rel.startswith(f"models/{pkg}/"):
                    found.add((rel, name))
    assert found == REACHING_IN, f"new: {sorted(found - REACHING_IN)}; gone (remove them from REACHING_IN): {sorted(REACHING_IN - found)}"


def test_shipped_models_are_found_through_their_entry_points_as_a_users_would_be() -> None:
    import tomllib

    from etswarm.contracts.scenario import installed_models

    declared = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["entry-points"]["etswarm.models"]
    assert installed_models().items() >= declared.items()
    assert {value.split(":")[0] for value in declared.values()} == {f"etswarm.models.{pkg}" for pkg in MODEL_PACKAGES}


def test_a_models_capabilities_are_asked_with_isinstance_never_looked_up_by_name() -> None:
    """contracts/capabilities.py: no getattr or hasattr on a model, its plant, its metric or its agents
    anywhere in the roles, the runtime, the contracts or the orchestrator (contracts/plugins.py loads
    the plug-in by its name: that is its job)."""
    for folder in ("contracts", "runtime", "agent", "plant", "netem", "orchestrator"):
        for path in (ROOT / folder).rglob("*.py"):
            if path.name == "plugins.py":
                continue
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id in ("getattr", "hasattr") and node.args:
                    target = ast.unparse(node.args[0])
                    assert not any(word in target for word in ("model", "plant", "metric", "agent")), \
                        f"{path.relative_to(ROOT)}:{node.lineno} {node.func.id}({target}, ...)"


OUTSIDE_THE_HIERARCHY = {
    "orchestrator.signals.Interrupted": "a signal, like KeyboardInterrupt: no `except Exception` may swallow it",
    "runtime.local_bus._FromTap": "carries an orchestrator tap's own exception (Ctrl-C, Diverged) through a role's code untouched",
}


def test_every_error_of_ours_is_an_etswarm_error_with_its_exit_code() -> None:
    """One hierarchy (issue 29.4): each exception class the package defines derives from EtswarmError,
    which the CLI's one boundary maps to an exit code, except the two that must not be an Exception."""
    import importlib

    from etswarm.contracts.errors import EtswarmError

    found = []
    for folder in ("contracts", "runtime", "agent", "plant", "netem", "models", "orchestrator"):
        for path in sorted((ROOT / folder).rglob("*.py")):
            if path.name == "__main__.py":
                continue
            module = ".".join(path.relative_to(ROOT).with_suffix("").parts)
            classes = [node.name for node in ast.walk(ast.parse(path.read_text())) if isinstance(node, ast.ClassDef)]
            if not classes:
                continue
            loaded = importlib.import_module("etswarm." + module.removesuffix(".__init__"))
            for name in classes:
                cls = getattr(loaded, name, None)
                if isinstance(cls, type) and issubclass(cls, BaseException):
                    found.append(f"{module}.{name}")
                    if f"{module}.{name}" in OUTSIDE_THE_HIERARCHY:
                        assert not issubclass(cls, Exception) and isinstance(getattr(cls, "exit_code", 130), int)
                        continue
                    assert issubclass(cls, EtswarmError), f"{module}.{name} is not an EtswarmError"
                    assert cls.exit_code in (0, 1, 2, 130), f"{module}.{name}.exit_code = {cls.exit_code}"
    assert len(found) >= 15 and set(OUTSIDE_THE_HIERARCHY) <= set(found), found


# The orchestrator's jobs, each a package (issue 29.1), and who may import whom: a package imports only
# those below it; the modules at the top are what the packages share.
ORCHESTRATOR_SHARED = {"__init__", "__main__", "cli", "signals", "ports", "processes"}
ORCHESTRATOR_LAYERS = {  # package -> the orchestrator packages it may import (besides itself and the shared modules)
    "outputs": set(),
    "cluster": set(),
    "engines": {"outputs", "cluster"},
    "studies": {"engines", "outputs"},
    "commands": {"studies", "engines", "outputs", "cluster"},
}


def test_the_orchestrator_is_its_jobs_apart_and_each_imports_only_those_below_it() -> None:
    top = {p.stem for p in (ROOT / "orchestrator").glob("*.py")}
    packages = {p.name for p in (ROOT / "orchestrator").iterdir() if p.is_dir() and (p / "__init__.py").exists()}
    assert top == ORCHESTRATOR_SHARED, f"modules at the orchestrator's top beyond what its packages share: {sorted(top - ORCHESTRATOR_SHARED)}"
    assert packages == set(ORCHESTRATOR_LAYERS), packages
    for path in (ROOT / "orchestrator").rglob("*.py"):
        rel = path.relative_to(ROOT / "orchestrator")
        own = rel.parts[0] if len(rel.parts) > 1 else None
        for name in imports(path):
            if not name.startswith("etswarm.orchestrator."):
                continue
            other = name.split(".")[2]
            if other in ORCHESTRATOR_SHARED or other == own:
                continue
            if own is None:
                assert path.stem in ("cli", "__main__"), f"orchestrator/{rel} (shared) imports {name}"
                continue
            assert other in ORCHESTRATOR_LAYERS[own], f"orchestrator/{rel} imports {name}: {own} may import {sorted(ORCHESTRATOR_LAYERS[own])}"


def test_the_layers_import_downwards_only() -> None:
    """docs/architecture.md's picture: each top package imports only the ones below it."""
    allowed = {"contracts": set(), "runtime": {"contracts"}, "agent": {"runtime", "contracts"}, "plant": {"runtime", "contracts"},
               "netem": {"runtime", "contracts"}, "models": {"agent", "plant", "netem", "contracts"},
               "orchestrator": {"agent", "plant", "netem", "runtime", "contracts"}}
    for top, below in allowed.items():
        for path in (ROOT / top).rglob("*.py"):
            for name in imports(path):
                if name.startswith("etswarm."):
                    other = name.split(".")[1]
                    assert other == top or other in below, f"{path.relative_to(ROOT)} imports {name}: {top} may import {sorted(below)}"


def test_key_expressions_are_built_in_contracts_keys_only() -> None:
    """Issue 29.2: every key expression comes from contracts/keys.py (Keys, LabKeys, under)."""
    for top in ("contracts", "runtime", "agent", "plant", "netem", "models", "orchestrator"):
        for path in (ROOT / top).rglob("*.py"):
            if path.relative_to(ROOT).as_posix() == "contracts/keys.py":
                continue
            tree = ast.parse(path.read_text())
            docstrings = {id(node.value) for node in ast.walk(tree) if isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant)}
            for node in ast.walk(tree):
                if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docstrings:
                    text = node.value
                    assert not ("/**" in text or text.endswith("/*") or text.startswith(("etswarm/", "etswarm-lab/"))), \
                        f"{path.relative_to(ROOT)}:{node.lineno} builds a key expression {text!r}"


def test_one_wire_format() -> None:
    """Issue 29.2: every message that crosses a process boundary is encoded by contracts/codec.py (the
    role messages, the lab's requests and replies, the site router's notices): nothing else imports msgpack."""
    for top in ("contracts", "runtime", "agent", "plant", "netem", "models", "orchestrator"):
        for path in (ROOT / top).rglob("*.py"):
            if path.relative_to(ROOT).as_posix() != "contracts/codec.py":
                assert not any(name == "msgpack" or name.startswith("msgpack.") for name in imports(path)), \
                    f"{path.relative_to(ROOT)} imports msgpack: encode with contracts/codec.py"


def test_no_free_map_crosses_the_wire() -> None:
    """Issues 29.2 and 30.1: every message the codec carries is typed field by field. A field whose type
    is left open (Any) must be declared for the wire as bounded plain data (contracts/bounded.py Plain,
    perhaps inside a Table, Seq or Maybe): a scenario's tables, an agent's configuration, a model's
    checks. Everything else has a concrete type, checked on decoding."""
    import dataclasses

    from etswarm.contracts import bounded
    from etswarm.contracts.lab import LAB_KINDS
    from etswarm.contracts.messages import Message
    from etswarm.contracts.reports import REPORTS, LinkReport
    from etswarm.contracts.role_config import RoleConfig

    def plain_inside(f: object) -> bool:
        while isinstance(f, (bounded.Maybe, bounded.Seq, bounded.Table)):
            f = f.inner if not isinstance(f, bounded.Table) else f.value
        return isinstance(f, bounded.Plain)

    role_messages = list(Message.__args__)  # type: ignore[attr-defined]
    declared = [*LAB_KINDS, *REPORTS.values(), LinkReport, RoleConfig]
    open_fields = []
    for cls in [*role_messages, *declared]:
        for f in dataclasses.fields(cls):
            if "Any" in str(f.type):
                fields = getattr(cls, "FIELDS", None)
                if fields is None or not plain_inside(fields[f.name]):
                    open_fields.append(f"{cls.__name__}.{f.name}: {f.type}")
    assert not open_fields, open_fields
    assert len(role_messages) >= 15 and len(declared) >= 15
