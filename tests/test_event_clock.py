"""The event clock (runtime/event_clock.py): the lock-step clock's run, byte for byte, at the cost of
its events. Each case runs the same scenario on both clocks and compares trace.csv, events.csv and
the counts; the shuffled bus (tests/shuffled_bus.py) delivers the protocol's messages out of turn,
several hosts at once; the distributed cases run it over Zenoh."""
from __future__ import annotations

import copy
import csv
import functools
import json
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from etswarm.agent.lookahead import AgentAhead, BankAhead
from etswarm.contracts.messages import Broadcast
from etswarm.contracts.rows import Rows
from etswarm.contracts.scenario import load
from etswarm.orchestrator.cli import main
from etswarm.orchestrator.engines import inprocess
from etswarm.orchestrator.outputs.results import Results
from etswarm.orchestrator.outputs.summary import summary
from etswarm.plant.tapes import InputTape

from tests.helpers import ROOT, raw, write
from tests.shuffled_bus import ShuffledBus

COMPARED = ("broadcasts", "switch_broadcasts", "final_error", "initial_error", "mean_interval_s", "min_interval_s", "samples", "complete")


def short(name: str, duration: float, **changes: Any) -> dict[str, Any]:
    data = copy.deepcopy(raw(name))
    data["duration"] = duration
    if "topology" in data and "schedule" in data["topology"]:
        data["topology"]["schedule"] = [e for e in data["topology"]["schedule"] if e["t"] < duration]
    for table, values in changes.items():
        if isinstance(values, dict) and "rule" not in values:  # (a [trigger] with its rule replaces the scenario's)
            data.setdefault(table, {}).update(values)
        else:
            data[table] = values
    return data


def run(path: Path, out: Path, *extra: str, engine: str = "inprocess") -> dict[str, Any]:
    assert main(["run", str(path), "--engine", engine, "--out", str(out), "--quiet", *extra]) == 0
    return json.loads((out / "results.json").read_text())


def assert_same(a: Path, b: Path) -> None:
    ra, rb = (json.loads((d / "results.json").read_text()) for d in (a, b))
    for key in COMPARED:
        assert ra[key] == rb[key], key
    assert ra["messages"]["per_link"] == rb["messages"]["per_link"]
    assert ra["messages"]["per_sender"] == rb["messages"]["per_sender"]
    assert (a / "trace.csv").read_bytes() == (b / "trace.csv").read_bytes()
    assert (a / "events.csv").read_bytes() == (b / "events.csv").read_bytes()


def rule(name: str, **keys: Any) -> dict[str, Any]:
    return {"trigger": {"rule": name, **keys}}


SWAP_CLOSER = [{"id": 1, "x0": [15.0, 1.0]}, {"id": 2, "x0": [10.0, 0.5]}, {"id": 3, "x0": [4.0, -1.0]}]


def swap(duration: float, **changes: Any) -> dict[str, Any]:
    """Three formation agents on a path 1-2-3 whose goal puts 1 and 3 on the other sides of 2: agent 1
    passes agent 2 within delta_1 = 5 (its collision term acts, Assumption 3.5) within the first second."""
    data: dict[str, Any] = {
        "name": "swap", "model": "formation_stopgo", "dt": 0.0004, "duration": duration, "seed": 2,
        "agents": [{"id": 1, "x0": [15.25, 1.3]}, {"id": 2, "x0": [10.0, 0.5]}, {"id": 3, "x0": [4.0, -1.0]}],
        "graphs": {"formation": {"edges": [[1, 2], [2, 3]]}}, "record": {"every": 25},
        "formation": {"R_s": 25.0, "delta_1": 5.0, "delta_2": 5.0, "k": 0.1, "Gamma": 500.0, "obstacles": [[10.0, 8.0]],
                      "offsets": {"1-2": [-10, 0], "2-3": [-10, 0]}},
        "sensing": {"publish": "moved", "threshold": 0.001, "heartbeat": 97}}
    for table, values in changes.items():
        if isinstance(values, dict):
            data.setdefault(table, {}).update(values)
        else:
            data[table] = values
    if data["sensing"]["publish"] == "every_sample":
        data["sensing"] = {"publish": "every_sample"}
    return data


CASES: dict[str, dict[str, Any]] = {
    "fixed": short("consensus_fixed", 2.0),
    "switching": short("consensus_switching", 3.5),
    "containment": short("containment", 2.0),
    "loss": short("consensus_switching", 3.5, netem={"loss": 0.2, "seed": 3}),
    "burst loss": short("consensus_fixed", 2.0, netem={"gemodel": [0.05, 0.3, 0.8, 0.0]}),
    "delay": short("consensus_switching", 3.5, netem={"delay": 7}),
    "delay and loss": short("containment", 2.0, netem={"delay": 2, "loss": 0.1}),
    "duplication": short("consensus_fixed", 2.0, netem={"duplicate": 0.3}),
    "up/down links": short("consensus_fixed", 2.0, netem={"updown": {"p_up": 0.6, "period": 0.05}}),
    "link fault": short("consensus_fixed", 2.0, netem={"faults": [{"kind": "link_down", "link": "1-2", "t": [0.5, 1.5]}]}),
    "heartbeat": short("consensus_fixed", 2.0, netem={"loss": 0.3}, trigger={"heartbeat": 40}),
    "partition": short("containment", 2.0, netem={"faults": [{"kind": "partition", "agents": [1, 2], "t": [0.4, 1.2]}]}),
    "asymmetric links": short("consensus_switching", 3.0, netem={"links": {"1->2": {"loss": 0.5}, "2-4": {"delay": 4, "duplicate": 0.5}}}),
    "random switching": short("consensus_switching", 3.5, topology={"mode": "random", "dwell_min": 0.2, "dwell_max": 0.6, "seed": 5}),
    "certified threshold": short("consensus_fixed", 0.2, trigger={"threshold": "certified"}),
    "heartbeat, delay, duplicates": short("consensus_fixed", 2.0, netem={"delay": 5, "duplicate": 0.4, "loss": 0.2},
                                          trigger={"heartbeat": 25}),
    "time_decay": short("consensus_fixed", 2.0, **rule("time_decay", c0=0.01, c1=0.1, alpha=0.5)),
    "mixed": short("containment", 2.0, **rule("mixed", c=0.02, c0=0.01)),
    "dynamic": short("consensus_switching", 3.0, **rule("dynamic", sigma=0.01, theta=1.0, beta=1.0, eta0=0.01)),
    "periodic_event_held": short("consensus_fixed", 2.0, **rule("periodic_event_held", c=0.05, period=10)),
    "periodic": short("consensus_fixed", 2.0, **rule("periodic", period=25)),
    "zoh": short("consensus_fixed", 2.0, **rule("zoh", c=0.05)),
    "continuous": short("consensus_fixed", 0.5, **rule("continuous")),
    # chapter 3's formation: agents that sense each other onboard within delta_1 run in step while they may be that
    # close (runtime/proximity.py), the others ahead; SWAP's agents 1 and 2 pass within delta_1 of each other
    "formation, moved, agents within delta_1": swap(1.5),
    "formation, every sample": swap(0.5, sensing={"publish": "every_sample"}, agents=SWAP_CLOSER),
    "formation, moved, up/down links, loss, delay, duplicates": swap(1.5, netem={"updown": {"p_up": 0.7, "period": 0.5}, "loss": 0.1, "delay": 3,
                                                                                   "duplicate": 0.2, "seed": 5},
                                                                     sensing={"heartbeat": 100, "hold": 200}, agents=SWAP_CLOSER),
    "formation as shipped, moved": short("formation_stopgo", 1.0, sensing={"publish": "moved", "threshold": 0.002, "heartbeat": 250}),
    # chapter 2's arm: its node run ahead on the arm's own step, the controller on a seat that predicts nothing
    "arm, event-triggered sensor": short("arm_switch_1s", 2.5, sensing={"threshold": 0.002, "heartbeat": 15}),
    "arm, every sample, lossy and late": short("arm_switch_3s", 1.5, netem={"links": {"1->2": {"loss": 0.2}, "2->1": {"delay": 2}},
                                                                           "seed": 4}),
    "arm, random switching, disturbed": short("arm_switch_1s", 2.5, sensing={"threshold": 0.001},
                                              switching={"signal": "random", "min_dwell": 0.3, "max_dwell": 0.7, "seed": 2},
                                              arm={"disturbance": {"amplitude": [0.5, 0.2], "frequency": 3.0}}),
}


@pytest.mark.parametrize("case", list(CASES))
def test_the_event_clock_is_the_lock_step_clock_byte_for_byte(tmp_path: Path, case: str) -> None:
    path = write(tmp_path, CASES[case])
    lock = run(path, tmp_path / "lock")
    event = run(path, tmp_path / "event", "--clock", "event")
    assert event["clock"] == "event" and event["complete"]
    assert_same(tmp_path / "lock", tmp_path / "event")
    assert lock["messages"]["broadcasts"] > 0
    if case.startswith("formation") and "shipped" not in case:  # the agents did come within delta_1 of each other
        assert lock["checks"]["min_agent_distance"]["value"] < CASES[case]["formation"]["delta_1"]


def _generated(tmp_path: Path, graph: str, n: int, c: float, seed: int = 4) -> Path:
    path = tmp_path / f"{graph}{n}.toml"
    assert main(["generate", "--followers", str(n), "--graph", graph, "--duration", "1.5", "--c", str(c), "--seed", str(seed),
                 "--out", str(path), "--force"]) == 0
    return path


@pytest.mark.parametrize("graph, n, c", [("ring", 12, 0.05), ("grid", 16, 0.1), ("random", 20, 0.05)])
def test_generated_scenarios_on_the_event_clock(tmp_path: Path, graph: str, n: int, c: float) -> None:
    path = _generated(tmp_path, graph, n, c)
    run(path, tmp_path / "lock")
    run(path, tmp_path / "event", "--clock", "event")
    assert_same(tmp_path / "lock", tmp_path / "event")


def test_the_held_dfj_rules_on_the_event_clock(tmp_path: Path) -> None:
    with open(ROOT / "examples" / "dfj" / "random10.toml", "rb") as fh:
        data = tomllib.load(fh)
    data["duration"] = 2.0
    for name, keys in (("dfj_held", {}), ("self_triggered_held", {})):
        data["trigger"] = {"rule": name, "sigma": 0.5, "a": data["trigger"].get("a", 1.0), **keys}
        path = write(tmp_path, data, f"{name}.toml")
        run(path, tmp_path / f"{name}-lock")
        run(path, tmp_path / f"{name}-event", "--clock", "event")
        assert_same(tmp_path / f"{name}-lock", tmp_path / f"{name}-event")


@pytest.mark.parametrize("case, seed", [("switching", 1), ("delay and loss", 2), ("duplication", 3), ("heartbeat", 4), ("delay", 5),
                                        ("arm, event-triggered sensor", 6), ("formation, moved, agents within delta_1", 7),
                                        ("formation, moved, up/down links, loss, delay, duplicates", 8)])
def test_the_protocol_does_not_depend_on_who_is_quicker(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, case: str, seed: int) -> None:
    """One agent per host, every message of the protocol delivered late and out of turn at random
    (order kept per publisher and key, as Zenoh keeps it): still the lock-step run."""
    path = write(tmp_path, CASES[case])
    run(path, tmp_path / "lock")
    monkeypatch.setattr(ShuffledBus, "seed", seed)
    monkeypatch.setattr(inprocess, "run", functools.partial(inprocess.run, per_host=1, bus_type=ShuffledBus))
    run(path, tmp_path / "event", "--clock", "event")
    assert_same(tmp_path / "lock", tmp_path / "event")


@pytest.mark.parametrize("name, per_process, netem, data_path", [
    ("consensus_switching", 1, {}, "direct"), ("containment", 2, {"delay": 3, "loss": 0.1}, "direct"),
    ("consensus_fixed", 3, {"duplicate": 0.2}, "direct"), ("consensus_switching", 2, {"loss": 0.2}, "hub")])
def test_distributed_event_clock_equals_the_lock_step_run(tmp_path: Path, name: str, per_process: int, netem: dict[str, Any],
                                                          data_path: str) -> None:
    """Over Zenoh, on both data paths, with the run's secret and access control (orchestrator/cluster/auth.py)."""
    path = write(tmp_path, short(name, 2.0, netem=netem) if netem else short(name, 2.0))  # (consensus_switching: two switches)
    run(path, tmp_path / "lock")
    dist = run(path, tmp_path / "event", "--clock", "event", "--agents-per-process", str(per_process), "--data-path", data_path,
               engine="distributed")
    assert dist["engine"] == "distributed" and dist["clock"] == "event" and dist["decode_errors"] == 0
    assert dist["data_path"] == data_path and dist["authenticated"] == "run secret"
    assert_same(tmp_path / "lock", tmp_path / "event")
    assert all(p["exit_code"] == 0 for p in dist["processes"])
    for p in dist["processes"]:  # every agent senses every sample at least once; a rewind only re-senses some
        if p["role"] == "agent":
            assert p["samples_run_ahead"] >= len(p["agents"]) * dist["samples"] and 0 <= p["samples_rewound"] < p["samples_run_ahead"]
    sensed = sum(p.get("samples_run_ahead", 0) for p in dist["processes"])
    assert f"look-ahead: the hosts sensed {sensed:,} agent-samples for {4 * dist['samples']:,}" in summary(Results.from_json(dist))
    # what the run's messages cost: per round at most a report, the inputs and a marker per host, one
    # telemetry message and the plant's round; nothing per quiet sample
    rounds, hosts = dist["netem_rounds"], len(dist["processes"]) - 2
    assert dist["plumbing"]["sensing"] == hosts
    assert dist["plumbing"]["actuation"] <= hosts * (rounds + 1)
    assert dist["plumbing"]["barrier"] <= (2 * hosts + 1) * (rounds + 1) + 3
    assert dist["plumbing"]["telemetry"] <= rounds + 2 + hosts + 2  # one batch per round, the reports
    # a round is a sample with broadcasts or with delayed deliveries due, or where an agent's look-ahead
    # window ran out before either (agent/lookahead.py: it reports anyway, so a rewind wastes little)
    with open(tmp_path / "event" / "events.csv") as fh:
        sent = {int(row["sample"]) for row in csv.DictReader(fh)}
    delay = netem.get("delay", 0)
    assert len(sent) <= rounds <= 1.5 * len(sent | {k + delay for k in sent if k + delay < dist["samples"]})


def test_formation_agents_that_pass_close_on_the_event_clock_over_zenoh(tmp_path: Path) -> None:
    """One agent per process: the agents that may be within delta_1 of each other run in step and get each
    other's true states from netem, asked for where one of them had run ahead; the lock-step run's files."""
    path = write(tmp_path, CASES["formation, moved, agents within delta_1"])
    lock = run(path, tmp_path / "lock")
    dist = run(path, tmp_path / "event", "--clock", "event", "--agents-per-process", "1", engine="distributed")
    assert dist["engine"] == "distributed" and dist["clock"] == "event" and dist["decode_errors"] == 0
    assert_same(tmp_path / "lock", tmp_path / "event")
    assert all(p["exit_code"] == 0 for p in dist["processes"])
    assert dist["netem_rounds"] < dist["samples"] and lock["checks"]["min_agent_distance"]["value"] < 5.0


def test_faults_the_event_clock_cannot_run_exactly_are_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    crash = write(tmp_path, short("consensus_fixed", 2.0, netem={"faults": [{"kind": "crash", "agent": 2, "t": 1.0}]}))
    assert main(["run", str(crash), "--engine", "inprocess", "--clock", "event", "--out", str(tmp_path / "c"), "--quiet"]) == 2
    assert "scripted crash" in capsys.readouterr().err


def test_the_arm_on_the_event_clock_over_zenoh_checks_the_arm_and_not_the_controllers_seat(tmp_path: Path) -> None:
    """Two processes, the arm's node and the controller: the node's q at each of its events is checked
    against the plant's arm bit for bit; the controller's 'state' (the torque the arm applies) is not
    its own, and no prediction of it is sent."""
    path = write(tmp_path, CASES["arm, event-triggered sensor"])
    lock = run(path, tmp_path / "lock")
    dist = run(path, tmp_path / "event", "--clock", "event", engine="distributed")
    assert_same(tmp_path / "lock", tmp_path / "event")
    events = lock["messages"]["per_sender"]
    assert 0 < dist["predictions_checked"] <= events["1"] and lock["predictions_checked"] is None
    assert dist["netem_rounds"] < 0.6 * dist["samples"]  # the quiet samples are skipped


# -- the pure parts -------------------------------------------------------------------------------------
def test_an_input_tape_is_cut_where_a_later_report_starts() -> None:
    tape = InputTape(1)
    tape.write(0, np.arange(10.0).reshape(10, 1))
    tape.write(4, 100 + np.arange(3.0).reshape(3, 1))  # the agent came back to sample 4
    assert [float(tape.read(s)[0]) for s in range(7)] == [0, 1, 2, 3, 100, 101, 102]
    with pytest.raises(ValueError, match="no input for sample 7"):
        tape.read(7)


def _committed_at_0(a: BankAhead) -> Any:
    a.start()
    a.commit()
    return a


def _ahead_to_its_first_event(a: BankAhead, n_samples: int) -> Any:
    a.run_ahead(n_samples)
    return a


def _rewound_and_stepped(fresh: Callable[[], BankAhead], k: int, n_samples: int) -> tuple[Any, Any]:
    """`fresh()` run ahead and rewound to sample k, and `fresh()` driven one sample at a time to k, never
    ahead (the reference): at the same sample with the same inputs."""
    probe = fresh()
    probe.run_ahead(n_samples)
    probe.rewind(k)
    step = fresh()
    for _ in range(k):
        step.replica.step(Rows(step.ids, step.inputs[-1]))
        step.at += 1
        assert not step._sense(step.at)
        if step.at < k:
            step.inputs.append(step._control())
    assert probe.at == k and len(probe.inputs) == len(step.inputs) == k
    assert all(np.array_equal(a, b) for a, b in zip(probe.inputs, step.inputs, strict=True))
    return probe, step


def test_an_agent_run_ahead_and_rewound_is_the_agent_run_sample_by_sample() -> None:
    """Run ahead to its broadcast, rewound to any earlier sample: the same state, estimates and inputs
    as the agent driven one sample at a time on the full plant."""
    s = load(ROOT / "scenarios" / "consensus_fixed.toml")
    model, d = s.model, s.model.design(s)
    configs = model.agent_configs(s, d)
    graph = s.topology.graph_at(0)
    i = 1
    leaders = tuple(sorted(graph.leaders_of(i)))

    def wiring(k: int) -> tuple[tuple[int, ...], frozenset[int]]:
        return leaders, graph.neighbours(i)

    def fresh() -> AgentAhead:
        agent = model.agents(s, [configs[i]])[i]
        states = s.initial_states()
        replica = model.local_plant(s, {j: states[j] for j in (i, *leaders)}, i)
        return _committed_at_0(AgentAhead(agent, replica, i, wiring))

    ahead = _ahead_to_its_first_event(fresh(), s.n_samples)
    f = ahead.at
    assert 1 < f < s.n_samples and ahead.out and ahead.out[0].kind == "trigger"
    for k in (1, 7, 8, 9, f - 1):
        if not 0 < k < f:
            continue
        probe, step = _rewound_and_stepped(fresh, k, s.n_samples)
        assert np.array_equal(probe.state(), step.state())
        assert probe.agent.estimates.keys() == step.agent.estimates.keys()
        assert all(np.array_equal(probe.agent.estimates[j], step.agent.estimates[j]) for j in step.agent.estimates)
    out = ahead.out
    ahead.rewind(f)  # sensed again where it broadcast: the same broadcasts
    assert ahead.at == f and [(b.seq, b.kind, b.state.tolist()) for b in ahead.out] == [(b.seq, b.kind, b.state.tolist()) for b in out]
    with pytest.raises(ValueError, match="outside"):
        ahead.rewind(f + 1)


def test_a_bank_run_ahead_and_rewound_is_the_bank_run_sample_by_sample() -> None:
    """agent/lookahead.py BankAhead: three agents of consensus_fixed as one bank on one replica, run
    ahead to the first broadcast of any of them and rewound to earlier samples: the same states,
    inputs and estimates as the bank driven one sample at a time on the full plant."""
    from etswarm.agent.bank import Wiring

    s = load(ROOT / "scenarios" / "consensus_fixed.toml")
    model, d = s.model, s.model.design(s)
    configs = model.agent_configs(s, d)
    ids = (1, 2, 3)
    graph = s.topology.graph_at(0)
    wiring = Wiring("g", tuple(tuple(sorted(graph.leaders_of(i))) for i in ids), tuple(graph.neighbours(i) for i in ids))
    fed = sorted({j for f in wiring.fed for j in f})

    def fresh() -> BankAhead:
        states = s.initial_states()
        return _committed_at_0(BankAhead(model.bank(s, [configs[i] for i in ids]),
                                         model.bank_plant(s, {j: states[j] for j in (*ids, *fed)}, ids), lambda k: wiring))

    ahead = _ahead_to_its_first_event(fresh(), s.n_samples)
    f = ahead.at
    assert 1 < f < s.n_samples and ahead.out and {b.sender for b in ahead.out} <= set(ids)
    assert ahead.samples_run == 3 * (f + 1)  # agent-samples
    for k in sorted({1, 2, f // 2, f - 1} & set(range(1, f))):
        probe, step = _rewound_and_stepped(fresh, k, s.n_samples)
        assert all(np.array_equal(probe.state(i), step.state(i)) for i in ids)
        assert all(np.array_equal(probe.inputs_of(i), step.inputs_of(i)) for i in ids)
        assert np.array_equal(probe.bank.H, step.bank.H)  # the estimates


class _FiresAt:
    """A toy agent that broadcasts at the given samples, and its replica: only when it runs ahead matters."""

    def __init__(self, fires: set[int]) -> None:
        self.fires = fires
        self.x = np.zeros(1)

    def sense(self, k: int, x: np.ndarray, leaders: dict[int, np.ndarray], neighbours: frozenset[int], *,
              allow_gap: bool = False) -> list[Broadcast]:
        return [Broadcast(1, k, 0, "trigger", x)] if k in self.fires else []

    def control(self) -> np.ndarray:
        return np.zeros(1)

    def step(self, inputs: dict[int, np.ndarray]) -> None:
        self.x = self.x + 1.0

    def state(self, i: int) -> np.ndarray:
        return self.x


def test_the_look_ahead_window_shrinks_after_events_and_grows_while_nothing_happens() -> None:
    """agent/lookahead.py: the next window is EVENT_GROWTH times the stretch just ended by the agent's own
    broadcast or by a delivery, QUIET_GROWTH times the window that ran out with nothing happening,
    within WINDOW_MIN .. WINDOW_MAX. Where it stops changes no value, only the work a rewind wastes."""
    from etswarm.agent.lookahead import EVENT_GROWTH, QUIET_GROWTH, WINDOW_MAX, WINDOW_MIN

    a = AgentAhead(_FiresAt({100, 400}), _FiresAt(set()), 1, lambda k: ((), frozenset()))
    a.start()
    a.commit()
    assert a.window == WINDOW_MIN
    a.run_ahead(10**6)  # nothing within its first window: it reports at the window's end
    assert a.at == WINDOW_MIN and not a.out
    a.commit()
    assert a.window == QUIET_GROWTH * WINDOW_MIN
    a.run_ahead(10**6)  # its own broadcast at 100
    assert a.at == 100 and a.out
    a.commit()
    assert a.window == max(WINDOW_MIN, EVENT_GROWTH * (100 - WINDOW_MIN))
    a.run_ahead(10**6)
    assert a.at == 100 + a.window and not a.out
    a.rewind(150)  # a delivery at 150: a stretch of 50 a delivery ended
    a.commit()
    assert a.window == EVENT_GROWTH * 50
    a.run_ahead(10**6)  # to 250, quietly
    assert a.at == 250 and not a.out
    a.commit()
    assert a.window == QUIET_GROWTH * 100
    for _ in range(6):  # its second broadcast at 400, then nothing: QUIET_GROWTH each time, up to WINDOW_MAX
        a.run_ahead(10**6)
        a.commit()
    assert a.committed > 400 and a.window == WINDOW_MAX


# -- continuous time ------------------------------------------------------------------------------------
def _continuous(s: Any, grid_s: float, certified: bool = False) -> Any:
    from etswarm.models.consensus.continuous_time import ContinuousTime

    d = s.model.design(s)
    c = d.c_certified if certified else {i: float(s.model.agent_configs(s, d)[i]["trigger"]["c"]) for i in s.followers}
    return ContinuousTime(s, d.K, c, grid_s=grid_s).run(), d


def test_continuous_time_events_do_not_depend_on_the_grid_that_brackets_them(tmp_path: Path) -> None:
    """The grid only brackets the roots: a quarter of the step finds the same events at the same instants."""
    for name, duration in (("consensus_fixed", 1.0), ("consensus_switching", 1.5), ("containment", 0.6)):
        s = load(write(tmp_path, short(name, duration), f"{name}.toml"))
        coarse, _ = _continuous(s, 1e-4)
        fine, _ = _continuous(s, 2.5e-5)
        assert [(i, kind) for _, i, kind in coarse.events] == [(i, kind) for _, i, kind in fine.events], name
        assert max(abs(a[0] - b[0]) for a, b in zip(coarse.events, fine.events, strict=True)) < 1e-12, name
        assert any(kind == "switch" for _, _, kind in coarse.events) == (name == "consensus_switching")


def test_continuous_time_intervals_beside_the_sampled_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """With the given c the sampled run (dt = 1 ms) is close to the continuous-time scheme: the same
    broadcasts and mean intervals within 15% (sampling at 1 ms loses a few events of agent 4, whose
    intervals are shortest), and the instants are not on the samples."""
    path = write(tmp_path, short("consensus_fixed", 2.0))
    assert main(["run", str(path), "--time", "continuous", "--out", str(tmp_path / "o")]) == 0
    body = json.loads((tmp_path / "o" / "continuous.json").read_text())
    assert "certified bound" in capsys.readouterr().out
    for i, r in body["agents"].items():
        assert abs(r["broadcasts"] - r["sampled"]["broadcasts"]) <= 0.15 * r["sampled"]["broadcasts"] + 1, i
        assert abs(r["mean_interval_s"] - r["sampled"]["mean_interval_s"]) <= 0.15 * r["sampled"]["mean_interval_s"], i
    with open(tmp_path / "o" / "continuous_events.csv") as fh:
        times = [float(row["t"]) for row in csv.DictReader(fh)]
    assert len(times) == sum(r["broadcasts"] for r in body["agents"].values())
    assert any(t * 1000 != round(t * 1000) for t in times)  # instants, not samples


def test_with_the_certified_threshold_no_interval_is_below_the_certified_bound(tmp_path: Path) -> None:
    """(4-32): with c_i of (4-20) the inter-event intervals are bounded below; the run's smallest."""
    s = load(write(tmp_path, short("consensus_fixed", 0.002)))
    run_, d = _continuous(s, 1e-4, certified=True)
    for i in s.followers:
        iv = run_.intervals(i)
        assert len(iv) > 20 and min(iv) >= d.tau_bound_s[i], i


def test_continuous_time_refuses_what_it_does_not_model(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    lossy = write(tmp_path, short("consensus_fixed", 1.0, netem={"loss": 0.1}), "lossy.toml")
    assert main(["run", str(lossy), "--time", "continuous", "--out", str(tmp_path / "a")]) == 2
    assert "--time" in capsys.readouterr().err
    other = write(tmp_path, short("consensus_fixed", 1.0, **rule("periodic", period=10)), "periodic.toml")
    assert main(["run", str(other), "--time", "continuous", "--out", str(tmp_path / "b")]) == 2
    assert "estimate trigger" in capsys.readouterr().err


def test_a_round_marker_with_deliveries_for_another_hosts_agent_is_refused() -> None:
    from etswarm.contracts.keys import Keys
    from etswarm.contracts.messages import Ahead, Broadcast, Delivery, Routed
    from etswarm.runtime.admission import Facts, problem

    keys = Keys("r1")
    facts = Facts({"h0": frozenset({1, 2}), "h1": frozenset({3})}, frozenset({1, 2, 3}), frozenset({0, 1, 2, 3}), 100, 2)
    b = Broadcast(3, 10, 0, "trigger", np.zeros(2))
    assert problem("routed", keys.routed_to("h0"), Routed(10, {1: 1}, (), (Delivery(1, 10, b),)), facts) is None
    assert "host h0's marker" in str(problem("routed", keys.routed_to("h0"), Routed(10, {3: 1}, (), (Delivery(3, 10, b),)), facts))
    assert "of sample 12" in str(problem("routed", keys.routed_to("h0"), Routed(12, {1: 1}, (), (Delivery(1, 10, b),)), facts))
    # a host's report carries only its own agents' broadcasts, of the sample it names
    assert problem("ahead", keys.ahead("h1"), Ahead(11, "h1", 10, (b,)), facts) is None
    assert "not host h0's" in str(problem("ahead", keys.ahead("h0"), Ahead(11, "h0", 10, (b,)), facts))
    assert "sample 10 in a report of sample 12" in str(problem("ahead", keys.ahead("h1"), Ahead(11, "h1", 12, (b,)), facts))


def test_agents_may_sense_each_other_while_their_last_broadcasts_are_within_radius_and_twice_the_slack() -> None:
    from etswarm.contracts.capabilities import Proximity
    from etswarm.runtime.proximity import Nearness

    near = Nearness(Proximity(radius=5.0, slack=0.5), [3, 1, 2], 2)
    assert near.partners() == {1: (2, 3), 2: (1, 3), 3: (1, 2)}  # nobody heard from yet: anyone may be anywhere
    near.broadcast([Broadcast(1, 0, 0, "initial", np.array([0.0, 0.0])), Broadcast(2, 0, 0, "initial", np.array([5.9, 0.0])),
                    Broadcast(3, 0, 0, "initial", np.array([0.0, 6.1]))])
    assert near.partners() == {1: (2,), 2: (1,)}  # 5.9 <= 5 + 2 * 0.5 < 6.1
    near.broadcast([Broadcast(2, 7, 1, "trigger", np.array([20.0, 0.0]))])
    assert near.partners() == {}
    near.broadcast([Broadcast(3, 9, 1, "trigger", np.array([np.nan, 0.0]))])  # a diverged state: close to everyone
    assert near.partners() == {1: (3,), 2: (3,), 3: (1, 2)}
    with pytest.raises(ValueError, match="radius and slack >= 0"):
        Nearness(Proximity(radius=-1.0, slack=0.0), [1], 2)


def test_the_exchange_of_true_states_travels_checked() -> None:
    from etswarm.contracts import codec
    from etswarm.contracts.codec import DecodeError
    from etswarm.contracts.messages import Ahead, Routed

    x = np.array([1.5, -2.0])
    marker = codec.decode(codec.encode(Routed(10, {}, (), (), (1, 2), {2: x, 3: 2 * x})))
    assert isinstance(marker, Routed) and marker.tight == (1, 2) and set(marker.sensed) == {2, 3} and not marker.asks
    assert np.array_equal(marker.sensed[3], 2 * x)
    ask = codec.decode(codec.encode(Routed(10, {}, asks=(4,))))
    assert isinstance(ask, Routed) and ask.asks == (4,) and not ask.tight and not ask.sensed
    answer = codec.decode(codec.encode(Ahead(10, "h0", 10, (), {4: x})))
    assert isinstance(answer, Ahead) and np.array_equal(answer.states[4], x) and not answer.broadcasts
    plain = codec.encode(Routed(10, {1: 0}))  # nothing of it in the other models' markers
    assert b"tight" not in plain and b"asks" not in plain
    import msgpack

    for field, value in (("tight", ["1"]), ("asks", [-1]), ("xs", {1: "x"})):
        body = msgpack.unpackb(plain, strict_map_key=False)
        body[field] = value
        with pytest.raises(DecodeError, match=field):
            codec.decode(msgpack.packb(body))
