"""Chapter 2 as a networked loop: the switched arm under output feedback (models/arm/model.py,
models/arm/control.py, models/arm/plant.py ArmPlant, models/arm/design.py)."""
from __future__ import annotations

import copy
import json
import math
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from etswarm.contracts.messages import Broadcast, Delivery
from etswarm.contracts.scenario import load
from etswarm.models.arm.control import ArmNode, ControllerAgent, Gains, desired, feedforward, filter_rate, torque
from etswarm.models.arm.model import Switching, SwitchingSignal
from etswarm.models.arm.plant import THETA_1, THETA_1_HAT, THETA_2, coriolis, friction, inertia, inertia_ratio
from etswarm.orchestrator.cli import main

from tests.helpers import distributed_is_inprocess, to_toml

ROOT = Path(__file__).resolve().parents[1]
G = Gains(2.0, 50.0)


def shipped(period: int = 1, duration: float | None = None, **changes: Any) -> dict[str, Any]:
    with open(ROOT / "scenarios" / f"arm_switch_{period}s.toml", "rb") as fh:
        data = tomllib.load(fh)
    if duration is not None:
        data["duration"] = duration
    data.update(changes)
    return data


def test_the_torque_and_the_filter_are_the_printed_laws_on_a_hand_computed_case() -> None:
    t, e, p = 0.3, np.array([0.2, -0.1]), np.array([10.5, -4.0])
    y = p - G.k * e  # (2-15): (0.5, 1.0)
    qd, vd, ad = desired(t)
    yd = inertia(qd[1], THETA_1_HAT) @ ad + coriolis(qd[1], vd, THETA_1_HAT) @ vd + friction(THETA_1_HAT) @ vd
    assert feedforward(t, THETA_1_HAT).tolist() == yd.tolist()
    expected = yd - G.k * G.a * y / (G.a - y * y) ** 2 + np.tanh(e)  # (2-13), Gamma = diag((a - y_j^2)^2)
    assert torque(t, e, p, THETA_1_HAT, G) == pytest.approx(expected, rel=1e-15)
    assert torque(t, e, p, THETA_1_HAT, G)[0] == pytest.approx(yd[0] - 50 * 2 * 0.5 / 1.75**2 + math.tanh(0.2), rel=1e-14)
    rate = filter_rate(G)(t, p, e)  # (2-16) with k' = 0
    assert rate[1] == pytest.approx(-(2 - 1.0) ** 2 * (1.0 - math.tanh(-0.1)) - 50 * (math.tanh(-0.1) + 2 * 1.0), rel=1e-14)
    with pytest.raises(ValueError, match=r"left the region where Gamma\^-1 of \(2-14\) exists"):
        torque(t, e, np.array([0.0, G.k * e[1] + 1.5]), THETA_1_HAT, G)  # y_2^2 = 2.25 >= a


def test_the_arm_node_holds_the_last_torque_and_the_controller_sends_only_on_a_new_q() -> None:
    node = ArmNode()
    assert [b.kind for b in node.sense(0, np.array([0.0, 0.0]), {}, frozenset({2}))] == ["initial"]
    assert node.control().tolist() == [0.0, 0.0]
    node.sense(1, np.array([0.0, 0.1]), {}, frozenset({2}))
    node.receive(Delivery(1, 1, Broadcast(2, 1, 0, "trigger", np.array([1.0, -2.0]))))
    assert node.control().tolist() == [1.0, -2.0]
    node.sense(2, np.array([0.0, 0.2]), {}, frozenset({2}))  # no torque arrives: the last one is held
    assert node.control().tolist() == [1.0, -2.0]
    ctl = ControllerAgent(G, (THETA_1_HAT, THETA_1_HAT), lambda k: 0, 1e-3, np.zeros(2))
    assert ctl.sense(0, np.zeros(2), {}, frozenset({1})) == []
    ctl.receive(Delivery(2, 0, Broadcast(1, 0, 0, "initial", np.zeros(2))))
    ctl.control()
    sent = ctl.sense(1, np.zeros(2), {}, frozenset({1}))
    assert len(sent) == 1 and sent[0].state.tolist() == torque(0.0, desired(0.0)[0], G.k * desired(0.0)[0], THETA_1_HAT, G).tolist()
    ctl.control()  # nothing new at sample 1
    assert ctl.sense(2, np.zeros(2), {}, frozenset({1})) == []


def test_the_event_triggered_sensor_publishes_on_change_and_heartbeat() -> None:
    node = ArmNode(threshold=0.01, heartbeat=3)
    kinds = [[b.kind for b in node.sense(k, np.array([x, 0.0]), {}, frozenset({2}))] for k, x in
             enumerate([0.0, 0.005, 0.011, 0.012, 0.013, 0.014, 0.03])]
    assert kinds == [["initial"], [], ["trigger"], [], [], ["heartbeat"], ["trigger"]]


def test_switching_signals_are_periodic_or_random_with_their_dwell() -> None:
    periodic = SwitchingSignal(Switching("periodic", 1.0, None, None, 0, 1, False), 0.001, 5000)
    assert [periodic(k) for k in (0, 999, 1000, 1999, 2000, 4999)] == [0, 0, 1, 1, 0, 0]
    assert periodic.switch_times(0.001, 5000) == [1.0, 2.0, 3.0, 4.0]  # one at t = 5 s, the end, acts on no sample
    second = SwitchingSignal(Switching("periodic", 3.0, None, None, 0, 2, False), 0.001, 7000)
    assert [second(k) for k in (0, 2999, 3000, 6000)] == [1, 1, 0, 1]
    rnd = SwitchingSignal(Switching("random", None, 0.5, 2.0, 7, 1, False), 0.001, 60000)
    gaps = np.diff(rnd.starts)
    assert gaps.min() >= 500 and gaps.max() <= 2000 and len(set(gaps.tolist())) > 3
    assert rnd.starts == SwitchingSignal(Switching("random", None, 0.5, 2.0, 7, 1, False), 0.001, 60000).starts


def test_the_design_reports_the_bounds_and_the_dwell_time_recomputed_here() -> None:
    s = load(ROOT / "scenarios" / "arm_switch_1s.toml")
    d = s.model.design(s)
    assert d.m1 == pytest.approx(0.1457, abs=1e-3) and d.m2 == pytest.approx(4.554, abs=1e-3)  # SPEC: [0.146, 4.01], [0.246, 4.55]
    assert d.mu_sharp == pytest.approx(max(inertia_ratio(THETA_1, THETA_2), inertia_ratio(THETA_2, THETA_1))) and 2.0 < d.mu_sharp < 2.1
    assert d.epsilon == 0.375 and d.kn4_min == 2.0  # (2-19), (2-20) with k_n = (2, 2, 2, 3)
    assert d.lambda_1 == pytest.approx(min(1 / 4, d.m1 / 2)) and d.lambda_2 == pytest.approx(max(1.0, d.m2 / 2))
    assert d.beta_star == pytest.approx(d.beta_0 / 2)
    assert d.tau_star_sharp == pytest.approx(math.log(d.mu_sharp) / (d.beta_0 - d.beta_star), rel=1e-12)
    assert d.tau_star == pytest.approx(math.log(d.mu) / (d.beta_0 - d.beta_star), rel=1e-12)
    assert d.tau_star_sharp > 3.0  # the printed signals are not covered by Theorem 2.2 at these bounds


@pytest.mark.parametrize("change, expected", [
    (lambda d: d["controller"].update({"a": 0.5}), "controller.a: 0.5 -- a number >= 1"),
    (lambda d: d["controller"].update({"kn": [1.0, 1.0, 1.0, 5.0]}), "epsilon = 1/(4 k_n1) + 1/(4 k_n2) + 1/(4 k_n3) < 1/2"),
    (lambda d: d["controller"].update({"kn": [2.0, 2.0, 2.0, 1.5]}), "k_n4 > 1 / (4 (1/2 - epsilon)) = 2"),
    (lambda d: d["controller"].update({"p0": [0.0, 52.0]}), "(2-17)"),
    (lambda d: d["switching"].update({"require_dwell": True}), "a dwell of at least tau*"),
    (lambda d: d["switching"].update({"period": 0.0015}), "switching.period: 0.0015 -- a whole, positive number of samples"),
    (lambda d: d["graphs"].update({"loop": {"edges": [[1, 2], [2, 3]], "leader_edges": []}}), "graphs"),
    (lambda d: d["switching"].update({"signal": "random"}), 'min_dwell and max_dwell in seconds with signal = "random"'),
])
def test_validation_refuses_gains_and_signals_outside_the_conditions(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                                     change: Any, expected: str) -> None:
    data = copy.deepcopy(shipped())
    change(data)
    path = tmp_path / "a.toml"
    path.write_text(to_toml(data))
    assert main(["validate", str(path)]) == 2
    assert expected in capsys.readouterr().err


def test_a_short_dwell_is_a_warning_unless_the_guarantee_is_asked_for(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["validate", str(ROOT / "scenarios" / "arm_switch_3s.toml")]) == 0
    err = capsys.readouterr().err
    assert "warning: the switching dwell 3 s is below tau*" in err


def test_the_loop_tracks_under_both_signals_identically_in_both_engines_and_v_jumps_stay_below_mu(tmp_path: Path) -> None:
    results = {}
    for period, duration in ((1, 4.0), (3, 7.0)):
        path = tmp_path / f"a{period}.toml"
        path.write_text(to_toml(data := shipped(period, duration, arm={"qdot0": [0.0, 0.0], "substeps": 4, "transient": 3.0})))
        out = tmp_path / f"inprocess{period}"
        assert main(["run", str(path), "--engine", "inprocess", "--out", str(out), "--quiet"]) == 0
        results["inprocess", period] = json.loads((out / "results.json").read_text())
        if period == 1:  # distributed, one process per node, through the first switch (q and tau through netem every sample)
            results["distributed", 1] = distributed_is_inprocess(data, tmp_path, 1.5)
            results["short", 1] = json.loads((tmp_path / "short-inprocess" / "results.json").read_text())
    s = load(ROOT / "scenarios" / "arm_switch_1s.toml")
    mu = s.model.design(s).mu_sharp
    for period, switches in ((1, 3), (3, 2)):  # 4 s with a 1 s period: 1, 2, 3 (one at 4 s, the end, acts on nothing)
        c = results["inprocess", period]["checks"]
        assert c["ultimate_bound"] < 0.1 and c["rms_error"] < 0.06, c["summary"]  # bounded tracking after the transient
        assert len(c["jumps"]) == switches and all(1 / mu <= j["ratio"] <= mu for j in c["jumps"])
        V, t = np.array(c["lyapunov"]["V"]), np.array(c["lyapunov"]["t"])
        assert V[t <= 3.0][-1] < 0.01 * V[0]  # V falls from its initial value through the first switches
    assert results["distributed", 1]["checks"] == results["short", 1]["checks"] and len(results["short", 1]["checks"]["jumps"]) == 1
    assert results["distributed", 1]["messages"] == results["short", 1]["messages"]


def test_sensing_loss_and_delay_pass_through_netem_and_the_loop_holds(tmp_path: Path) -> None:
    data = shipped(1, 4.0, netem={"links": {"1->2": {"loss": 0.2, "delay": 5}, "2->1": {"delay": 5}}})
    path = tmp_path / "lossy.toml"
    path.write_text(to_toml(data))
    assert main(["run", str(path), "--engine", "inprocess", "--out", str(tmp_path / "r"), "--quiet"]) == 0
    r = json.loads((tmp_path / "r" / "results.json").read_text())
    links = r["messages"]["per_link"]
    assert links["1->2"]["dropped_by"]["loss"] > 0.15 * 4000 and links["1->2"]["delayed"] > 0
    assert r["broadcasts"]["2"] < r["broadcasts"]["1"]  # a lost q: no torque is sent, the arm holds the last one
    assert r["complete"] and max(r["final_error"].values()) < 0.2


def test_a_bounded_disturbance_is_applied_and_tracking_stays_bounded(tmp_path: Path) -> None:
    base = shipped(1, 6.0, arm={"qdot0": [0.0, 0.0], "substeps": 4, "transient": 4.0})
    pushed = copy.deepcopy(base)
    pushed["arm"]["disturbance"] = {"amplitude": [2.0, 0.5], "frequency": 3.0}
    out = {}
    for name, data in (("clean", base), ("pushed", pushed)):
        path = tmp_path / f"{name}.toml"
        path.write_text(to_toml(data))
        assert main(["run", str(path), "--engine", "inprocess", "--out", str(tmp_path / name), "--quiet"]) == 0
        out[name] = json.loads((tmp_path / name / "results.json").read_text())["checks"]
    assert out["pushed"]["rms_error"] != out["clean"]["rms_error"] and out["pushed"]["ultimate_bound"] < 0.1


def test_a_dt_at_which_the_filters_rk4_step_diverges_is_refused_with_the_reason(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """a = 2, k = 50: the filter's rate falls as steeply as about a^2 + k a = 105 /s, so RK4 once a sample
    diverges above 2.785 / 105 s; dt = 0.04 was accepted and then failed with "left the region D"."""
    from etswarm.models.arm.model import filter_slope

    assert filter_slope(2.0, 50.0) == pytest.approx(105.25, abs=0.05) and filter_slope(2.0, 50.0) >= 2.0**2 + 50.0 * 2.0
    data = shipped(1, 20.0)
    data["dt"] = 0.04
    path = tmp_path / "coarse.toml"
    path.write_text(to_toml(data))
    assert main(["validate", str(path)]) == 2
    err = capsys.readouterr().err
    assert "dt: 0.04 -- a sampling period below 2.785 / 105.3 = 0.02646 s" in err and "RK4" in err


def test_leaving_d_of_2_28_is_noted_apart_from_leaving_where_gamma_inverse_exists(tmp_path: Path) -> None:
    """D of (2-28) is |y_j| < a / sqrt(n); Gamma^-1 of (2-14) needs y_j^2 < a. With a = 1 they differ
    (0.707 against 1): a y of 0.8 (validation refuses one outside D at t = 0, (2-17), so it is put into
    the plant's filter by hand) leaves the controller defined, and the plant's checks say when y left D,
    where Theorem 2.1 stops covering the run."""
    import tomllib

    with open(ROOT / "scenarios" / "arm_switch_1s.toml", "rb") as fh:
        data = tomllib.load(fh)
    data.update(duration=0.05)
    data["controller"].update(a=1.0)
    path = tmp_path / "a1.toml"
    path.write_text(to_toml(data))
    s = load(path)
    plant = s.model.plant(s)
    assert plant.checks()["left_D"] is None
    e = np.array([0.0, 1.0]) - plant.states()[1]  # q_d(0) = (sin 0, cos 0)
    plant.shadow.p = 50.0 * e + np.array([0.8, 0.0])  # y = p - k e = (0.8, 0)
    plant.step({1: np.zeros(2), 2: np.zeros(2)})
    checks = plant.checks()
    assert checks["left_D"]["t"] == pytest.approx(s.dt) and checks["left_D"]["bound"] == pytest.approx(1 / math.sqrt(2))
    assert 1 / math.sqrt(2) < abs(checks["left_D"]["y"][0]) < 1.0
    assert any("y left D of (2-28)" in line for line in checks["summary"])
