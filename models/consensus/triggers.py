"""Trigger rules: when does a follower broadcast? Each rule is one class, registered by name, with its
own keys in the scenario's [trigger] table (and [trigger.agents.<id>]), their validation, and
`fires(sample, t, error_norm, z_norm)`, a pure function of the sample's values.

A rule type has three parts: `parse` reads and checks its keys (Problems, never raises) into a spec;
`params(spec, agent, design)` is one agent's share of it as plain data (it travels to the agent's
process); `build(params)` makes the agent's rule object. `trigger.rule = "module:Class"` names a rule
of the user's own code with the same three parts (docs/models.md).
"""
from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

from etswarm.contracts import fields as f
from etswarm.contracts.errors import Problem
from etswarm.contracts.topology import AgentId
from etswarm.models.consensus.design import DEFAULT_SIGMA

Table = Mapping[str, Any]
THRESHOLDS = ("given", "certified")
COMMON_KEYS = frozenset({"rule", "heartbeat", "agents", "strict"})  # read by the scenario loader for every rule


class TriggerRule(Protocol):
    def fires(self, sample: int, t: float, error_norm: float, z_norm: float) -> bool:
        """True when the agent must broadcast at this sample (t = sample dt), from its estimate error
        ||e_i|| and ||z_hat_i|| of (4-8)."""
        ...


class RuleType(Protocol):
    name: str
    keys: frozenset[str]  # its keys in [trigger]
    agent_keys: frozenset[str]  # its keys in [trigger.agents.<id>]

    def parse(self, table: Table, agents: dict[AgentId, Table], followers: tuple[AgentId, ...], out: list[Problem]) -> Any: ...

    def params(self, spec: Any, agent: AgentId, design: Any) -> dict[str, Any]: ...

    def build(self, params: dict[str, Any]) -> TriggerRule: ...


@runtime_checkable
class NeedsDegrees(Protocol):
    """A rule for single integrators whose threshold needs each agent's degree (dfj, dfj_held, ...):
    only a model whose design gives the degrees takes it (model = "average_consensus")."""

    needs_degrees: bool


@runtime_checkable
class HoldsEstimates(Protocol):
    """A rule whose agents hold x_hat_j constant between broadcasts instead of propagating it (zoh)."""

    holds_estimates: bool


def needs_degrees(kind: RuleType) -> bool:
    return isinstance(kind, NeedsDegrees) and bool(kind.needs_degrees)


def holds_estimates(kind: RuleType) -> bool:
    return isinstance(kind, HoldsEstimates) and bool(kind.holds_estimates)


# -- the estimate rule of chapters 4 and 5 -------------------------------------------------------------
@dataclass(frozen=True)
class EstimateTrigger:
    """(4-19)/(4-20), (4-57), (5-22) on samples: fire when ||e_i|| > c_i ||z_hat_i|| (strict, docs/semantics.md)."""

    c: float

    def fires(self, sample: int, t: float, error_norm: float, z_norm: float) -> bool:
        return error_norm > self.c * z_norm


@dataclass(frozen=True)
class EstimateSpec:
    threshold: str  # "given" c_i, or "certified" from sigma_i by the design
    c: dict[AgentId, float]  # given thresholds per follower (may be empty when certified)
    sigma: dict[AgentId, float]  # sigma_i (eta_i) per follower, for the certified threshold
    delta1: float | None = None
    beta: float | None = None


class EstimateRule:
    name = "estimate"
    keys = frozenset({"threshold", "c", "sigma", "delta1", "beta"})
    agent_keys = frozenset({"c", "sigma"})
    unit = {"check": lambda v: 0 < v < 1, "expected": "a number strictly between 0 and 1 (sigma_i of (4-20))"}
    pos = {"check": lambda v: v > 0, "expected": "a positive number"}

    def parse(self, table: Table, agents: dict[AgentId, Table], followers: tuple[AgentId, ...], out: list[Problem]) -> EstimateSpec:
        threshold = f.string(table, "threshold", "trigger", out, default="given", choices=THRESHOLDS) or "given"
        c = f.number(table, "c", "trigger", out, default=None, **self.pos)  # type: ignore[arg-type]
        sigma = f.number(table, "sigma", "trigger", out, default=DEFAULT_SIGMA, **self.unit)  # type: ignore[arg-type]
        delta1 = f.number(table, "delta1", "trigger", out, default=None, **self.pos)  # type: ignore[arg-type]
        beta = f.number(table, "beta", "trigger", out, default=None, **self.pos)  # type: ignore[arg-type]
        cs = {i: c for i in followers} if c is not None else {}
        sigmas = {i: sigma for i in followers if sigma is not None}
        for i, body in agents.items():
            path = f"trigger.agents.{i}"
            if "c" in body and (value := f.number(body, "c", path, out, default=None, **self.pos)) is not None:  # type: ignore[arg-type]
                cs[i] = value
            if "sigma" in body and (value := f.number(body, "sigma", path, out, default=None, **self.unit)) is not None:  # type: ignore[arg-type]
                sigmas[i] = value
        if threshold == "given":
            missing = [i for i in followers if i not in cs]
            if missing and "c" not in table:
                out.append(Problem("trigger.c", "<missing>",
                                   f"a positive c for threshold = 'given' (missing for followers {missing}); or set threshold = 'certified'"))
        return EstimateSpec(threshold, cs, sigmas, delta1, beta)

    def params(self, spec: EstimateSpec, agent: AgentId, design: Any) -> dict[str, Any]:
        return {"c": design.c_certified[agent] if spec.threshold == "certified" else spec.c[agent]}

    def build(self, params: dict[str, Any]) -> EstimateTrigger:
        return EstimateTrigger(float(params["c"]))


# -- baselines -----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ContinuousTrigger:
    """Baseline: broadcast at every sample."""

    def fires(self, sample: int, t: float, error_norm: float, z_norm: float) -> bool:
        return True


class ContinuousRule:
    name = "continuous"
    keys: frozenset[str] = frozenset()
    agent_keys: frozenset[str] = frozenset()

    def parse(self, table: Table, agents: dict[AgentId, Table], followers: tuple[AgentId, ...], out: list[Problem]) -> None:
        return None

    def params(self, spec: None, agent: AgentId, design: Any) -> dict[str, Any]:
        return {}

    def build(self, params: dict[str, Any]) -> ContinuousTrigger:
        return ContinuousTrigger()


@dataclass(frozen=True)
class PeriodicTrigger:
    """Baseline: broadcast every `period` samples (k mod period = 0)."""

    period: int

    def fires(self, sample: int, t: float, error_norm: float, z_norm: float) -> bool:
        return sample % self.period == 0


class PeriodicRule:
    name = "periodic"
    keys = frozenset({"period"})
    agent_keys: frozenset[str] = frozenset()

    def parse(self, table: Table, agents: dict[AgentId, Table], followers: tuple[AgentId, ...], out: list[Problem]) -> int | None:
        period = f.integer(table, "period", "trigger", out, default=None, minimum=1)
        if period is None and "period" not in table:
            out.append(Problem("trigger.period", "<missing>", "the broadcast period in samples, for rule = 'periodic'"))
        return period

    def params(self, spec: int, agent: AgentId, design: Any) -> dict[str, Any]:
        return {"period": spec}

    def build(self, params: dict[str, Any]) -> PeriodicTrigger:
        return PeriodicTrigger(int(params["period"]))


def _literature() -> dict[str, Callable[[], RuleType]]:
    from etswarm.models.consensus.literature_rules import DynamicRule, MixedRule, PeriodicEventRule, TimeDecayRule, ZohRule

    return {"zoh": ZohRule, "time_decay": TimeDecayRule, "mixed": MixedRule, "periodic_event_held": PeriodicEventRule,
            "dynamic": DynamicRule}


RULES: dict[str, Callable[[], RuleType]] = {"estimate": EstimateRule, "continuous": ContinuousRule, "periodic": PeriodicRule,
                                            **_literature()}
RULE_CALLS = ("parse", "params", "build", "keys", "agent_keys")
# names a rule had, or has in another model: the error says where it is now
RENAMED = {
    "periodic_event": "renamed 'periodic_event_held' (the estimate rule checked every `period` samples, on the estimates); "
                      "Meng & Chen 2013's rule, on exchanged state samples, is 'meng_chen' (model = \"average_consensus\")",
    "self_triggered": "renamed 'self_triggered_held' (DFJ's threshold on the neighbours' last broadcasts, model = "
                      "\"average_consensus\"); DFJ 2012's own self-triggered rule (Def. 6) is not implemented",
}
SINGLE_INTEGRATOR_RULES = ("dfj", "meng_chen", "dfj_held", "self_triggered_held")  # rules of model = "average_consensus"


def rule_type(name: str, rules: dict[str, Callable[[], RuleType]] | None = None) -> RuleType:
    """The rule type `trigger.rule` names among `rules` (default: this model's; raises contracts.plugins.PluginError)."""
    from etswarm.contracts.plugins import PluginError, load

    table = RULES if rules is None else rules
    if isinstance(name, str) and name not in table:
        if name in RENAMED:
            raise PluginError("trigger.rule", name, RENAMED[name])
        if name in SINGLE_INTEGRATOR_RULES:
            raise PluginError("trigger.rule", name, f"a rule of model = \"average_consensus\" (single integrators); this model's "
                                                    f"rules are {', '.join(sorted(table))}")
    rule: RuleType = load("trigger.rule", name, table, RULE_CALLS)
    return rule
