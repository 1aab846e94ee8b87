"""Chapter 2's robust output-feedback tracking controller (2-13)-(2-17), and the two agents of the
networked arm loop. Pure: no I/O, no clock.

With e = q_d - q (2-10), y = p - k e (2-15) and Gamma = diag((a - y_j^2)^2) (2-14):
  tau  = Y_d theta_hat_sigma - k a Gamma^-1 y + Tanh(e)                                   (2-13)
  p_j' = -(a - y_j^2)^2 (y_j - tanh e_j) - k (tanh e_j + a y_j) + k' e_j                   (2-16)
with k constant here (k' = 0) and Y_d theta_hat = M_hat(q_d) q_d'' + V_m,hat(q_d, q_d') q_d' + F_hat q_d'
(2-6), computed from the arm's functions with the best-guess parameters (models/arm/plant.py). Only q is
measured. The filter is integrated over each sample by RK4 with e held (`filter_step`); `FilterState`
is also what the plant runs on the true q to report the Lyapunov function (2-33).

The loop as agents (models/arm/model.py):
- `ArmNode` (agent 1) sits at the arm: it reads q from the plant and publishes it (every sample, or
  only when it moved by more than `threshold` since the last published value, an event-triggered
  sensor), and applies the last torque it received, holding it when a torque message is lost;
- `ControllerAgent` (agent 2) receives q, runs the filter and (2-13) with theta_hat of the active
  subsystem, and publishes tau at the next sample when a new q arrived (one sample of transport: a
  message computed at step 6 goes out at the next step 4); without a new q it sends nothing and the
  arm holds its last torque, while the filter goes on with the last q.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np
from etswarm.agent.publishing import Newest, Publisher, consecutive, due_now
from etswarm.contracts.messages import Broadcast, Delivery
from etswarm.contracts.topology import AgentId
from etswarm.models.arm.plant import Theta, coriolis, friction, inertia
from etswarm.plant.integrators import rk4_step

ARM, CONTROLLER = 1, 2


def desired(t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """q_d = (sin t, cos t) of section 2.5 and its first two derivatives."""
    s, c = math.sin(t), math.cos(t)
    return np.array([s, c]), np.array([c, -s]), np.array([-s, -c])


def feedforward(t: float, th: Theta) -> np.ndarray:
    """Y_d theta (2-6): M(q_d) q_d'' + V_m(q_d, q_d') q_d' + F q_d' (no gravity: the arm is horizontal)."""
    qd, vd, ad = desired(t)
    return inertia(qd[1], th) @ ad + coriolis(qd[1], vd, th) @ vd + friction(th) @ vd


@dataclass(frozen=True)
class Gains:
    a: float  # (2-14), a >= 1
    k: float  # constant, so k' = 0 in (2-16)


def filter_rate(g: Gains) -> Callable[[float, np.ndarray, np.ndarray], np.ndarray]:
    """p' of (2-16) as f(t, p, e) for the integrator (e held over the sample)."""
    def f(_t: float, p: np.ndarray, e: np.ndarray) -> np.ndarray:
        y = p - g.k * e
        te = np.tanh(e)
        return -((g.a - y * y) ** 2) * (y - te) - g.k * (te + g.a * y)

    return f


def torque(t: float, e: np.ndarray, p: np.ndarray, th_hat: Theta, g: Gains) -> np.ndarray:
    """(2-13). ValueError when some y_j^2 >= a, where Gamma^-1 of (2-14) is undefined (D of (2-28) is
    |y_j| < a / sqrt(n), the same bound for a = n; the plant's checks note leaving D apart)."""
    y = p - g.k * e
    gap = g.a - y * y
    if np.any(gap <= 0):
        raise ValueError(f"y = {y.tolist()} left the region where Gamma^-1 of (2-14) exists (y_j^2 < a = {g.a:g}; "
                         f"D of (2-28): |y_j| < a / sqrt(n) = {g.a / math.sqrt(len(y)):.4g}) at t = {t:g} s")
    return feedforward(t, th_hat) - g.k * g.a * y / gap**2 + np.tanh(e)


class FilterState:
    """p of (2-16) stepped once per sample with the error of that sample held."""

    def __init__(self, g: Gains, e0: np.ndarray, p0: np.ndarray | None = None) -> None:
        self.g = g
        self.rate = filter_rate(g)
        self.p = np.array(p0 if p0 is not None else g.k * np.asarray(e0, dtype=float), dtype=float)  # y(0) = 0 by default

    def y(self, e: np.ndarray) -> np.ndarray:
        return self.p - self.g.k * e

    def step(self, t: float, e: np.ndarray, dt: float) -> None:
        self.p = rk4_step(self.rate, t, self.p, e, dt, 1)


class ArmNode:
    """Agent 1: the arm's sensor and actuator on the network. Its arrays are replaced, never written
    into (`immutable_arrays`: the event clock's saved copies share them)."""

    immutable_arrays = True

    def __init__(self, threshold: float = 0.0, heartbeat: int = 0) -> None:
        self.id = ARM
        self.publisher = Publisher(ARM, threshold, heartbeat, lambda a, b: float(np.max(np.abs(a - b))), every=threshold == 0.0)
        self.sample = -1
        self.q = np.zeros(2)
        self.tau = np.zeros(2)  # held until a torque arrives
        self._newest = Newest()
        self.stale = 0

    def sense(self, sample: int, state: np.ndarray, fed_states: Mapping[AgentId, np.ndarray],
              neighbours: frozenset[AgentId], *, allow_gap: bool = False) -> list[Broadcast]:
        consecutive(self.id, sample, self.sample, allow_gap)
        self.sample = sample
        self.q = np.array(state, dtype=float)
        return self.publisher.publish(sample, self.q)

    def receive(self, delivery: Delivery) -> bool:
        b = delivery.broadcast
        due_now(self.id, delivery, self.sample)
        if b.sender != CONTROLLER or not self._newest.admit(b.sender, b.seq):
            self.stale += 1
            return False
        self.tau = b.state.copy()
        return True

    def control(self) -> np.ndarray:
        """The torque the arm applies over this sample: the last one received (held)."""
        return self.tau.copy()


class ControllerAgent:
    """Agent 2: the output-feedback controller, fed q over the network. Its arrays are replaced, never
    written into (`immutable_arrays`)."""

    immutable_arrays = True

    def __init__(self, g: Gains, estimates: tuple[Theta, ...], sigma: Callable[[int], int], dt: float,
                 q0: np.ndarray, p0: np.ndarray | None = None) -> None:
        self.id = CONTROLLER
        self.g, self.estimates, self.sigma, self.dt = g, estimates, sigma, dt
        self.q = np.array(q0, dtype=float)  # the last q received (before the first: the scenario's q(0))
        self.filter = FilterState(g, desired(0.0)[0] - self.q, p0)
        self.sample = -1
        self.fresh = False  # a new q arrived at this sample
        self.pending: np.ndarray | None = None  # the torque to publish at the next sample
        self._seq = 0
        self._newest = Newest()
        self.stale = 0

    def shared_parts(self) -> tuple[object, ...]:
        """What never changes (gains, estimates, the switching signal): the event clock's saved copies share it."""
        return (self.g, self.estimates, self.sigma, self.filter.g, self.filter.rate)

    def sense(self, sample: int, state: np.ndarray, fed_states: Mapping[AgentId, np.ndarray],
              neighbours: frozenset[AgentId], *, allow_gap: bool = False) -> list[Broadcast]:
        gap = consecutive(self.id, sample, self.sample, allow_gap)
        if self.sample >= 0:  # the filter over the sample that ended, with the error it used
            t_prev = self.sample * self.dt
            self.filter.step(t_prev, desired(t_prev)[0] - self.q, self.dt * gap)
        self.sample = sample
        self.fresh = False
        out = []
        if self.pending is not None:
            out.append(Broadcast(self.id, sample, self._seq, "trigger", self.pending))
            self._seq += 1
            self.pending = None
        return out

    def receive(self, delivery: Delivery) -> bool:
        b = delivery.broadcast
        due_now(self.id, delivery, self.sample)
        if b.sender != ARM or not self._newest.admit(b.sender, b.seq):
            self.stale += 1
            return False
        self.q = b.state.copy()
        self.fresh = True
        return True

    def control(self) -> np.ndarray:
        """Computes tau(t_k) on a new q (published at the next sample); its own input to the plant is none."""
        if self.fresh:
            t = self.sample * self.dt
            e = desired(t)[0] - self.q
            self.pending = torque(t, e, self.filter.p, self.estimates[self.sigma(self.sample)], self.g)
        return np.zeros(2)
