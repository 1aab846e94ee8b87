"""The scenario model and its loader. Every key is documented in docs/scenarios.md.

`load(path)` reads TOML with tomllib, checks every key and value, and either returns a Scenario or
raises ScenarioError with one Problem per thing wrong, so that nothing runs half-valid.
"""
from __future__ import annotations

import dataclasses
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from etswarm.contracts import fields as f
from etswarm.contracts.errors import Problem, ScenarioError
from etswarm.contracts.netem_spec import NetemSpec, parse_netem
from etswarm.contracts.topology import AgentId, Graph, Switch, Topology, random_switches

RULES = ("estimate", "continuous", "periodic")
THRESHOLDS = ("given", "certified")
DEFAULT_SIGMA = 0.5
DEFAULT_MARGIN = 0.1


@dataclass(frozen=True)
class AgentSpec:
    id: AgentId
    role: str  # "leader" or "follower"
    x0: np.ndarray


@dataclass(frozen=True)
class TriggerSpec:
    rule: str
    threshold: str
    c: dict[AgentId, float]  # given thresholds per follower (empty when certified)
    sigma: dict[AgentId, float]  # sigma_i (eta_i) per follower, for the certified threshold
    period: int | None  # samples, for the periodic rule
    delta1: float | None
    beta: float | None
    heartbeat: int | None = None  # mitigation: broadcast after this many samples without a broadcast


@dataclass(frozen=True)
class GainSpec:
    P: np.ndarray | None
    margin: float


@dataclass(frozen=True)
class TopologySpec:
    mode: str  # "explicit" or "random"
    dwell_min: float | None
    dwell_max: float | None
    seed: int | None


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    A: np.ndarray
    B: np.ndarray
    agents: tuple[AgentSpec, ...]
    graphs: dict[str, Graph]
    topology: Topology
    topology_spec: TopologySpec
    trigger: TriggerSpec
    gains: GainSpec
    dt: float
    duration: float
    seed: int
    record_every: int
    source: str
    raw: dict[str, Any]
    netem: NetemSpec = dataclasses.field(default_factory=NetemSpec)

    @property
    def followers(self) -> tuple[AgentId, ...]:
        return tuple(a.id for a in self.agents if a.role == "follower")

    @property
    def leaders(self) -> tuple[AgentId, ...]:
        return tuple(a.id for a in self.agents if a.role == "leader")

    @property
    def n_samples(self) -> int:
        return round(self.duration / self.dt)

    @property
    def objective(self) -> str:
        """Consensus (4-4) with one leader, containment (5-3) with several."""
        return "consensus" if len(self.leaders) == 1 else "containment"

    def initial_states(self) -> dict[AgentId, np.ndarray]:
        return {a.id: a.x0.copy() for a in self.agents}

    def with_threshold(self, mode: str) -> Scenario:
        """The same scenario with the estimate trigger's threshold mode switched (--threshold)."""
        if mode not in THRESHOLDS:
            raise ScenarioError([Problem("--threshold", mode, f"one of {', '.join(THRESHOLDS)}")])
        if self.trigger.rule != "estimate":
            why = f"a threshold mode applies to trigger.rule = 'estimate', not {self.trigger.rule!r}"
            raise ScenarioError([Problem("--threshold", mode, why)], self.source)
        if mode == "given" and set(self.trigger.c) != set(self.followers):
            raise ScenarioError([Problem("trigger.c", "<missing>", "a given c for every follower (needed by --threshold given)")], self.source)
        return dataclasses.replace(self, trigger=dataclasses.replace(self.trigger, threshold=mode))


def load(path: str | Path) -> Scenario:
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ScenarioError([Problem("file", str(path), f"a readable scenario file ({exc.strerror})")]) from exc
    except UnicodeDecodeError as exc:
        raise ScenarioError([Problem("file", str(path), f"a TOML text file in UTF-8 (byte {exc.start} is not UTF-8)")]) from exc
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError([Problem("file", str(path), f"valid TOML ({exc})")], str(path)) from exc
    return parse(raw, str(path))


NAME = re.compile(r"[A-Za-z0-9_-][A-Za-z0-9 ._-]{0,63}")
TOP_KEYS = {"name", "description", "dt", "duration", "seed", "dynamics", "agents", "graphs",
            "topology", "trigger", "gains", "record", "netem"}


def parse(raw: dict[str, Any], source: str = "<scenario>", *, check: bool = True) -> Scenario:
    """The Scenario of a raw TOML dict; `check=False` skips the semantic checks (for processes handed
    a scenario that their orchestrator has already validated)."""
    out: list[Problem] = []
    f.check_keys(raw, "", TOP_KEYS, {"name", "dt", "duration", "dynamics", "agents", "graphs", "trigger"}, out)
    name = f.string(raw, "name", "", out, default="")
    if "name" in raw and name is not None and not NAME.fullmatch(name):
        out.append(Problem("name", name, "1-64 letters, digits, spaces, '.', '_' or '-', not starting with '.' "
                                         "(it names the output folder runs/<name>)"))
    description = f.string(raw, "description", "", out, default="")
    dt = f.number(raw, "dt", "", out, default=None, check=lambda v: v > 0, expected="a positive number of seconds")
    duration = f.number(raw, "duration", "", out, default=None, check=lambda v: v > 0, expected="a positive number of seconds")
    seed = f.integer(raw, "seed", "", out, default=0, minimum=0)
    n_samples = None
    if dt and duration:
        n_samples = round(duration / dt)
        if abs(n_samples * dt - duration) > 1e-9 * max(1.0, duration) or n_samples < 1:
            out.append(Problem("duration", duration, f"a whole, positive number of samples of dt = {dt}"))
            n_samples = None

    A, B = _dynamics(raw, out)
    n = A.shape[0] if A is not None else None
    ids: dict[int, str] = {}
    agents = _agents(raw, n, out, ids)
    followers = sorted(i for i, role in ids.items() if role == "follower")
    graphs = _graphs(raw, ids, out)
    topology, topo_spec = _topology(raw, graphs, dt, n_samples, seed or 0, out)
    trigger = _trigger(raw, followers, out)
    gains = _gains(raw, n, out)
    record = f.table(raw, "record", "", out, required=False) or {}
    f.check_keys(record, "record", {"every"}, set(), out)
    default_every = max(1, (n_samples or 1) // 2000)
    record_every = f.integer(record, "every", "record", out, default=default_every, minimum=1)
    netem = parse_netem(raw, followers, graphs, dt, n_samples, seed or 0, out) if dt and n_samples else NetemSpec()

    if out:
        raise ScenarioError(out, source)
    assert A is not None and B is not None and dt is not None and duration is not None and topology and topo_spec
    scenario = Scenario(name=name or Path(source).stem, description=description or "", A=A, B=B,
                        agents=tuple(agents), graphs=graphs, topology=topology, topology_spec=topo_spec,
                        trigger=trigger, gains=gains, dt=dt, duration=duration, seed=seed or 0,
                        record_every=record_every or 1, source=source, raw=raw, netem=netem)
    if not check:
        return scenario
    from etswarm.contracts.checks import semantic_problems  # the checks that need the parsed whole

    problems = semantic_problems(scenario)
    if problems:
        raise ScenarioError(problems, source)
    return scenario


def _dynamics(raw: dict[str, Any], out: list[Problem]) -> tuple[np.ndarray | None, np.ndarray | None]:
    dyn = f.table(raw, "dynamics", "", out, required=True)
    if dyn is None:
        return None, None
    f.check_keys(dyn, "dynamics", {"A", "B"}, {"A", "B"}, out)
    A = f.matrix(dyn["A"], "dynamics.A", out, name="A") if "A" in dyn else None
    B = f.matrix(dyn["B"], "dynamics.B", out, name="B") if "B" in dyn else None
    if A is not None and A.shape[0] != A.shape[1]:
        out.append(Problem("dynamics.A", A.tolist(), f"a square matrix A; expected (n, n) but found {A.shape}"))
        A = None
    if A is not None and B is not None and B.shape[0] != A.shape[0]:
        out.append(Problem("dynamics.B", B.tolist(),
                           f"Incompatible dimensions of B matrix; expected ({A.shape[0]}, m) to match A {A.shape} but found {B.shape}"))
        B = None
    return A, B


def _agents(raw: dict[str, Any], n: int | None, out: list[Problem], ids: dict[int, str]) -> list[AgentSpec]:
    """The agents; `ids` gets the role of every well-formed id, even one whose x0 is wrong."""
    items = raw.get("agents")
    if items is None:
        return []
    if not isinstance(items, list) or not all(isinstance(a, dict) for a in items):
        out.append(Problem("agents", items, "an array of tables ([[agents]] with id, role, x0)"))
        return []
    agents: list[AgentSpec] = []
    seen: dict[int, int] = {}
    for k, item in enumerate(items):
        path = f"agents[{k}]"
        f.check_keys(item, path, {"id", "role", "x0"}, {"id", "role", "x0"}, out)
        aid = f.integer(item, "id", path, out, default=None, minimum=0)
        role = f.string(item, "role", path, out, default=None, choices=("leader", "follower"))
        x0 = f.vector(item["x0"], f"{path}.x0", out, length=n, name="x0") if "x0" in item else None
        if aid is not None and aid in seen:
            out.append(Problem(f"{path}.id", aid, f"a unique agent id; {aid} is already used by agents[{seen[aid]}]"))
            continue
        if aid is not None:
            seen[aid] = k
            ids[aid] = role or "?"  # "?": a role already reported as wrong; edges to it are not judged
        if aid is not None and role is not None and x0 is not None:
            agents.append(AgentSpec(aid, role, x0))
    for role in ("follower", "leader"):
        if role not in ids.values() and not out:
            out.append(Problem("agents", sorted(ids), f"at least one agent with role = '{role}'"))
    return agents


def _pairs(value: Any, path: str, out: list[Problem]) -> list[tuple[int, int]] | None:
    ok = isinstance(value, list) and all(
        isinstance(p, list) and len(p) == 2 and all(isinstance(v, int) and not isinstance(v, bool) for v in p) for p in value)
    if not ok:
        out.append(Problem(path, value, "a list of [i, j] pairs of agent ids"))
        return None
    return [(int(p[0]), int(p[1])) for p in value]


def _graphs(raw: dict[str, Any], ids: dict[int, str], out: list[Problem]) -> dict[str, Graph]:
    table = f.table(raw, "graphs", "", out, required=True)
    if table is None:
        return {}
    if not table:
        out.append(Problem("graphs", table, "at least one graph, as [graphs.NAME]"))
    graphs: dict[str, Graph] = {}
    for name, body in table.items():
        path = f"graphs.{name}"
        if not isinstance(body, dict):
            out.append(Problem(path, body, "a table with edges and leader_edges"))
            continue
        f.check_keys(body, path, {"edges", "leader_edges"}, set(), out)
        edges = _pairs(body.get("edges", []), f"{path}.edges", out) or []
        leader_edges = _pairs(body.get("leader_edges", []), f"{path}.leader_edges", out) or []
        skip = any(ids.get(a) == "?" for pair in edges + leader_edges for a in pair)
        bad = skip
        for k, (i, j) in enumerate(edges if not skip else []):
            for end in (i, j):
                if end not in ids:
                    out.append(Problem(f"{path}.edges[{k}]", [i, j], f"an edge between known agents; {end} is not an agent id"))
                    bad = True
                elif ids[end] != "follower":
                    out.append(Problem(f"{path}.edges[{k}]", [i, j], f"edges join followers; {end} is a leader (put it in leader_edges as [leader, follower])"))
                    bad = True
            if i == j:
                out.append(Problem(f"{path}.edges[{k}]", [i, j], "an edge between two different agents"))
                bad = True
        for k, (lead, fol) in enumerate(leader_edges if not skip else []):
            if ids.get(lead) != "leader" or ids.get(fol) != "follower":
                out.append(Problem(f"{path}.leader_edges[{k}]", [lead, fol],
                                   f"[leader, follower] of known agents; {lead} is {_role(ids, lead)}, {fol} is {_role(ids, fol)}"))
                bad = True
        if not bad:
            graphs[name] = Graph.from_pairs(name, edges, leader_edges)
    return graphs


def _role(ids: dict[int, str], aid: int) -> str:
    return f"a {ids[aid]}" if aid in ids else "not an agent id"


def _topology(raw: dict[str, Any], graphs: dict[str, Graph], dt: float | None, n_samples: int | None,
              seed: int, out: list[Problem]) -> tuple[Topology | None, TopologySpec | None]:
    table = f.table(raw, "topology", "", out, required=False)
    names = list(graphs)
    declared = raw["graphs"] if isinstance(raw.get("graphs"), dict) else {}  # as written, valid or not
    if table is None:
        if len(declared) > 1:
            out.append(Problem("topology", "<missing>", "a [topology] table with a schedule when there are several graphs"))
            return None, None
        if len(names) != 1:
            return None, None
        return Topology(graphs, [Switch(0, names[0])]), TopologySpec("explicit", None, None, None)
    f.check_keys(table, "topology", {"mode", "schedule", "initial", "dwell_min", "dwell_max", "seed"}, set(), out)
    mode = f.string(table, "mode", "topology", out, default="explicit", choices=("explicit", "random"))
    positive = {"check": lambda v: v > 0, "expected": "a positive number of seconds"}
    dwell_min = f.number(table, "dwell_min", "topology", out, default=None, **positive)  # type: ignore[arg-type]
    dwell_max = f.number(table, "dwell_max", "topology", out, default=None, **positive)  # type: ignore[arg-type]
    topo_seed = f.integer(table, "seed", "topology", out, default=seed, minimum=0)
    if dwell_min is not None and dwell_max is not None and dwell_min >= dwell_max:
        out.append(Problem("topology.dwell_max", dwell_max, f"greater than topology.dwell_min = {dwell_min}"))
        return None, None
    if dt is None or n_samples is None or len(names) != len(declared):
        return None, None
    spec = TopologySpec(mode or "explicit", dwell_min, dwell_max, topo_seed)
    if mode == "random":
        return _random_topology(table, graphs, spec, dt, n_samples, out), spec
    schedule = table.get("schedule")
    if schedule is None:
        if len(names) > 1:
            out.append(Problem("topology.schedule", "<missing>", "a list of {t, graph} (mode = 'explicit') with several graphs"))
            return None, None
        return Topology(graphs, [Switch(0, names[0])]), spec
    if not isinstance(schedule, list) or not schedule or not all(isinstance(e, dict) for e in schedule):
        out.append(Problem("topology.schedule", schedule, "a non-empty list of {t = seconds, graph = NAME}"))
        return None, None
    switches: list[Switch] = []
    for k, entry in enumerate(schedule):
        path = f"topology.schedule[{k}]"
        f.check_keys(entry, path, {"t", "graph"}, {"t", "graph"}, out)
        t = f.number(entry, "t", path, out, default=None, check=lambda v: v >= 0, expected="a time >= 0 in seconds")
        g = f.string(entry, "graph", path, out, default=None)
        if g is not None and g not in graphs:
            out.append(Problem(f"{path}.graph", g, f"the name of a graph in [graphs] ({', '.join(names)})"))
            continue
        if t is None or g is None:
            continue
        sample = round(t / dt)
        if abs(sample * dt - t) > 1e-9 * max(1.0, t):
            out.append(Problem(f"{path}.t", t, f"a whole number of samples of dt = {dt}"))
            continue
        if switches and sample <= switches[-1].sample:
            out.append(Problem(f"{path}.t", t, f"a time later than the previous entry ({switches[-1].sample * dt} s)"))
            continue
        if not switches and sample != 0:
            out.append(Problem(f"{path}.t", t, "the first entry at t = 0 (sigma(0) must be defined)"))
            continue
        switches.append(Switch(sample, g))
    if out:
        return None, None
    for prev, nxt in zip(switches, switches[1:], strict=False):
        gap = (nxt.sample - prev.sample) * dt
        k = switches.index(nxt)
        if dwell_min is not None and not gap > dwell_min:
            out.append(Problem(f"topology.schedule[{k}].t", nxt.sample * dt,
                               f"a dwell of more than topology.dwell_min = {dwell_min} s after the switch at {prev.sample * dt} s "
                               f"(Assumption 4.5); found {gap:g} s"))
        if dwell_max is not None and not gap < dwell_max:
            out.append(Problem(f"topology.schedule[{k}].t", nxt.sample * dt,
                               f"a dwell of less than topology.dwell_max = {dwell_max} s after the switch at {prev.sample * dt} s "
                               f"(Assumption 4.5); found {gap:g} s"))
    return (Topology(graphs, switches) if not out else None), spec


def _random_topology(table: f.Table, graphs: dict[str, Graph], spec: TopologySpec, dt: float,
                     n_samples: int, out: list[Problem]) -> Topology | None:
    if spec.dwell_min is None or spec.dwell_max is None:
        for key in ("dwell_min", "dwell_max"):
            if key not in table:
                out.append(Problem(f"topology.{key}", "<missing>", "required with mode = 'random' (Assumption 4.5 bounds)"))
        return None
    lo, hi = round(spec.dwell_min / dt), round(spec.dwell_max / dt)
    if hi - lo < 2:
        out.append(Problem("topology.dwell_max", spec.dwell_max,
                           f"at least 2 samples above dwell_min = {spec.dwell_min} so that a dwell fits strictly between them"))
        return None
    initial = f.string(table, "initial", "topology", out, default=next(iter(graphs)))
    if initial not in graphs:
        out.append(Problem("topology.initial", initial, f"the name of a graph in [graphs] ({', '.join(graphs)})"))
        return None
    return Topology(graphs, random_switches(list(graphs), n_samples, lo, hi, spec.seed or 0, initial))


def _trigger(raw: dict[str, Any], followers: list[int], out: list[Problem]) -> TriggerSpec:
    table = f.table(raw, "trigger", "", out, required=True) or {}
    f.check_keys(table, "trigger", {"rule", "threshold", "c", "sigma", "period", "delta1", "beta", "agents", "heartbeat"}, set(), out)
    rule = f.string(table, "rule", "trigger", out, default="estimate", choices=RULES) or "estimate"
    threshold = f.string(table, "threshold", "trigger", out, default="given", choices=THRESHOLDS) or "given"
    unit = {"check": lambda v: 0 < v < 1, "expected": "a number strictly between 0 and 1 (sigma_i of (4-20))"}
    pos = {"check": lambda v: v > 0, "expected": "a positive number"}
    c = f.number(table, "c", "trigger", out, default=None, **pos)  # type: ignore[arg-type]
    sigma = f.number(table, "sigma", "trigger", out, default=DEFAULT_SIGMA, **unit)  # type: ignore[arg-type]
    period = f.integer(table, "period", "trigger", out, default=None, minimum=1)
    delta1 = f.number(table, "delta1", "trigger", out, default=None, **pos)  # type: ignore[arg-type]
    beta = f.number(table, "beta", "trigger", out, default=None, **pos)  # type: ignore[arg-type]
    heartbeat = f.integer(table, "heartbeat", "trigger", out, default=0, minimum=0)
    cs = {i: c for i in followers} if c is not None else {}
    sigmas = {i: sigma for i in followers if sigma is not None}
    per_agent = f.table(table, "agents", "trigger", out, required=False) or {}
    for key, body in per_agent.items():
        path = f"trigger.agents.{key}"
        if not key.isdigit() or int(key) not in followers:
            out.append(Problem(path, key, f"the id of a follower ({', '.join(map(str, followers))})"))
            continue
        if not isinstance(body, dict):
            out.append(Problem(path, body, "a table with c and/or sigma"))
            continue
        f.check_keys(body, path, {"c", "sigma"}, set(), out)
        if "c" in body:
            value = f.number(body, "c", path, out, default=None, **pos)  # type: ignore[arg-type]
            if value is not None:
                cs[int(key)] = value
        if "sigma" in body:
            value = f.number(body, "sigma", path, out, default=None, **unit)  # type: ignore[arg-type]
            if value is not None:
                sigmas[int(key)] = value
    if rule == "estimate" and threshold == "given":
        missing = [i for i in followers if i not in cs]
        if missing and "c" not in table:
            out.append(Problem("trigger.c", "<missing>",
                               f"a positive c for threshold = 'given' (missing for followers {missing}); or set threshold = 'certified'"))
    if rule == "periodic" and period is None and "period" not in table:
        out.append(Problem("trigger.period", "<missing>", "the broadcast period in samples, for rule = 'periodic'"))
    return TriggerSpec(rule, threshold, cs, sigmas, period, delta1, beta, heartbeat or None)


def _gains(raw: dict[str, Any], n: int | None, out: list[Problem]) -> GainSpec:
    table = f.table(raw, "gains", "", out, required=False) or {}
    f.check_keys(table, "gains", {"P", "margin"}, set(), out)
    margin = f.number(table, "margin", "gains", out, default=DEFAULT_MARGIN, check=lambda v: v > 0,
                      expected="a positive number (Q = (delta + margin) I in the Riccati design)")
    P = f.matrix(table["P"], "gains.P", out, name="P") if "P" in table else None
    if P is not None and n is not None and P.shape != (n, n):
        out.append(Problem("gains.P", P.tolist(), f"Incompatible dimensions of P matrix; expected ({n}, {n}) but found {P.shape}"))
        P = None
    return GainSpec(P, margin or DEFAULT_MARGIN)
