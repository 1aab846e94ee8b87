"""Models as plug-ins: what a model brings to a run, through one small interface (docs/models.md).

A scenario names its model (`model = "linear_consensus"`, the default: chapters 4 and 5), either one
etswarm ships or one in the user's own code (`model = "mypkg.flock:Model"`, importable from the
scenario's folder or the environment). The runtime and the orchestrator only ever talk to a model
through `Model`; its parts (dynamics, agents, error metric) are plain objects with no I/O and no
clock, driven the same way by the in-process engine and by the Zenoh processes.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
from etswarm.contracts.capabilities import Banks, LimitsEventClock, RunsAhead, RunsBanksAhead, Senses
from etswarm.contracts.errors import Problem
from etswarm.contracts.messages import Broadcast, Delivery
from etswarm.contracts.topology import AgentId, Graph

if TYPE_CHECKING:
    from etswarm.contracts.scenario import Scenario


class Agent(Protocol):
    """One agent, driven once per sample in three calls (docs/semantics.md):

        out = agent.sense(k, x_i, fed_states, neighbours)   # steps 2-4: the broadcasts it sends at t_k;
                                                           # fed_states: the true states the plant feeds it (leaders, or sensed others)
        agent.receive(delivery) for each delivery due at k     # step 5
        u = agent.control()                                    # step 6
    """

    stale: int  # deliveries it ignored (from a non-neighbour, or older than one applied)

    def sense(self, sample: int, state: np.ndarray, fed_states: Mapping[AgentId, np.ndarray],
              neighbours: frozenset[AgentId], *, allow_gap: bool = False) -> list[Broadcast]: ...

    def receive(self, delivery: Delivery) -> bool: ...

    def control(self) -> np.ndarray: ...

    # Optional: `link_drops() -> {sender: {cause: n}}`, messages it received and refused for a reason of
    # the link (formation_stopgo: "range", the sender beyond R_s); they count as drops of link sender->i.


class Plant(Protocol):
    """The true dynamics of every agent (leaders included), stepped over one sample with inputs held."""

    def states(self) -> dict[AgentId, np.ndarray]:
        """x(t_k) of every agent (copies)."""
        ...

    def step(self, inputs: Mapping[AgentId, np.ndarray]) -> None:
        """From t_k to t_k + dt with every follower's u_i(t_k) held (zero-order hold)."""
        ...

    # Optional (the event clock, runtime/event_clock.py): the model's `local_plant(s, states, agent)` is
    # a plant of this kind over agent `agent` and the agents it is fed, with the same arithmetic per agent.
    # Optional: `checks() -> dict` with what the plant checked at every sample (formation_stopgo: the
    # smallest distances, connectivity); a "violations" list in it flags the run (results.json "checks").


class Metric(Protocol):
    def errors(self, states: Mapping[AgentId, np.ndarray], graph: Graph) -> Mapping[AgentId, float]:
        """Each follower's error from the true states (the quantity the model drives to zero): a dict,
        or a `Scalars` (contracts/rows.py) when they are computed as one array."""
        ...

    # Optional: `errors_at(sample, states, graph)`, for an error that needs the time (a tracking error);
    # the orchestrator calls it instead of errors() when the metric has it.


class Model(Protocol):
    """What a model brings. `parse` and `problems` report Problems (never raise); the others are
    called only on a scenario that validated."""

    name: str
    tables: tuple[str, ...]  # the top-level scenario tables it reads, beside the common ones
    needs_leader: bool  # at least one agent with role = "leader"

    def parse(self, raw: dict[str, Any], followers: tuple[AgentId, ...], out: list[Problem]) -> Any:
        """Its own tables of the raw scenario, checked: the parameters the other calls get as s.params.
        `followers` are the ids the [[agents]] table declares as followers (for per-agent tables)."""
        ...

    def state_size(self, params: Any) -> int | None:
        """The length of every agent's x0 (None: not fixed by the parameters)."""
        ...

    def problems(self, s: Scenario) -> list[Problem]:
        """Checks that need the whole scenario (its assumptions, given gains)."""
        ...

    def design(self, s: Scenario) -> Any:
        """Its design (an object with to_json()), or None when it has none."""
        ...

    def agent_configs(self, s: Scenario, design: Any) -> dict[AgentId, dict[str, Any]]:
        """What each follower is told (plain data: it travels to the agent's process)."""
        ...

    def agents(self, s: Scenario, configs: list[dict[str, Any]]) -> dict[AgentId, Agent]:
        """The agents of one host, from their configs."""
        ...

    def plant(self, s: Scenario) -> Plant: ...

    def metric(self, s: Scenario) -> Metric: ...

    def describe(self, s: Scenario, design: Any) -> dict[str, Any]:
        """What results.json says of this model's set-up: at least "trigger", "threshold", "design"."""
        ...


def fed(s: Scenario, graph: Graph, agent: AgentId) -> frozenset[AgentId]:
    """Whose true states the plant sends agent `agent` at a sample of `graph` (onboard sensing, apart
    from the inter-agent messages): the leaders that feed it, unless the model says otherwise with an
    optional `sensed(s, graph, agent)` (formation_stopgo: every other agent, for collision avoidance)."""
    return frozenset(s.model.sensed(s, graph, agent)) if isinstance(s.model, Senses) else graph.leaders_of(agent)


def fed_each(s: Scenario, graph: Graph, agents: Sequence[AgentId]) -> list[frozenset[AgentId]]:
    """`fed` of each of `agents` (the model asked once whether it says whom its agents sense: a
    Protocol check costs about 15 us, and a plant asks for every agent of a 1024 ring)."""
    if isinstance(s.model, Senses):
        return [frozenset(s.model.sensed(s, graph, i)) for i in agents]
    return [graph.leaders_of(i) for i in agents]


def fed_any(s: Scenario) -> frozenset[AgentId]:
    """Every agent whose state the plant may send to an agent host (what admission accepts)."""
    every = frozenset(a.id for a in s.agents)
    return every if isinstance(s.model, Senses) else every - frozenset(s.followers)


def fed_ever(s: Scenario, agent: AgentId) -> frozenset[AgentId]:
    """Every agent whose true state the plant sends `agent` at some sample (in any graph of the run)."""
    return frozenset().union(*(fed(s, graph, agent) for graph in s.topology.graphs.values()))


def event_clock_problem(s: Scenario) -> str | None:
    """Why the event clock (runtime/event_clock.py) cannot run this scenario exactly, or None.

    It needs the model's optional `local_plant(s, states, agent)`, a plant over agent `agent` and the
    agents it is fed whose arithmetic per agent is the full plant's (so that an agent run ahead on it
    computes the true state bit for bit), and its `event_clock(s)` (a reason, or None) for what else it
    needs (a model may give its reason without local_plant); agents whose `control()`, asked once before
    a sample's deliveries and again after them (a rewound sample), leaves the agent as one call after
    them would; and no scripted crash, which the lock-step clock places at a sample no host reaches on
    this one."""
    model = s.model
    why = model.event_clock(s) if isinstance(model, LimitsEventClock) else None
    if why:
        return str(why)
    if not isinstance(model, RunsAhead) and not (isinstance(model, RunsBanksAhead) and isinstance(model, Banks)):
        return (f"model {model.name!r} has no local_plant(): its agents cannot be run ahead of the plant exactly "
                f"(their dynamics are shared between agents, or the model does not say how); use --clock virtual")
    if s.netem.crashes:
        return "netem.faults has a scripted crash: the event clock does not visit every sample, so it cannot crash at one; use --clock virtual"
    return None


def leaderless_problems(s: Scenario, what: str) -> list[Problem]:
    """What a model without leaders refuses (its problems() calls this): an agent with role = "leader"
    (the plant would carry it as an exogenous state no agent reads) and leader edges, `what` naming the model."""
    out = [Problem("agents", list(s.leaders), f'no agent with role = "leader": {what} has none (leave role out)')] if s.leaders else []
    out += [Problem(f"graphs.{name}.leader_edges", sorted(g.leader_edges), f"none: {what} has no leader")
            for name, g in s.graphs.items() if g.leader_edges]
    return out


MODEL_CALLS = ("parse", "state_size", "problems", "design", "agent_configs", "agents", "plant", "metric", "describe")


class ModelBase:
    """Defaults for a model of one's own: subclass it and write what differs (docs/models.md)."""

    name = "model"
    tables: tuple[str, ...] = ()
    needs_leader = False
    state_dimension: int | None = None  # the length of every x0, when the model fixes it

    def state_size(self, params: Any) -> int | None:
        return self.state_dimension

    def agent_configs(self, s: Scenario, design: Any) -> dict[AgentId, dict[str, Any]]:
        """Each agent is told its id; everything else its process reads from the scenario."""
        return {i: {"id": i} for i in s.followers}

    def problems(self, s: Scenario) -> list[Problem]:
        return []

    def design(self, s: Scenario) -> Any:
        return None

    def describe(self, s: Scenario, design: Any) -> dict[str, Any]:
        return {}
