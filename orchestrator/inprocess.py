"""The in-process engine: one loop over the samples of SPEC 2, driving the pure core directly."""
from __future__ import annotations

from collections.abc import Callable

from etswarm.agent.config import agent_configs
from etswarm.agent.follower import Propagator
from etswarm.contracts.design import Design
from etswarm.contracts.errors import RunError
from etswarm.contracts.messages import Broadcast
from etswarm.contracts.metrics import ErrorMetric
from etswarm.contracts.scenario import Scenario
from etswarm.netem.network import Network
from etswarm.orchestrator.record import Recorder
from etswarm.plant.linear import LinearPlant

Progress = Callable[[int], None]


class Stopped(Exception):
    """Raised by a progress callback to end a run early (SIGINT); the record so far is kept."""


def run(s: Scenario, d: Design, recorder: Recorder, progress: Progress | None = None) -> Network:
    """Run every sample; fills `recorder`. Raises Stopped (from progress) with the record intact."""
    phi = Propagator(s.A, s.dt)
    agents = {i: cfg.build(phi) for i, cfg in agent_configs(s, d).items()}
    plant = LinearPlant(s.A, s.B, s.dt, s.initial_states(), s.followers)
    network = Network(s.topology, s.netem)
    metric = ErrorMetric(s)
    for k in range(s.n_samples):
        for agent_id, at in s.netem.crashes.items():
            if at == k:
                raise RunError(f"agent {agent_id} crashed at sample {k} (scripted fault netem.faults)")
        states = plant.states()  # x(t_k), step 1 of the previous sample
        graph = s.topology.graph_at(k)
        if recorder.wants(k):
            recorder.sample(k, metric.errors(states, graph), states)
        sent: list[Broadcast] = []
        for i, agent in agents.items():  # steps 2-4, all followers at once
            leaders = {leader: states[leader] for leader in graph.leaders_of(i)}
            sent.extend(agent.sense(k, states[i], leaders, graph.neighbours(i)))
        for b in sent:
            recorder.broadcast(k, b.sender, b.kind, b.seq)
        for delivery in network.route(k, sent):  # step 5
            agents[delivery.receiver].receive(delivery)
        plant.step({i: agent.control() for i, agent in agents.items()})  # step 6, then step 1
        recorder.samples_done = k + 1
        if progress is not None:
            progress(k + 1)
    states = plant.states()
    recorder.sample(s.n_samples, metric.errors(states, s.topology.graph_at(s.n_samples)), states)
    return network
