"""What the agents share: the checks of one sample's calls (docs/semantics.md) and a publisher that
sends a value when it changed by more than a threshold since the last one sent, or after a heartbeat.
Pure: no I/O, no clock."""
from __future__ import annotations

from collections.abc import Callable

import numpy as np
from etswarm.contracts.messages import Broadcast, Delivery
from etswarm.contracts.topology import AgentId


def consecutive(agent: AgentId, sample: int, last: int, allow_gap: bool) -> int:
    """The samples since the last one sensed; ValueError unless consecutive (a gap only on the wall clock)."""
    gap = sample - last
    if gap != 1 and not (allow_gap and gap > 1):
        raise ValueError(f"agent {agent}: sample {sample} after sample {last}; samples must be consecutive")
    return gap


def due_now(agent: AgentId, delivery: Delivery, sample: int) -> None:
    if delivery.due != sample:
        raise ValueError(f"agent {agent}: delivery due at sample {delivery.due} applied at sample {sample}")


class Newest:
    """The newest sequence number applied per sender: a copy (netem's duplicate) or an older message
    that overtook nothing is refused."""

    def __init__(self) -> None:
        self._seen: dict[AgentId, int] = {}

    def admit(self, sender: AgentId, seq: int) -> bool:
        if self._seen.get(sender, -1) >= seq:
            return False
        self._seen[sender] = seq
        return True

    def forget(self, sender: AgentId) -> None:
        self._seen.pop(sender, None)


class Publisher:
    """Sends `value` as a Broadcast: "initial" the first time, "trigger" when distance(value, last sent)
    exceeds `threshold` (always when `every` is set), "heartbeat" after `heartbeat` silent samples."""

    def __init__(self, agent: AgentId, threshold: float, heartbeat: int, distance: Callable[[np.ndarray, np.ndarray], float],
                 every: bool = False) -> None:
        self.agent, self.threshold, self.heartbeat, self.distance, self.every = agent, threshold, heartbeat, distance, every
        self.last_sent: np.ndarray | None = None
        self.last_broadcast = 0
        self._seq = 0

    def publish(self, sample: int, value: np.ndarray) -> list[Broadcast]:
        if self.last_sent is None:
            return [self._send(sample, value, "initial")]
        if self.every or self.distance(value, self.last_sent) > self.threshold:
            return [self._send(sample, value, "trigger")]
        if self.heartbeat and sample - self.last_broadcast >= self.heartbeat:
            return [self._send(sample, value, "heartbeat")]
        return []

    def _send(self, sample: int, value: np.ndarray, kind: str) -> Broadcast:
        self.last_sent = value.copy()
        self.last_broadcast = sample
        b = Broadcast(self.agent, sample, self._seq, kind, value.copy())
        self._seq += 1
        return b
