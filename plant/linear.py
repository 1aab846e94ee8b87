"""Linear agents x' = A x + B u (4-1), (4-2), (5-1), (5-2), integrated exactly under zero-order hold.

The plant is pure: `step(inputs)` advances every agent from t_k to t_{k+1} with u_i held constant
(docs/semantics.md, step 1); leaders have u = 0. The discretisation is expm([[A, B], [0, 0]] dt), which is what
scipy.signal.cont2discrete(method="zoh") computes (tests/test_plant.py checks they agree); importing
scipy.signal costs 0.66 s of start-up in every plant process, scipy.linalg.expm does not.
"""
from __future__ import annotations

from collections.abc import Iterable, Mapping

import numpy as np
from etswarm.contracts.sampling import zoh
from etswarm.contracts.topology import AgentId
from etswarm.plant.inputs import require_inputs


class LinearPlant:
    immutable_arrays = True  # every step replaces the states: a snapshot may share them (agent/lookahead.py)

    def __init__(self, A: np.ndarray, B: np.ndarray, dt: float, initial: Mapping[AgentId, np.ndarray],
                 followers: Iterable[AgentId]) -> None:
        self.Ad, self.Bd = zoh(A, B, dt)
        m = B.shape[1]
        self.m = m
        self.input_size = m
        self.followers = frozenset(followers)
        self._states = {i: np.array(x, dtype=float) for i, x in sorted(initial.items())}
        self.sample = 0

    def states(self) -> dict[AgentId, np.ndarray]:
        """x(t_k) of every agent (copies)."""
        return {i: x.copy() for i, x in self._states.items()}

    def state(self, agent: AgentId) -> np.ndarray:
        return self._states[agent].copy()

    def step(self, inputs: Mapping[AgentId, np.ndarray]) -> None:
        """Hold every follower's u_i(t_k) over [t_k, t_k + dt) and integrate exactly."""
        require_inputs(self.followers, inputs, self.sample)
        for i, x in self._states.items():
            if i in self.followers:
                u = np.asarray(inputs[i], dtype=float).reshape(self.m)
                self._states[i] = self.Ad @ x + self.Bd @ u
            else:
                self._states[i] = self.Ad @ x
        self.sample += 1
