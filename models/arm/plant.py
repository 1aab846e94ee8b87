"""The two-link revolute direct-drive arm of chapter 2 ((2-1) and section 2.6 of the dissertation),
pure: no I/O, no clock.

M(q) q'' + V_m(q, q') q' + F q' + tau_d = tau (2-1), in the horizontal plane (no gravity), with
  M(q) = [[p1 + 2 p3 cos q2, p2 + p3 cos q2], [p2 + p3 cos q2, p2]],
  V_m(q, q') = [[-p3 sin q2 q2', -p3 sin q2 (q1' + q2')], [p3 sin q2 q1', 0]],
  F = diag(fd1, fd2), theta = [p1, p2, p3, fd1, fd2].
The state is x = (q1, q2, q1', q2'); `dynamics(theta)` is the f(t, x, tau) that plant/integrators.py
steps with tau held over a sample. The parameter vector switches between THETA_1 and THETA_2 with the
switching signal; the controller's best guesses are THETA_1_HAT and THETA_2_HAT (section 2.6).
`ArmPlant` is the model's Plant (models/arm/model.py): the arm integrated by RK4 at a sub-step
of dt with the torque held, the parameters of the active subsystem over each sample, and at every
sample the tracking error and the Lyapunov function (2-33) checked (its `checks()`).
"""
from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from etswarm.plant.integrators import rk4_step


@dataclass(frozen=True)
class Theta:
    p1: float
    p2: float
    p3: float
    fd1: float
    fd2: float


THETA_1 = Theta(3.473, 0.196, 0.242, 5.3, 1.1)
THETA_2 = Theta(3.6, 0.4, 0.4, 3.3, 1.1)
THETA_1_HAT = Theta(3.7, 0.22, 0.22, 4.8, 1.0)
THETA_2_HAT = Theta(3.3, 0.36, 0.44, 3.0, 1.0)


def inertia(q2: float, th: Theta) -> np.ndarray:
    c = math.cos(q2)
    return np.array([[th.p1 + 2.0 * th.p3 * c, th.p2 + th.p3 * c], [th.p2 + th.p3 * c, th.p2]])


def coriolis(q2: float, qd: np.ndarray, th: Theta) -> np.ndarray:
    """V_m(q, q') of (2-1); V_m q' is the Coriolis and centripetal torque."""
    s = th.p3 * math.sin(q2)
    return np.array([[-s * qd[1], -s * (qd[0] + qd[1])], [s * qd[0], 0.0]])


def friction(th: Theta) -> np.ndarray:
    return np.diag([th.fd1, th.fd2])


def dynamics(th: Theta, disturbance: Callable[[float], np.ndarray] | None = None) -> Callable[[float, np.ndarray, np.ndarray], np.ndarray]:
    """f(t, x, tau) = (q', M^-1 (tau - tau_d(t) - V_m q' - F q')) for x = (q, q'): (2-1) solved for q''.

    Written out in floats: M is 2 x 2 and symmetric positive definite (det M = p2 (p1 - p2) - p3^2 cos^2 q2
    > 0 for both subsystems), so q'' is Cramer's rule on it. The same arithmetic on every machine (LAPACK's
    solve picks its kernel by CPU) and about five times faster than numpy's calls on 2 x 2 arrays: the
    plant's RK4 makes 16 of these a sample."""
    p1, p2, p3, fd1, fd2 = th.p1, th.p2, th.p3, th.fd1, th.fd2

    def f(t: float, x: np.ndarray, tau: np.ndarray) -> np.ndarray:
        q2, w1, w2 = float(x[1]), float(x[2]), float(x[3])
        c, s = math.cos(q2), p3 * math.sin(q2)
        r1 = float(tau[0]) + s * w2 * w1 + s * (w1 + w2) * w2 - fd1 * w1  # tau - V_m q' - F q', row 1
        r2 = float(tau[1]) - s * w1 * w1 - fd2 * w2
        if disturbance is not None:
            d = disturbance(t)
            r1, r2 = r1 - float(d[0]), r2 - float(d[1])
        m11, m12 = p1 + 2.0 * p3 * c, p2 + p3 * c
        det = m11 * p2 - m12 * m12
        return np.array([w1, w2, (p2 * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det])

    return f


def kinetic_energy(x: np.ndarray, th: Theta) -> float:
    """1/2 q'^T M(q) q': with F = 0 and tau = 0 it is constant (M' - 2 V_m is skew-symmetric)."""
    qd = x[2:]
    return 0.5 * float(qd @ inertia(x[1], th) @ qd)


def inertia_eigenvalue_range(th: Theta, points: int = 3601) -> tuple[float, float]:
    """The smallest and the largest eigenvalue of M(q) over q2 in [0, 2 pi) (a grid of `points`)."""
    eig = np.array([np.linalg.eigvalsh(inertia(q2, th)) for q2 in np.linspace(0.0, 2 * math.pi, points)])
    return float(eig.min()), float(eig.max())


def inertia_ratio(th_i: Theta, th_j: Theta, points: int = 3601) -> float:
    """max over q2 of the largest eigenvalue of M_i^-1 M_j: how much V_j = 1/2 q'^T M_j q' can exceed
    V_i at one state, the sharper mu of the dwell time (2-48) from the two Lyapunov functions' inertia
    terms (estimated on a grid of q2; M depends on q2 only)."""
    best = 0.0
    for q2 in np.linspace(0.0, 2 * math.pi, points):
        best = max(best, float(np.max(np.linalg.eigvals(np.linalg.solve(inertia(q2, th_i), inertia(q2, th_j))).real)))
    return best


def lyapunov(e: np.ndarray, edot: np.ndarray, y: np.ndarray, a: float, th: Theta, q2: float) -> float:
    """V_i of (2-33): sum ln cosh e_j + 1/2 eta^T M_i eta + 1/2 sum y_j^2 / (a - y_j^2), with
    eta = e' + Tanh(e) + a y (2-22)."""
    eta = edot + np.tanh(e) + a * y
    return float(np.sum(np.log(np.cosh(e))) + 0.5 * eta @ inertia(q2, th) @ eta + 0.5 * np.sum(y * y / (a - y * y)))


class ArmPlant:
    """The switched arm as the run's plant. Agent 1 (the arm's node) gives the torque; agent 2's input
    is ignored. states(): agent 1 -> q (what the sensor reads), agent 2 -> the torque applied over the
    last sample. At every sample it measures e = q_d - q and V of (2-33), the latter with a shadow of
    the controller's filter run on the true q (the controller's own filter under a perfect network)."""

    def __init__(self, dt: float, q0: np.ndarray, qdot0: np.ndarray, thetas: tuple[Theta, ...], sigma: Callable[[int], int],
                 substeps: int, desired: Callable[[float], tuple[np.ndarray, np.ndarray, np.ndarray]], shadow: Any, a: float,
                 transient_s: float, every: int, n_samples: int,
                 disturbance: Callable[[float], np.ndarray] | None = None) -> None:
        self._desired = desired
        self.dt, self.thetas, self.sigma, self.substeps = dt, thetas, sigma, substeps
        self.f = [dynamics(th, disturbance) for th in thetas]  # tau_d enters every subsystem alike
        self.x = np.concatenate([np.asarray(q0, dtype=float), np.asarray(qdot0, dtype=float)])
        self.tau = np.zeros(2)
        self.input_size = 2
        self.followers = frozenset({1, 2})
        self.shadow, self.a = shadow, a
        self.left_d: dict[str, Any] | None = None  # when the shadow's y first left D of (2-28), |y_j| < a / sqrt(n)
        self.transient = round(transient_s / dt)
        self.every, self.n_samples = every, n_samples
        self.sample = 0
        self.max_abs = np.zeros(2)  # max |e_j| after the transient
        self.sq, self.counted = 0.0, 0
        self.V: list[tuple[float, float]] = []  # (t, V) at every `every` samples
        self.peak_tau = np.zeros(2)  # max |tau_j| applied, at every sample (the trace keeps every `every`-th)
        self.peak_tau_at = np.zeros(2, dtype=np.int64)
        self.peak_tau_value = np.zeros(2)
        self.peak_e = np.zeros(2)  # max |e_j| over the whole run, at every sample
        self.peak_e_at = np.zeros(2, dtype=np.int64)
        self.peak_e_value = np.zeros(2)
        self.jumps: list[dict[str, float]] = []
        self._measure()

    def states(self) -> dict[int, np.ndarray]:
        return {1: self.x[:2].copy(), 2: self.tau.copy()}

    def _v(self, th: Theta) -> float:
        t = self.sample * self.dt
        qd, vd, _ = self._desired(t)
        e, edot = qd - self.x[:2], vd - self.x[2:]
        return lyapunov(e, edot, self.shadow.y(e), self.a, th, float(self.x[1]))

    def _measure(self) -> None:
        k = self.sample
        e = self._desired(k * self.dt)[0] - self.x[:2]
        if self.left_d is None:
            y = self.shadow.y(e)
            if np.any(np.abs(y) >= self.a / math.sqrt(len(y))):  # Theorem 2.1 holds in D only
                self.left_d = {"t": k * self.dt, "y": y.tolist(), "bound": self.a / math.sqrt(len(y))}
        if k >= self.transient:
            self.max_abs = np.maximum(self.max_abs, np.abs(e))
            self.sq += float(e @ e)
            self.counted += 1
        active = self.sigma(min(k, self.n_samples - 1))  # the last state ends the last sample: no switch acts after it
        if k % self.every == 0 or k == self.n_samples:
            self.V.append((k * self.dt, self._v(self.thetas[active])))
        if 0 < k < self.n_samples and active != self.sigma(k - 1):
            before, after = self._v(self.thetas[self.sigma(k - 1)]), self._v(self.thetas[self.sigma(k)])
            self.jumps.append({"t": k * self.dt, "before": before, "after": after, "ratio": after / before if before > 0 else 1.0})

    def step(self, inputs: Mapping[int, np.ndarray]) -> None:
        t = self.sample * self.dt
        e = self._desired(t)[0] - self.x[:2]
        self._move(inputs)
        self._peaks(self.tau, self.peak_tau, self.peak_tau_at, self.peak_tau_value)
        self._peaks(e, self.peak_e, self.peak_e_at, self.peak_e_value)
        self.shadow.step(t, e, self.dt)
        self._measure()

    def _move(self, inputs: Mapping[int, np.ndarray]) -> None:
        """x over one sample (2-1), the torque of agent 1 held, the parameters of the active subsystem."""
        if 1 not in inputs:
            raise ValueError(f"plant at sample {self.sample}: no torque from the arm's node (agent 1)")
        self.tau = np.asarray(inputs[1], dtype=float).reshape(2)
        self.x = rk4_step(self.f[self.sigma(self.sample)], self.sample * self.dt, self.x, self.tau, self.dt, self.substeps)
        self.sample += 1
        if not np.all(np.isfinite(self.x)):
            raise ValueError(f"the arm's state left the floating-point range at t = {self.sample * self.dt:g} s")

    def _peaks(self, v: np.ndarray, peak: np.ndarray, at: np.ndarray, value: np.ndarray) -> None:
        higher = np.abs(v) > peak
        if higher.any():
            peak[higher], at[higher], value[higher] = np.abs(v[higher]), self.sample, v[higher]

    def _peak_json(self, value: np.ndarray, at: np.ndarray) -> list[dict[str, float]]:
        return [{"axis": j + 1, "value": float(value[j]), "t": float(at[j] * self.dt)} for j in range(2)]

    def checks(self) -> dict[str, Any]:
        rms = math.sqrt(self.sq / self.counted) if self.counted else None
        worst = max((j["ratio"] for j in self.jumps), default=None)
        after = self.transient * self.dt
        summary = [f"after t = {after:g} s: max |e1| {self.max_abs[0]:.4g}, max |e2| {self.max_abs[1]:.4g} rad, "
                   f"RMS ||e|| {rms:.4g} rad" if rms is not None else f"the run ended before t = {after:g} s (no ultimate bound)"]
        if self.left_d is not None:
            summary.append(f"y left D of (2-28) (|y_j| < a / sqrt(n) = {self.left_d['bound']:.4g}) at t = {self.left_d['t']:.4g} s: "
                           "Theorem 2.1 covers the run only inside D")
        if worst is not None:
            summary.append(f"{len(self.jumps)} switches; V jumps by at most {worst:.4g}x (bounded by mu = lambda_max(M_i^-1 M_j) <= 2.05)")
        return {"transient_s": after, "max_abs_error": self.max_abs.tolist() if self.counted else None,
                "ultimate_bound": float(np.max(self.max_abs)) if self.counted else None, "rms_error": rms,
                "lyapunov": {"t": [t for t, _ in self.V], "V": [v for _, v in self.V]}, "jumps": self.jumps,
                "peaks": {"tau": self._peak_json(self.peak_tau_value, self.peak_tau_at),  # every sample, not only the recorded ones
                          "error": self._peak_json(self.peak_e_value, self.peak_e_at)},
                "left_D": self.left_d, "violations": [], "summary": summary}


class ArmReplica(ArmPlant):
    """The event clock's replica of the arm's node (agent 1, runtime/event_clock.py): the plant's own
    step of x (2-1) under the torque the node applies, without what the plant measures on the way (the
    tracking error, V of (2-33) on its shadow filter: none of it feeds back into x). So the node run
    ahead on it senses q as the plant has it, bit for bit, and the plant checks it at every event.
    Its step replaces x and tau, never writes into them (`immutable_arrays`)."""

    immutable_arrays = True

    def step(self, inputs: Mapping[int, np.ndarray]) -> None:
        self._move(inputs)

    def state(self, agent: int) -> np.ndarray:
        if agent != 1:
            raise ValueError(f"the arm's replica holds the arm's node (agent 1), not agent {agent}")
        return self.x[:2].copy()

    def shared_parts(self) -> tuple[Any, ...]:
        """What never changes (the subsystems' right-hand sides, the switching signal): a saved copy shares it."""
        return (self.f, self.sigma, self.thetas, self._desired, self.shadow)


class ControllerSeat:
    """The event clock's replica for the controller (agent 2): the plant integrates nothing of its own
    (its input is ignored) and the controller reads nothing from it; what it senses, q, comes over the
    network. The plant's state of agent 2 is the torque the arm applies, which agent 1 sets, so this
    replica predicts no state (`predicts_state = False`) and the plant checks none for agent 2."""

    predicts_state = False
    immutable_arrays = True

    def __init__(self, tau: np.ndarray) -> None:
        self._tau = np.array(tau, dtype=float).reshape(2)

    def step(self, inputs: Mapping[int, np.ndarray]) -> None:
        pass

    def state(self, agent: int) -> np.ndarray:
        if agent != 2:
            raise ValueError(f"the controller's seat holds agent 2, not agent {agent}")
        return self._tau
