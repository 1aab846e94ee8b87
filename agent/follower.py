"""The follower agent of chapters 4 and 5: a bank of model-based estimates, a trigger, a controller.

One sample (docs/semantics.md) is driven from outside in three calls, so that the in-process engine and a Zenoh
process shell run the same object:

    out = agent.sense(k, x_i, leader_states, neighbours)   # steps 2-4: propagate, switch, trigger
    agent.receive(delivery) for each delivery due at k     # step 5
    u = agent.control()                                    # step 6: u_i = K z_hat_i

The object does no I/O and reads no clock.
"""
from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
from etswarm.agent.publishing import Newest, consecutive, due_now
from etswarm.agent.triggers import TriggerRule
from etswarm.contracts.messages import Broadcast, Delivery
from etswarm.contracts.topology import AgentId
from scipy.linalg import expm


class Propagator:
    """expm(A d dt) for the model-based estimates (4-9)/(4-46)/(5-8), cached per delay d in samples."""

    def __init__(self, A: np.ndarray, dt: float) -> None:
        self.A = np.asarray(A, dtype=float)
        self.dt = dt
        self._cache: dict[int, np.ndarray] = {1: expm(self.A * dt)}

    def __call__(self, samples: int) -> np.ndarray:
        phi = self._cache.get(samples)
        if phi is None:
            phi = self._cache[samples] = expm(self.A * (samples * self.dt))
        return phi


class FollowerAgent:
    """Follower i: estimates x_hat_j of itself and its neighbours, reset only by broadcasts."""

    immutable_arrays = True  # it replaces its arrays, never writes into one: a snapshot may share them (agent/lookahead.py)

    def __init__(self, agent_id: AgentId, K: np.ndarray, rule: TriggerRule, propagator: Propagator,
                 heartbeat: int | None = None) -> None:
        self.id = agent_id
        self.K = np.asarray(K, dtype=float)
        self.rule = rule
        self._fires_vec = getattr(rule, "fires_vec", None)
        self.phi = propagator
        self.estimates: dict[AgentId, np.ndarray] = {}
        self.neighbours: frozenset[AgentId] | None = None  # None until sample 0
        self.leader_states: dict[AgentId, np.ndarray] = {}
        self.state: np.ndarray | None = None
        self.sample = -1
        self._seq = 0
        self._newest = Newest()  # newest applied seq per sender
        self.stale = 0  # deliveries ignored: from a non-neighbour, or older than one already applied
        self.heartbeat = heartbeat  # samples without a broadcast before a heartbeat re-broadcast (None: off)
        self.last_broadcast = 0
        self.last_error_norm = 0.0
        self.last_z_norm = 0.0
        self._z: np.ndarray | None = None  # z_hat of this sample while no estimate changed since sense computed it
        self._order: tuple[frozenset[AgentId] | None, tuple[AgentId, ...]] = (None, ())  # (neighbours, sorted)

    # -- steps 2 to 4 --------------------------------------------------------------------------
    def sense(self, sample: int, state: np.ndarray, leader_states: Mapping[AgentId, np.ndarray],
              neighbours: frozenset[AgentId], *, allow_gap: bool = False) -> list[Broadcast]:
        """Sense x_i(t_k) and the leaders it is fed; return the broadcasts it sends at t_k.

        Samples are consecutive (docs/semantics.md). `allow_gap` (wall clock only) lets an agent that fell behind
        jump to the newest sample, propagating its estimates over the samples it skipped."""
        gap = consecutive(self.id, sample, self.sample, allow_gap)
        self.sample = sample
        self.state = np.array(state, dtype=float)
        self.leader_states = {leader: np.asarray(x, dtype=float) for leader, x in leader_states.items()}
        if self.neighbours is None:  # t = 0: every follower broadcasts its initial state
            self.neighbours = neighbours
            return [self._broadcast("initial")]
        phi = self.phi(gap)
        for j, x_hat in self.estimates.items():  # step 2
            self.estimates[j] = phi @ x_hat
        out: list[Broadcast] = []
        if neighbours is not self.neighbours and neighbours != self.neighbours:  # step 3: the topology switched for this agent
            gained = neighbours - self.neighbours
            for lost in self.neighbours - neighbours:
                self.estimates.pop(lost, None)
                self._newest.forget(lost)
            self.neighbours = neighbours
            if gained:
                out.append(self._broadcast("switch"))
        error = self.estimates[self.id] - self.state  # e_i = x_hat_i - x_i (4-11)
        self.last_error_norm = math.sqrt(float(error @ error))
        z = self._z = self.z_hat()
        self.last_z_norm = math.sqrt(float(z @ z))
        if not out and self._fires(sample, error, z):  # step 4
            out.append(self._broadcast("trigger"))
        if not out and self.heartbeat and sample - self.last_broadcast >= self.heartbeat:
            out.append(self._broadcast("heartbeat"))  # refreshes neighbours whose copy a lost message left stale
        return out

    def _fires(self, sample: int, error: np.ndarray, z: np.ndarray) -> bool:
        if self._fires_vec is not None:  # a rule that works on the vectors (self_triggered)
            return bool(self._fires_vec(sample, error, z, self.state))
        return self.rule.fires(sample, sample * self.phi.dt, self.last_error_norm, self.last_z_norm)

    def _broadcast(self, kind: str) -> Broadcast:
        assert self.state is not None
        self.estimates[self.id] = self.state.copy()
        self._z = None
        self.last_broadcast = self.sample
        message = Broadcast(self.id, self.sample, self._seq, kind, self.state.copy())
        self._seq += 1
        return message

    # -- step 5 --------------------------------------------------------------------------------
    def receive(self, delivery: Delivery) -> bool:
        """Apply a neighbour's broadcast: x_hat_j = expm(A d dt) x_j(t_s) (4-10). False when stale."""
        b = delivery.broadcast
        due_now(self.id, delivery, self.sample)
        if self.neighbours is None or b.sender not in self.neighbours or not self._newest.admit(b.sender, b.seq):
            self.stale += 1
            return False
        self._z = None
        self.estimates[b.sender] = b.state.copy() if delivery.delay == 0 else self.phi(delivery.delay) @ b.state
        return True

    # -- step 6 --------------------------------------------------------------------------------
    def z_hat(self) -> np.ndarray:
        """(4-8)/(4-44)/(5-5): sum_j (x_hat_j - x_hat_i) + sum_l (x_l - x_hat_i), ascending ids.

        A neighbour whose first broadcast has not arrived yet (only under network delay) is left out.
        """
        own = self.estimates[self.id]
        z = np.zeros_like(own)
        assert self.neighbours is not None
        if self._order[0] is not self.neighbours:  # sorted once per neighbour set, not per sample
            self._order = (self.neighbours, tuple(sorted(self.neighbours)))
        for j in self._order[1]:
            x_hat = self.estimates.get(j)
            if x_hat is not None:
                z = z + (x_hat - own)
        for leader in sorted(self.leader_states):
            z = z + (self.leader_states[leader] - own)
        return z

    def control(self) -> np.ndarray:
        """u_i = K z_hat_i (4-7), (4-43), (5-4); the z_hat of steps 2-4 when step 5 changed no estimate."""
        return self.K @ (self._z if self._z is not None else self.z_hat())
