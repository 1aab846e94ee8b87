"""Trigger rules of the event-triggered consensus literature, each one class with its own keys in
[trigger] (models/consensus/triggers.py describes the three parts of a rule type).

The formulas are those the project's issue on peer trigger rules states; the papers themselves could
not be read here, so each docstring names the paper and the equation form, not an equation number.
All take the estimate error e_i = x_hat_i - x_i and z_hat_i of (4-8) at the sample, as the
dissertation's rule does, and all are evaluated on samples (t = k dt).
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


# -- periodic_event -------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PeriodicEventTrigger:
    """Heemels, Donkers and Teel 2013 (periodic event-triggered control): the estimate rule
    ||e_i|| > c ||z_hat_i|| evaluated only at every h-th sample."""

    c: float
    h: int

    def fires(self, sample: int, t: float, error_norm: float, z_norm: float) -> bool:
        return sample % self.h == 0 and error_norm > self.c * z_norm


class PeriodicEventRule(_Rule):
    name = "periodic_event"
    keys = frozenset({"c", "h"})

    def parse(self, table: Table, agents: dict[AgentId, Table], followers: tuple[AgentId, ...], out: list[Problem]) -> dict[str, Any]:
        c = _required(table, "c", self.name, out, POSITIVE)
        h = f.integer(table, "h", "trigger", out, default=None, minimum=1)
        if h is None and "h" not in table:
            out.append(Problem("trigger.h", "<missing>", f"the evaluation period in samples (an integer >= 1), for rule = {self.name!r}"))
        return {"c": c, "h": h}

    def build(self, params: dict[str, Any]) -> PeriodicEventTrigger:
        return PeriodicEventTrigger(float(params["c"]), int(params["h"]))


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


# -- dfj: single integrators ----------------------------------------------------------------------------
class DfjRule(_Rule):
    """Dimarogonas, Frazzoli and Johansson 2012, the decentralized rule for single integrators x' = u,
    u_i = -sum_j (x_hat_i - x_hat_j): fire when e_i^2 >= sigma_i a (1 - a d_i) / d_i z_i^2, with
    0 < a < 1 / d_max and 0 < sigma_i < 1, d_i agent i's degree. On samples it is the estimate rule with
    c_i = sqrt(sigma_i a (1 - a d_i) / d_i), strict (> instead of >=) so that an agent at rest with
    e_i = z_i = 0 does not fire at every sample. `needs_degrees`: only a model whose design gives the
    degrees takes it (model = "average_consensus")."""

    name = "dfj"
    keys = frozenset({"sigma", "a"})
    agent_keys = frozenset({"sigma"})
    needs_degrees = True

    def parse(self, table: Table, agents: dict[AgentId, Table], followers: tuple[AgentId, ...], out: list[Problem]) -> dict[str, Any]:
        sigma = _required(table, "sigma", self.name, out, UNIT)
        return {"sigma": _per_agent(sigma, "sigma", agents, followers, out, UNIT), "a": _required(table, "a", self.name, out, POSITIVE)}

    def params(self, spec: dict[str, Any], agent: AgentId, design: Any) -> dict[str, Any]:
        d = design.degrees[agent]
        return {"c": math.sqrt(spec["sigma"][agent] * spec["a"] * (1.0 - spec["a"] * d) / d)}

    def build(self, params: dict[str, Any]) -> Any:
        from etswarm.models.consensus.triggers import EstimateTrigger

        return EstimateTrigger(float(params["c"]))


# -- self_triggered ----------------------------------------------------------------------------------
class SelfTriggered:
    """Agent i's next broadcast, computed (not monitored) from what it holds: between changes of z_i
    (its own broadcast, a neighbour's arriving) the single integrator moves with u_i = z_i held, so
    e_i(t_n + s) = e_i(t_n) - s z_i exactly, and the first s with ||e_i|| > c ||z_i|| is the larger root
    of ||z||^2 s^2 - 2 (e.z) s + ||e||^2 - c^2 ||z||^2 = 0. The agent is silent until that sample unless
    z_i changes first, when it computes again. `recomputed` counts the computations."""

    def __init__(self, c: float, dt: float) -> None:
        self.c, self.dt = c, dt
        self.next: float = 0.0  # the sample of the next broadcast
        self._z: Any = None
        self.recomputed = 0

    def fires(self, sample: int, t: float, error_norm: float, z_norm: float) -> bool:
        raise TypeError("self_triggered schedules from vectors: the agent calls fires_vec")

    def fires_vec(self, sample: int, error: Any, z: Any, state: Any) -> bool:
        import numpy as np

        if self._z is None or not np.array_equal(z, self._z):
            self._z = np.array(z, dtype=float)
            self.next = sample + self.wait(np.asarray(error, dtype=float), self._z, float(np.max(np.abs(state), initial=0.0)))
            self.recomputed += 1
        if sample >= self.next:
            self._z = None  # it broadcasts: e_i is reset, the next time is computed at the next sample
            return True
        return False

    def wait(self, e: Any, z: Any, scale: float = 0.0) -> float:
        """Samples from now to the first one that breaks ||e|| <= c ||z|| (inf: never while z holds).
        A z whose step dt ||z|| is lost in the rounding of the state (below 4 ulp of its size) moves
        nothing: the error then stays as it is."""
        zz, ez, ee = float(z @ z), float(e @ z), float(e @ e)
        gap = ee - self.c**2 * zz
        if gap > 0:
            return 0
        if self.dt * math.sqrt(zz) <= 4.0 * 2.220446049250313e-16 * scale or zz == 0.0:
            return math.inf
        s = (ez + math.sqrt(max(ez * ez - zz * gap, 0.0))) / zz
        return math.floor(s / self.dt) + 1


class SelfTriggeredRule(DfjRule):
    """The self-triggered variant of Dimarogonas, Frazzoli and Johansson 2012 for single integrators:
    the threshold of rule "dfj", c_i = sqrt(sigma_i a (1 - a d_i) / d_i), but each agent computes its
    next broadcast time when its z_i changes and does not watch its error in between (SelfTriggered).
    On samples it fires at the sample the event-triggered rule would, up to rounding at ties."""

    name = "self_triggered"
    needs_dt = True

    def params(self, spec: dict[str, Any], agent: AgentId, design: Any) -> dict[str, Any]:
        return {**super().params(spec, agent, design), "dt": design.dt}

    def build(self, params: dict[str, Any]) -> Any:
        return SelfTriggered(float(params["c"]), float(params["dt"]))
