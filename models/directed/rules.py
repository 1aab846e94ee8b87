"""The trigger rules of the directed-graph papers, as they print them, on the broadcast-only information
pattern both assume: each agent monitors only its own state, broadcasts x_i(t_k^i), and every agent
propagates each last broadcast it holds, xbar_j = e^{A(t - t_k^j)} x_j(t_k^j) (the FollowerBank's
model-based estimates). So e_i = xbar_i - x_i and z_i = sum_j a_ij (xbar_i - xbar_j) are the papers'
quantities exactly (up to the sign of z_i, which no rule here sees: they take its norm).

- `yang`: Yang, Ren, Liu, Lin and Wang 2016, trigger (5): an event when ||e_i|| - c1 exp(-alpha t) >= 0,
  e_i of (4); no z_i. Theorem 1: c1 > 0 and 0 < alpha < -max Re eig(Pi), Pi = I (x) A + c Delta (x) BK.
  Seyboth et al. 2013's rule is its A = 0 special case (`time_decay` of the other models, with c0 = 0).
- `li_dynamic`: Li, Sun, Xie and Ma 2021, trigger (4): the next event is the largest r with
  ||e_i||^2 <= (eps / alpha*) ||z_i||^2 + eta_i / theta_i on [t_k^i, r], with the internal variable
  eta_i' = -chi_i eta_i + xi_i ((eps / alpha*) ||z_i||^2 - ||e_i||^2), eta_i(0) > 0, the first event at t = 0.
- `li_static`: Li et al. 2021's static rule (5), theta_i -> infinity: an event when
  ||e_i||^2 > (eps / alpha*) ||z_i||^2.

On samples (t = k dt): the decision of sample k uses eta_i(t_k); then eta_i takes one explicit Euler step
over dt with the values after the decision (e_i = 0 after an event). Each rule says which of its theorem's
conditions hold (models/directed/model.py computes the graph's numbers); the ones the papers leave
unprintable are checked in the necessary form the printed ones allow, and say so.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from etswarm.contracts import fields as f
from etswarm.contracts.conditions import Condition, below
from etswarm.contracts.errors import Problem
from etswarm.contracts.topology import AgentId

if TYPE_CHECKING:
    from etswarm.models.directed.model import DirectedDesign

Table = Mapping[str, Any]
POSITIVE = {"check": lambda v: v > 0, "expected": "a positive number"}
NON_NEGATIVE = {"check": lambda v: v >= 0, "expected": "a number >= 0"}


def _number(table: Table, key: str, rule: str, out: list[Problem], checks: dict[str, Any] = POSITIVE) -> float | None:
    value = f.number(table, key, "trigger", out, default=None, **checks)
    if value is None and key not in table:
        out.append(Problem(f"trigger.{key}", "<missing>", f"{checks['expected']}, for rule = {rule!r}"))
    return value


def per_agent(table: Table, key: str, agents: dict[AgentId, Table], followers: tuple[AgentId, ...], rule: str,
               out: list[Problem], checks: dict[str, Any]) -> dict[AgentId, float | None]:
    """`key` for every agent: [trigger] key, overridden by [trigger.agents.ID] key; missing somewhere: a problem."""
    common = f.number(table, key, "trigger", out, default=None, **checks)
    values: dict[AgentId, float | None] = {i: common for i in followers}
    for i, body in agents.items():
        if key in body:
            values[i] = f.number(body, key, f"trigger.agents.{i}", out, default=None, **checks)
    missing = [i for i in followers if key not in table and key not in agents.get(i, {})]
    if missing:
        out.append(Problem(f"trigger.{key}", "<missing>", f"{checks['expected']} (in [trigger] or [trigger.agents.ID]; missing for "
                                                          f"agents {missing}), for rule = {rule!r}"))
    return values


# -- yang -------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class YangTrigger:
    """Yang et al. 2016 (5): an event when ||e_i|| - c1 exp(-alpha t) >= 0. An agent whose error is 0 does
    not fire (once exp(-alpha t) underflows, 0 >= 0 would fire it at every sample)."""

    c1: float
    alpha: float

    def fires(self, sample: int, t: float, error_norm: float, z_norm: float) -> bool:
        return error_norm > 0.0 and error_norm >= self.c1 * math.exp(-self.alpha * t)


class YangRule:
    name = "yang"
    keys = frozenset({"c1", "alpha"})
    agent_keys: frozenset[str] = frozenset()

    def parse(self, table: Table, agents: dict[AgentId, Table], followers: tuple[AgentId, ...], out: list[Problem]) -> dict[str, Any]:
        return {"c1": _number(table, "c1", self.name, out), "alpha": _number(table, "alpha", self.name, out)}

    def params(self, spec: dict[str, Any], agent: AgentId, design: DirectedDesign) -> dict[str, Any]:
        return dict(spec)

    def build(self, params: dict[str, Any]) -> YangTrigger:
        return YangTrigger(float(params["c1"]), float(params["alpha"]))

    def conditions(self, spec: dict[str, Any], design: DirectedDesign) -> list[Condition]:
        """Theorem 1: 0 < alpha < -max Re eig(Pi) (c1 > 0 is parsed). Its consensus condition, every
        A + c lambda_i B K Hurwitz over the nonzero eigenvalues of L, is the model's (DirectedDesign.conditions)."""
        return [below("trigger.alpha", spec["alpha"], design.rate, "Yang et al. 2016 Theorem 1",
                      label="-max Re eig(Pi), Pi = I (x) A + c Delta (x) BK")]


# -- li_dynamic, li_static -------------------------------------------------------------------------------------
@dataclass
class LiTrigger:
    """Li et al. 2021 (4) (theta = inf: the static rule (5)): an event when ||e_i||^2 > sigma ||z_i||^2 +
    eta_i / theta, sigma = eps / alpha*; eta_i' = -chi eta_i + xi (sigma ||z_i||^2 - ||e_i||^2), one explicit
    Euler step of dt per sample, after the decision. Stateful."""

    sigma: float
    chi: float
    xi: float
    theta: float
    eta: float
    dt: float

    def fires(self, sample: int, t: float, error_norm: float, z_norm: float) -> bool:
        e2, z2 = error_norm * error_norm, z_norm * z_norm
        if math.isinf(self.theta):
            return e2 > self.sigma * z2
        fire = e2 > self.sigma * z2 + self.eta / self.theta
        after = 0.0 if fire else e2
        self.eta = self.eta + self.dt * (-self.chi * self.eta + self.xi * (self.sigma * z2 - after))
        return fire


class LiStaticRule:
    name = "li_static"
    keys = frozenset({"eps", "alpha_star"})
    agent_keys: frozenset[str] = frozenset()

    def parse(self, table: Table, agents: dict[AgentId, Table], followers: tuple[AgentId, ...], out: list[Problem]) -> dict[str, Any]:
        return {"eps": _number(table, "eps", self.name, out), "alpha_star": _number(table, "alpha_star", self.name, out)}

    def params(self, spec: dict[str, Any], agent: AgentId, design: DirectedDesign) -> dict[str, Any]:
        return {"sigma": spec["eps"] / spec["alpha_star"], "chi": 0.0, "xi": 0.0, "theta": math.inf, "eta": 0.0, "dt": design.dt}

    def build(self, params: dict[str, Any]) -> LiTrigger:
        return LiTrigger(*(float(params[k]) for k in ("sigma", "chi", "xi", "theta", "eta", "dt")))

    def conditions(self, spec: dict[str, Any], design: DirectedDesign) -> list[Condition]:
        """The static rule is the dynamic one with theta_i -> infinity and xi_i = 0: of the theorem's chain
        only alpha* > gamma ||L||^2 remains printable, with gamma >= 0 (necessary: alpha* > 0, parsed)."""
        return [_strongly_connected(design)]


class LiDynamicRule(LiStaticRule):
    name = "li_dynamic"
    keys = frozenset({"eps", "alpha_star", "chi", "xi", "theta", "eta0"})
    agent_keys = frozenset({"chi", "xi", "theta", "eta0"})

    def parse(self, table: Table, agents: dict[AgentId, Table], followers: tuple[AgentId, ...], out: list[Problem]) -> dict[str, Any]:
        spec = super().parse(table, agents, followers, out)
        spec["chi"] = per_agent(table, "chi", agents, followers, self.name, out, POSITIVE)
        spec["xi"] = per_agent(table, "xi", agents, followers, self.name, out, NON_NEGATIVE)
        spec["theta"] = per_agent(table, "theta", agents, followers, self.name, out, POSITIVE)
        spec["eta0"] = per_agent(table, "eta0", agents, followers, self.name, out, POSITIVE)
        return spec

    def params(self, spec: dict[str, Any], agent: AgentId, design: DirectedDesign) -> dict[str, Any]:
        return {"sigma": spec["eps"] / spec["alpha_star"], "chi": spec["chi"][agent], "xi": spec["xi"][agent],
                "theta": spec["theta"][agent], "eta": spec["eta0"][agent], "dt": design.dt}

    def conditions(self, spec: dict[str, Any], design: DirectedDesign) -> list[Condition]:
        """Li et al. 2021's theorem, as far as the printed numbers go. gamma (defined after its (3) through the
        Young parameters alpha, beta, which the paper does not print) must satisfy xi_i <= gamma and
        alpha* > gamma ||L||^2; so alpha* > max xi_i ||L||^2 is necessary, and theta_i > (gamma - xi_i) / chi_i
        needs at least theta_i > (max xi - xi_i) / chi_i. The last line is ours: the explicit Euler step of
        eta_i keeps eta_i > 0 (the theorem's premise) while dt (chi_i + xi_i / theta_i) < 1."""
        theorem = "Li et al. 2021 Theorem (necessary form: gamma >= max xi_i)"
        xi_max = max(spec["xi"].values())
        norm2 = design.norm_L ** 2
        out = [_strongly_connected(design),
               Condition("trigger.alpha_star", spec["alpha_star"], f"> max xi_i ||L||^2 = {xi_max:g} x {norm2:.6g} = {xi_max * norm2:.6g}",
                         bool(spec["alpha_star"] > xi_max * norm2), theorem)]
        for i in distinct_agents(spec, ("chi", "xi", "theta")):
            need = (xi_max - spec["xi"][i]) / spec["chi"][i]
            out.append(Condition(value_name(spec, "theta", i), spec["theta"][i], f"> (max xi - xi_i) / chi_i = {need:.6g}",
                                 bool(spec["theta"][i] > need), theorem))
            step = design.dt * (spec["chi"][i] + spec["xi"][i] / spec["theta"][i])
            out.append(below(f"dt (chi_i + xi_i / theta_i) of agent {i}", step, 1.0,
                             "etswarm's explicit Euler step of eta_i (keeps eta_i > 0)"))
        return out


def _strongly_connected(design: DirectedDesign) -> Condition:
    return Condition("graph strongly connected", float(design.strongly_connected), "= 1 (every agent hears every other through arcs)",
                     design.strongly_connected, "Li et al. 2021 (a strongly connected digraph)")


def distinct_agents(spec: dict[str, Any], keys: tuple[str, ...]) -> list[AgentId]:
    """One agent per distinct combination of its per-agent values: one condition line each, not one per agent."""
    seen: dict[tuple[float, ...], AgentId] = {}
    for i in sorted(spec[keys[0]]):
        seen.setdefault(tuple(spec[k][i] for k in keys), i)
    return sorted(seen.values())


def value_name(spec: dict[str, Any], key: str, agent: AgentId) -> str:
    values = spec[key]
    return f"trigger.{key}" if len(set(values.values())) == 1 else f"{key} of agent {agent}"


DIRECTED_RULES: dict[str, type[YangRule] | type[LiStaticRule]] = {"yang": YangRule, "li_dynamic": LiDynamicRule, "li_static": LiStaticRule}
