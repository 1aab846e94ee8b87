"""The in-process engine: the run's roles, the very objects the processes run, on the in-process bus.

One plant, one netem and one agent host holding every follower, driven by the deterministic scheduler
of runtime/local_bus.py through the protocol of runtime/protocol.py: the distributed engine's results,
bit for bit, by construction, with no process, thread or encoding. On the wall clock (`clock="wall"`)
the same roles run paced in real time on the same scheduler, which then waits as processes wait.
"""
from __future__ import annotations

from collections.abc import Callable
from typing import Any

from etswarm.agent.host import AgentHost
from etswarm.contracts.errors import RunError
from etswarm.contracts.keys import Keys
from etswarm.contracts.role_config import RoleConfig
from etswarm.contracts.scenario import Scenario
from etswarm.netem.role import NetemRole
from etswarm.orchestrator.engines.collector import Collector
from etswarm.orchestrator.engines.role_configs import NETEM, PLANT, hosts_of, role_configs
from etswarm.plant.role import PlantRole
from etswarm.runtime.bus import Crashed, Role, Stopped
from etswarm.runtime.local_bus import LocalBus, LocalEndpoint


def run(s: Scenario, d: Any, collector: Collector, run_id: str = "inprocess", clock: str = "virtual", *,
        per_host: int | None = None, bus_type: type[LocalBus] = LocalBus) -> None:
    """Run every sample; `collector` gathers the record and every role's report. An exception from its
    progress callback (Ctrl-C) or its recorder (Diverged) ends the run with the record intact.
    `per_host` and `bus_type` are for tests of the protocol: several hosts, a bus that reorders."""
    keys = Keys(run_id)
    bus = bus_type(keys)
    bus.tap(keys.telemetry(), lambda _key, msg: collector.telemetry(msg))  # type: ignore[arg-type]
    live = collector.rec.listener is not None
    if live:  # the live view draws broadcasts as they are sent; otherwise netem's record is the record
        bus.tap(keys.broadcast_all(), lambda _key, msg: collector.broadcasts(msg))  # type: ignore[arg-type]
    bus.tap(keys.report_all(), lambda _key, msg: collector.report(msg))  # type: ignore[arg-type]
    hosts = hosts_of(s, per_host or max(1, len(s.followers)))
    configs = role_configs(s, d, hosts, clock)
    roles: list[tuple[LocalEndpoint, Role]] = []
    builders: list[tuple[tuple[str, str], Callable[[LocalEndpoint, RoleConfig], Role]]] = [
        (PLANT, PlantRole), (NETEM, NetemRole), *((("agent", h), AgentHost) for h in hosts)]
    for key, build in builders:
        endpoint = bus.endpoint(*key)
        roles.append((endpoint, build(endpoint, configs[key].body)))
    netem_endpoint, netem = roles[1]
    assert isinstance(netem, NetemRole)
    if clock == "wall":  # netem routes as broadcasts come until told the samples are over, as the launcher tells it
        others = {(endpoint.role, endpoint.name) for endpoint, _ in roles if endpoint is not netem_endpoint}

        def end_netem(_key: str, msg: Any) -> None:
            others.discard((msg.role, msg.name))
            if not others:
                netem_endpoint.inbox.append(("end", None))
        bus.tap(keys.report_all(), end_netem)
    try:
        bus.run(roles)
    except (Crashed, Stopped) as exc:
        raise RunError(str(exc)) from None
    finally:
        if not live and NETEM not in collector.reports:  # a run that ended early: what a tap would have seen,
            events = netem.seen.sorted()  # netem's record, the broadcasts it holds and those still in its inbox
            held = [items for by_host in netem.held.values() for items in by_host.values()]
            for items in held + [msg.items for topic, msg in netem_endpoint.inbox if topic == "bcast"]:
                for b in items:
                    events.append(b.sample, b.sender, b.kind, b.seq)
            collector.rec.events = events
        collector.settle_events()
