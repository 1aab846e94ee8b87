"""Trigger rules that test against the neighbours' current states, as their papers state them, and
the bank that runs them: every agent exchanges state samples with its neighbours over the network
(kind "sample", through netem, so that loss and delay apply; counted apart from the event broadcasts),
and broadcasts its event value x_i(t_k^i) only when its trigger fires.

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
from etswarm.agent.publishing import consecutive, due_now
from etswarm.contracts import fields as f
from etswarm.contracts.columns import KIND_INDEX, BroadcastColumns
from etswarm.contracts.errors import Problem
from etswarm.contracts.messages import Broadcast, Delivery
from etswarm.contracts.rows import Index, Rows, take_rows
from etswarm.contracts.topology import AgentId
from etswarm.models.consensus.conditions import Condition, below, between, laplacian_spectrum

if TYPE_CHECKING:
    from etswarm.contracts.scenario import Scenario

Table = Mapping[str, Any]
POSITIVE = {"check": lambda v: v > 0, "expected": "a positive number"}
SAMPLE, INITIAL, TRIGGER, HEARTBEAT = KIND_INDEX["sample"], KIND_INDEX["initial"], KIND_INDEX["trigger"], KIND_INDEX["heartbeat"]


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

    def parse(self, table: Table, agents: dict[AgentId, Table], followers: tuple[AgentId, ...], out: list[Problem]) -> dict[str, Any]:
        return {"sigma": _sigmas(table, agents, followers, self.name, out), "a": _number(table, "a", self.name, out)}

    def params(self, spec: dict[str, Any], agent: AgentId, design: Any) -> dict[str, Any]:
        d = design.degrees[agent]
        return {"coef": spec["sigma"][agent] * spec["a"] * (1.0 - spec["a"] * d) / d, "period": 1}

    def conditions(self, spec: dict[str, Any], s: Scenario, design: Any) -> list[Condition]:
        """Theorem 4's (Theorem 3 omits them): 0 < a < 1/|N_i| for every i, 0 < sigma_i < 1."""
        d_max = max(design.degrees.values())
        out = [below("trigger.a", spec["a"], 1.0 / d_max, "DFJ 2012 Theorem 4", label=f"1 / max |N_i| (max |N_i| = {d_max})")]
        out += [between(_sigma_name(spec, i), spec["sigma"][i], 0.0, 1.0, "DFJ 2012 Theorem 4") for i in _sigma_agents(spec)]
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


class ExchangeBank:
    """The agents of one host under an exchange rule: own event values xh_i, the neighbours' event
    values (for the control) and their newest state samples (for the test), each in slots (agent,
    neighbour) made at sample 0, with the newest seq applied in each."""

    immutable_arrays = False  # (the event clock, which saves copies of banks, refuses these rules)

    def __init__(self, ids: Sequence[AgentId], tests: Sequence[ExchangeTest], heartbeat: int | None = None) -> None:
        if list(ids) != sorted(set(ids)) or not ids:
            raise ValueError(f"ExchangeBank: agent ids ascending and distinct, not {list(ids)}")
        if len(tests) != len(ids) or len({t.period for t in tests}) != 1:
            raise ValueError(f"ExchangeBank: one test per agent ({len(ids)}), all with one check period")
        self.ids = tuple(ids)
        self.index = Index(self.ids)
        self.coef = np.array([t.coef for t in tests], dtype=float)
        self.period = tests[0].period
        self.heartbeat = heartbeat
        self.sample = -1
        self.neighbours: tuple[frozenset[AgentId], ...] | None = None
        self._id_array = np.array(self.ids, dtype=np.int64)
        self.seq = np.zeros(len(self.ids), dtype=np.int64)
        self.last_event = np.zeros(len(self.ids), dtype=np.int64)
        self.stale_counts = np.zeros(len(self.ids), dtype=np.int64)
        self.samples_applied = 0  # state samples applied (the others are in stale)

    def _wire(self, wiring: Wiring, n: int) -> None:
        self.neighbours = wiring.neighbours
        self.slot: dict[tuple[int, AgentId], int] = {}
        rows: list[list[int]] = []
        for a, nbrs in enumerate(self.neighbours):
            rows.append([self.slot.setdefault((a, j), len(self.slot)) for j in sorted(nbrs)])
        slots = len(self.slot)
        self.events = np.zeros((slots, n))  # the neighbours' event values xh_j
        self.samples = np.zeros((slots, n))  # the neighbours' newest state samples
        self.have_event = np.zeros(slots, dtype=bool)
        self.have_sample = np.zeros(slots, dtype=bool)
        self.newest_event = np.full(slots, -1, dtype=np.int64)
        self.newest_sample = np.full(slots, -1, dtype=np.int64)
        width = max((len(r) for r in rows), default=0)
        self._columns = [(np.array([r[d] if d < len(r) else 0 for r in rows], dtype=np.intp),
                          np.array([d < len(r) for r in rows], dtype=bool)) for d in range(width)]

    def _sum(self, values: np.ndarray, have: np.ndarray, own: np.ndarray) -> np.ndarray:
        """sum_j (own_i - values_j) over each agent's neighbours heard from, in ascending neighbour id."""
        total = np.zeros_like(own)
        for slots, has in self._columns:
            mask = (has & have[slots])[:, None]
            total = np.where(mask, total + (own - values[slots]), total)
        return total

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
            from etswarm.contracts.sampling import row_squares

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

    def _sent(self, parts: list[tuple[np.ndarray, int, np.ndarray]]) -> BroadcastColumns:
        """The broadcasts of this sample in (sender, seq) order: per agent its event (or heartbeat) first, then its sample."""
        rows, kinds, values = [], [], []
        for who, kind, value in parts:
            r = np.flatnonzero(who)
            rows.append(r)
            kinds.append(np.full(len(r), kind, dtype=np.int8))
            values.append(value[r])
        row = np.concatenate(rows)
        order = np.argsort(row, kind="stable")
        row, kind_codes, states = row[order], np.concatenate(kinds)[order], np.concatenate(values)[order]
        firsts = np.r_[True, row[1:] != row[:-1]]
        offset = np.arange(len(row)) - np.maximum.accumulate(np.where(firsts, np.arange(len(row)), 0))  # 0, 1 within an agent
        seqs = self.seq[row] + offset
        self.seq = self.seq + np.bincount(row, minlength=len(self.ids))
        return BroadcastColumns(self.sample, self._id_array[row], seqs, kind_codes, states)

    # -- step 5 ----------------------------------------------------------------------------------
    def receive(self, deliveries: Sequence[Delivery]) -> int:
        """Event values into the event slots, state samples into the sample slots (the initial broadcast
        into both), each only when newer than the newest applied there; the others are stale."""
        if not deliveries:
            return 0
        assert self.neighbours is not None
        events, samples = self.events.copy(), self.samples.copy()
        applied = 0
        for d in deliveries:
            due_now(d.receiver, d, self.sample)
            b = d.broadcast
            a = self.index[d.receiver]
            slot = self.slot.get((a, b.sender), -1)
            used = False
            if slot >= 0 and b.kind in ("sample", "initial") and b.seq > self.newest_sample[slot]:
                samples[slot], self.newest_sample[slot], self.have_sample[slot] = b.state, b.seq, True
                self.samples_applied += b.kind == "sample"
                used = True
            if slot >= 0 and b.kind != "sample" and b.seq > self.newest_event[slot]:
                events[slot], self.newest_event[slot], self.have_event[slot] = b.state, b.seq, True
                used = True
            applied += used
            if not used:
                self.stale_counts[a] += 1
        self.events, self.samples = events, samples
        return applied

    # -- step 6 ----------------------------------------------------------------------------------
    def control(self, only: Collection[AgentId] | None = None) -> Mapping[AgentId, np.ndarray]:
        """(9)/(3): u_i = -sum_j (xh_i - xh_j) over the neighbours whose event value it holds."""
        u = -self._sum(self.events, self.have_event, self.own_event)
        if only is None:
            return Rows(self.ids, u, self.index)
        chosen = tuple(i for i in sorted(only) if i in self.index)
        return Rows(chosen, u[[self.index[i] for i in chosen]])

    def stale(self) -> dict[AgentId, int]:
        return {i: int(n) for i, n in zip(self.ids, self.stale_counts.tolist(), strict=True)}

    def link_drops(self) -> dict[str, dict[str, int]]:
        return {}


def exchanges_samples(kind: Any) -> bool:
    return isinstance(kind, ExchangeRule)

