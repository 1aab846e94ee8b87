"""Who may sense whom, for the event clock with agents that sense each other onboard within a radius
(contracts/capabilities.py `SensesNearby`: formation_stopgo's collision terms, Assumption 3.5).

Netem sees every broadcast. Between two of its broadcasts an agent's true state stays within `slack`
of the state it broadcast last (publish = "moved": its threshold), so two agents whose last broadcast
states are more than radius + 2 slack apart are more than `radius` apart at every sample until one of
them broadcasts again, and neither senses the other: each can be run ahead on its own, the other
given as NaN. Agents closer than that may sense each other at the very next sample: they run in step,
sample by sample, and netem hands each the other's true state (runtime/event_clock.py).

    near = Nearness(proximity, ids, size)
    near.broadcast(broadcasts)      # a round's, in the order they are routed
    near.partners()                 # {agent: the agents it may sense now}, only agents that have any

Pure: no I/O, no clock.
"""
from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np
from etswarm.contracts.capabilities import Proximity
from etswarm.contracts.messages import Broadcast
from etswarm.contracts.rows import Index
from etswarm.contracts.topology import AgentId

MARGIN = 1e-6  # relative: the model's own distance (e.g. np.hypot) may round the other way at the boundary


class Nearness:
    def __init__(self, proximity: Proximity, agents: Sequence[AgentId], size: int | None) -> None:
        if not (proximity.radius >= 0 and proximity.slack >= 0):
            raise ValueError(f"proximity: radius and slack >= 0, not {proximity.radius!r} and {proximity.slack!r}")
        if size is None:
            raise ValueError("proximity: the agents' states of one size (the model's state_size), not None")
        self.reach = (proximity.radius + 2.0 * proximity.slack) * (1.0 + MARGIN)
        self.ids = tuple(sorted(agents))
        self.row = Index(self.ids)
        self.last = np.full((len(self.ids), size), np.nan)  # each agent's last broadcast state (NaN: none yet)
        self._partners: dict[AgentId, tuple[AgentId, ...]] | None = None

    def broadcast(self, broadcasts: Iterable[Broadcast]) -> None:
        for b in broadcasts:
            r = self.row.get(b.sender)
            if r is not None:
                self.last[r] = b.state
                self._partners = None

    def partners(self) -> dict[AgentId, tuple[AgentId, ...]]:
        """Every agent that may be within the radius of another at this sample, with those others: any two
        whose last broadcast states are within radius + 2 slack, and an agent not heard from yet with
        everyone. Changes only with a broadcast."""
        if self._partners is None:
            diff = self.last[:, None, :] - self.last[None, :, :]
            with np.errstate(invalid="ignore"):
                d = np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))
            close = ~(d > self.reach)  # (a NaN distance, an agent not heard from yet or a diverged state: close to all)
            np.fill_diagonal(close, False)
            self._partners = {self.ids[a]: tuple(self.ids[b] for b in np.flatnonzero(close[a])) for a in np.flatnonzero(close.any(axis=1))}
        return self._partners
