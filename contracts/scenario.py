"""The scenario model and its loader. Every key is documented in docs/scenarios.md.

`load(path)` reads TOML with tomllib, checks every key and value, and either returns a Scenario or
raises ScenarioError with one Problem per thing wrong, so that nothing runs half-valid. The loader
checks the tables every run has (name, dt, duration, agents, graphs, topology, record, netem) and
hands the others to the scenario's model (contracts/model.py), which checks its own.
"""
from __future__ import annotations

import dataclasses
import functools
import math
import re
import tomllib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from etswarm.contracts import fields as f
from etswarm.contracts.capabilities import TakesDirectedGraphs, Warns
from etswarm.contracts.errors import Problem, ScenarioError
from etswarm.contracts.model import MODEL_CALLS, Model
from etswarm.contracts.netem_spec import NetemSpec, parse_netem
from etswarm.contracts.placement import PlacementTable, parse_table
from etswarm.contracts.plugins import PluginError, search_in
from etswarm.contracts.plugins import load as load_plugin
from etswarm.contracts.topology import AgentId, Graph, Switch, Topology, random_switches

DEFAULT_MODEL = "linear_consensus"
ENTRY_POINTS = "etswarm.models"  # the entry-point group of models, etswarm's own and any installed package's (pyproject.toml)


@dataclass(frozen=True)
class AgentSpec:
    id: AgentId
    role: str  # "leader" or "follower"
    x0: np.ndarray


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
    agents: tuple[AgentSpec, ...]
    graphs: dict[str, Graph]
    topology: Topology
    topology_spec: TopologySpec
    dt: float
    duration: float
    seed: int
    record_every: int
    source: str
    raw: dict[str, Any]
    model: Model
    params: Any  # the model's own tables, as its parse() returned them
    netem: NetemSpec = dataclasses.field(default_factory=NetemSpec)
    base_dir: str | None = None  # where the scenario file is: user plug-ins are imported from there too
    placement: PlacementTable | None = None  # [placement]: where processes go on daemons (contracts/placement.py)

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
    def state_size(self) -> int:
        return int(self.agents[0].x0.shape[0])

    def initial_states(self) -> dict[AgentId, np.ndarray]:
        return {a.id: a.x0.copy() for a in self.agents}

    def replace(self, **changes: Any) -> Scenario:
        return dataclasses.replace(self, **changes)


def model_named(name: Any, base_dir: str | None, trust_folder: bool = True) -> Model:
    """The model a scenario names (raises PluginError with the key, the name and the fix): a name of the
    `etswarm.models` entry points (etswarm's four and those of any installed package), or
    "module:attribute" of the user's own code."""
    builtin: dict[str, Callable[[], Any]] = {short: functools.partial(_entry, short) for short in installed_models()}
    if not builtin and isinstance(name, str) and ":" not in name:
        raise PluginError("model", name, f"a model of the {ENTRY_POINTS!r} entry points, and none is installed: etswarm's own "
                                         "installation is incomplete or older than this code (pip install -e . again)")
    search_in(base_dir, trust_folder)
    model: Model = load_plugin("model", name, builtin, MODEL_CALLS)
    return model


def installed_models() -> dict[str, str]:
    """Model name -> "module:attribute", from the entry points of every installed package."""
    from importlib.metadata import entry_points

    return {ep.name: ep.value for ep in entry_points(group=ENTRY_POINTS)}


def _entry(name: str) -> Any:
    from importlib.metadata import entry_points

    (ep,) = entry_points(group=ENTRY_POINTS, name=name)
    try:
        obj = ep.load()
    except Exception as exc:
        raise PluginError("model", name, f"the installed entry point {ep.value!r} could not be loaded: {type(exc).__name__}: {exc}") from None
    return obj() if isinstance(obj, type) else obj


def warnings_of(s: Scenario) -> list[str]:
    """What validate and run say of a valid scenario that may not do what its author meant: the common
    tables' (a period longer than the run, which a scenario cut short keeps without harm, so it is not
    refused) and then its model's (`Warns`: e.g. a rule outside its theorem's conditions)."""
    out = []
    if s.record_every > s.n_samples:
        out.append(f"record.every = {s.record_every:,} samples is longer than the run ({s.n_samples:,}): only t = 0 and the last "
                   "sample are recorded")
    longest = max((spec.updown.period_samples for spec in (s.netem.default, *s.netem.links.values()) if spec.updown is not None), default=0)
    if longest > s.n_samples:
        out.append(f"netem.updown.period = {longest * s.dt:g} s is longer than the run ({s.duration:g} s): each link's state "
                   "is drawn once for the whole run")
    return out + (list(s.model.warnings(s)) if isinstance(s.model, Warns) else [])


MAX_SAMPLES = 2_000_000  # more only with allow_long (--allow-long): 2.5 min in-process at 13,000 samples/s, hours distributed
SAMPLES_PER_S = 13_000  # the in-process engine on the 4-follower scenarios (README), for the estimate in the refusal


def load(path: str | Path, *, allow_long: bool = False, trust_folder: bool = True) -> Scenario:
    """The scenario of a file; `trust_folder=False` imports no plug-in from the file's folder (validate)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError as exc:
        raise ScenarioError([], f"{path}: not found") from exc
    except IsADirectoryError as exc:
        raise ScenarioError([], f"{path}: a folder, not a scenario file") from exc
    except OSError as exc:
        raise ScenarioError([Problem("file", str(path), f"a readable scenario file ({exc.strerror})")]) from exc
    except UnicodeDecodeError as exc:
        raise ScenarioError([Problem("file", str(path), f"a TOML text file in UTF-8 (byte {exc.start} is not UTF-8)")]) from exc
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError([Problem("file", str(path), f"valid TOML ({exc})")], str(path)) from exc
    except RecursionError:
        raise ScenarioError([Problem("file", str(path), "TOML nested less deeply (arrays or tables inside each other "
                                                        "hundreds of levels deep; tomllib gave up)")], str(path)) from None
    return parse(raw, str(path), base_dir=str(path.resolve().parent), allow_long=allow_long, trust_folder=trust_folder)


NAME = re.compile(r"[A-Za-z0-9_-][A-Za-z0-9 ._-]{0,63}")
COMMON_KEYS = {"name", "description", "model", "dt", "duration", "seed", "agents", "graphs", "topology", "record", "netem", "placement"}


def parse(raw: dict[str, Any], source: str = "<scenario>", *, check: bool = True, base_dir: str | None = None,
          allow_long: bool = False, trust_folder: bool = True) -> Scenario:
    """The Scenario of a raw TOML dict; `check=False` skips the semantic checks (for processes handed
    a scenario that their orchestrator has already validated)."""
    out: list[Problem] = []
    named = raw.get("model", DEFAULT_MODEL)
    if isinstance(named, str) and ":" in named:  # a plug-in's code runs when it is imported: not for a file wrong already
        for key in ("name", "dt", "duration"):
            if key in ("dt", "duration"):
                f.number(raw, key, "", out, default=None, check=lambda v: v > 0, expected="a positive number of seconds")
            elif not isinstance(raw.get(key), str):
                out.append(Problem(key, raw.get(key, "<missing>"), "a name (a string)"))
        if out:
            out.append(Problem("model", named, "a scenario right in its common keys before its plug-in module is imported (and run)"))
            raise ScenarioError(out, source)
    try:
        model = model_named(named, base_dir, trust_folder)
    except PluginError as exc:
        raise ScenarioError([Problem(exc.key, exc.name, exc.why)], source) from None
    f.check_keys(raw, "", COMMON_KEYS | set(model.tables), {"name", "dt", "duration", "agents", "graphs"}, out)
    name = f.string(raw, "name", "", out, default="")
    if "name" in raw and name is not None and not NAME.fullmatch(name):
        out.append(Problem("name", name, "1-64 letters, digits, spaces, '.', '_' or '-', not starting with '.' "
                                         "(it names the output folder runs/<name>)"))
    description = f.string(raw, "description", "", out, default="")
    dt = f.number(raw, "dt", "", out, default=None, check=lambda v: v > 0, expected="a positive number of seconds")
    duration = f.number(raw, "duration", "", out, default=None, check=lambda v: v > 0, expected="a positive number of seconds")
    seed = f.integer(raw, "seed", "", out, default=0, minimum=0)
    n_samples = None
    if dt and duration and not math.isfinite(duration / dt):
        out.append(Problem("duration", duration, f"a finite number of samples of dt = {dt} (duration / dt overflows)"))
    elif dt and duration:
        n_samples = round(duration / dt)
        if abs(n_samples * dt - duration) > 1e-9 * max(1.0, duration) or n_samples < 1:
            out.append(Problem("duration", duration, f"a whole, positive number of samples of dt = {dt}"))
            n_samples = None
        elif check and n_samples > MAX_SAMPLES and not allow_long:
            hours = n_samples / SAMPLES_PER_S / 3600
            count = f"{n_samples:,}" if n_samples < 10**15 else f"{n_samples:.3g}"
            out.append(Problem("duration", duration, f"at most {MAX_SAMPLES:,} samples, or --allow-long: duration / dt = "
                                                     f"{count} samples, about {hours:,.3g} h in-process for 4 followers "
                                                     "and longer distributed"))
            n_samples = None
        elif n_samples >= 2**53:
            out.append(Problem("duration", duration, f"fewer than 2^53 samples of dt = {dt}, even with --allow-long"))
            n_samples = None

    ids: dict[int, str] = {}
    agents_table = raw.get("agents")
    default_role = None if model.needs_leader else "follower"
    followers_hint = tuple(sorted({a["id"] for a in agents_table if isinstance(a, dict) and a.get("role", default_role) == "follower"
                                  and isinstance(a.get("id"), int)})) if isinstance(agents_table, list) else ()
    params = _model_params(model, raw, followers_hint, out)
    n = model.state_size(params) if params is not None else None
    agents = _agents(raw, n, out, ids, model.needs_leader)
    if any(p.expected.startswith("a unique agent id") for p in out):  # what refers to agents would only echo it
        raise ScenarioError([p for p in out if not p.path.startswith(tuple(model.tables))], source)
    followers = sorted(i for i, role in ids.items() if role == "follower")
    graphs = _graphs(raw, ids, out, directed=isinstance(model, TakesDirectedGraphs) and bool(model.directed_graphs), model_name=model.name,
                     needs_leader=model.needs_leader)
    topology, topo_spec = _topology(raw, graphs, dt, n_samples, seed or 0, out)
    record = f.table(raw, "record", "", out, required=False) or {}
    f.check_keys(record, "record", {"every"}, set(), out)
    default_every = max(1, (n_samples or 1) // 2000)
    record_every = f.integer(record, "every", "record", out, default=default_every, minimum=1)
    netem = parse_netem(raw, followers, graphs, dt, n_samples, seed or 0, out) if dt and n_samples else NetemSpec()
    placement = parse_table(raw["placement"], tuple(followers), out) if "placement" in raw else None

    if out:
        raise ScenarioError(out, source)
    assert dt is not None and duration is not None and topology and topo_spec
    scenario = Scenario(name=name or Path(source).stem, description=description or "", agents=tuple(agents), graphs=graphs,
                        topology=topology, topology_spec=topo_spec, dt=dt, duration=duration, seed=seed or 0,
                        record_every=record_every or 1, source=source, raw=raw, model=model, params=params, netem=netem,
                        base_dir=base_dir, placement=placement)
    if not check:
        return scenario
    problems = _model_problems(model, scenario)
    if problems:
        raise ScenarioError(problems, source)
    return scenario


def _model_params(model: Model, raw: dict[str, Any], followers: tuple[int, ...], out: list[Problem]) -> Any:
    """The model's parse of its tables; a model that raises is reported, not propagated."""
    try:
        return model.parse(raw, followers, out)
    except Exception as exc:
        out.append(Problem("model", raw.get("model", DEFAULT_MODEL), f"a model whose parse() reports problems instead of raising; "
                                                                     f"it raised {type(exc).__name__}: {exc}"))
        return None


def _model_problems(model: Model, s: Scenario) -> list[Problem]:
    try:
        return list(model.problems(s))
    except Exception as exc:
        return [Problem("model", s.raw.get("model", DEFAULT_MODEL), f"a model whose problems() reports problems instead of raising; "
                                                                   f"it raised {type(exc).__name__}: {exc}")]


def _agents(raw: dict[str, Any], n: int | None, out: list[Problem], ids: dict[int, str], needs_leader: bool) -> list[AgentSpec]:
    """The agents; `ids` gets the role of every well-formed id, even one whose x0 is wrong. An agent is
    its id and initial state; `role` is required only by a model with leaders (`needs_leader`): for
    the others every agent is a follower unless it says otherwise (and the model then refuses a leader)."""
    default_role = None if needs_leader else "follower"
    items = raw.get("agents")
    if items is None:
        return []
    if not isinstance(items, list) or not all(isinstance(a, dict) for a in items):
        out.append(Problem("agents", items, "an array of tables ([[agents]] with id and x0, and role where the model has leaders)"))
        return []
    agents: list[AgentSpec] = []
    seen: dict[int, int] = {}
    for k, item in enumerate(items):
        path = f"agents[{k}]"
        f.check_keys(item, path, {"id", "role", "x0"}, {"id", "x0"} if default_role else {"id", "role", "x0"}, out)
        aid = f.integer(item, "id", path, out, default=None, minimum=0)
        role = f.string(item, "role", path, out, default=default_role, choices=("leader", "follower"))
        x0 = f.vector(item["x0"], f"{path}.x0", out, length=n, name="x0") if "x0" in item else None
        if aid is not None and aid in seen:
            out.append(Problem(f"{path}.id", aid, f"a unique agent id; {aid} is already used by agents[{seen[aid]}]"))
            continue
        if aid is not None:
            seen[aid] = k
            ids[aid] = role or "?"  # "?": a role already reported as wrong; edges to it are not judged
        if aid is not None and role is not None and x0 is not None:
            agents.append(AgentSpec(aid, role, x0))
    if n is None and agents:  # the model does not fix the length: every agent's state has the first one's
        first = agents[0]
        for k, a in enumerate(agents):
            if a.x0.shape != first.x0.shape:
                out.append(Problem(f"agents[{k}].x0", a.x0.tolist(), f"a state of {first.x0.shape[0]} numbers, as agent "
                                                                     f"{first.id}'s (every agent's state has one length)"))
    for role in ("follower", "leader") if needs_leader else ("follower",):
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


def _graphs(raw: dict[str, Any], ids: dict[int, str], out: list[Problem], *, directed: bool = False,
            model_name: str = "", needs_leader: bool = True) -> dict[str, Graph]:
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
        f.check_keys(body, path, {"edges", "leader_edges", "arcs"}, set(), out)
        edges = _pairs(body.get("edges", []), f"{path}.edges", out) or []
        leader_edges = _pairs(body.get("leader_edges", []), f"{path}.leader_edges", out) or []
        arcs = _pairs(body.get("arcs", []), f"{path}.arcs", out) or []
        if arcs and not directed:
            out.append(Problem(f"{path}.arcs", body["arcs"], f"undirected edges: model {model_name!r} takes no directed graph "
                                                             "(its design assumes a symmetric Laplacian)"))
            arcs = []
        skip = any(ids.get(a) == "?" for pair in edges + leader_edges + arcs for a in pair)
        bad = skip
        for k, (i, j) in enumerate(edges if not skip else []):
            for end in (i, j):
                if end not in ids:
                    out.append(Problem(f"{path}.edges[{k}]", [i, j], f"an edge between known agents; {end} is not an agent id"))
                    bad = True
                elif ids[end] != "follower":
                    fix = ("put it in leader_edges as [leader, follower]" if needs_leader
                           else f"model {model_name!r} needs no leader: leave its role out")
                    out.append(Problem(f"{path}.edges[{k}]", [i, j], f"edges join followers; {end} is a leader ({fix})"))
                    bad = True
            if i == j:
                out.append(Problem(f"{path}.edges[{k}]", [i, j], "an edge between two different agents"))
                bad = True
        undirected = {frozenset(e) for e in edges}
        seen: set[tuple[int, int]] = set()
        for k, (i, j) in enumerate(arcs if not skip else []):
            where = f"{path}.arcs[{k}]"
            if any(end not in ids or ids[end] != "follower" for end in (i, j)):
                end = next(e for e in (i, j) if e not in ids or ids[e] != "follower")
                fix = f" (model {model_name!r} needs no leader: leave its role out)" if ids.get(end) == "leader" and not needs_leader else ""
                out.append(Problem(where, [i, j], f"an arc [from, to] between followers; {end} is {_role(ids, end)}{fix}"))
                bad = True
            elif i == j:
                out.append(Problem(where, [i, j], "an arc between two different agents"))
                bad = True
            elif (i, j) in seen or frozenset((i, j)) in undirected:
                out.append(Problem(where, [i, j], f"each link once; {i} -> {j} is {'an arc' if (i, j) in seen else 'in edges'} already"))
                bad = True
            seen.add((i, j))
        for k, (lead, fol) in enumerate(leader_edges if not skip else []):
            if ids.get(lead) != "leader" or ids.get(fol) != "follower":
                out.append(Problem(f"{path}.leader_edges[{k}]", [lead, fol],
                                   f"[leader, follower] of known agents; {lead} is {_role(ids, lead)}, {fol} is {_role(ids, fol)}"))
                bad = True
        if not bad:
            graphs[name] = Graph.from_pairs(name, edges, leader_edges, arcs)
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
        t = f.number(entry, "t", path, out, default=None, check=lambda v: 0 <= v and v / dt < 2**53,
                     expected="a time >= 0 in seconds, a whole number of samples of dt below 2^53")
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
    if not spec.dwell_max / dt < 2**53:
        out.append(Problem("topology.dwell_max", spec.dwell_max, f"fewer than 2^53 samples of dt = {dt}"))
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
