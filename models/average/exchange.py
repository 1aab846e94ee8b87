"""Trigger rules that test against the neighbours' current states, as their papers state them, and
the bank that runs them: every agent exchanges state samples with its neighbours over the network
(kind "sample", through netem, so that loss and delay apply; counted apart from the event broadcasts;
the slots and the messages are agent/exchange.py's kit), and broadcasts its event value x_i(t_k^i)
only when its trigger fires.

- `dfj`: Dimarogonas, Frazzoli and Johansson 2012, Sec. IV: control (9) u_i = -sum_{j in N_i}
  (x_i(t_k^i) - x_j(t_k'^j)) on the neighbours' event values; error (8) e_i = x_i(t_k^i) - x_i(t);
  z_i = sum_{j in N_i} (x_i(t) - x_j(t)) on CURRENT states; trigger (11): an event when
  e_i^2 = sigma_i a (1 - a |N_i|) / |N_i| z_i^2. The paper senses continuously; here the states are
  exchanged at every sample.
- `meng_chen`: Meng and Chen 2013: every h seconds each agent exchanges its sampled state (Remark 2);
  control (3) u_i = -sum_j (xh_i - xh_j); trigger (2): t_{k+1}^i = t_k^i + h min{l : ||e_i||^2 >
  sigma_i ||z_i||^2}, e_i and z_i at the current check (strict), a sigma_i per agent.

On samples (docs/semantics.md, and docs/triggers.md "Rules that sense their neighbours"): the test
needs the neighbours' states of the check instant t_c, which arrive with their state samples at step 5
of sample c (after the trigger step of c). The agent therefore decides at step 4 of sample c + 1, on
e_i(t_c) = xh_i - x_i(t_c) and z_i(t_c) = sum_j (x_i(t_c) - x_j(t_c)) (the newest sample it holds of
each neighbour: with delay or loss an older one), and a firing agent broadcasts the event value of the
check, xh_i = x_i(t_c). So the decisions are the papers' decisions on the check instants, and the
controls (its own and its neighbours') switch one sample (dt) after the check: with dt much smaller
than the check period (Meng and Chen's h) the runs approach the papers'. At t = 0 the initial
broadcast is both the first event (t_0^i = 0) and the first state sample.

A fixed graph (both papers' setting; the model refuses switching topologies for these rules). Pure:
no I/O, no clock; arrays over the agents of a host, each agent's arithmetic in a fixed order so that
every grouping of agents into hosts computes the same bits.
"""
from __future__ import annotations

from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from etswarm.agent.bank import Wiring
from etswarm.agent.exchange import HEARTBEAT, INITIAL, SAMPLE, TRIGGER, SampleExchange
from etswarm.agent.publishing import consecutive
from etswarm.contracts import fields as f
from etswarm.contracts.conditions import Condition, below, between
from etswarm.contracts.errors import Problem
from etswarm.contracts.messages import Broadcast
from etswarm.contracts.rows import take_rows
from etswarm.contracts.sampling import row_squares
from etswarm.contracts.topology import AgentId
from etswarm.models.consensus.conditions import laplacian_spectrum

if TYPE_CHECKING:
    from etswarm.contracts.scenario import Scenario

Table = Mapping[str, Any]
POSITIVE = {"check": lambda v: v > 0, "expected": "a positive number"}


@dataclass(frozen=True)
class ExchangeTest:
    """One agent's test at a check: fire when ||e_i||^2 > coef ||z_i||^2 (strict, so that an agent at
    rest with e_i = z_i = 0 does not fire), the checks every `period` samples."""

    coef: float
    period: int

    def fires(self, sample: int, t: float, error_norm: float, z_norm: float) -> bool:
        return error_norm * error_norm > self.coef * (z_norm * z_norm)


def _number(table: Table, key: str, rule: str, out: list[Problem]) -> float | None:
    value = f.number(table, key, "trigger", out, default=None, **POSITIVE)  # type: ignore[arg-type]
    if value is None and key not in table:
        out.append(Problem(f"trigger.{key}", "<missing>", f"a positive number, for rule = {rule!r}"))
    return value


def _sigmas(table: Table, agents: dict[AgentId, Table], followers: tuple[AgentId, ...], rule: str,
            out: list[Problem]) -> dict[AgentId, float | None]:
    """sigma_i for every follower: [trigger] sigma, overridden by [trigger.agents.ID] sigma."""
    common = f.number(table, "sigma", "trigger", out, default=None, **POSITIVE)  # type: ignore[arg-type]
    sigmas: dict[AgentId, float | None] = {i: common for i in followers}
    for i, body in agents.items():
        if "sigma" in body:
            sigmas[i] = f.number(body, "sigma", f"trigger.agents.{i}", out, default=None, **POSITIVE)  # type: ignore[arg-type]
    missing = [i for i, v in sigmas.items() if v is None and "sigma" not in table and "sigma" not in agents.get(i, {})]
    if missing:
        out.append(Problem("trigger.sigma", "<missing>", f"a positive sigma (in [trigger] or [trigger.agents.ID]; missing for "
                                                         f"agents {missing}), for rule = {rule!r}"))
    return sigmas


class ExchangeRule:
    """What the rules of this module share: they exchange state samples (`exchanges_samples`), so only
    a model that runs ExchangeBank takes them (model = "average_consensus")."""

    name = ""
    keys: frozenset[str] = frozenset()
    agent_keys = frozenset({"sigma"})
    exchanges_samples = True

    def build(self, params: dict[str, Any]) -> ExchangeTest:
        return ExchangeTest(float(params["coef"]), int(params["period"]))


class DfjRule(ExchangeRule):
    """DFJ 2012's event-triggered rule (8)-(11), with a and sigma_i (keys `a`, `sigma`)."""

    name = "dfj"
    keys = frozenset({"sigma", "a"})
    theorem = "DFJ 2012 Theorem 4"

    def parse(self, table: Table, agents: dict[AgentId, Table], followers: tuple[AgentId, ...], out: list[Problem]) -> dict[str, Any]:
        return {"sigma": _sigmas(table, agents, followers, self.name, out), "a": _number(table, "a", self.name, out)}

    def params(self, spec: dict[str, Any], agent: AgentId, design: Any) -> dict[str, Any]:
        d = design.degrees[agent]
        return {"coef": spec["sigma"][agent] * spec["a"] * (1.0 - spec["a"] * d) / d, "period": 1}

    def conditions(self, spec: dict[str, Any], s: Scenario, design: Any) -> list[Condition]:
        """Theorem 4's (Theorem 3 omits them): 0 < a < 1/|N_i| for every i, 0 < sigma_i < 1."""
        d_max = max(design.degrees.values())
        out = [below("trigger.a", spec["a"], 1.0 / d_max, self.theorem, label=f"1 / max |N_i| (max |N_i| = {d_max})")]
        out += [between(_sigma_name(spec, i), spec["sigma"][i], 0.0, 1.0, self.theorem) for i in _sigma_agents(spec)]
        return out


class MengChenRule(ExchangeRule):
    """Meng and Chen 2013's periodic event detection (2)-(3): checks every `h` seconds (a multiple of
    dt), a sigma_i per agent."""

    name = "meng_chen"
    keys = frozenset({"sigma", "h"})

    def parse(self, table: Table, agents: dict[AgentId, Table], followers: tuple[AgentId, ...], out: list[Problem]) -> dict[str, Any]:
        return {"sigma": _sigmas(table, agents, followers, self.name, out), "h": _number(table, "h", self.name, out)}

    def params(self, spec: dict[str, Any], agent: AgentId, design: Any) -> dict[str, Any]:
        return {"coef": spec["sigma"][agent], "period": period_samples(spec["h"], design.dt)}

    def period_problem(self, spec: dict[str, Any], dt: float) -> Problem | None:
        h = spec["h"]
        if h is not None and (h < dt * (1 - 1e-9) or abs(h / dt - round(h / dt)) > 1e-6):
            return Problem("trigger.h", h, f"a multiple of dt = {dt:g} s (the checks fall on samples): e.g. {max(1, round(h / dt)) * dt:g}")
        return None

    def conditions(self, spec: dict[str, Any], s: Scenario, design: Any) -> list[Condition]:
        """Theorem 8: 0 < h <= 1 / (2 lambda_n), 0 < sigma_max < 1 / lambda_n^2."""
        _lam2, lam_n = laplacian_spectrum(design.laplacian)
        sigma_max = max(spec["sigma"].values())
        return [below("trigger.h", spec["h"], 1.0 / (2.0 * lam_n), "Meng & Chen 2013 Theorem 8", strict=False,
                      label=f"1 / (2 lambda_n) (lambda_n = {lam_n:.6g})"),
                below("max sigma_i", sigma_max, 1.0 / lam_n**2, "Meng & Chen 2013 Theorem 8", label="1 / lambda_n^2")]


def _sigma_agents(spec: dict[str, Any]) -> list[AgentId]:
    """One agent per distinct sigma_i (the first with it): one condition line each, not one per agent."""
    seen: dict[float, AgentId] = {}
    for i, v in sorted(spec["sigma"].items()):
        seen.setdefault(v, i)
    return sorted(seen.values())


def _sigma_name(spec: dict[str, Any], agent: AgentId) -> str:
    values = spec["sigma"]
    same = [i for i in values if values[i] == values[agent]]
    return "trigger.sigma" if len(same) == len(values) else f"sigma of agents {same}"


def period_samples(h: float, dt: float) -> int:
    return max(1, int(round(h / dt)))


class ExchangeBank(SampleExchange):
    """The agents of one host under an exchange rule (agent/exchange.py keeps the slots): own event
    values xh_i and own state samples, the test of (11)/(2) at each check, the control (9)/(3)."""

    def __init__(self, ids: Sequence[AgentId], tests: Sequence[ExchangeTest], heartbeat: int | None = None) -> None:
        super().__init__(ids, heartbeat)
        if len(tests) != len(self.ids) or len({t.period for t in tests}) != 1:
            raise ValueError(f"ExchangeBank: one test per agent ({len(self.ids)}), all with one check period")
        self.coef = np.array([t.coef for t in tests], dtype=float)
        self.period = tests[0].period

    # -- steps 2 to 4 ----------------------------------------------------------------------------
    def sense(self, sample: int, states: Mapping[AgentId, np.ndarray], fed: Mapping[AgentId, np.ndarray], wiring: Wiring,
              *, allow_gap: bool = False) -> Sequence[Broadcast]:
        consecutive(self.ids[0] if len(self.ids) == 1 else f"bank {self.ids[0]}..{self.ids[-1]}", sample, self.sample, allow_gap)  # type: ignore[arg-type]
        x = take_rows(states, self.ids)
        self.sample = sample
        if self.neighbours is None:  # t = 0: the initial broadcast is the first event and the first state sample
            self._wire(wiring, x.shape[1])
            self.own_event, self.own_sample = x.copy(), x.copy()
            return self._sent([(np.ones(len(self.ids), dtype=bool), INITIAL, x)])
        if wiring.neighbours != self.neighbours:
            raise ValueError(f"ExchangeBank: the graph switched at sample {sample}; these rules are for a fixed graph")
        parts: list[tuple[np.ndarray, int, np.ndarray]] = []
        if (sample - 1) % self.period == 0:  # decide on the check of sample - 1 (its samples arrived at its step 5)
            e = self.own_event - self.own_sample  # (8): e_i = x_i(t_k^i) - x_i(t_c)
            z = self._sum(self.samples, self.have_sample, self.own_sample)  # z_i(t_c) = sum_j (x_i(t_c) - x_j(t_c))
            fired = row_squares(e) > self.coef * row_squares(z)
            if fired.any():
                event = self.own_event.copy()
                event[fired] = self.own_sample[fired]
                self.own_event = event
                self.last_event = np.where(fired, sample, self.last_event)
                parts.append((fired, TRIGGER, self.own_sample))
            if self.heartbeat:
                beat = ~fired & (sample - self.last_event >= self.heartbeat)
                if beat.any():
                    self.last_event = np.where(beat, sample, self.last_event)
                    parts.append((beat, HEARTBEAT, self.own_event))
        if sample % self.period == 0:  # a check instant: every agent sends its state sample
            self.own_sample = x.copy()
            parts.append((np.ones(len(self.ids), dtype=bool), SAMPLE, x))
        return self._sent(parts) if parts else []

    # -- step 6 ----------------------------------------------------------------------------------
    def control(self, only: Collection[AgentId] | None = None) -> Mapping[AgentId, np.ndarray]:
        """(9)/(3): u_i = -sum_j (xh_i - xh_j) over the neighbours whose event value it holds."""
        u = -self._sum(self.events, self.have_event, self.own_event)
        return self._rows(u, only)


def exchanges_samples(kind: Any) -> bool:
    return isinstance(kind, ExchangeRule)

