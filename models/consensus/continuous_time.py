"""The dissertation's continuous-time scheme of chapters 4 and 5, without sampling: event instants
found by root finding (docs/distributed.md, "Continuous time").

Between two events the whole network is linear and time-invariant. With the state
xi = (x_1..x_N, x_hat_1..x_hat_N, x_l...) of the followers' true states, their broadcast estimates
(4-9)/(5-8) (every neighbour holds the same x_hat_j = e^(A (t - t_j)) x_j(t_j)) and the leaders,
    x_i' = A x_i + B K z_i,  z_i = sum_j a_ij (x_hat_j - x_hat_i) + sum_l b_il (x_l - x_hat_i)   (4-7), (4-8)
    x_hat_j' = A x_hat_j,    x_l' = A x_l
so xi(t_e + tau) = expm(M tau) xi(t_e). Follower i broadcasts when f_i = ||e_i|| - c_i ||z_hat_i||,
e_i = x_hat_i - x_i (4-11), becomes positive (4-19)/(4-20): the first root of f_i after its last
event, bracketed on a grid (geometric from `first_s` right after every event, where intervals are
shortest, then every `grid_s`) and refined with scipy.optimize.brentq to `xtol`. An event resets
x_hat_i = x_i; a topology switch (chapter 4.3) makes the agents that gained a neighbour broadcast, as
in the sampled runs. A crossing that goes up and back down within one grid step is not seen; the
tests run every case again at a tenth of the step and get the same events.

Pure: no I/O, no clock.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from scipy.linalg import expm
from scipy.optimize import brentq

if TYPE_CHECKING:
    from etswarm.contracts.scenario import Scenario
    from etswarm.contracts.topology import Graph


@dataclass
class ContinuousRun:
    events: list[tuple[float, int, str]] = field(default_factory=list)  # (t, agent, kind)
    final_states: dict[int, np.ndarray] = field(default_factory=dict)
    duration: float = 0.0

    def intervals(self, agent: int) -> list[float]:
        """Inter-event intervals of `agent` (its broadcasts after t = 0, any kind)."""
        times = [t for t, i, _ in self.events if i == agent]
        return [b - a for a, b in zip(times, times[1:], strict=False)]


class ContinuousTime:
    def __init__(self, s: Scenario, K: np.ndarray, c: dict[int, float], grid_s: float = 1e-4, first_s: float = 1e-9,
                 xtol: float = 1e-15) -> None:
        if not grid_s > 0 or not 0 < first_s <= grid_s:
            raise ValueError(f"grid {grid_s!r} s, first step {first_s!r} s: expected 0 < first <= grid")
        self.s = s
        self.A = np.asarray(s.params.A, dtype=float)
        self.BK = np.asarray(s.params.B, dtype=float) @ np.asarray(K, dtype=float)
        self.c = c
        self.grid_s, self.first_s, self.xtol = grid_s, first_s, xtol
        self.F = list(s.followers)
        self._c = np.array([c[i] for i in self.F], dtype=float)
        self.L = list(s.leaders)
        self.n = s.state_size
        self._M: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self._phis: dict[tuple[str, float], np.ndarray] = {}

    # -- the linear system of one graph --------------------------------------------------------------
    def _system(self, graph: Graph) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(M, E, Z): xi' = M xi; e = E xi and z = Z xi stacked per follower (n rows each)."""
        cached = self._M.get(graph.name)
        if cached is not None:
            return cached
        n, F, L = self.n, self.F, self.L
        N, m = len(F), len(L)
        size = (2 * N + m) * n
        x, xh, xl = (lambda k: slice(k * n, (k + 1) * n)), (lambda k: slice((N + k) * n, (N + k + 1) * n)), \
            (lambda k: slice((2 * N + k) * n, (2 * N + k + 1) * n))
        Z = np.zeros((N * n, size))
        E = np.zeros((N * n, size))
        eye = np.eye(n)
        for a, i in enumerate(F):
            row = slice(a * n, (a + 1) * n)
            E[row, xh(a)] += eye
            E[row, x(a)] -= eye
            for j in graph.neighbours(i):
                Z[row, xh(F.index(j))] += eye
                Z[row, xh(a)] -= eye
            for lead in graph.leaders_of(i):
                Z[row, xl(L.index(lead))] += eye
                Z[row, xh(a)] -= eye
        M = np.zeros((size, size))
        for a in range(N):
            M[x(a), x(a)] = self.A
            M[xh(a), xh(a)] = self.A
            M[x(a), :] += self.BK @ Z[a * n:(a + 1) * n, :]
        for k in range(m):
            M[xl(k), xl(k)] = self.A
        self._M[graph.name] = (M, E, Z)
        return self._M[graph.name]

    def _f(self, xi: np.ndarray, E: np.ndarray, Z: np.ndarray) -> np.ndarray:
        """f_i = ||e_i|| - c_i ||z_i|| of every follower."""
        n = self.n
        e = (E @ xi).reshape(-1, n)
        z = (Z @ xi).reshape(-1, n)
        return np.sqrt((e * e).sum(axis=1)) - self._c * np.sqrt((z * z).sum(axis=1))

    # -- the run -----------------------------------------------------------------------------------
    def run(self) -> ContinuousRun:
        s, n, F = self.s, self.n, self.F
        N = len(F)
        x0 = s.initial_states()
        xi = np.concatenate([x0[i] for i in F] + [x0[i] for i in F] + [x0[j] for j in self.L]).astype(float)
        T = s.n_samples * s.dt
        out = ContinuousRun(duration=T)
        out.events += [(0.0, i, "initial") for i in F]
        switches = [(sw.sample * s.dt, sw.sample) for sw in s.topology.switches if sw.sample > 0]
        t = 0.0
        graph = s.topology.graph_at(0)
        for end, sample in [*switches, (T, None)]:
            while True:
                tau = self._next_event(xi, graph, end - t)
                if tau is None:
                    xi = expm(self._system(graph)[0] * (end - t)) @ xi
                    t = end
                    break
                tau_star, agent = tau
                xi = expm(self._system(graph)[0] * tau_star) @ xi
                t += tau_star
                a = F.index(agent)
                xi[(N + a) * n:(N + a + 1) * n] = xi[a * n:(a + 1) * n]  # the broadcast resets x_hat_i = x_i
                out.events.append((t, agent, "trigger"))
            if sample is not None:  # a switch: agents that gained a neighbour broadcast (docs/semantics.md, step 3)
                new = s.topology.graph_at(sample)
                for a, i in enumerate(F):
                    if new.neighbours(i) - graph.neighbours(i):
                        xi[(N + a) * n:(N + a + 1) * n] = xi[a * n:(a + 1) * n]
                        out.events.append((t, i, "switch"))
                graph = new
        out.final_states = {i: xi[a * n:(a + 1) * n].copy() for a, i in enumerate(F)}
        out.final_states.update({j: xi[(2 * N + k) * n:(2 * N + k + 1) * n].copy() for k, j in enumerate(self.L)})
        return out

    def _next_event(self, xi: np.ndarray, graph: Graph, horizon: float) -> tuple[float, int] | None:
        """(tau, agent) of the first f_i > 0 within [0, horizon], or None. An agent already above its
        threshold (only by rounding, at another's event) fires at once."""
        M, E, Z = self._system(graph)
        prev_tau, f = 0.0, self._f(xi, E, Z)
        if (f > 0).any():
            return 0.0, self.F[int(np.argmax(f))]
        cur: np.ndarray | None = None
        prev_xi = xi
        for tau in self._grid(horizon):
            if cur is not None and math.isclose(tau - prev_tau, self.grid_s):
                cur = self._phi(M, graph.name, self.grid_s) @ cur
            else:
                cur = self._phi(M, graph.name, tau) @ xi
            f = self._f(cur, E, Z)
            fired = np.nonzero(f > 0)[0]
            if fired.size:
                roots = []
                for a in fired:
                    def g(t: float, a: int = int(a), base: np.ndarray = prev_xi, t0: float = prev_tau) -> float:
                        return float(self._f(_expm_times(M, t - t0, base), E, Z)[a])
                    roots.append((self._root(g, prev_tau, tau), self.F[int(a)]))
                return min(roots)
            prev_tau, prev_xi = tau, cur
        return None

    def _root(self, g: Callable[[float], float], lo: float, hi: float) -> float:
        """The first instant in (lo, hi] with g > 0, g(lo) <= 0 < g(hi) on the grid. Where f only grazes
        zero, the bracket's ends evaluated again may round to the same sign: the grid's instant stands."""
        if g(hi) <= 0:
            return hi
        if g(lo) > 0:
            return lo
        return _just_after(g, brentq(g, lo, hi, xtol=self.xtol, rtol=4 * np.finfo(float).eps), hi)

    def _phi(self, M: np.ndarray, name: str, tau: float) -> np.ndarray:
        """expm(M tau), kept for the grid's steps (the ladder's and grid_s), computed for any other."""
        key = (name, tau)
        phi = self._phis.get(key)
        if phi is None:
            phi = expm(M * tau)
            if tau <= self.grid_s:
                self._phis[key] = phi
        return phi

    def _grid(self, horizon: float) -> Iterator[float]:
        """first_s, 2 first_s, 4 first_s, ... below grid_s, then every grid_s, and the horizon last."""
        tau = self.first_s
        while tau < self.grid_s and tau < horizon:
            yield tau
            tau *= 2
        k = 1
        while k * self.grid_s < horizon:
            yield k * self.grid_s
            k += 1
        yield horizon


def _expm_times(M: np.ndarray, t: float, v: np.ndarray) -> np.ndarray:
    """expm(M t) v: its Taylor series on v when ||M t|| <= 1/16 (30 terms at most, each below double
    precision's rounding once the term is), else scipy.linalg.expm."""
    norm = float(np.abs(M).sum(axis=1).max()) * abs(t)
    if norm > 1 / 16:
        return np.asarray(expm(M * t) @ v)
    out, term = v.copy(), v
    for k in range(1, 30):
        term = (M @ term) * (t / k)
        out = out + term
        if not np.any(np.abs(term) > 1e-18 * np.abs(out)):
            break
    return out


def _just_after(g: Callable[[float], float], root: float, hi: float) -> float:
    """brentq's root may sit where f is still <= 0 (the trigger is strict): the first float after it,
    within a few ulps, at which f > 0."""
    t = root
    for _ in range(64):
        if t >= hi or g(t) > 0:
            return min(t, hi)
        t = float(np.nextafter(t, math.inf))
    return root
