"""The model of chapters 4 and 5: linear agents x' = A x + B u (4-1), (4-2), (5-1), (5-2) with
model-based estimates and event-triggered broadcasts, one leader (consensus, chapter 4) or several
(containment, chapter 5). Its tables: [dynamics] A, B; [trigger] (a rule from models/consensus/triggers.py or the
user's own); [gains] P, margin. Its parts: the exact ZOH plant (plant/linear.py), the followers of a
host as one FollowerBank (models/consensus/bank.py), the error metric (4-4)/(5-3) (models/consensus/metrics.py) and the gain design with the
certified threshold (models/consensus/design.py).
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np
from etswarm.agent.bank import BankAgent
from etswarm.contracts import fields as f
from etswarm.contracts.conditions import Condition, strict_problems
from etswarm.contracts.conditions import warnings as condition_warnings
from etswarm.contracts.errors import Problem, ScenarioError
from etswarm.contracts.plugins import PluginError
from etswarm.contracts.topology import AgentId
from etswarm.models.consensus.bank import FollowerBank, Propagator, one_agent
from etswarm.models.consensus.conditions import closed_loop_rate, yang_time_decay
from etswarm.models.consensus.literature_rules import TimeDecayRule
from etswarm.models.consensus.triggers import RULES, THRESHOLDS, EstimateSpec, RuleType, holds_estimates, needs_degrees, rule_type
from etswarm.plant.linear import LinearPlant

if TYPE_CHECKING:
    from etswarm.contracts.capabilities import ContinuousOutcome
    from etswarm.contracts.scenario import Scenario
    from etswarm.models.consensus.design import Design
    from etswarm.models.consensus.metrics import ErrorMetric

DEFAULT_MARGIN = 0.1
TRIGGER_KEYS = {"rule", "heartbeat", "agents", "strict"}


@dataclass(frozen=True)
class TriggerSpec:
    rule: str  # the name the scenario gives
    kind: RuleType  # its rule type (models/consensus/triggers.py)
    spec: Any  # what kind.parse returned
    heartbeat: int | None = None  # mitigation: broadcast after this many samples without a broadcast
    strict: bool = False  # refuse a scenario outside the rule's theorem's conditions (instead of a warning)

    @property
    def estimate(self) -> EstimateSpec:
        """The estimate rule's spec; for other rules its defaults (the design is reported for every run)."""
        return self.spec if isinstance(self.spec, EstimateSpec) else EstimateSpec("given", {}, {}, None, None)


@dataclass(frozen=True)
class GainSpec:
    P: np.ndarray | None
    margin: float


@dataclass(frozen=True)
class LinearParams:
    A: np.ndarray
    B: np.ndarray
    trigger: TriggerSpec
    gains: GainSpec


class LinearParts:
    """The run's parts of a model of linear agents x' = A x + B u whose params carry A and B and whose bank()
    builds its agents: the exact ZOH plant, its one-agent replica for the event clock, and each agent as a
    bank of one, each with its id, the bank's gain, its trigger's params and the heartbeat. Shared by this
    model and models/directed."""

    def bank(self, s: Scenario, configs: list[dict[str, Any]]) -> FollowerBank:
        raise NotImplementedError

    def bank_gain(self, design: Any) -> np.ndarray:
        """K of u_i = K z_hat_i, from the model's design."""
        raise NotImplementedError

    def agent_configs(self, s: Scenario, design: Any) -> dict[AgentId, dict[str, Any]]:
        trigger = s.params.trigger
        return {i: {"id": i, "K": self.bank_gain(design).tolist(), "trigger": trigger.kind.params(trigger.spec, i, design),
                    "heartbeat": trigger.heartbeat} for i in s.followers}

    def agents(self, s: Scenario, configs: list[dict[str, Any]]) -> dict[AgentId, BankAgent]:
        """Each follower on its own, a bank of one (the event clock runs each ahead of the plant)."""
        return {int(c["id"]): one_agent(self.bank(s, [c])) for c in configs}

    def plant(self, s: Scenario) -> LinearPlant:
        return LinearPlant(s.params.A, s.params.B, s.dt, s.initial_states(), s.followers)

    def local_plant(self, s: Scenario, states: dict[AgentId, np.ndarray], agent: AgentId) -> LinearPlant:
        """The event clock's replica of agent `agent` and the leaders it is fed."""
        return self.bank_plant(s, states, (agent,))

    def bank_plant(self, s: Scenario, states: dict[AgentId, np.ndarray], agents: tuple[AgentId, ...]) -> LinearPlant:
        """The event clock's replica of a host's agents and the leaders they are fed: each agent of a
        LinearPlant is stepped on its own by the same arithmetic, so this one computes the plant's values
        bit for bit."""
        return LinearPlant(s.params.A, s.params.B, s.dt, states, list(agents))


class LinearConsensus(LinearParts):
    name = "linear_consensus"
    tables = ("dynamics", "trigger", "gains")
    needs_leader = True

    # -- the scenario's tables -----------------------------------------------------------------------
    def parse(self, raw: dict[str, Any], followers: tuple[AgentId, ...], out: list[Problem]) -> LinearParams | None:
        before = len(out)
        A, B = parse_dynamics(raw, out)
        trigger = parse_trigger(raw, followers, out)
        gains = _gains(raw, A.shape[0] if A is not None else None, out)
        if len(out) > before or A is None or B is None or trigger is None:
            return None
        return LinearParams(A, B, trigger, gains)

    def state_size(self, params: LinearParams | None) -> int | None:
        return int(params.A.shape[0]) if params is not None else None

    def problems(self, s: Scenario) -> list[Problem]:
        from etswarm.models.consensus.checks import semantic_problems

        p: LinearParams = s.params
        if needs_degrees(p.trigger.kind):
            return [Problem("trigger.rule", p.trigger.rule, "a rule for linear agents; this one is for single integrators "
                                                             "(model = \"average_consensus\")")]
        out = semantic_problems(s)
        if not out and p.trigger.strict:
            out += strict_problems(self.conditions(s), isinstance(p.trigger.kind, TimeDecayRule),
                                   f"time_decay; rule {p.trigger.rule!r} has none here")
        return out

    def conditions(self, s: Scenario) -> list[Condition]:
        """time_decay: Yang et al. 2016 Theorem 1 on the leader-follower error dynamics e' = (I (x) A - H (x) BK) e
        of the design's K (u_i = K z_i, z_i = -(H e)_i): 0 < alpha < the closed-loop rate, -max Re eig(A - lambda BK)
        over the eigenvalues lambda of every graph's H; c0 = 0 for asymptotic consensus (c0 > 0: bounded error)."""
        p: LinearParams = s.params
        if not isinstance(p.trigger.kind, TimeDecayRule):
            return []
        from etswarm.models.consensus.sampled_loop import symmetric_eigenvalues

        BK = p.B @ self.design(s).K
        rate = min(closed_loop_rate(p.A, BK, symmetric_eigenvalues(g.follower_matrix(s.followers))) for g in s.graphs.values())
        return yang_time_decay(p.trigger.spec, rate, "Yang et al. 2016 Theorem 1", "the closed-loop rate -max Re eig(A - lambda BK)")

    def warnings(self, s: Scenario) -> list[str]:
        """One line per broken condition of the rule's theorem."""
        return condition_warnings(self.conditions(s))

    def design(self, s: Scenario) -> Design:
        from etswarm.models.consensus.design import design

        return design(s)

    def design_table(self, s: Scenario, design: Design) -> str:
        """`etswarm design`'s table (models/consensus/design_table.py)."""
        from etswarm.models.consensus.design_table import table

        return table(s, design)

    # -- `etswarm generate`: rings, grids and random graphs of any size (models/consensus/generate.py) ----
    def generator_options(self, parser: Any) -> None:
        from etswarm.models.consensus.generate import generator_options

        generator_options(parser)

    def generate(self, options: Any, source: str) -> tuple[dict[str, Any], list[str]]:
        from etswarm.models.consensus.generate import generate

        return generate(options, source)

    # -- the continuous-time scheme (`etswarm run --time continuous`) -------------------------------------
    def continuous_time_problem(self, s: Scenario) -> str | None:
        rule = s.params.trigger.rule
        if rule != "estimate":
            return f"a scenario of chapters 4 and 5 with the estimate trigger (4-19)/(4-20) (this one: rule {rule!r})"
        if not s.netem.perfect or s.netem.crashes:
            return "a perfect network: the continuous-time scheme of the dissertation has no [netem] (remove the table, or run sampled)"
        return None

    def continuous_time(self, s: Scenario, design: Design, grid_s: float) -> ContinuousOutcome:
        """Event instants by root finding (models/consensus/continuous_time.py), with each follower's c, the
        certified c of (4-20) and the certified lower bound on its intervals (4-32) / (5-39)."""
        from etswarm.contracts.capabilities import ContinuousOutcome
        from etswarm.models.consensus.continuous_time import ContinuousTime

        configs = self.agent_configs(s, design)
        c = {i: float(configs[i]["trigger"]["c"]) for i in s.followers}
        result = ContinuousTime(s, design.K, c, grid_s=grid_s).run()
        agents = {i: {"c": c[i], "certified_bound_s": float(design.tau_bound_s[i]), "certified_c": float(design.c_certified[i])}
                  for i in s.followers}
        return ContinuousOutcome(result.events, result.final_states, result.duration, agents)

    # -- the parts of a run --------------------------------------------------------------------------
    def bank_gain(self, design: Design) -> np.ndarray:
        return design.K

    def bank(self, s: Scenario, configs: list[dict[str, Any]]) -> FollowerBank:
        """The followers of one host, computed together."""
        p: LinearParams = s.params
        held = holds_estimates(p.trigger.kind)  # rule "zoh": x_hat_j constant between broadcasts
        return follower_bank(configs, p.trigger.kind, Propagator(np.zeros_like(p.A) if held else p.A, s.dt))

    def metric(self, s: Scenario) -> ErrorMetric:
        from etswarm.models.consensus.metrics import ErrorMetric

        return ErrorMetric(s)

    def describe(self, s: Scenario, design: Design) -> dict[str, Any]:
        p: LinearParams = s.params
        estimate = p.trigger.rule == "estimate"
        c = {str(i): p.trigger.kind.params(p.trigger.spec, i, design)["c"] for i in s.followers} if estimate else None
        trigger = {"rule": p.trigger.rule, "period": p.trigger.spec if p.trigger.rule == "periodic" else None, "heartbeat": p.trigger.heartbeat}
        if isinstance(p.trigger.kind, TimeDecayRule):
            trigger.update(conditions=[cond.to_json() for cond in self.conditions(s)], strict=p.trigger.strict)
        return {"objective": "consensus" if len(s.leaders) == 1 else "containment",
                "trigger": trigger,
                "threshold": {"mode": p.trigger.estimate.threshold if estimate else None, "c": c},
                "design": design.to_json()}

    def error_name(self, s: Scenario) -> str:
        return "consensus error" if len(s.leaders) == 1 else "containment error"

    def references(self, s: Scenario, states_of: Callable[[AgentId], np.ndarray]) -> dict[AgentId, np.ndarray]:
        from etswarm.models.consensus.metrics import references

        return references(s, states_of)

    def reference_name(self, s: Scenario) -> str:
        return "the leader" if len(s.leaders) == 1 else "the containment target"

    def with_threshold(self, s: Scenario, mode: str) -> Scenario:
        """The same scenario with the estimate trigger's threshold mode switched (--threshold)."""
        p: LinearParams = s.params
        if mode not in THRESHOLDS:
            raise ScenarioError([Problem("--threshold", mode, f"one of {', '.join(THRESHOLDS)}")])
        if p.trigger.rule != "estimate":
            why = f"a threshold mode applies to trigger.rule = 'estimate', not {p.trigger.rule!r}"
            raise ScenarioError([Problem("--threshold", mode, why)], s.source)
        spec = p.trigger.estimate
        if mode == "given" and set(spec.c) != set(s.followers):
            raise ScenarioError([Problem("trigger.c", "<missing>", "a given c for every follower (needed by --threshold given)")], s.source)
        trigger = replace(p.trigger, spec=replace(spec, threshold=mode))
        return s.replace(params=replace(p, trigger=trigger))


def follower_bank(configs: list[dict[str, Any]], kind: RuleType, phi: Propagator) -> FollowerBank:
    """A FollowerBank from the followers' configs (each its id, K, trigger params and heartbeat)."""
    configs = sorted(configs, key=lambda c: int(c["id"]))
    K = np.array(configs[0]["K"], dtype=float)
    for c in configs:
        if not np.array_equal(np.array(c["K"], dtype=float), K) or c["heartbeat"] != configs[0]["heartbeat"]:
            raise ValueError(f"follower {c['id']}: a bank's followers share K and the heartbeat")
    return FollowerBank([int(c["id"]) for c in configs], K, [kind.build(c["trigger"]) for c in configs], phi, configs[0]["heartbeat"])


def parse_dynamics(raw: dict[str, Any], out: list[Problem]) -> tuple[np.ndarray | None, np.ndarray | None]:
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


def parse_trigger(raw: dict[str, Any], followers: tuple[AgentId, ...], out: list[Problem],
                  rules: dict[str, Callable[[], RuleType]] | None = None) -> TriggerSpec | None:
    """[trigger]: the rule by name among `rules` (default: this model's), its own keys (the rule checks
    them), heartbeat, strict and per-agent tables. Keys of the model's other rules are accepted and
    ignored, so that a sweep can switch the rule."""
    table = f.table(raw, "trigger", "", out, required=True) or {}
    name = table.get("rule", "estimate")
    rules = RULES if rules is None else rules
    try:
        kind = rule_type(name, rules)
    except PluginError as exc:
        out.append(Problem(exc.key, exc.name, exc.why))
        return None
    known = {key for make in rules.values() for key in make().keys}
    f.check_keys(table, "trigger", TRIGGER_KEYS | set(kind.keys) | known, set(), out)
    heartbeat = f.integer(table, "heartbeat", "trigger", out, default=0, minimum=0)
    per_agent: dict[AgentId, f.Table] = {}
    for key, body in (f.table(table, "agents", "trigger", out, required=False) or {}).items():
        path = f"trigger.agents.{key}"
        if not key.isdigit() or int(key) not in followers:
            out.append(Problem(path, key, f"the id of a follower ({', '.join(map(str, followers))})"))
        elif not isinstance(body, dict):
            out.append(Problem(path, body, f"a table with {' and/or '.join(sorted(kind.agent_keys)) or 'no keys for this rule'}"))
        else:
            f.check_keys(body, path, set(kind.agent_keys), set(), out)
            per_agent[int(key)] = body
    try:
        spec = kind.parse(table, per_agent, followers, out)
    except Exception as exc:
        out.append(Problem("trigger.rule", name, f"a rule whose parse() reports problems instead of raising; it raised {type(exc).__name__}: {exc}"))
        return None
    strict = f.boolean(table, "strict", "trigger", out, default=False)
    return TriggerSpec(name, kind, spec, heartbeat or None, bool(strict))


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
