"""The inter-agent message types every role speaks (pure data; wire encoding in contracts/wire.py)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from etswarm.contracts.topology import AgentId

KINDS = ("initial", "trigger", "switch", "heartbeat")


@dataclass(frozen=True)
class Broadcast:
    """Agent `sender` sends its true state x_i(t_k) to all its current neighbours (SPEC 2, steps 3-4)."""

    sender: AgentId
    sample: int
    seq: int  # per-sender sequence number, from 0
    kind: str  # "initial" (t = 0), "trigger" (4-20 fired), "switch" (gained a neighbour), "heartbeat" (mitigation)
    state: np.ndarray


@dataclass(frozen=True)
class Delivery:
    """A broadcast that the network emulation hands to one receiver, to apply at sample `due`."""

    receiver: AgentId
    due: int
    broadcast: Broadcast

    @property
    def delay(self) -> int:
        return self.due - self.broadcast.sample
