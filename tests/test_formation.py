"""Chapter 3: formation control with connectivity maintenance under intermittent sensing
(models/formation/model.py, models/formation/bank.py, models/formation/plant.py)."""
from __future__ import annotations

import copy
import itertools
import json
import math
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from etswarm.contracts.messages import Broadcast, Delivery
from etswarm.contracts.scenario import load
from etswarm.models.formation.bank import FormationBank, StopGoAgent
from etswarm.models.formation.navigation import NavigationGains, navigation
from etswarm.models.formation.plant import KinematicPlant
from etswarm.netem.links import Link
from etswarm.orchestrator.cli import main

from tests.helpers import to_toml

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "scenarios" / "formation_stopgo.toml"
G = NavigationGains()


def shipped(duration: float | None = None, **changes: Any) -> dict[str, Any]:
    with open(SHIPPED, "rb") as fh:
        data = tomllib.load(fh)
    if duration is not None:
        data["duration"] = duration
    data.update(changes)
    return data


def problems_of(tmp_path: Path, data: dict[str, Any], capsys: pytest.CaptureFixture[str]) -> str:
    path = tmp_path / "f.toml"
    path.write_text(to_toml(data))
    assert main(["validate", str(path)]) == 2
    return capsys.readouterr().err


# -- the agent -------------------------------------------------------------------------------------
def deliver(agent: StopGoAgent, sender: int, at: np.ndarray, sample: int, seq: int) -> bool:
    return agent.receive(Delivery(agent.id, sample, Broadcast(sender, sample, seq, "trigger", np.array(at, dtype=float))))


def test_an_agent_moves_only_while_it_senses_every_formation_neighbour() -> None:
    a = StopGoAgent(1, {2: [-10.0, 0.0], 3: [0.0, -10.0]}, [], G)
    out = a.sense(0, np.array([0.0, 0.0]), {}, frozenset({2, 3}))
    assert [b.kind for b in out] == ["initial"]
    deliver(a, 2, [8.0, 0.0], 0, 0)
    assert not a.senses_all() and a.control().tolist() == [0.0, 0.0]  # 3 unheard: V_u, u = 0 (3-9)
    deliver(a, 3, [0.0, 12.0], 0, 0)
    u = a.control()
    expected = -G.Gamma * navigation(np.zeros(2), {2: (np.array([8.0, 0.0]), np.array([-10.0, 0.0])),
                                                   3: (np.array([0.0, 12.0]), np.array([0.0, -10.0]))}, [], G).gradient[0]
    assert u.tolist() == expected.tolist() and a.moving
    assert [b.kind for b in a.sense(1, np.array([0.1, 0.0]), {}, frozenset({2, 3}))] == ["trigger"]
    assert a.control().tolist() == [0.0, 0.0]  # hold = 0: last sample's positions do not count now
    assert a.moving_samples == 1


def test_a_neighbour_beyond_the_sensing_range_is_refused_and_counted_as_a_range_drop() -> None:
    a = StopGoAgent(1, {2: [-10.0, 0.0]}, [], G)
    a.sense(0, np.zeros(2), {}, frozenset({2}))
    assert not deliver(a, 2, [25.0, 0.0], 0, 0)  # d = R_s: the link fails
    assert deliver(a, 2, [24.9, 0.0], 0, 1)
    assert a.link_drops() == {2: {"range": 1}}
    assert not deliver(a, 2, [24.0, 0.0], 0, 1) and a.stale == 1  # a copy already applied


def test_agents_and_obstacles_within_delta_1_are_sensed_onboard() -> None:
    a = StopGoAgent(1, {2: [-10.0, 0.0]}, [[3.0, 0.0], [30.0, 0.0]], G)
    a.sense(0, np.zeros(2), {2: np.array([4.0, 0.0]), 3: np.array([0.0, 4.5]), 4: np.array([0.0, 9.0])}, frozenset({2}))
    assert sorted(map(tuple, a.near)) == [(0.0, 4.5), (3.0, 0.0), (4.0, 0.0)]  # 4 and the far obstacle are outside delta_1
    assert a.senses_all()  # neighbour 2 is within delta_1: sensed without a message (Assumption 3.5)
    u = a.control()
    expected = -G.Gamma * navigation(np.zeros(2), {2: (np.array([4.0, 0.0]), np.array([-10.0, 0.0]))}, a.near, G).gradient[0]
    assert u.tolist() == expected.tolist()


def test_the_moved_publication_rule_sends_on_motion_and_heartbeat_and_holds_a_silent_neighbour() -> None:
    a = StopGoAgent(1, {2: [-10.0, 0.0]}, [], G, publish="moved", threshold=0.5, heartbeat=3, hold=3)
    kinds = [[b.kind for b in a.sense(k, np.array([x, 0.0]), {}, frozenset({2}))] for k, x in enumerate([0.0, 0.3, 0.6, 0.7, 0.8, 0.9, 1.0])]
    assert kinds == [["initial"], [], ["trigger"], [], [], ["heartbeat"], []]
    b = StopGoAgent(1, {2: [-10.0, 0.0]}, [], G, publish="moved", threshold=0.5, heartbeat=3, hold=3)
    b.sense(0, np.zeros(2), {}, frozenset({2}))
    deliver(b, 2, [9.0, 0.0], 0, 0)
    for k in (1, 2, 3):
        b.sense(k, np.zeros(2), {}, frozenset({2}))
        assert b.senses_all()
    b.sense(4, np.zeros(2), {}, frozenset({2}))
    assert not b.senses_all()


@pytest.mark.parametrize("publish", ["every_sample", "moved"])
def test_a_bank_of_all_agents_computes_each_agent_as_a_bank_of_one_does(publish: str) -> None:
    """The agents of the shipped formation, with messages that arrive only now and then (the hold and
    heartbeat at work), some from beyond R_s: one bank of six and six banks of one send the same
    broadcasts, refuse the same messages and compute the same inputs, bit for bit."""
    s = load(SHIPPED)
    sensing = {"publish": publish, "threshold": 0.05, "heartbeat": 4, "hold": 4} if publish == "moved" else {}
    offsets = {i: s.params.offsets_of(i) for i in s.followers}
    ids = list(s.followers)
    whole = FormationBank(ids, offsets, s.params.obstacles, G, **sensing)  # type: ignore[arg-type]
    ones = [StopGoAgent(i, offsets[i], s.params.obstacles, G, **sensing) for i in ids]  # type: ignore[arg-type]
    graph = next(iter(s.graphs.values()))
    x = s.initial_states()
    rng = np.random.default_rng(7)
    from etswarm.agent.bank import Wiring
    wiring = Wiring("g", tuple(tuple(j for j in ids if j != i) for i in ids), tuple(graph.neighbours(i) for i in ids))
    moved = 0
    for k in range(400):
        sent = whole.sense(k, x, x, wiring)
        alone = [b for a in ones for b in a.sense(k, x[a.id], {j: x[j] for j in ids if j != a.id}, graph.neighbours(a.id))]
        assert [(b.sender, b.seq, b.kind, b.state.tolist()) for b in sent] == [(b.sender, b.seq, b.kind, b.state.tolist()) for b in alone]
        far = {j: x[j] + (30.0 if k % 9 == 0 else 0.0) for j in ids}  # now and then a position from beyond R_s
        deliveries = sorted((Delivery(j, k, Broadcast(b.sender, k, b.seq, b.kind, far[b.sender])) for b in sent
                             for j in sorted(graph.neighbours(b.sender)) if rng.random() < 0.4), key=lambda d: (d.receiver, d.broadcast.sender))
        whole.receive(deliveries)
        for a in ones:
            for d in deliveries:
                if d.receiver == a.id:
                    a.receive(d)
        u = whole.control()
        assert all(u[a.id].tolist() == a.control().tolist() for a in ones)
        moved += int(whole.moving.sum())
        x = {i: x[i] + s.dt * 40 * u[i] for i in ids}
    assert 0 < moved < 6 * 400 and whole.link_drops() and whole.stale() == {a.id: a.stale for a in ones}
    assert whole.link_drops() == {f"{j}->{a.id}": c for a in ones for j, c in a.link_drops().items()}


def test_the_time_to_10_percent_is_of_the_formation_error_the_figure_draws() -> None:
    """One definition (TotalsItsError): the sum over pairs, within 10% of its initial value. Here agent
    1's error rises to 2 (above 10% of the largest initial error, 10) while the total falls below 10%
    of its own initial value: the run is within 10% from then on, by the formation error."""
    from etswarm.orchestrator.outputs.record import Trace, error_series, time_to

    s = load(SHIPPED)
    trace = Trace(list(s.followers), 2)
    zero = {i: np.zeros(2) for i in s.followers}
    for k, (first, others) in enumerate([(1.0, 10.0), (1.5, 5.0), (2.0, 0.01), (2.0, 0.02), (1.8, 0.01)]):
        trace.append(k * 100, {i: first if i == 1 else others for i in s.followers}, zero)
    series, initial = error_series(s, trace)
    assert series.tolist() == pytest.approx([25.5, 13.25, 1.025, 1.05, 0.925]) and initial.tolist() == [25.5]  # (e_1 + 5 e) / 2
    assert time_to(s, trace, 0.1) == pytest.approx(200 * s.dt)
    assert time_to(s, trace, 0.01) is None


# -- the plant -------------------------------------------------------------------------------------
def test_the_plant_integrates_q_dot_u_exactly_and_flags_lost_connectivity_and_collisions() -> None:
    p = KinematicPlant(0.5, {1: np.array([0.0, 0.0]), 2: np.array([10.0, 0.0])}, [1, 2], [(1, 2)], [[0.0, 20.0]], 25.0, 5.0)
    p.step({1: np.array([0.0, 2.0]), 2: np.array([0.0, 0.0])})
    assert p.states()[1].tolist() == [0.0, 1.0]
    assert p.checks()["violations"] == [] and not p.checks()["entered_delta_1"]
    for _ in range(19):  # agent 1 walks into the obstacle at (0, 20)
        p.step({1: np.array([0.0, 2.0]), 2: np.array([32.0, 0.0])})
    c = p.checks()
    assert c["min_obstacle_distance"]["value"] == 0.0 and c["collisions"] >= 1 and c["entered_delta_1"]
    assert not c["connectivity_kept"] and c["max_pair_distance"]["pair"] == [1, 2]
    assert any("connectivity lost" in v for v in c["violations"]) and any("hit obstacle 0" in v for v in c["violations"])


# -- validation ------------------------------------------------------------------------------------
def test_the_shipped_scenario_validates_and_its_choices_satisfy_the_assumptions() -> None:
    s = load(SHIPPED)
    p = s.params
    assert (p.gains.R_s, p.gains.delta_1, p.gains.delta_2, p.gains.k, p.gains.Gamma) == (25.0, 5.0, 5.0, 0.1, 500.0)
    norms = {(i, j): math.hypot(*c) for (i, j), c in p.offsets.items() if i < j}
    assert norms == pytest.approx({(1, 4): 5 * math.sqrt(5), (2, 5): 5 * math.sqrt(5), (4, 6): 5 * math.sqrt(5),
                                   (5, 6): 5 * math.sqrt(5), (2, 3): 10.0})
    assert len(p.obstacles) == 3 and s.netem.default.updown is not None and s.netem.default.updown.p_up == 0.5
    d = s.model.design(s)
    assert s.dt < d.dt_max and d.residual < 1e-12


@pytest.mark.parametrize("change, expected", [
    (lambda d: d["formation"]["offsets"].update({"4-1": [10.0, -4.0]}), 'formation.offsets."4-1": [10.0, -4.0] -- c_41 = -c_14'),
    (lambda d: d["formation"]["offsets"].update({"2-3": [-4.0, 0.0]}), "delta_1 = 5 < |c_ij| < R_s - delta_2 = 20 (Assumption 3.4); |c_23| = 4"),
    (lambda d: d["formation"]["offsets"].update({"2-3": [-21.0, 0.0]}), "|c_23| = 21"),
    (lambda d: d["agents"][2].update({"x0": [200.0, 0.0]}), "formation neighbours inside the feedback range R_s = 25 at t = 0 (Assumption 3.3)"),
    (lambda d: d["agents"][1].update({"x0": [d["agents"][0]["x0"][0] + 1.0, d["agents"][0]["x0"][1]]}), "no two agents within delta_1 = 5 at t = 0"),
    (lambda d: d["formation"].update({"obstacles": [[d["agents"][0]["x0"][0], d["agents"][0]["x0"][1] + 4.0]]}),
     "formation.obstacles[0]"),
    (lambda d: d.update({"dt": 0.001}), "dt: 0.001 -- dt < 1 / (Gamma lambda_max(L_f)) = 0.000535898"),
    (lambda d: d["graphs"]["formation"].update({"edges": d["graphs"]["formation"]["edges"] + [[1, 3]]}),
     "an offset c_13 for every formation pair"),
    (lambda d: (d["graphs"]["formation"].update({"edges": d["graphs"]["formation"]["edges"] + [[1, 3]]}),
                d["formation"]["offsets"].update({"1-3": [-30.0, 0.0]})), "|c_13| = 30"),
    (lambda d: d.update({"sensing": {"publish": "moved", "threshold": 0.1}}), "sensing.heartbeat: 0 -- a number of samples >= 1"),
    (lambda d: d["formation"].update({"Gamma": -1}), "formation.Gamma: -1 -- a positive number"),
])
def test_validation_refuses_what_breaks_the_assumptions(tmp_path: Path, capsys: pytest.CaptureFixture[str], change: Any,
                                                       expected: str) -> None:
    data = copy.deepcopy(shipped())
    change(data)
    assert expected in problems_of(tmp_path, data, capsys)


def test_offsets_inconsistent_around_a_cycle_are_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = copy.deepcopy(shipped())
    off = data["formation"]["offsets"]
    c14, c46 = np.array(off["1-4"]), np.array(off["4-6"])
    data["graphs"]["formation"]["edges"].append([1, 6])
    off["1-6"] = (c14 + c46 + np.array([3.0, 0.0])).tolist()  # off by 3 around the cycle 1-4-6
    err = problems_of(tmp_path, data, capsys)
    assert "offsets that add up to zero around every cycle" in err


# -- runs ------------------------------------------------------------------------------------------
def test_both_engines_give_the_same_sensing_counts_trace_and_events(tmp_path: Path) -> None:
    path = tmp_path / "f.toml"
    path.write_text(to_toml(shipped(0.4, netem={"updown": {"p_up": 0.5, "period": 0.2}})))  # 1000 samples, 2 draws of the links
    outs = {}
    for engine, extra in (("inprocess", []), ("distributed", ["--agents-per-process", "2"])):
        assert main(["run", str(path), "--engine", engine, "--out", str(tmp_path / engine), "--quiet", *extra]) == 0
        outs[engine] = json.loads((tmp_path / engine / "results.json").read_text())
    ref, dist = outs["inprocess"], outs["distributed"]
    for name in ("trace.csv", "events.csv"):
        assert (tmp_path / "distributed" / name).read_bytes() == (tmp_path / "inprocess" / name).read_bytes()
    assert dist["messages"] == ref["messages"] and dist["checks"] == ref["checks"]
    assert ref["objective"] == "formation" and sum(ref["broadcasts"].values()) == 6 * 1000
    links = ref["messages"]["per_link"]
    assert sorted(links) == sorted(f"{a}->{b}" for i, j in [(1, 4), (2, 5), (4, 6), (5, 6), (2, 3)] for a, b in ((i, j), (j, i)))
    s = load(path)
    for key, c in links.items():
        i, j = map(int, key.split("->"))
        down = sum(not Link(i, j, s.netem.spec(i, j), s.netem.seed).up(k) for k in range(1000))
        assert c["sent"] == 1000 and c["dropped_by"]["down"] == down and c["delivered"] + c["dropped"] == c["sent"]
    assert any(c["dropped_by"]["down"] for c in links.values())  # (this seed: some link is down in one of the draws)
    up = {key: c["delivered"] for key, c in links.items()}
    assert all(up[f"{i}->{j}"] == up[f"{j}->{i}"] for i, j in [(1, 4), (2, 5), (4, 6), (5, 6), (2, 3)])  # one draw for both directions
    assert ref["checks"]["connectivity_kept"] and ref["checks"]["violations"] == [] and ref["checks"]["samples_checked"] == 1001


def test_a_run_that_breaks_the_checks_fails_regress(tmp_path: Path) -> None:
    from etswarm.orchestrator.outputs.results import Results
    from etswarm.orchestrator.studies.regress import Tolerance, compare

    path = tmp_path / "f.toml"
    path.write_text(to_toml(shipped(0.01)))
    assert main(["run", str(path), "--engine", "inprocess", "--out", str(tmp_path / "r"), "--quiet"]) == 0
    data = json.loads((tmp_path / "r" / "results.json").read_text())
    r = Results.from_json(data)
    base = {"messages": r.messages_per_agent(), "final_error": r.final_error}
    assert compare("f", base, r, Tolerance(0, 0.0, 1e-9))[0]
    data["checks"]["violations"] = ["collision at t = 0.004 s: agents 1 and 4 met"]
    ok, lines = compare("f", base, Results.from_json(data), Tolerance(0, 0.0, 1e-9))
    assert not ok and "agents 1 and 4 met" in lines[0]


@pytest.mark.parametrize("seed", [3, 4, 5])
def test_other_seeded_initial_positions_keep_connectivity_and_avoid_collisions_at_every_sample(tmp_path: Path, seed: int) -> None:
    """Random x0 around the shipped ones (rejection-sampled until the assumptions validate), another
    link seed: the plant's per-sample checks find nothing broken over 3 s (7 500 samples)."""
    rng = np.random.default_rng(seed)
    base = shipped(3.0)
    for _attempt in range(200):
        data = copy.deepcopy(base)
        for agent in data["agents"]:
            agent["x0"] = (np.array(agent["x0"]) + rng.uniform(-4.0, 4.0, 2)).round(3).tolist()
        data["netem"] = {"updown": {"p_up": 0.5, "period": 1.0}, "seed": seed}
        path = tmp_path / "f.toml"
        path.write_text(to_toml(data))
        try:
            load(path)
            break
        except Exception:
            continue
    else:
        pytest.fail("no admissible x0 in 200 draws")
    assert main(["run", str(path), "--engine", "inprocess", "--out", str(tmp_path / "r"), "--quiet"]) == 0
    checks = json.loads((tmp_path / "r" / "results.json").read_text())["checks"]
    assert checks["violations"] == [] and checks["connectivity_kept"] and checks["collisions"] == 0
    assert checks["samples_checked"] == 7501 and checks["max_pair_distance"]["value"] < G.R_s
    assert checks["min_agent_distance"]["value"] > 0 and checks["min_obstacle_distance"]["value"] > 0


def test_report_draws_the_chapter_3_figures(tmp_path: Path) -> None:
    pytest.importorskip("matplotlib", reason="the report extra (pip install 'etswarm[report]') is not installed")
    path = tmp_path / "f.toml"
    path.write_text(to_toml(shipped(1.0)))
    assert main(["run", str(path), "--engine", "inprocess", "--out", str(tmp_path / "r"), "--quiet"]) == 0
    assert main(["report", str(tmp_path / "r")]) == 0
    names = {p.name for p in (tmp_path / "r" / "report").iterdir()}
    assert {"formation_plane.png", "pair_distances.png", "link_states.png", "formation_error.png", "errors.png"} <= names
    assert (tmp_path / "r" / "run.rrd").stat().st_size > 0


def test_the_stop_go_the_agents_did_is_recorded_from_the_run_and_drawn(tmp_path: Path) -> None:
    """Links that drop (netem updown): the plant records each agent's samples with u_i = 0 (stopped, V_u
    of (3-9)) as intervals in results.json's checks, and the report draws them (stop_go.png): what the
    agents did, not a redraw of netem's process."""
    pytest.importorskip("matplotlib", reason="the report extra (pip install 'etswarm[report]') is not installed")
    path = tmp_path / "f.toml"
    path.write_text(to_toml(shipped(0.8, netem={"updown": {"p_up": 0.5, "period": 0.2}})))
    assert main(["run", str(path), "--engine", "inprocess", "--out", str(tmp_path / "r"), "--quiet"]) == 0
    res = json.loads((tmp_path / "r" / "results.json").read_text())
    stopped = res["checks"]["stopped"]
    assert set(stopped) == {str(i) for i in range(1, 7)} and any(stopped.values())
    for runs in stopped.values():
        assert all(0 <= a <= b < res["samples"] for a, b in runs) and all(b + 1 < c for (_, b), (c, _) in itertools.pairwise(runs))
    assert main(["report", str(tmp_path / "r")]) == 0
    assert (tmp_path / "r" / "report" / "stop_go.png").stat().st_size > 5_000


def test_the_plant_names_a_period_2_oscillation_of_the_explicit_step_and_only_that() -> None:
    """An input that reverses at every sample without dying out is the explicit step's period-2 cycle (a goal
    within delta_1 of an obstacle raises the loop's gain by 1 / beta_i^(1/k)); a damped one, a smooth one and
    one broken by Stop-Go's u = 0 are not."""
    def run(inputs: list[np.ndarray]) -> dict[str, Any]:
        plant = KinematicPlant(0.001, {1: np.array([0.0, 0.0]), 2: np.array([8.0, 0.0])}, [1, 2], [(1, 2)], [], 25.0, 5.0)
        for u in inputs:
            plant.step({1: u, 2: np.zeros(2)})
        return plant.checks()

    flip = [np.array([1.0, 0.5]) * (-1.0) ** k for k in range(400)]
    out = run(flip)
    assert out["oscillating"] == {"1": {"t": pytest.approx(0.001), "samples": 399, "step": pytest.approx(0.001 * math.hypot(1.0, 0.5))}}
    assert any("agent 1's input reversed at every sample for 399 samples from t = 0.001 s" in v for v in out["summary"])
    assert not out["violations"]
    assert run([np.array([1.0, 0.0]) * (-0.98) ** k for k in range(400)])["oscillating"] == {}  # damped: 0.98^200 = 0.02
    assert run([np.array([1.0, 0.0])] * 400)["oscillating"] == {}
    broken = [u if k % 150 else np.zeros(2) for k, u in enumerate(flip)]  # a stop every 150 samples: never 200 in a row
    assert run(broken)["oscillating"] == {}


def test_a_goal_within_delta_1_of_an_obstacle_oscillates_at_a_large_dt_and_the_run_says_so(tmp_path: Path) -> None:
    """Two agents whose goal puts agent 1 at about 4 of an obstacle (delta_1 = 5, so beta_1 < 1 there): at
    dt = 0.9 ms, inside the model's dt check (1 / (Gamma lambda_max) = 1 ms, which assumes beta = 1), the
    explicit step settles into a period-2 cycle from t = 19.4 s; the summary names it."""
    data = {"name": "near_obstacle", "model": "formation_stopgo", "dt": 0.0009, "duration": 19.8, "seed": 1,
            "agents": [{"id": 1, "role": "follower", "x0": [-10.0, 0.0]}, {"id": 2, "role": "follower", "x0": [10.0, 0.0]}],
            "graphs": {"formation": {"edges": [[1, 2]]}},
            "formation": {"R_s": 25.0, "delta_1": 5.0, "delta_2": 5.0, "k": 0.1, "Gamma": 500.0, "obstacles": [[-4.0, 3.0]],
                          "offsets": {"1-2": [-8, 0]}},
            "sensing": {"publish": "every_sample"}}
    path = tmp_path / "near.toml"
    path.write_text(to_toml(data))
    assert main(["run", str(path), "--engine", "inprocess", "--out", str(tmp_path / "run"), "--quiet"]) == 0
    checks = json.loads((tmp_path / "run" / "results.json").read_text())["checks"]
    assert set(checks["oscillating"]) == {"1", "2"} and checks["oscillating"]["1"]["t"] == pytest.approx(19.41, abs=0.01)
    assert any("the explicit step oscillates with period 2" in line for line in checks["summary"])
    assert checks["min_obstacle_distance"]["value"] < 5.0 and not checks["violations"]
