"""DFJ 2012's thresholds on held broadcasts: variants that are NOT the paper's rules, named so.

DFJ's event-triggered rule (11) tests e_i against z_i of the neighbours' CURRENT states, which it senses
continuously (the paper's rule is `dfj`, models/average/exchange.py); its self-triggered rule (Def. 6)
uses the neighbours' current inputs. The variants here take the same threshold but build z from what
the agent holds, the neighbours' last broadcasts (z_hat_i = sum_j (x_hat_j - x_hat_i)), so they need
no sensing and no exchange of states: only event broadcasts travel.

- `dfj_held`: fire when e_i^2 > sigma_i a (1 - a d_i) / d_i z_hat_i^2 (strict), d_i agent i's degree.
- `self_triggered_held`: the same threshold, but each agent computes its next broadcast when z_hat_i
  changes and does not watch its error in between (SelfTriggeredHeld). On samples it fires at the
  sample `dfj_held` would, up to rounding at ties.

Which guarantee carries over: none of DFJ's theorems. Theorems 3 and 4 (and 7) bound the Lyapunov
derivative with z of the current states; with z_hat the agents' control and test use the same held
values, which is the setting of event-based broadcasting (Seyboth, Dimarogonas, Johansson 2013), whose
results are for state-independent thresholds. The runs converge on the shipped examples (the tests
check it); no theorem of the cited papers says they must (docs/triggers.md).
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np
from etswarm.contracts.conditions import Condition, below, between
from etswarm.contracts.errors import Problem
from etswarm.contracts.topology import AgentId
from etswarm.models.consensus.literature_rules import POSITIVE, UNIT, Table, _per_agent, _required, _Rule
from etswarm.models.consensus.triggers import EstimateTrigger

if TYPE_CHECKING:
    from etswarm.contracts.scenario import Scenario


class DfjHeldRule(_Rule):
    """DFJ's threshold c_i = sqrt(sigma_i a (1 - a d_i) / d_i) on the held estimates: the estimate rule
    ||e_i|| > c_i ||z_hat_i|| with A = 0. `needs_degrees`: only model = "average_consensus" takes it."""

    name = "dfj_held"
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
        return EstimateTrigger(float(params["c"]))

    def conditions(self, spec: dict[str, Any], s: Scenario, design: Any) -> list[Condition]:
        """The conditions of DFJ's Theorem 4 on a and sigma_i: they make the threshold real, not a proof for z_hat."""
        d_max = max(design.degrees.values())
        theorem = "DFJ 2012 Theorem 4 (its threshold; no theorem covers z_hat)"
        return [below("trigger.a", spec["a"], 1.0 / d_max, theorem, label=f"1 / max |N_i| (max |N_i| = {d_max})"),
                *[between(f"sigma of agent {i}", v, 0.0, 1.0, theorem) for i, v in sorted(spec["sigma"].items()) if not 0 < v < 1]]


class SelfTriggeredHeld:
    """Agent i's next broadcast, computed (not monitored) from what it holds: between changes of z_hat_i
    (its own broadcast, a neighbour's arriving) the single integrator moves with u_i = z_hat_i held, so
    e_i(t_n + s) = e_i(t_n) - s z_hat_i exactly, and the first s with ||e_i|| > c ||z_hat_i|| is the larger
    root of ||z||^2 s^2 - 2 (e.z) s + ||e||^2 - c^2 ||z||^2 = 0. The agent is silent until that sample
    unless z_hat_i changes first, when it computes again. `recomputed` counts the computations."""

    def __init__(self, c: float, dt: float) -> None:
        self.c, self.dt = c, dt
        self.next: float = 0.0  # the sample of the next broadcast
        self._z: Any = None
        self.recomputed = 0

    def fires(self, sample: int, t: float, error_norm: float, z_norm: float) -> bool:
        raise TypeError("self_triggered_held schedules from vectors: the agent calls fires_vec")

    def fires_vec(self, sample: int, error: Any, z: Any, state: Any) -> bool:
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


class SelfTriggeredHeldRule(DfjHeldRule):
    """dfj_held's threshold, each agent scheduling its next broadcast itself (SelfTriggeredHeld)."""

    name = "self_triggered_held"
    needs_dt = True

    def params(self, spec: dict[str, Any], agent: AgentId, design: Any) -> dict[str, Any]:
        return {**super().params(spec, agent, design), "dt": design.dt}

    def build(self, params: dict[str, Any]) -> Any:
        return SelfTriggeredHeld(float(params["c"]), float(params["dt"]))
