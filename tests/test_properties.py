"""Properties over many generated inputs (hypothesis)."""
from __future__ import annotations

import copy
import os
from typing import Any

import numpy as np
from etswarm.contracts.errors import ScenarioError
from etswarm.contracts.messages import Broadcast
from etswarm.contracts.netem_spec import LinkSpec, NetemSpec
from etswarm.contracts.scenario import Scenario, parse
from etswarm.contracts.topology import Graph, Switch, Topology
from etswarm.netem.network import Network
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.helpers import raw

BASE = raw("consensus_switching")
BASE["trigger"]["heartbeat"] = 20
BASE["netem"] = {"loss": 0.1, "delay": 1, "duplicate": 0.01, "gemodel": [0.1, 0.3, 1.0, 0.0], "updown": {"p_up": 0.5, "period": 1.0},
                 "links": {"1->2": {"loss": 0.2}, "1-4": {"delay": 2}},
                 "faults": [{"kind": "link_down", "link": "1-2", "t": [1.0, 2.0]}, {"kind": "partition", "agents": [3], "t": [2.0, 3.0]},
                            {"kind": "crash", "agent": 4, "t": 5.0}]}
values = st.recursive(st.none() | st.booleans() | st.integers(-5, 30) | st.floats(allow_nan=True, allow_infinity=True)
                      | st.text(max_size=6), lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=4), inner, max_size=3),
                      max_leaves=8)


def paths(node: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    out = [prefix] if prefix else []
    if isinstance(node, dict):
        for k, v in node.items():
            out += paths(v, (*prefix, k))
    elif isinstance(node, list):
        for k, v in enumerate(node):
            out += paths(v, (*prefix, k))
    return out


PATHS = paths(BASE)


def mutate(data: dict[str, Any], mutations: list[tuple[tuple[Any, ...], Any]]) -> None:
    """Each value put at its path, where the path still leads somewhere (an earlier mutation may have cut it)."""
    for path, value in mutations:
        node: Any = data
        try:
            for key in path[:-1]:
                node = node[key]
            node[path[-1]] = value
        except (KeyError, IndexError, TypeError):
            continue


@settings(max_examples=int(os.environ.get("ETSWARM_FUZZ_EXAMPLES", "300")), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.sampled_from(PATHS), values), min_size=1, max_size=3))
def test_the_loader_answers_a_scenario_or_a_scenario_error(mutations: list[tuple[tuple[Any, ...], Any]]) -> None:
    data = copy.deepcopy(BASE)
    mutate(data, mutations)
    try:
        result = parse(data, "fuzz.toml")
    except ScenarioError as exc:
        assert exc.problems and all(p.path and p.expected for p in exc.problems)
    else:
        assert isinstance(result, Scenario)


@settings(max_examples=60, deadline=None)
@given(st.floats(0.0, 1.0), st.floats(0.0, 1.0), st.integers(0, 3), st.integers(0, 10_000))
def test_every_copy_sent_is_accounted_for(loss: float, duplicate: float, delay: int, seed: int) -> None:
    g = Graph.from_pairs("G", [(1, 2), (2, 3), (1, 3)], [(0, 1)])
    net = Network(Topology({"G": g}, [Switch(0, "G")]), NetemSpec(LinkSpec(loss=loss, duplicate=duplicate, delay=delay), seed=seed))
    delivered = 0
    for k in range(60):
        out = [Broadcast(i, k, k, "trigger", np.zeros(2)) for i in (1, 2, 3) if (k + i) % 2 == 0]
        got = net.route(k, out)
        assert all(d.due == k and d.receiver in g.neighbours(d.broadcast.sender) for d in got)
        delivered += len(got)
    for c in net.links.values():
        assert sum(c.dropped_by.values()) == c.dropped <= c.sent
        assert c.delivered <= c.sent - c.dropped + c.duplicated
    assert delivered == sum(c.delivered for c in net.links.values())
    # every copy that was not dropped is delivered or still held for its delay
    assert sum(c.sent - c.dropped + c.duplicated for c in net.links.values()) == delivered + net.in_flight()


def _directed_base() -> dict[str, Any]:
    import tomllib

    from tests.helpers import ROOT

    data = tomllib.loads((ROOT / "examples" / "li2021" / "example51.toml").read_text())
    data["netem"] = {"loss": 0.1, "links": {"1->2": {"delay": 2}}}
    return data


DIRECTED_BASE = _directed_base()
DIRECTED_PATHS = paths(DIRECTED_BASE)


@settings(max_examples=int(os.environ.get("ETSWARM_FUZZ_EXAMPLES", "200")), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.sampled_from(DIRECTED_PATHS), values), min_size=1, max_size=3), st.sampled_from(["li_dynamic", "li_static", "yang"]))
def test_the_directed_model_answers_a_scenario_or_a_scenario_error(mutations: list[tuple[tuple[Any, ...], Any]], rule: str) -> None:
    """The same for model directed_consensus (arcs, [gains], the papers' rules), and what a run asks of an
    accepted one: its design, its theorem's conditions and its metric."""
    data = copy.deepcopy(DIRECTED_BASE)
    data["trigger"]["rule"] = rule
    data["trigger"].update(c1=0.6, alpha=0.4)
    mutate(data, mutations)
    if rule != "li_dynamic" and isinstance(data.get("trigger"), dict):
        data["trigger"].pop("agents", None)
    try:
        s = parse(data, "fuzz.toml")
    except ScenarioError as exc:
        assert exc.problems and all(p.path and p.expected for p in exc.problems)
    else:
        assert isinstance(s, Scenario)
        s.model.conditions(s)
        s.model.metric(s).errors(s.initial_states(), next(iter(s.graphs.values())))
