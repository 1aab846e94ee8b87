"""Integrators for a model's plant over one sample with the inputs held (zero-order hold).

Linear dynamics have their exact step (plant/linear.py: expm of the augmented [A B; 0 0]). For
nonlinear ones, x' = f(t, x, u) with u held over [t, t + dt):
- `rk4_step`: classical fixed-step Runge-Kutta, `substeps` steps of dt / substeps; deterministic, the
  same floating-point operations in every engine, global error O((dt / substeps)^4);
- `ivp_step`: SciPy's `solve_ivp` (RK45 by default) with the tolerances given, for stiff or fast
  dynamics; also deterministic for one platform and SciPy version.
`NonlinearPlant` is a model's Plant (contracts/model.py) built on either.
"""
from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping

import numpy as np
from etswarm.contracts.topology import AgentId
from etswarm.plant.inputs import require_inputs

Dynamics = Callable[[float, np.ndarray, np.ndarray], np.ndarray]  # f(t, x, u) -> x'


def rk4_step(f: Dynamics, t: float, x: np.ndarray, u: np.ndarray, dt: float, substeps: int = 1) -> np.ndarray:
    """x(t + dt) by `substeps` classical RK4 steps of x' = f(t, x, u), u held."""
    if substeps < 1:
        raise ValueError(f"substeps {substeps}: expected an integer >= 1")
    h = dt / substeps
    for k in range(substeps):
        s = t + k * h
        k1 = f(s, x, u)
        k2 = f(s + h / 2, x + h / 2 * k1, u)
        k3 = f(s + h / 2, x + h / 2 * k2, u)
        k4 = f(s + h, x + h * k3, u)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def ivp_step(f: Dynamics, t: float, x: np.ndarray, u: np.ndarray, dt: float, *, method: str = "RK45",
             rtol: float = 1e-9, atol: float = 1e-12) -> np.ndarray:
    """x(t + dt) by scipy.integrate.solve_ivp of x' = f(t, x, u), u held; RuntimeError if it fails."""
    from scipy.integrate import solve_ivp

    sol = solve_ivp(lambda s, y: f(s, y, u), (t, t + dt), x, method=method, rtol=rtol, atol=atol)
    if not sol.success:
        raise RuntimeError(f"solve_ivp ({method}) from t = {t:g} over {dt:g} s: {sol.message}")
    return np.asarray(sol.y[:, -1], dtype=float)


class NonlinearPlant:
    """Every agent's x' = f(t, x, u) (leaders: u = 0), stepped by `rk4_step` or `ivp_step`."""

    def __init__(self, f: Dynamics, dt: float, initial: Mapping[AgentId, np.ndarray], followers: Iterable[AgentId],
                 input_size: int, *, integrator: str = "rk4", substeps: int = 10) -> None:
        if integrator not in ("rk4", "ivp"):
            raise ValueError(f"integrator {integrator!r}: expected 'rk4' or 'ivp'")
        self.f, self.dt, self.input_size = f, dt, input_size
        self.integrator, self.substeps = integrator, substeps
        self.followers = frozenset(followers)
        self._states = {i: np.array(x, dtype=float) for i, x in sorted(initial.items())}
        self.sample = 0

    def states(self) -> dict[AgentId, np.ndarray]:
        return {i: x.copy() for i, x in self._states.items()}

    def step(self, inputs: Mapping[AgentId, np.ndarray]) -> None:
        require_inputs(self.followers, inputs, self.sample)
        t = self.sample * self.dt
        zero = np.zeros(self.input_size)
        for i, x in self._states.items():
            u = np.asarray(inputs[i], dtype=float).reshape(self.input_size) if i in self.followers else zero
            if self.integrator == "rk4":
                self._states[i] = rk4_step(self.f, t, x, u, self.dt, self.substeps)
            else:
                self._states[i] = ivp_step(self.f, t, x, u, self.dt)
        self.sample += 1
