"""The model of chapter 3: formation control with connectivity maintenance and collision avoidance
under intermittent sensing, by the decentralized navigation function (3-5) and Stop-Go (3-9).

Agents are kinematic points q_i' = u_i in the plane (3-1), all followers (no leader). The formation
graph is the scenario's one graph: its edges are the formation pairs, and the only inter-agent links.
Every agent publishes its position as a sensing message (models/formation/bank.py); netem's per-pair up/down
process ([netem] updown = { p_up, period }, the same draw for both directions) and the range R_s decide
whether it gets through; agents within delta_1 of each other sense each other onboard (the plant feeds
every agent the others' true positions; only those within delta_1 are used, Assumption 3.5).

Its tables:
  [formation]  R_s, delta_1, delta_2, k, Gamma (3-5)-(3-9); obstacles = [[x, y], ...] (point
               obstacles); [formation.offsets] "i-j" = [x, y], the desired c_ij = q_i* - q_j* of every
               formation pair (c_ji = -c_ij; give both directions only if you want them checked).
  [sensing]    publish = "every_sample" (the dissertation) or "moved" (publish when moved more than
               `threshold` since the last publication); heartbeat (samples; publish after that many
               silent ones); hold (samples a received position counts as sensed; default: heartbeat).
What it validates (Assumptions 3.3-3.5 and the sampled loop), one Problem each: c_ij = -c_ji, every
delta_1 < |c_ij| < R_s - delta_2, offsets consistent around every cycle, no two agents of the desired
formation within delta_1; initial formation pairs inside R_s - delta_2, no two agents and no agent and
obstacle within delta_1; dt with Gamma dt lambda_max(L_f) < 1, the step that keeps the sampled loop
stable near the goal (there phi_i ~ gamma_i, so u = -2 Gamma L_f (q - q*) per coordinate: the explicit
step is stable iff 2 Gamma dt lambda_max < 2).
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from etswarm.contracts import fields as f
from etswarm.contracts.capabilities import Proximity
from etswarm.contracts.errors import Problem
from etswarm.contracts.model import leaderless_problems
from etswarm.contracts.topology import AgentId, Graph
from etswarm.models.formation.bank import PUBLISH, FormationBank, StopGoAgent
from etswarm.models.formation.navigation import NavigationGains
from etswarm.models.formation.plant import KinematicPlant

if TYPE_CHECKING:
    from etswarm.contracts.scenario import Scenario

FORMATION_KEYS = {"R_s", "delta_1", "delta_2", "k", "Gamma", "obstacles", "offsets"}
SENSING_KEYS = {"publish", "threshold", "heartbeat", "hold"}
Pair = tuple[AgentId, AgentId]


@dataclass(frozen=True)
class Sensing:
    publish: str
    threshold: float
    heartbeat: int
    hold: int


@dataclass(frozen=True)
class FormationParams:
    gains: NavigationGains
    offsets: dict[Pair, np.ndarray]  # both directions of every pair given (or implied)
    obstacles: tuple[tuple[float, float], ...]
    sensing: Sensing

    def offsets_of(self, i: AgentId) -> dict[AgentId, np.ndarray]:
        return {j: c for (a, j), c in sorted(self.offsets.items()) if a == i}


@dataclass(frozen=True)
class FormationDesign:
    """What the gains and the graph imply: the largest Laplacian eigenvalue, the largest stable dt and
    the desired formation q* (least squares of q_i - q_j = c_ij, centred on the initial centroid)."""

    lambda_max: float
    dt_max: float
    desired: dict[AgentId, np.ndarray]
    residual: float  # ||q_i* - q_j* - c_ij|| at worst: 0 for consistent offsets

    def to_json(self) -> dict[str, Any]:
        return {"lambda_max_L_f": self.lambda_max, "dt_max": self.dt_max, "offset_residual": self.residual,
                "desired": {str(i): q.tolist() for i, q in self.desired.items()}}


class FormationMetric:
    """The formation error of agent i: sum over its formation pairs of ||q_i - q_j - c_ij||."""

    def __init__(self, s: Scenario) -> None:
        p: FormationParams = s.params
        self.of = {i: list(p.offsets_of(i).items()) for i in s.followers}

    def errors(self, states: Mapping[AgentId, np.ndarray], graph: Graph) -> dict[AgentId, float]:
        out = {}
        for i, terms in self.of.items():
            q = states[i]
            out[i] = sum(math.hypot(*(q - states[j] - c)) for j, c in terms)
        return out


def pairs_total(errors: np.ndarray) -> np.ndarray:
    """The formation error, the sum over formation pairs of ||q_i - q_j - c_ij||, at each row of the
    agents' errors (FormationMetric: each sums its pairs, so every pair is counted twice over the agents)."""
    total: np.ndarray = np.sum(errors, axis=1) / 2.0
    return total


class FormationStopGo:
    name = "formation_stopgo"
    tables = ("formation", "sensing")
    needs_leader = False

    def parse(self, raw: dict[str, Any], followers: tuple[AgentId, ...], out: list[Problem]) -> FormationParams | None:
        before = len(out)
        table = f.table(raw, "formation", "", out, required=True) or {}
        f.check_keys(table, "formation", FORMATION_KEYS, {"offsets"}, out)
        d = NavigationGains()
        positive = {"check": lambda v: v > 0, "expected": "a positive number"}
        values = {key: f.number(table, key, "formation", out, default=getattr(d, key), **positive)  # type: ignore[arg-type]
                  for key in ("R_s", "delta_1", "delta_2", "k", "Gamma")}
        gains = None
        if all(v is not None for v in values.values()):
            gains = NavigationGains(**{k: float(v) for k, v in values.items()})  # type: ignore[arg-type]
            if not gains.delta_1 < gains.R_s - gains.delta_2:
                out.append(Problem("formation.delta_2", gains.delta_2,
                                   f"delta_1 < R_s - delta_2, so that some |c_ij| is admissible (R_s = {gains.R_s:g}, delta_1 = {gains.delta_1:g})"))
        obstacles = _obstacles(table.get("obstacles", []), out)
        offsets = _offsets(f.table(table, "offsets", "formation", out, required=False) or {}, followers, out)
        sensing = _sensing(f.table(raw, "sensing", "", out, required=False) or {}, out)
        if len(out) > before or gains is None or sensing is None:
            return None
        return FormationParams(gains, offsets, obstacles, sensing)

    def state_size(self, params: Any) -> int:
        return 2

    def proximity(self, s: Scenario) -> Proximity:
        """The event clock (runtime/proximity.py): an agent senses the others onboard within delta_1 only
        (Assumption 3.5; beyond it B = 1 and its gradient 0, and an agent given as NaN is beyond it), and
        with publish = "moved" its true position stays within `threshold` of its last publication (with
        every_sample it publishes at every sample). Its publications depend on its own position only."""
        p: FormationParams = s.params
        return Proximity(p.gains.delta_1, p.sensing.threshold if p.sensing.publish == "moved" else 0.0)

    def local_plant(self, s: Scenario, states: dict[AgentId, np.ndarray], agent: AgentId) -> KinematicPlant:
        """The event clock's replica of `agent` alone."""
        return self.bank_plant(s, states, (agent,))

    def bank_plant(self, s: Scenario, states: dict[AgentId, np.ndarray], agents: tuple[AgentId, ...]) -> KinematicPlant:
        """The event clock's replica of a host's agents: the plant's own step (3-1) of those agents (no
        pairs, no obstacles to check: the plant checks those)."""
        return KinematicPlant(s.dt, {i: states[i] for i in agents}, agents, [], [], s.params.gains.R_s, s.params.gains.delta_1, checks=False)

    def problems(self, s: Scenario) -> list[Problem]:
        p: FormationParams = s.params
        g = p.gains
        out: list[Problem] = leaderless_problems(s, "formation_stopgo")
        if len(s.graphs) != 1:
            out.append(Problem("graphs", sorted(s.graphs), "one graph: its edges are the formation pairs (a fixed formation graph)"))
            return out
        name, graph = next(iter(s.graphs.items()))
        edges = {tuple(sorted(e)) for e in graph.edges}
        given = {tuple(sorted(pair)) for pair in p.offsets}
        for i, j in sorted(edges - given):
            out.append(Problem("formation.offsets", f"{i}-{j}", f"an offset c_{i}{j} for every formation pair (edge {i}-{j} of graphs.{name})"))
        for i, j in sorted(given - edges):
            out.append(Problem(f'formation.offsets."{i}-{j}"', p.offsets[i, j].tolist(),
                               f"an offset of a formation pair: {i}-{j} is not an edge of graphs.{name}"))
        for (i, j), c in sorted(p.offsets.items()):
            n = float(np.hypot(*c))
            if i < j and not g.delta_1 < n < g.R_s - g.delta_2:
                out.append(Problem(f'formation.offsets."{i}-{j}"', c.tolist(),
                                   f"delta_1 = {g.delta_1:g} < |c_ij| < R_s - delta_2 = {g.R_s - g.delta_2:g} (Assumption 3.4); |c_{i}{j}| = {n:.6g}"))
        if out:
            return out
        design = self.design(s)
        if design.residual > 1e-9 * max(1.0, max(float(np.hypot(*c)) for c in p.offsets.values())):
            out.append(Problem("formation.offsets", "<cycle>", "offsets that add up to zero around every cycle of the formation "
                               f"graph (a formation exists); the best fit misses one by {design.residual:.6g}"))
        ids = sorted(design.desired)
        for a, i in enumerate(ids):
            linked = graph.reachable([i])  # a formation fixes relative positions only within a component
            for j in ids[a + 1:]:
                dq = float(np.hypot(*(design.desired[i] - design.desired[j])))
                if j in linked and dq <= g.delta_1:
                    out.append(Problem("formation.offsets", f"{i},{j}", f"agents more than delta_1 = {g.delta_1:g} apart in the "
                                       f"desired formation (Assumption 3.4: the goal outside every collision disk); {i} and {j} are {dq:.6g} apart"))
        x0 = s.initial_states()
        for i, j in sorted(edges):
            dij = float(np.hypot(*(x0[i] - x0[j])))
            if not dij < g.R_s:
                out.append(Problem(f"agents[{i}].x0", x0[i].tolist(), f"formation neighbours inside the feedback range R_s = {g.R_s:g} "
                                   f"at t = 0 (Assumption 3.3); {i} and {j} are {dij:.6g} apart"))
        for a, i in enumerate(ids):
            for j in ids[a + 1:]:
                dij = float(np.hypot(*(x0[i] - x0[j])))
                if dij <= g.delta_1:
                    out.append(Problem(f"agents[{i}].x0", x0[i].tolist(), f"no two agents within delta_1 = {g.delta_1:g} at t = 0; "
                                       f"{i} and {j} are {dij:.6g} apart"))
            for o, q in enumerate(p.obstacles):
                do = float(np.hypot(*(x0[i] - np.array(q))))
                if do <= g.delta_1:
                    out.append(Problem(f"formation.obstacles[{o}]", list(q), f"no obstacle within delta_1 = {g.delta_1:g} of an agent at "
                                       f"t = 0; agent {i} is {do:.6g} away"))
        if not s.dt < design.dt_max:
            out.append(Problem("dt", s.dt, f"dt < 1 / (Gamma lambda_max(L_f)) = {design.dt_max:.6g}: the sampled loop near the goal "
                               f"(u = -2 Gamma L_f (q - q*)) is unstable beyond (Gamma = {g.Gamma:g}, lambda_max = {design.lambda_max:.6g})"))
        return out

    def design(self, s: Scenario) -> FormationDesign:
        p: FormationParams = s.params
        ids = list(s.followers)
        graph = next(iter(s.graphs.values()))
        L = graph.follower_matrix(ids)
        lam = float(np.max(np.linalg.eigvalsh(L))) if len(ids) else 0.0
        pairs = [(i, j) for (i, j) in sorted(p.offsets) if i < j]
        index = {i: n for n, i in enumerate(ids)}
        M = np.zeros((len(pairs) + 1, len(ids)))
        rhs = np.zeros((len(pairs) + 1, 2))
        for r, (i, j) in enumerate(pairs):
            M[r, index[i]], M[r, index[j]] = 1.0, -1.0
            rhs[r] = p.offsets[i, j]
        M[-1, :] = 1.0  # centred: sum q* = sum q(0)
        x0 = s.initial_states()
        rhs[-1] = np.sum([x0[i] for i in ids], axis=0) if ids else 0.0
        q, *_ = np.linalg.lstsq(M, rhs, rcond=None)
        residual = max((float(np.hypot(*(q[index[i]] - q[index[j]] - p.offsets[i, j]))) for i, j in pairs), default=0.0)
        return FormationDesign(lam, 1.0 / (p.gains.Gamma * lam) if lam > 0 else math.inf,
                               {i: q[index[i]] for i in ids}, residual)

    def sensed(self, s: Scenario, graph: Graph, agent: AgentId) -> frozenset[AgentId]:
        """Every other agent's true position (onboard proximity sensing; only those within delta_1 are used)."""
        return frozenset(i for i in s.followers if i != agent)

    def agent_configs(self, s: Scenario, design: Any) -> dict[AgentId, dict[str, Any]]:
        p: FormationParams = s.params
        return {i: {"id": i, "offsets": {str(j): c.tolist() for j, c in p.offsets_of(i).items()}} for i in s.followers}

    def bank(self, s: Scenario, configs: list[dict[str, Any]]) -> FormationBank:
        """The agents of one host, computed together."""
        p: FormationParams = s.params
        sn = p.sensing
        ordered = sorted(configs, key=lambda c: int(c["id"]))
        return FormationBank([int(c["id"]) for c in ordered], {int(c["id"]): {int(j): v for j, v in c["offsets"].items()} for c in ordered},
                             p.obstacles, p.gains, publish=sn.publish, threshold=sn.threshold, heartbeat=sn.heartbeat, hold=sn.hold)

    def agents(self, s: Scenario, configs: list[dict[str, Any]]) -> dict[AgentId, StopGoAgent]:
        """Each agent on its own, a bank of one."""
        return {int(c["id"]): StopGoAgent.of(self.bank(s, [c])) for c in configs}

    def plant(self, s: Scenario) -> KinematicPlant:
        p: FormationParams = s.params
        pairs = sorted({(i, j) for (i, j) in p.offsets if i < j})
        return KinematicPlant(s.dt, s.initial_states(), s.followers, pairs, p.obstacles, p.gains.R_s, p.gains.delta_1)

    def metric(self, s: Scenario) -> FormationMetric:
        return FormationMetric(s)

    def describe(self, s: Scenario, design: FormationDesign) -> dict[str, Any]:
        p: FormationParams = s.params
        sn = p.sensing
        g = p.gains
        return {"objective": "formation",
                "trigger": {"rule": sn.publish, "threshold": sn.threshold, "heartbeat": sn.heartbeat or None, "hold": sn.hold},
                "threshold": {"mode": None, "c": None},
                "design": {**design.to_json(), "gains": {"R_s": g.R_s, "delta_1": g.delta_1, "delta_2": g.delta_2, "k": g.k,
                                                         "Gamma": g.Gamma}, "obstacles": [list(o) for o in p.obstacles]}}

    def error_name(self, s: Scenario) -> str:
        return "formation error"

    def total_error_name(self, s: Scenario) -> str:
        return "formation error, the sum over pairs of ||q_i - q_j - c_ij||"

    def total_error(self, s: Scenario, errors: np.ndarray) -> np.ndarray:
        return pairs_total(errors)

    def figures(self, s: Scenario, fig: Any) -> None:
        """Figs. 3-3 to 3-5 for `etswarm report` (models/formation/figures.py)."""
        from etswarm.models.formation.figures import draw

        draw(s, fig)

    def record(self, s: Scenario, rec: Any, stream: Any) -> None:
        """The animated scene of the recording (models/formation/scene.py)."""
        from etswarm.models.formation.scene import log_scene

        log_scene(s, rec, stream)


def _obstacles(value: Any, out: list[Problem]) -> tuple[tuple[float, float], ...]:
    if not isinstance(value, list) or not all(isinstance(o, list) and len(o) == 2 and all(f.is_number(v) for v in o) for o in value):
        out.append(Problem("formation.obstacles", value, "a list of points [[x, y], ...] (finite numbers)"))
        return ()
    return tuple((float(o[0]), float(o[1])) for o in value)


def _offsets(table: Mapping[str, Any], followers: tuple[AgentId, ...], out: list[Problem]) -> dict[Pair, np.ndarray]:
    given: dict[Pair, np.ndarray] = {}
    for key, value in table.items():
        path = f'formation.offsets."{key}"'
        parts = key.split("-")
        if len(parts) != 2 or not all(x.strip().isdigit() for x in parts):
            out.append(Problem(path, key, 'a formation pair written "i-j"'))
            continue
        i, j = int(parts[0]), int(parts[1])
        if i not in followers or j not in followers or i == j:
            out.append(Problem(path, key, f"two different agents among {', '.join(map(str, followers))}"))
            continue
        if not isinstance(value, list) or len(value) != 2 or not all(f.is_number(v) for v in value):
            out.append(Problem(path, value, "the desired offset c_ij = q_i* - q_j* as [x, y]"))
            continue
        given[i, j] = np.array(value, dtype=float)
    offsets: dict[Pair, np.ndarray] = {}
    for (i, j), c in sorted(given.items()):
        back = given.get((j, i))
        if back is not None and not np.allclose(back, -c, rtol=0.0, atol=1e-12):
            if i < j:
                out.append(Problem(f'formation.offsets."{j}-{i}"', back.tolist(),
                                   f"c_{j}{i} = -c_{i}{j} = {(-c).tolist()} (the offsets of one pair, Assumption 3.4)"))
            continue
        offsets[i, j], offsets[j, i] = c, -c
    return offsets


def _sensing(table: Mapping[str, Any], out: list[Problem]) -> Sensing | None:
    f.check_keys(table, "sensing", SENSING_KEYS, set(), out)
    before = len(out)
    publish = f.string(table, "publish", "sensing", out, default="every_sample", choices=PUBLISH)
    threshold = f.number(table, "threshold", "sensing", out, default=0.0, check=lambda v: v >= 0,
                         expected="a distance >= 0 (publish when moved more than this)")
    heartbeat = f.integer(table, "heartbeat", "sensing", out, default=0, minimum=0)
    hold = f.integer(table, "hold", "sensing", out, default=None, minimum=0)
    if len(out) > before or publish is None or threshold is None or heartbeat is None:
        return None
    if publish == "moved":
        if not threshold > 0:
            out.append(Problem("sensing.threshold", threshold, 'a positive distance with publish = "moved"'))
        if heartbeat < 1:
            out.append(Problem("sensing.heartbeat", heartbeat, 'a number of samples >= 1 with publish = "moved": a neighbour '
                               "that stands still must still be heard now and then"))
        hold = heartbeat if hold is None else hold
        if hold < heartbeat:
            out.append(Problem("sensing.hold", hold, f">= sensing.heartbeat = {heartbeat}: a silent neighbour is held that long"))
    else:
        for key in ("threshold", "heartbeat"):
            if table.get(key):
                out.append(Problem(f"sensing.{key}", table[key], 'only with publish = "moved" (every_sample publishes at every sample)'))
        hold = 0 if hold is None else hold
    return Sensing(publish, float(threshold), int(heartbeat), int(hold)) if len(out) == before else None
