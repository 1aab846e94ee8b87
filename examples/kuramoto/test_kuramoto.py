"""The Kuramoto plug-in's own test: its parts on hand-computed cases, and a run that synchronises."""
import json
import math
from pathlib import Path

import numpy as np
from etswarm.contracts.messages import Broadcast, Delivery
from etswarm.orchestrator.cli import main
from kuramoto import Kuramoto, Oscillator, Phases

HERE = Path(__file__).parent


def test_an_oscillator_broadcasts_when_its_modelled_phase_drifts_by_more_than_c() -> None:
    a = Oscillator(1, omega=1.0, k=2.0, c=0.1, dt=0.01)
    (first,) = a.sense(0, np.array([0.0]), {}, frozenset({2}))
    assert first.kind == "initial" and first.seq == 0
    assert a.sense(1, np.array([0.01 + 0.1]), {}, frozenset({2})) == []  # model says 0.01: off by exactly c
    (b,) = a.sense(2, np.array([0.02 + 0.1001]), {}, frozenset({2}))
    assert b.kind == "trigger" and b.seq == 1 and b.state[0] == 0.02 + 0.1001
    assert a.control()[0] == 0.0  # no neighbour heard from yet
    assert a.receive(Delivery(1, 2, Broadcast(2, 1, 0, "initial", np.array([0.5]))))
    assert a.hat[2] == 0.5 + 0.01  # propagated by its one sample of delay
    assert a.control()[0] == 2.0 * math.sin(0.51 - 0.1201)
    assert not a.receive(Delivery(1, 2, Broadcast(2, 1, 0, "initial", np.array([0.5]))))  # a duplicate is stale
    assert a.stale == 1


def test_the_plant_integrates_a_held_input_exactly() -> None:
    p = Phases({1: np.array([0.5])}, omega=2.0, dt=0.1)
    p.step({1: np.array([1.0])})
    assert p.states()[1][0] == 0.5 + 0.1 * 3.0


def test_the_error_is_the_distance_to_the_circular_mean() -> None:
    errors = Kuramoto().errors({1: np.array([0.1]), 2: np.array([-0.1]), 3: np.array([2 * math.pi])}, None)
    assert errors[3] < 1e-12 and abs(errors[1] - 0.1) < 1e-12


def test_the_shipped_scenario_synchronises_with_few_messages(tmp_path: Path) -> None:
    assert main(["run", str(HERE / "kuramoto.toml"), "--engine", "inprocess", "--out", str(tmp_path), "--quiet"]) == 0
    res = json.loads((tmp_path / "results.json").read_text())
    assert res["model"] == "kuramoto" and res["objective"] == "synchrony" and res["design"] is None
    assert max(res["final_error"].values()) < 0.2 < max(res["initial_error"].values())
    assert sum(res["broadcasts"].values()) < 0.01 * res["continuous_broadcasts"] * 8
