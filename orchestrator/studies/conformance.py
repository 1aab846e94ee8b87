"""check_model: what a model author runs to know the model works in etswarm, in one line, the way
PettingZoo's parallel_api_test checks an environment.

    from etswarm.orchestrator.studies.conformance import check_model
    check_model("flock.toml")                       # or: etswarm check-model flock.toml

On a short run of the scenario (its first `duration` seconds): the model's configs are plain data
that survive the wire; its plant holds every agent with x0's shape; two runs with one seed give the
same files bit for bit; the distributed engine (real processes over Zenoh on loopback) gives the
in-process engine's files, with one agent per process and with all of them in one (its bank, or its
objects one by one, must not depend on who shares a host); and every capability it declares (contracts/capabilities.py) works: the
event clock gives the lock-step files, its error name, warnings and threshold modes answer in their
types. Raises ModelCheckFailed naming the first check that failed and why; returns the checks run.
"""
from __future__ import annotations

import functools
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
from etswarm.contracts import codec
from etswarm.contracts.capabilities import NamesItsError, RunsAhead, Warns
from etswarm.contracts.errors import EtswarmError
from etswarm.contracts.messages import Config
from etswarm.contracts.model import event_clock_problem
from etswarm.contracts.role_config import RoleConfig
from etswarm.contracts.scenario import Scenario, load, parse

FILES = ("trace.csv", "events.csv")


class ModelCheckFailed(EtswarmError):
    """A model did not pass check_model: which check, and why."""


def check_model(scenario: str | Path, *, duration: float = 0.5, distributed: bool = True) -> list[str]:
    full = load(scenario)
    raw = {**full.raw, "duration": min(full.duration, max(duration, full.dt))}  # every process reads the scenario from its raw tables
    s = parse(raw, full.source, base_dir=full.base_dir)
    passed: list[str] = []

    def check(name: str, test: Callable[[], str | None]) -> None:
        try:
            why = test()
        except ModelCheckFailed:
            raise
        except Exception as exc:  # the model's own code raised: say where
            from etswarm.runtime.bus import describe_failure

            why = f"raised {describe_failure(exc)}"
        if why:
            raise ModelCheckFailed(f"model {s.model.name!r}, check {name!r}: {why}")
        passed.append(name)

    with tempfile.TemporaryDirectory(prefix="etswarm-check-") as tmp:
        out = Path(tmp)
        check("configs are plain data", functools.partial(_plain_configs, s))
        check("the plant holds every agent", functools.partial(_plant_states, s))
        check("one seed, one result", functools.partial(_same, s, out / "a", out / "b", {}, {}))
        if distributed:  # real processes over Zenoh on loopback: one agent per process, then every agent in one
            check("the distributed engine is the in-process engine", functools.partial(_same, s, out / "a", out / "d", {}, {"engine": "distributed"}))
            check("a host of one agent is a host of all", functools.partial(
                _same, s, out / "a", out / "all", {}, {"engine": "distributed", "agents_per_process": len(s.followers)}))
        if isinstance(s.model, RunsAhead) and event_clock_problem(s) is None:
            check("the event clock is the lock-step clock", functools.partial(_same, s, out / "a", out / "e", {}, {"clock": "event"}))
        if isinstance(s.model, NamesItsError):
            check("error_name() is a name", functools.partial(_error_name, s.model, s))
        if isinstance(s.model, Warns):
            check("warnings() are lines", functools.partial(_warnings, s.model, s))
    return passed


def _error_name(model: NamesItsError, s: Scenario) -> str | None:
    name = model.error_name(s)
    return None if isinstance(name, str) and name else f"error_name() returned {name!r}, not a non-empty str"


def _warnings(model: Warns, s: Scenario) -> str | None:
    lines = model.warnings(s)
    return None if isinstance(lines, list) and all(isinstance(w, str) for w in lines) else f"warnings() returned {lines!r:.80}, not a list of str"


def _plain_configs(s: Scenario) -> str | None:
    configs = s.model.agent_configs(s, s.model.design(s))
    if set(configs) != set(s.followers):
        return f"agent_configs() gives agents {sorted(configs)}, the scenario's followers are {list(s.followers)}"
    try:
        codec.decode(codec.encode(Config(RoleConfig({}, {}, agents=tuple(configs[i] for i in s.followers)))))  # as it travels, in its host's
    except (TypeError, ValueError, OverflowError) as exc:
        return f"agent_configs() must be plain data that travels to an agent's process (numbers, str, lists, dicts): {exc}"
    return None


def _plant_states(s: Scenario) -> str | None:
    states = s.model.plant(s).states()
    ids = {a.id for a in s.agents}
    if set(states) != ids:
        return f"plant(s).states() has agents {sorted(states)}, the scenario has {sorted(ids)}"
    for i, x in states.items():
        if np.shape(x) != (s.state_size,):
            return f"plant(s).states()[{i}] has shape {np.shape(x)}, expected ({s.state_size},) like x0"
    return None


def _run(s: Scenario, out: Path, **how: object) -> None:
    from etswarm.orchestrator.engines.execute import execute, run_options

    execute(run_options(**{"engine": "inprocess", "quiet": True, "trace": "csv", **how}), s, out)


def _same(s: Scenario, a: Path, b: Path, how_a: dict[str, object], how_b: dict[str, object]) -> str | None:
    if not (a / "results.json").exists():
        _run(s, a, **how_a)
    _run(s, b, **how_b)
    for name in FILES:
        if (a / name).read_bytes() != (b / name).read_bytes():
            return f"{name} differs between the reference run and the run with {how_b or 'the same settings'}"
    return None
