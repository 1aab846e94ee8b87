"""Agent banks: the agents one host holds, computed together, one call per sample for all of them.

A bank is driven once per sample in three calls (docs/semantics.md), whatever the number of agents:

    out = bank.sense(k, states, fed, wiring)   # steps 2-4 of every agent: the broadcasts they send at t_k
    bank.receive(deliveries)                    # step 5, in (receiver, sender, seq) order
    u = bank.control()                          # step 6: u_i(t_k) of every agent (or of `only` these)

A model that computes its agents as arrays (the linear model's FollowerBank, models/consensus/bank.py) gives
its bank; a model written as one object per agent (examples/kuramoto) is driven through ObjectBank,
the adapter that loops over them. BankAgent is the other direction: a bank of one agent seen as one
agent, which the event clock runs ahead of the plant (agent/lookahead.py). Banks do no I/O and read
no clock.
"""
from __future__ import annotations

from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np
from etswarm.contracts.messages import Broadcast, Delivery
from etswarm.contracts.topology import AgentId


@dataclass(frozen=True)
class Wiring:
    """Who feeds and who neighbours each agent of a bank at a sample, in the bank's id order. `key`
    names it: two samples with one key have one wiring (the host uses the graph's name), so a bank
    rebuilds what it derives from the wiring only when the key changes."""

    key: Any
    fed: tuple[tuple[AgentId, ...], ...]  # per agent: the agents whose true states it is fed, ascending
    neighbours: tuple[frozenset[AgentId], ...]  # per agent: its neighbours in the graph


class AgentBank(Protocol):
    ids: tuple[AgentId, ...]  # its agents, ascending

    def sense(self, sample: int, states: Mapping[AgentId, np.ndarray], fed: Mapping[AgentId, np.ndarray], wiring: Wiring,
              *, allow_gap: bool = False) -> Sequence[Broadcast]:
        """Steps 2-4 of every agent on x_i(t_k) (`states`) and the states it is fed (`fed`, by id):
        the broadcasts they send at t_k, in ascending sender order (a list, or BroadcastColumns:
        contracts/columns.py). Samples are consecutive (a gap only
        with `allow_gap`, the wall clock)."""
        ...

    def receive(self, deliveries: Sequence[Delivery]) -> int:
        """Step 5: apply deliveries due now, in the order given (a list, or DeliveryColumns); returns how many were applied (the
        others were stale)."""
        ...

    def control(self, only: Collection[AgentId] | None = None) -> Mapping[AgentId, np.ndarray]:
        """Step 6: u_i(t_k) of every agent (or of `only` these)."""
        ...

    def stale(self) -> dict[AgentId, int]:
        """Deliveries each agent ignored (from a non-neighbour, or older than one applied)."""
        ...

    def link_drops(self) -> dict[str, dict[str, int]]:
        """Messages its agents refused for a reason of their link ("j->i" -> cause -> count)."""
        ...


@runtime_checkable
class SharesParts(Protocol):
    def shared_parts(self) -> tuple[Any, ...]:
        """Parts that never change (gains, propagators, discretised matrices): a saved copy shares them (agent/lookahead.py)."""
        ...


@runtime_checkable
class DropsLinks(Protocol):
    """An agent that refuses messages for a reason of the link (formation_stopgo: "range", the
    sender beyond R_s); they count as drops of link sender -> i."""

    def link_drops(self) -> dict[AgentId, dict[str, int]]: ...


class ObjectBank:
    """A bank over one object per agent (the Agent interface of contracts/model.py): each call loops
    over them in ascending id order. `agents` is shared, not copied: whoever replaces an agent in it
    (the event clock's rewind) replaces it here."""

    def __init__(self, agents: dict[AgentId, Any]) -> None:
        self.agents = agents
        self.ids = tuple(sorted(agents))

    def sense(self, sample: int, states: Mapping[AgentId, np.ndarray], fed: Mapping[AgentId, np.ndarray], wiring: Wiring,
              *, allow_gap: bool = False) -> list[Broadcast]:
        sent: list[Broadcast] = []
        agents = self.agents
        for i, leaders, neighbours in zip(self.ids, wiring.fed, wiring.neighbours, strict=True):
            sent += agents[i].sense(sample, states[i], {j: fed[j] for j in leaders}, neighbours, allow_gap=allow_gap)
        return sent

    def receive(self, deliveries: Sequence[Delivery]) -> int:
        agents = self.agents
        return sum(bool(agents[d.receiver].receive(d)) for d in deliveries)

    def control(self, only: Collection[AgentId] | None = None) -> dict[AgentId, np.ndarray]:
        agents = self.agents
        return {i: agents[i].control() for i in self.ids if only is None or i in only}

    def stale(self) -> dict[AgentId, int]:
        return {i: int(self.agents[i].stale) for i in self.ids}

    def link_drops(self) -> dict[str, dict[str, int]]:
        out: dict[str, dict[str, int]] = {}
        for i in self.ids:
            agent = self.agents[i]
            if isinstance(agent, DropsLinks):
                for sender, causes in agent.link_drops().items():
                    out[f"{sender}->{i}"] = {cause: int(n) for cause, n in causes.items()}
        return out


class BankAgent:
    """A bank of one agent as one agent (the Agent interface): what the event clock runs ahead on its
    replica of the agent's dynamics, and what a test drives by hand."""

    def __init__(self, bank: Any) -> None:
        if len(bank.ids) != 1:
            raise ValueError(f"BankAgent: a bank of one agent, not of {len(bank.ids)} ({bank.ids})")
        self.bank = bank
        self.id: AgentId = bank.ids[0]
        self._wirings: dict[tuple[tuple[AgentId, ...], frozenset[AgentId]], Wiring] = {}

    @property
    def immutable_arrays(self) -> bool:
        """Whether a snapshot may share its arrays (agent/lookahead.py): when its bank says so."""
        return bool(self.bank.immutable_arrays)

    def shared_parts(self) -> tuple[Any, ...]:
        """What its bank shares with its saved copies (agent/lookahead.py)."""
        parts: tuple[Any, ...] = self.bank.shared_parts() if isinstance(self.bank, SharesParts) else ()
        return parts

    @property
    def stale(self) -> int:
        return self.bank.stale()[self.id]

    def sense(self, sample: int, state: np.ndarray, fed_states: Mapping[AgentId, np.ndarray],
              neighbours: frozenset[AgentId], *, allow_gap: bool = False) -> list[Broadcast]:
        key = (tuple(sorted(fed_states)), neighbours)
        wiring = self._wirings.get(key)
        if wiring is None:
            wiring = self._wirings[key] = Wiring(key, (key[0],), (neighbours,))
        return list(self.bank.sense(sample, {self.id: state}, fed_states, wiring, allow_gap=allow_gap))

    def receive(self, delivery: Delivery) -> bool:
        return bool(self.bank.receive([delivery]))

    def control(self) -> np.ndarray:
        u: np.ndarray = self.bank.control()[self.id]
        return u

    def link_drops(self) -> dict[AgentId, dict[str, int]]:
        drops = self.bank.link_drops()
        return {int(link.split("->")[0]): causes for link, causes in drops.items()}
