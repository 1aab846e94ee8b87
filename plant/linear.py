"""Linear agents x' = A x + B u (4-1), (4-2), (5-1), (5-2), integrated exactly under zero-order hold.

The plant is pure: `step(inputs)` advances every agent from t_k to t_{k+1} with u_i held constant
(docs/semantics.md, step 1); leaders have u = 0. The discretisation is expm([[A, B], [0, 0]] dt), which is what
scipy.signal.cont2discrete(method="zoh") computes (tests/test_plant.py checks they agree); importing
scipy.signal costs 0.66 s of start-up in every plant process, scipy.linalg.expm does not. The states
are one array, a row per agent, stepped by apply_rows (contracts/sampling.py): each row's arithmetic is
the same whichever agents the plant holds, so the event clock's replica of one agent
(LinearConsensus.local_plant) computes the plant's bits.
"""
from __future__ import annotations

from collections.abc import Iterable, Mapping

import numpy as np
from etswarm.contracts.rows import Index, Rows, take_rows
from etswarm.contracts.sampling import apply_rows, zoh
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
        self.ids = tuple(sorted(initial))
        self.row = Index(self.ids)
        self._follower_ids = tuple(i for i in self.ids if i in self.followers)
        _, _, self._follower_rows = self.row.selection(self._follower_ids)  # a slice when consecutive: one add in place
        self._X = np.array([np.asarray(initial[i], dtype=float) for i in self.ids], dtype=float).reshape(len(self.ids), A.shape[0])
        self._X.flags.writeable = False
        self.sample = 0

    def shared_parts(self) -> tuple[np.ndarray, ...]:
        """The discretised matrices: a saved copy (agent/lookahead.py) shares them."""
        return (self.Ad, self.Bd)

    def states(self) -> Rows:
        """x(t_k) of every agent: the plant's own matrix, read-only (every step makes a new one)."""
        return Rows(self.ids, self._X, self.row)

    def state(self, agent: AgentId) -> np.ndarray:
        return self._X[self.row[agent]].copy()

    def step(self, inputs: Mapping[AgentId, np.ndarray]) -> None:
        """Hold every follower's u_i(t_k) over [t_k, t_k + dt) and integrate exactly."""
        if not (isinstance(inputs, Rows) and inputs.ids == self._follower_ids):
            require_inputs(self.followers, inputs, self.sample)
        X = apply_rows(self._X, self.Ad)
        if self._follower_ids:
            if isinstance(inputs, Rows) and inputs.matrix.shape[1] == self.m:
                U = take_rows(inputs, self._follower_ids)
            else:
                U = np.array([np.asarray(inputs[i], dtype=float).reshape(self.m) for i in self._follower_ids])
            X[self._follower_rows] += apply_rows(U, self.Bd)
        X.flags.writeable = False
        self._X = X
        self.sample += 1
