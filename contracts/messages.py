"""Every message a run's roles exchange, as typed data (pure; their wire encoding is contracts/codec.py).

Inter-agent messages (the figure of merit): Broadcast (agent -> netem, a host's of one sample together
in one Broadcasts) and Delivery (netem -> agent, a host's of one round together in its Routed marker).
Plumbing (counted apart): Sense (plant -> host), Actuate (host -> plant), Round and Routed (the
lock-step markers between plant, netem and hosts), Ahead, Inputs and Advance (the event clock's), Telemetry
and Telemetries (plant -> orchestrator), Control
(orchestrator -> everyone) and Report (every process -> orchestrator, once, at its end).
On the in-process bus these objects pass as they are; receivers never modify them.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from etswarm.contracts.reports import RoleReport
from etswarm.contracts.role_config import RoleConfig
from etswarm.contracts.topology import AgentId

KINDS = ("initial", "trigger", "switch", "heartbeat", "sample", "input")
# what some rules exchange besides their events, counted apart: state samples (the rules on the
# neighbours' current states), inputs (DFJ's self-triggered rule, on the neighbours' current inputs)
EXCHANGE_KINDS = ("sample", "input")
CONTROLS = ("go", "end", "stop")


@dataclass(frozen=True, slots=True)
class Broadcast:
    """Agent `sender` sends its true state x_i(t_k) to all its current neighbours (docs/semantics.md, steps 3-4)."""

    sender: AgentId
    sample: int
    seq: int  # per-sender sequence number, from 0
    kind: str  # "initial" (t = 0), "trigger" (4-20 fired), "switch" (gained a neighbour), "heartbeat" (mitigation),
    # "sample" (a state sample for the neighbours' triggers, not an event: rules that sense their neighbours'
    # current states, models/average/exchange.py; counted apart)
    state: np.ndarray


@dataclass(frozen=True, slots=True)
class Broadcasts:
    """Agent host -> network emulation: the broadcasts its agents send at sample k, in ascending sender
    order, in one message (one per host and sample, whatever the number of agents it holds)."""

    sample: int
    host: str
    items: Sequence[Broadcast]  # a tuple, or BroadcastColumns (contracts/columns.py)


@dataclass(frozen=True, slots=True)
class Delivery:
    """A broadcast that the network emulation hands to one receiver, to apply at sample `due`."""

    receiver: AgentId
    due: int
    broadcast: Broadcast

    @property
    def delay(self) -> int:
        return self.due - self.broadcast.sample


@dataclass(frozen=True, slots=True)
class Sense:
    """Plant -> one agent host: x_i(t_k) of its agents and the states of the leaders that feed them.
    The sample after the last (`sample` = the run's sample count, nothing in it) ends the host's run."""

    sample: int
    states: Mapping[AgentId, np.ndarray]  # a dict, or Rows (contracts/rows.py) from a plant that holds them as one matrix
    leaders: Mapping[AgentId, np.ndarray]


@dataclass(frozen=True, slots=True)
class Actuate:
    """Host -> plant: u_i(t_k) of its agents and how many broadcasts each sent at t_k. A provisional
    input (`final` False) is computed before step 5; a final one after deliveries were applied."""

    sample: int
    host: str
    inputs: Mapping[AgentId, np.ndarray]  # a dict, or Rows from a bank
    counts: dict[AgentId, int]
    final: bool


@dataclass(frozen=True, slots=True)
class Round:
    """Plant -> netem: route sample k; how many broadcasts each host said it sent at k."""

    sample: int
    counts: dict[str, int]


@dataclass(frozen=True, slots=True)
class Routed:
    """Netem -> hosts and plant: how many deliveries each receiver got at sample k, and the samples at
    which delayed deliveries are still due (the plant calls a round at those too).

    On the event clock, for a model whose agents sense each other within a radius (contracts/capabilities.py
    `SensesNearby`): `tight`, this host's agents that may be that close to another at sample k, and
    `sensed`, the true states at k of the agents they may be that close to; `asks`, before the round's
    marker, the agents whose true state at k netem needs first (the host answers with an Ahead)."""

    sample: int
    counts: dict[AgentId, int]
    due: tuple[int, ...] = ()
    deliveries: Sequence[Delivery] = ()  # one host's deliveries of the round, in one message (a tuple, or DeliveryColumns)
    tight: tuple[AgentId, ...] = ()
    sensed: Mapping[AgentId, np.ndarray] = field(default_factory=dict)
    asks: tuple[AgentId, ...] = ()


@dataclass(frozen=True, slots=True)
class Ahead:
    """Host -> netem (event clock, runtime/event_clock.py), after round `after` - 1 (0: before the
    first): `next` is the earliest sample at which one of its agents broadcasts if nothing reaches it
    (the run's sample count: none before the end) and `broadcasts` what they send there. Netem hands
    them to the network only if the run gets to `next` with no delivery for them before; a later
    report replaces them (they are counted only when routed). `states`: for a model whose agents sense
    each other within a radius, the true states at `next` of its agents that stand there (an answer to
    a Routed's `asks` has `next` = `after` = the asked sample and no broadcasts)."""

    after: int
    host: str
    next: int
    broadcasts: tuple[Broadcast, ...]
    states: Mapping[AgentId, np.ndarray] = field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class Inputs:
    """One host's report to the plant (event clock), after round `after` - 1 (it travels in an InputsBatch):
    for each agent that moved in that round,
    u_i over samples [since, since + len) as rows, and its own state as predicted at its next event,
    which the plant checks bit for bit."""

    after: int
    host: str
    inputs: dict[AgentId, tuple[int, np.ndarray]]
    predicted: dict[AgentId, tuple[int, np.ndarray]]


@dataclass(frozen=True, slots=True)
class InputsBatch:
    """Host -> plant (event clock): several rounds' Inputs in one message (the plant is off the critical
    path, so a host sends them every few rounds and at the end)."""

    host: str
    items: tuple[Inputs, ...]


@dataclass(frozen=True, slots=True)
class Advance:
    """One round, netem -> plant (event clock; it travels in Advances): the run is at `sample` (it routed there, or it is the run's sample
    count: the end), computed from the reports of `reports` (the hosts of the round before); the hosts
    in `counts` broadcast there, that many each."""

    sample: int
    counts: dict[str, int]
    reports: tuple[str, ...] = ()


@dataclass(frozen=True, slots=True)
class Advances:
    """Netem -> plant (event clock): several rounds' Advance in one message."""

    items: tuple[Advance, ...]


@dataclass(frozen=True, slots=True)
class Telemetry:
    """Plant -> orchestrator: the true states at a recorded sample, and how many inter-agent broadcasts
    the hosts said they sent before it (so that a run that ends here can wait for all of them)."""

    sample: int
    states: Mapping[AgentId, np.ndarray]  # a dict, or Rows
    broadcasts_before: int = 0


@dataclass(frozen=True, slots=True)
class Telemetries:
    """Plant -> orchestrator (event clock): the telemetry of several recorded samples in one message."""

    items: tuple[Telemetry, ...]


@dataclass(frozen=True, slots=True)
class Control:
    """Orchestrator -> every process: go (start), end (wall clock: the samples are over), stop."""

    kind: str
    why: str = ""
    token: str = ""  # the run's capability (runtime/admission.py): a control without it is dropped


@dataclass(frozen=True, slots=True)
class Report:
    """Every process -> orchestrator, once, at its end: what it counted (keys per role, docs/results.md)."""

    role: str
    name: str
    body: RoleReport  # the role's own class (contracts/reports.py)
    token: str = ""  # the run's capability, from the process's configuration
    wrong: tuple[str, ...] = ()  # the decoder's: why it refused the body off the wire (then an empty one of the role); never encoded


@dataclass(frozen=True, slots=True)
class Config:
    """Orchestrator -> one process, by query: its configuration, and the processes it publishes to
    (their "up" tokens must be seen before it declares itself alive)."""

    body: RoleConfig  # every field declared with its type and bound (contracts/role_config.py)
    awaits: tuple[tuple[str, str], ...] = ()


@dataclass(frozen=True, slots=True)
class Refusal:
    """Orchestrator -> a process that asked for a configuration it has none for."""

    why: str


Message = (Broadcast | Broadcasts | Delivery | Sense | Actuate | Round | Routed | Ahead | InputsBatch | Advances | Telemetry
           | Telemetries | Control | Report | Config | Refusal)
