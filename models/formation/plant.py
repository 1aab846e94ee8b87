"""Kinematic agents in the plane, q_i' = u_i (3-1), with the checks chapter 3 promises at every sample.

The step is exact under zero-order hold: q_i(t_k + dt) = q_i(t_k) + dt u_i(t_k). After the initial
sample and after every step the plant measures what Theorems 3.1-3.2 guarantee: every formation pair
inside the sensing range (d_ij < R_s), no two agents and no agent and obstacle at distance <= 0, and
the smallest distances reached (whether the collision disk delta_1 was entered), and whether an agent's
input reverses at every sample without dying out: the explicit step's period-2 oscillation. Near its goal
an agent's loop has the gain Gamma / beta_i^(1/k) (the gradient of (3-5) at gamma_i = 0), which a goal
within delta_1 of an obstacle or of another agent (beta_i < 1, allowed by the assumptions) raises beyond
what the dt check of the model (beta_i = 1) allows: with k = 0.1, beta_i = 0.84 multiplies it by 5.7.
`checks()` reports them; its "violations" (not the oscillation: its summary says it, with its size) flag the run
(results.json "checks", exit 1 under `etswarm regress`).
"""
from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence

import numpy as np
from etswarm.contracts.topology import AgentId
from etswarm.plant.inputs import require_inputs

STOP_RUNS = 20_000  # intervals of u_i = 0 kept, over all agents (the plant's checks are bounded: contracts/reports.py)
OSCILLATION_SAMPLES = 200  # an input reversed at this many samples in a row, still at half its size or more: period 2


class KinematicPlant:
    """`checks = False` (the event clock's replica of a host's agents, models/formation/model.py
    `bank_plant`): the same step and nothing measured; it then replaces its arrays, never writes into one, so a saved
    copy may share them (agent/lookahead.py)."""

    def __init__(self, dt: float, initial: Mapping[AgentId, np.ndarray], followers: Iterable[AgentId],
                 pairs: Sequence[tuple[AgentId, AgentId]], obstacles: Sequence[Sequence[float]], R_s: float,
                 delta_1: float, *, checks: bool = True) -> None:
        self.measures = checks
        self.immutable_arrays = not checks
        self.dt = dt
        self.input_size = 2
        self.followers = frozenset(followers)
        self._states = {i: np.array(x, dtype=float) for i, x in sorted(initial.items())}
        self.ids = list(self._states)
        self.pairs: list[tuple[AgentId, AgentId]] = [(min(p), max(p)) for p in pairs]
        self.obstacles = np.asarray(obstacles, dtype=float).reshape(-1, 2)
        self.R_s, self.delta_1 = R_s, delta_1
        first, second = np.triu_indices(len(self.ids), 1)
        self._I, self._J = first, second  # every pair of agents, i < j in the order of ids
        where = {(self.ids[a], self.ids[b]): n for n, (a, b) in enumerate(zip(first.tolist(), second.tolist(), strict=True))}
        self._P = np.array([where[p] if p in where else where[p[::-1]] for p in self.pairs], dtype=int)  # formation pairs among them
        self.sample = 0
        self.min_agents: tuple[float, tuple[AgentId, AgentId] | None, int] = (np.inf, None, 0)  # (distance, pair, sample)
        self.min_obstacle: tuple[float, tuple[AgentId, int] | None, int] = (np.inf, None, 0)  # (distance, (agent, obstacle), sample)
        self.max_pair: tuple[float, tuple[AgentId, AgentId] | None, int] = (0.0, None, 0)  # the largest formation-pair distance
        self.out_of_range: dict[tuple[AgentId, AgentId], list[int]] = {}  # pair -> [samples at d >= R_s, first sample]
        self.collisions: list[tuple[int, str]] = []  # (sample, what) of the first few contacts
        self.collision_samples = 0
        self.stopped: dict[AgentId, list[list[int]]] = {i: [] for i in sorted(self.followers)}  # [first, last] samples with u_i = 0
        self._runs_each = max(1, STOP_RUNS // max(1, len(self.followers)))
        self._last_u: dict[AgentId, np.ndarray] = {}
        self._reversing: dict[AgentId, tuple[int, int, float]] = {}  # agent -> (first sample of the reversals, of the window, |u| there)
        self.oscillating: dict[AgentId, list[float]] = {}  # agent -> [first sample, samples, |step|] of its first period-2 oscillation
        if checks:
            self._check()

    def states(self) -> dict[AgentId, np.ndarray]:
        return {i: x.copy() for i, x in self._states.items()}

    def state(self, i: AgentId) -> np.ndarray:
        """Agent i's position (a step replaces it, never writes into it)."""
        return self._states[i]

    def step(self, inputs: Mapping[AgentId, np.ndarray]) -> None:
        require_inputs(self.followers, inputs, self.sample)
        for i in self.followers:
            u = np.asarray(inputs[i], dtype=float).reshape(2)
            if self.measures:
                self._stopped(i, u)
                self._watch(i, u)
            self._states[i] = self._states[i] + self.dt * u
        self.sample += 1
        if self.measures:
            self._check()

    def _stopped(self, i: AgentId, u: np.ndarray) -> None:
        """Note the samples at which u_i = 0: (3-9) stopped (V_u, a formation neighbour not sensed), or at rest."""
        if not u.any():
            runs = self.stopped[i]
            if runs and runs[-1][1] == self.sample - 1:
                runs[-1][1] = self.sample
            elif len(runs) < self._runs_each:
                runs.append([self.sample, self.sample])

    def _check(self) -> None:
        k = self.sample
        q = np.array([self._states[i] for i in self.ids])
        contact = False
        if self._I.size:
            diff = q[self._I] - q[self._J]
            d = np.sqrt(np.einsum("ij,ij->i", diff, diff))
            at = int(np.argmin(d))
            if d[at] < self.min_agents[0]:
                self.min_agents = (float(d[at]), (self.ids[int(self._I[at])], self.ids[int(self._J[at])]), k)
            if d[at] <= 0.0:
                contact = True
                self._collided(k, f"agents {self.ids[self._I[at]]} and {self.ids[self._J[at]]} met")
            dp = d[self._P]
            if dp.size:  # (no formation pair: nothing to keep in range)
                far = int(np.argmax(dp))
                if dp[far] > self.max_pair[0]:
                    self.max_pair = (float(dp[far]), self.pairs[far], k)
                if dp[far] >= self.R_s:
                    for n in np.flatnonzero(dp >= self.R_s):
                        seen = self.out_of_range.setdefault(self.pairs[n], [0, k])
                        seen[0] += 1
        if self.obstacles.size:
            diff = q[:, None, :] - self.obstacles[None, :, :]
            do = np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))
            a, o = np.unravel_index(int(np.argmin(do)), do.shape)
            if do[a, o] < self.min_obstacle[0]:
                self.min_obstacle = (float(do[a, o]), (self.ids[int(a)], int(o)), k)
            if do[a, o] <= 0.0:
                contact = True
                self._collided(k, f"agent {self.ids[int(a)]} hit obstacle {int(o)}")
        self.collision_samples += contact

    def _watch(self, i: AgentId, u: np.ndarray) -> None:
        """Count the samples at which u_i reverses (u_i(k) . u_i(k-1) < 0) in a row; a window of
        OSCILLATION_SAMPLES of such a run in which |u_i| keeps half its size or more is a period-2
        oscillation (a damped one dies out: 0.98^200 = 0.02)."""
        last = self._last_u.get(i)
        self._last_u[i] = u
        if last is None or float(u @ last) >= 0.0:
            self._reversing.pop(i, None)
            return
        norm = float(np.hypot(*u))
        first, window, size = self._reversing.setdefault(i, (self.sample, self.sample, float(np.hypot(*last))))
        seen = self.oscillating.get(i)
        if seen is not None and seen[0] == first:
            seen[1], seen[2] = self.sample - first + 1, self.dt * norm
        elif seen is None and self.sample - window + 1 >= OSCILLATION_SAMPLES:
            if norm >= 0.5 * size:
                self.oscillating[i] = [first, self.sample - first + 1, self.dt * norm]
            else:  # still dying out: the next window is measured from here
                self._reversing[i] = (first, self.sample, norm)

    def _collided(self, k: int, what: str) -> None:
        if len(self.collisions) < 10:
            self.collisions.append((k, what))

    def checks(self) -> dict[str, object]:
        """The smallest and largest distances reached, and what broke (results.json "checks")."""
        dt = self.dt
        violations = [f"formation pair {i}-{j} at d >= R_s = {self.R_s:g} on {n} samples from t = {first * dt:g} s "
                      f"(connectivity lost)" for (i, j), (n, first) in sorted(self.out_of_range.items())]
        violations += [f"collision at t = {k * dt:g} s: {what}" for k, what in self.collisions]
        min_a, pair_a, k_a = self.min_agents
        min_o, pair_o, k_o = self.min_obstacle
        max_p, pair_p, k_p = self.max_pair
        entered = min(min_a, min_o) < self.delta_1
        summary = [f"max formation-pair distance {max_p:.4g} (pair {pair_p[0]}-{pair_p[1]}, t = {k_p * dt:.4g} s; R_s = {self.R_s:g})"
                   if pair_p else "no formation pair"]
        if pair_a:
            summary.append(f"min agent distance {min_a:.4g} ({pair_a[0]}-{pair_a[1]}, t = {k_a * dt:.4g} s)"
                           + (f", min obstacle distance {min_o:.4g} (agent {pair_o[0]}, obstacle {pair_o[1]}, t = {k_o * dt:.4g} s)"
                              if pair_o else "")
                           + (f"; delta_1 = {self.delta_1:g} entered" if entered else f"; never within delta_1 = {self.delta_1:g}"))
        # said, not a violation: the cycle's size is what matters (seen at 1e-10 at the goal, where the nonlinearity bounds it)
        summary += [f"agent {i}'s input reversed at every sample for {int(n)} samples from t = {first * dt:g} s without dying out "
                    f"(a step of {step:.3g}): the explicit step oscillates with period 2; near its goal the gain is Gamma / beta_i^(1/k), "
                    f"beta_i < 1 within delta_1 of an obstacle or agent, and dt = {dt:g} s is too large for it: try a smaller dt"
                    for i, (first, n, step) in sorted(self.oscillating.items())]
        return {
            "samples_checked": self.sample + 1,
            "max_pair_distance": {"value": max_p, "pair": list(pair_p) if pair_p else None, "t": k_p * dt},
            "min_agent_distance": {"value": min_a if pair_a else None, "pair": list(pair_a) if pair_a else None, "t": k_a * dt},
            "min_obstacle_distance": {"value": min_o if pair_o else None, "agent": pair_o[0] if pair_o else None,
                                      "obstacle": pair_o[1] if pair_o else None, "t": k_o * dt},
            "entered_delta_1": bool(entered),
            "connectivity_kept": not self.out_of_range,
            "collisions": self.collision_samples,
            "oscillating": {str(i): {"t": first * dt, "samples": int(n), "step": step} for i, (first, n, step) in sorted(self.oscillating.items())},
            "violations": violations,
            "summary": summary,
            "stopped": {str(i): runs for i, runs in self.stopped.items()},  # what each agent did, from the run (Stop-Go)
        }
