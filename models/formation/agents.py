"""The formation agent of chapter 3: Stop-Go navigation (3-9) on what it senses of its formation neighbours.

Per sample (docs/semantics.md), agent i:
- `sense`: takes its true position q_i(t_k) and, from the plant, the true positions of the other agents
  (onboard proximity sensing: only those within delta_1 enter its collision terms, Assumption 3.5); it
  publishes its position as a sensing message, at every sample (`publish = "every_sample"`, the
  dissertation's setting) or only when it has moved more than `threshold` since its last publication
  (`publish = "moved"`, beyond the dissertation), and in any case after `heartbeat` samples of silence;
- `receive`: a neighbour's position reaches it over the (j, i) link (netem's up/down process); it is
  refused, and counted as a "range" drop of that link, when d_ij >= R_s (the link fails out of range);
- `control`: u_i = -Gamma grad phi_i (3-9), (3-10) while it senses every formation neighbour, else 0.
  "Senses j" means that j is within delta_1 (sensed onboard, Assumption 3.5: its true position is used)
  or that a position of j arrived at most `hold` samples ago (hold = 0: at this sample); with
  `publish = "moved"` a silent neighbour's last position is held, so hold must cover the heartbeat.
No I/O, no clock.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
from etswarm.agent.publishing import Newest, Publisher, consecutive, due_now
from etswarm.contracts.messages import Broadcast, Delivery
from etswarm.contracts.topology import AgentId
from etswarm.models.formation.navigation import NavigationGains, navigation

PUBLISH = ("every_sample", "moved")


class StopGoAgent:
    def __init__(self, agent_id: AgentId, offsets: Mapping[AgentId, Sequence[float]], obstacles: Sequence[Sequence[float]],
                 gains: NavigationGains, *, publish: str = "every_sample", threshold: float = 0.0, heartbeat: int = 0,
                 hold: int = 0) -> None:
        if publish not in PUBLISH:
            raise ValueError(f"publish {publish!r}: expected one of {', '.join(PUBLISH)}")
        self.id = agent_id
        self.offsets = {j: np.asarray(c, dtype=float) for j, c in sorted(offsets.items())}  # c_ij = q_i* - q_j*
        self.obstacles = [np.asarray(o, dtype=float) for o in obstacles]
        self._obstacle_xy = [tuple(o.tolist()) for o in self.obstacles]
        self.g = gains
        self.hold = hold
        self.sample = -1
        self.q = np.zeros(2)
        self.near: list[np.ndarray] = []  # agents and obstacles within delta_1 at this sample
        self.close: dict[AgentId, np.ndarray] = {}  # formation neighbours within delta_1: always sensed
        self.heard: dict[AgentId, tuple[np.ndarray, int]] = {}  # neighbour -> (position, sample it arrived)
        self.neighbours: frozenset[AgentId] = frozenset()
        self.publisher = Publisher(agent_id, threshold, heartbeat, lambda a, b: math.hypot(*(a - b).tolist()),
                                   every=publish == "every_sample")
        self._newest = Newest()
        self.stale = 0
        self.out_of_range: dict[AgentId, int] = {}
        self.moving = False  # in V_f (3-9) at this sample
        self.moving_samples = 0  # samples in V_f
        self._counted = -1

    def sense(self, sample: int, state: np.ndarray, leader_states: Mapping[AgentId, np.ndarray],
              neighbours: frozenset[AgentId], *, allow_gap: bool = False) -> list[Broadcast]:
        consecutive(self.id, sample, self.sample, allow_gap)
        self.sample = sample
        self.q = np.array(state, dtype=float)
        self.neighbours = neighbours
        qx, qy = self.q.tolist()
        r = self.g.delta_1
        close = {}
        for j, x in sorted(leader_states.items()):
            xj, yj = x.tolist()
            if math.hypot(qx - xj, qy - yj) <= r:
                close[j] = np.array(x, dtype=float)
        self.near = [*close.values(), *(p for p, (px, py) in zip(self.obstacles, self._obstacle_xy, strict=True)
                                        if math.hypot(qx - px, qy - py) <= r)]
        self.close = {j: x for j, x in close.items() if j in self.offsets}  # neighbours sensed onboard (Assumption 3.5)
        return self.publisher.publish(sample, self.q)

    def receive(self, delivery: Delivery) -> bool:
        b = delivery.broadcast
        due_now(self.id, delivery, self.sample)
        if b.sender not in self.offsets or not self._newest.admit(b.sender, b.seq):
            self.stale += 1
            return False
        if math.hypot(*(self.q - b.state).tolist()) >= self.g.R_s:  # the link fails while d_ij >= R_s
            self.out_of_range[b.sender] = self.out_of_range.get(b.sender, 0) + 1
            return False
        self.heard[b.sender] = (b.state.copy(), self.sample)
        return True

    def senses_all(self) -> bool:
        """i in V_f: every formation neighbour within delta_1, or a position of it arrived within `hold` samples."""
        return all(j in self.close or (j in self.heard and self.sample - self.heard[j][1] <= self.hold) for j in self.offsets)

    def control(self) -> np.ndarray:
        """(3-9): -Gamma grad phi_i in V_f, 0 in V_u."""
        self.moving = self.senses_all()
        if not self.moving:
            return np.zeros(2)
        if self._counted != self.sample:  # control() may be asked twice a sample (a provisional input first)
            self._counted = self.sample
            self.moving_samples += 1
        formation = {j: (self.close[j] if j in self.close else self.heard[j][0], c) for j, c in self.offsets.items()}
        return -self.g.Gamma * navigation(self.q, formation, self.near, self.g).gradient

    def link_drops(self) -> dict[AgentId, dict[str, int]]:
        return {j: {"range": n} for j, n in sorted(self.out_of_range.items())}
