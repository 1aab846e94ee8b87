"""Kinematic agents in the plane, q_i' = u_i (3-1), with the checks chapter 3 promises at every sample.

The step is exact under zero-order hold: q_i(t_k + dt) = q_i(t_k) + dt u_i(t_k). After the initial
sample and after every step the plant measures what Theorems 3.1-3.2 guarantee: every formation pair
inside the sensing range (d_ij < R_s), no two agents and no agent and obstacle at distance <= 0, and
the smallest distances reached (whether the collision disk delta_1 was entered). `checks()` reports
them; its "violations" flag the run (results.json "checks", exit 1 under `etswarm regress`).
"""
from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence

import numpy as np
from etswarm.contracts.topology import AgentId
from etswarm.plant.inputs import require_inputs

STOP_RUNS = 20_000  # intervals of u_i = 0 kept, over all agents (the plant's checks are bounded: contracts/reports.py)


class KinematicPlant:
    def __init__(self, dt: float, initial: Mapping[AgentId, np.ndarray], followers: Iterable[AgentId],
                 pairs: Sequence[tuple[AgentId, AgentId]], obstacles: Sequence[Sequence[float]], R_s: float,
                 delta_1: float) -> None:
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
        self._check()

    def states(self) -> dict[AgentId, np.ndarray]:
        return {i: x.copy() for i, x in self._states.items()}

    def step(self, inputs: Mapping[AgentId, np.ndarray]) -> None:
        require_inputs(self.followers, inputs, self.sample)
        for i in self.followers:
            u = np.asarray(inputs[i], dtype=float).reshape(2)
            if not u.any():  # (3-9): stopped (V_u, a formation neighbour not sensed), or at rest
                runs = self.stopped[i]
                if runs and runs[-1][1] == self.sample - 1:
                    runs[-1][1] = self.sample
                elif len(runs) < self._runs_each:
                    runs.append([self.sample, self.sample])
            self._states[i] = self._states[i] + self.dt * u
        self.sample += 1
        self._check()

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
        return {
            "samples_checked": self.sample + 1,
            "max_pair_distance": {"value": max_p, "pair": list(pair_p) if pair_p else None, "t": k_p * dt},
            "min_agent_distance": {"value": min_a if pair_a else None, "pair": list(pair_a) if pair_a else None, "t": k_a * dt},
            "min_obstacle_distance": {"value": min_o if pair_o else None, "agent": pair_o[0] if pair_o else None,
                                      "obstacle": pair_o[1] if pair_o else None, "t": k_o * dt},
            "entered_delta_1": bool(entered),
            "connectivity_kept": not self.out_of_range,
            "collisions": self.collision_samples,
            "violations": violations,
            "summary": summary,
            "stopped": {str(i): runs for i, runs in self.stopped.items()},  # what each agent did, from the run (Stop-Go)
        }
