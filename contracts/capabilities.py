"""What a model, its plant and its metric may bring beyond the required interface (contracts/model.py),
one typing.Protocol per capability. The runtime and the orchestrator ask `isinstance(model, Capability)`
and never look a method up by name; docs/models.md lists them with what each is for.

    if isinstance(s.model, Senses): ...        # the model says whose states each agent senses
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np
from etswarm.contracts.topology import AgentId, Graph

if TYPE_CHECKING:
    from etswarm.contracts.scenario import Scenario


@runtime_checkable
class Banks(Protocol):
    """The agents of a host computed together as arrays (agent/bank.py): one bank for them all."""

    def bank(self, s: Scenario, configs: list[dict[str, Any]]) -> Any: ...


@runtime_checkable
class Senses(Protocol):
    """Whose true states the plant sends agent i besides its own (default: the leaders that feed it;
    formation_stopgo: every other agent, for collision avoidance)."""

    def sensed(self, s: Scenario, graph: Graph, agent: AgentId) -> Any: ...


@dataclass(frozen=True)
class Proximity:
    """What onboard sensing couples (a model that `SensesNearby`): agent i's computation depends on the
    true state of a sensed agent j only at samples where ||x_i - x_j|| <= radius, and not at all beyond
    (there it must accept NaN for x_j); between two of its broadcasts an agent's true state stays within
    `slack` of the state it broadcast last (its first broadcast is at sample 0)."""

    radius: float
    slack: float


@runtime_checkable
class SensesNearby(Protocol):
    """The event clock (runtime/event_clock.py) for agents that sense each other's true states onboard
    (`Senses`), but only within a radius: netem keeps every agent's last broadcast state and runs in
    step, sample by sample, only the agents that may be that close (runtime/proximity.py); the others
    are run ahead with NaN for the agents they sense (formation_stopgo: delta_1, and `threshold` with
    publish = "moved")."""

    def proximity(self, s: Scenario) -> Proximity: ...


@runtime_checkable
class Exchanges(Protocol):
    """Agents that send their neighbours, besides their events, state samples (Broadcast kind "sample",
    for triggers on the neighbours' current states: models/average/exchange.py) or their inputs (kind
    "input": models/average/self_triggered.py): `exchanges` names the kind, or None. Then each agent
    may send one event and one message of that kind at a sample; admission refuses the other kind."""

    def exchanges(self, s: Scenario) -> str | None: ...


@runtime_checkable
class RunsAhead(Protocol):
    """The event clock (runtime/event_clock.py): a replica of agent i and the agents it is fed, whose
    arithmetic per agent is the full plant's (an agent run ahead on it computes the true state bit for bit)."""

    def local_plant(self, s: Scenario, states: dict[AgentId, np.ndarray], agent: AgentId) -> Any: ...


@runtime_checkable
class RunsBanksAhead(Protocol):
    """The event clock for a model with `Banks`: a host's agents run ahead together as one bank
    (agent/lookahead.py BankAhead) on one replica of them and of the agents they are fed, whose
    arithmetic per agent is the full plant's. Without it, each agent is run ahead on its own
    (`RunsAhead`, the model's `agents`)."""

    def bank_plant(self, s: Scenario, states: dict[AgentId, np.ndarray], agents: tuple[AgentId, ...]) -> Any: ...


@runtime_checkable
class PredictsNoState(Protocol):
    """A replica from local_plant for an agent whose state in the plant is not its own to predict (the
    arm's controller: the plant's state of agent 2 is the torque agent 1 applies). `predicts_state =
    False`: its host sends the plant no prediction for that agent and the plant checks none; the agent's
    inputs still go to the plant."""

    predicts_state: bool


@runtime_checkable
class LimitsEventClock(Protocol):
    def event_clock(self, s: Scenario) -> str | None:
        """Why the event clock cannot run this scenario (None: it can, if the model RunsAhead)."""
        ...


@runtime_checkable
class TakesDirectedGraphs(Protocol):
    """Graphs with follower arcs `arcs = [[a, b], ...]` (b hears a; contracts/topology.py). Without this
    capability a scenario with arcs is refused: the other models' designs assume a symmetric Laplacian."""

    directed_graphs: bool


@runtime_checkable
class NamesItsError(Protocol):
    def error_name(self, s: Scenario) -> str:
        """The error's name in the recording and the figures ("consensus error")."""
        ...


@runtime_checkable
class HasReferences(Protocol):
    def references(self, s: Scenario, states_of: Any) -> dict[AgentId, np.ndarray]:
        """Each follower's reference over the recorded samples, an array of the shape of its states
        (samples x n), given `states_of(agent)` of the record: what its error is measured from (the
        consensus model: the leader's states, or the follower's point in the leaders' hull). The
        recording and the figures draw the followers' states relative to it. Without it they draw them
        relative to the leader when there is one, else as they are (the recording) or relative to the
        leaders' mean (the figures)."""
        ...

    def reference_name(self, s: Scenario) -> str:
        """What the reference is, for titles ("the leader", "the containment target")."""
        ...


@runtime_checkable
class StatesInPlane(Protocol):
    """`paths_in_plane = False`: 2-D states that are no points in a plane (the arm's q and tau)."""

    paths_in_plane: bool


@runtime_checkable
class DrawsFigures(Protocol):
    def figures(self, s: Scenario, fig: Any) -> None:
        """Its own figures for `etswarm report` (orchestrator/outputs/figures.py Figures)."""
        ...


@runtime_checkable
class ComparesRuns(Protocol):
    def compare(self, runs: list[tuple[Scenario, Any]], fig: Any) -> None:
        """Figures that overlay several runs of this model for `etswarm report DIR --compare OTHER ...`
        (each run as its scenario and its Figures of orchestrator/outputs/figures.py; `fig.save` writes
        into the first run's report folder). The arm: both switching signals per axis, as Figs. 2-3 to 2-6."""
        ...


@runtime_checkable
class Records(Protocol):
    def record(self, s: Scenario, rec: Any, stream: Any) -> None:
        """Its own entities in the Rerun recording (formation_stopgo: the animated scene)."""
        ...


@runtime_checkable
class Warns(Protocol):
    def warnings(self, s: Scenario) -> list[str]:
        """Lines `etswarm validate` prints as warnings."""
        ...


@runtime_checkable
class SwitchesThreshold(Protocol):
    def with_threshold(self, s: Scenario, mode: str) -> Scenario:
        """The scenario with its trigger's threshold mode switched (`run --threshold`)."""
        ...


@runtime_checkable
class ChecksPlant(Protocol):
    def checks(self) -> dict[str, Any]:
        """What the plant checked at every sample; a "violations" list flags the run."""
        ...


@runtime_checkable
class SizedInputs(Protocol):
    input_size: int  # the length of every follower's u (default 1)


@runtime_checkable
class TimedErrors(Protocol):
    def errors_at(self, sample: int, states: Mapping[AgentId, np.ndarray], graph: Graph) -> dict[AgentId, float]:
        """The errors at a sample, for an error that needs the time (a tracking error)."""
        ...


@runtime_checkable
class TotalsItsError(Protocol):
    """One error for the whole run from the followers' errors at each recorded sample (formation_stopgo:
    the sum over pairs of ||q_i - q_j - c_ij||). results.json's time_to_10pct_s and time_to_1pct_s are
    then the time from which this total stays within 10% (1%) of its initial value, the summary and the
    model's figures show it. Without it, they are the time from which every follower's error stays
    within that fraction of the largest initial one."""

    def total_error_name(self, s: Scenario) -> str:
        """What the total is ("formation error, the sum over pairs of ||q_i - q_j - c_ij||")."""
        ...

    def total_error(self, s: Scenario, errors: np.ndarray) -> np.ndarray:
        """One value per row of `errors` (rows: recorded samples; columns: the followers in id order)."""
        ...


@runtime_checkable
class GeneratesScenarios(Protocol):
    """`etswarm generate --model NAME`: the model writes valid scenarios of a size asked (scale tests,
    benchmarks). It adds its own options to the command's parser and returns the scenario's tables
    with the lines to print (the orchestrator validates, writes and prints them)."""

    def generator_options(self, parser: Any) -> None:
        """Adds its options to `parser` (an argparse.ArgumentParser)."""
        ...

    def generate(self, options: Any, source: str) -> tuple[dict[str, Any], list[str]]:
        """The scenario's tables for the parsed `options`, and what to print about it; raises
        ScenarioError (a Problem per option) on options it cannot honour."""
        ...


@runtime_checkable
class TabulatesDesign(Protocol):
    """`etswarm design FILE` prints this text (without it, or with --json, the design's to_json())."""

    def design_table(self, s: Scenario, design: Any) -> str: ...


@runtime_checkable
class RunsInContinuousTime(Protocol):
    """`etswarm run --time continuous`: the model's continuous-time scheme, run exactly, beside the
    sampled run of the same scenario (the linear model: event instants by root finding)."""

    def continuous_time_problem(self, s: Scenario) -> str | None:
        """Why this scenario has no continuous-time run (the expected value of a Problem on --time), or None."""
        ...

    def continuous_time(self, s: Scenario, design: Any, grid_s: float) -> ContinuousOutcome: ...


@dataclass(frozen=True)
class ContinuousOutcome:
    """What a continuous-time run gives `etswarm run --time continuous`: its events (t, agent, kind) in
    time order, the true states at its end, and per agent the model's own numbers for the table and
    continuous.json (the linear model: its c, the certified c and the certified bound on intervals)."""

    events: list[tuple[float, AgentId, str]]
    final_states: Mapping[AgentId, np.ndarray]
    duration: float
    agents: Mapping[AgentId, Mapping[str, float]] = field(default_factory=dict)

    def intervals(self, agent: AgentId) -> list[float]:
        """Inter-event intervals of `agent` (its broadcasts after t = 0, any kind)."""
        times = [t for t, i, _ in self.events if i == agent]
        return [b - a for a, b in zip(times, times[1:], strict=False)]
