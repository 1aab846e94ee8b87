"""Trigger rules of the event-triggered consensus literature on the model-based estimates, each one
class with its own keys in [trigger] (models/consensus/triggers.py describes the three parts of a rule
type). All take the estimate error e_i = x_hat_i - x_i and z_hat_i of (4-8) at the sample, as the
dissertation's rule does, and all are evaluated on samples (t = k dt).

Rules that need the neighbours' current states (DFJ 2012, Meng and Chen 2013) are not here: they are
rules of the single-integrator model (models/average/exchange.py), which exchanges state samples.
What each rule here keeps of its paper, and what it does not, is in its docstring and docs/triggers.md.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from etswarm.contracts import fields as f
from etswarm.contracts.errors import Problem
from etswarm.contracts.topology import AgentId

Table = Mapping[str, Any]
POSITIVE = {"check": lambda v: v > 0, "expected": "a positive number"}
NON_NEGATIVE = {"check": lambda v: v >= 0, "expected": "a number >= 0"}
UNIT = {"check": lambda v: 0 < v < 1, "expected": "a number strictly between 0 and 1"}


def _required(table: Table, key: str, rule: str, out: list[Problem], checks: dict[str, Any], default: Any = None) -> float | None:
    value = f.number(table, key, "trigger", out, default=default, **checks)
    if value is None and key not in table and default is None:
        out.append(Problem(f"trigger.{key}", "<missing>", f"{checks['expected']}, for rule = {rule!r}"))
    return value


def _per_agent(value: float | None, key: str, agents: dict[AgentId, Table], followers: tuple[AgentId, ...],
               out: list[Problem], checks: dict[str, Any]) -> dict[AgentId, float | None]:
    """`value` for every follower, overridden by [trigger.agents.ID] `key` where given."""
    values = {i: value for i in followers}
    for i, body in agents.items():
        if key in body:
            values[i] = f.number(body, key, f"trigger.agents.{i}", out, default=None, **checks)
    return values


class _Rule:
    """The three parts every rule here shares: one spec for all followers, the same params for each."""

    name = ""
    keys: frozenset[str] = frozenset()
    agent_keys: frozenset[str] = frozenset()

    def params(self, spec: dict[str, Any], agent: AgentId, design: Any) -> dict[str, Any]:
        return dict(spec)


# -- time_decay -----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class TimeDecayTrigger:
    """Seyboth, Dimarogonas and Johansson 2013 (and Zhu, Jiang, Feng 2014): fire when
    ||e_i|| > c0 + c1 exp(-alpha t); the threshold does not depend on the state."""

    c0: float
    c1: float
    alpha: float

    def fires(self, sample: int, t: float, error_norm: float, z_norm: float) -> bool:
        return error_norm > self.c0 + self.c1 * math.exp(-self.alpha * t)


class TimeDecayRule(_Rule):
    name = "time_decay"
    keys = frozenset({"c0", "c1", "alpha"})

    def parse(self, table: Table, agents: dict[AgentId, Table], followers: tuple[AgentId, ...], out: list[Problem]) -> dict[str, Any]:
        c0 = _required(table, "c0", self.name, out, NON_NEGATIVE)
        c1 = _required(table, "c1", self.name, out, NON_NEGATIVE)
        alpha = _required(table, "alpha", self.name, out, POSITIVE)
        if c0 is not None and c1 is not None and c0 + c1 <= 0:
            out.append(Problem("trigger.c1", c1, "c0 + c1 > 0 (a zero threshold fires at every sample: rule = 'continuous')"))
        return {"c0": c0, "c1": c1, "alpha": alpha}

    def build(self, params: dict[str, Any]) -> TimeDecayTrigger:
        return TimeDecayTrigger(float(params["c0"]), float(params["c1"]), float(params["alpha"]))


# -- mixed ----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class MixedTrigger:
    """Garcia, Cao and Casbeer 2014: fire when ||e_i|| > c ||z_hat_i|| + c0; the offset c0 > 0 keeps
    the inter-event times away from zero (no Zeno behaviour) near consensus."""

    c: float
    c0: float

    def fires(self, sample: int, t: float, error_norm: float, z_norm: float) -> bool:
        return error_norm > self.c * z_norm + self.c0


class MixedRule(_Rule):
    name = "mixed"
    keys = frozenset({"c", "c0"})

    def parse(self, table: Table, agents: dict[AgentId, Table], followers: tuple[AgentId, ...], out: list[Problem]) -> dict[str, Any]:
        return {"c": _required(table, "c", self.name, out, NON_NEGATIVE), "c0": _required(table, "c0", self.name, out, POSITIVE)}

    def build(self, params: dict[str, Any]) -> MixedTrigger:
        return MixedTrigger(float(params["c"]), float(params["c0"]))


# -- periodic_event_held --------------------------------------------------------------------------------
@dataclass(frozen=True)
class PeriodicEventTrigger:
    """The estimate rule ||e_i|| > c ||z_hat_i|| evaluated only at every `period`-th sample: periodic
    event detection (Heemels, Donkers and Teel 2013 for one loop), on the model-based estimates. Not
    Meng and Chen 2013, whose agents exchange sampled states at every check and test against the
    current z_i with a sigma_i each (that rule is `meng_chen`, models/average/exchange.py)."""

    c: float
    period: int

    def fires(self, sample: int, t: float, error_norm: float, z_norm: float) -> bool:
        return sample % self.period == 0 and error_norm > self.c * z_norm


class PeriodicEventRule(_Rule):
    name = "periodic_event_held"
    keys = frozenset({"c", "period"})

    def parse(self, table: Table, agents: dict[AgentId, Table], followers: tuple[AgentId, ...], out: list[Problem]) -> dict[str, Any]:
        c = _required(table, "c", self.name, out, POSITIVE)
        period = f.integer(table, "period", "trigger", out, default=None, minimum=1)
        if period is None and "period" not in table:
            out.append(Problem("trigger.period", "<missing>", f"the check period in samples (an integer >= 1), for rule = {self.name!r}"))
        return {"c": c, "period": period}

    def build(self, params: dict[str, Any]) -> PeriodicEventTrigger:
        return PeriodicEventTrigger(float(params["c"]), int(params["period"]))


# -- dynamic --------------------------------------------------------------------------------------------
@dataclass
class DynamicTrigger:
    """Girard 2015, in the multi-agent form of Yi, Liu, Dimarogonas and Johansson 2019: an internal
    variable eta_i' = -beta eta_i + delta (sigma ||z_hat_i||^2 - ||e_i||^2); fire when
    theta (||e_i||^2 - sigma ||z_hat_i||^2) >= eta_i. On samples: the decision at t_k uses eta_i(t_k),
    then eta_i is stepped by explicit Euler over dt with the values after the decision (e_i = 0 after a
    broadcast). Stateful, and the same arithmetic in every engine."""

    sigma: float
    beta: float
    delta: float
    theta: float
    eta: float
    _last: tuple[int, float] | None = field(default=None, repr=False)  # (sample, t) of the previous call

    def fires(self, sample: int, t: float, error_norm: float, z_norm: float) -> bool:
        e2, z2 = error_norm * error_norm, z_norm * z_norm
        fire = self.theta * (e2 - self.sigma * z2) >= self.eta
        dt = t / sample if self._last is None else (t - self._last[1]) / (sample - self._last[0])
        after = 0.0 if fire else e2
        self.eta = self.eta + dt * (-self.beta * self.eta + self.delta * (self.sigma * z2 - after))
        self._last = (sample, t)
        return fire


class DynamicRule(_Rule):
    name = "dynamic"
    keys = frozenset({"sigma", "beta", "delta", "theta", "eta0"})

    def parse(self, table: Table, agents: dict[AgentId, Table], followers: tuple[AgentId, ...], out: list[Problem]) -> dict[str, Any]:
        return {"sigma": _required(table, "sigma", self.name, out, UNIT),
                "beta": _required(table, "beta", self.name, out, POSITIVE),
                "delta": f.number(table, "delta", "trigger", out, default=1.0, **POSITIVE),  # type: ignore[arg-type]
                "theta": f.number(table, "theta", "trigger", out, default=1.0, **POSITIVE),  # type: ignore[arg-type]
                "eta0": _required(table, "eta0", self.name, out, POSITIVE)}

    def build(self, params: dict[str, Any]) -> DynamicTrigger:
        return DynamicTrigger(float(params["sigma"]), float(params["beta"]), float(params["delta"]), float(params["theta"]),
                              float(params["eta0"]))


# -- zoh: the ablation of the model-based estimate ------------------------------------------------------
class ZohRule(_Rule):
    """The dissertation's rule ||e_i|| > c ||z_hat_i|| with zero-order-hold estimates: x_hat_j held
    constant between broadcasts instead of propagated by expm(A dt) (4-9). Comparing it with
    rule = "estimate" at the same c shows what the model-based estimate buys. `holds_estimates` tells
    the model to build its agents with held estimates."""

    name = "zoh"
    keys = frozenset({"c"})
    agent_keys = frozenset({"c"})
    holds_estimates = True

    def parse(self, table: Table, agents: dict[AgentId, Table], followers: tuple[AgentId, ...], out: list[Problem]) -> dict[str, Any]:
        return {"c": _per_agent(_required(table, "c", self.name, out, POSITIVE), "c", agents, followers, out, POSITIVE)}

    def params(self, spec: dict[str, Any], agent: AgentId, design: Any) -> dict[str, Any]:
        return {"c": spec["c"][agent]}

    def build(self, params: dict[str, Any]) -> Any:
        from etswarm.models.consensus.triggers import EstimateTrigger

        return EstimateTrigger(float(params["c"]))
