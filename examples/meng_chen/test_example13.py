"""Meng and Chen 2013, Example 13, against its Table 1 and against an independent implementation.

Table 1 (events; min / mean / max inter-event interval, s):
    agent 1: 66; 0.1320 / 0.1516 / 0.1560      agent 2: 69; 0.002 / 0.1453 / 0.3460
    agent 3: 75; 0.002 / 0.1309 / 0.6140      agent 4: 52; 0.1600 / 0.1955 / 0.1980

What agrees and why the rest does not:
- Agents 1 and 4 give Table 1's counts exactly (66, 52). Agent 1's min / mean / max intervals agree
  to the printed digits; agent 4's maximum does (0.198), its minimum is 0.1602 (its first interval
  counts from the initial event at t = 0 to a decision one sample, dt = 0.0002 s, after the check, where
  the paper's counts to the check) and its mean 0.1953 against 0.1955 (that first interval, and the
  neighbours' controls changing one sample late; the instantaneous re-implementation gives 0.1955).
- Agent 2 gives 68 events, one fewer than the table, as the instantaneous re-implementation of rule (2)
  does (66/68/61/52): the table's 69 is reached by neither.
- Agent 3, the hub (z_3 passes close to zero, so its test compares two small numbers), gives 69; the
  instantaneous re-implementation gives 61 and the table 75. Its count depends on when the neighbours'
  controls change (at the check, or one sample after it): 61 with the change at the check, 69 with the
  change dt = h/10 after it, 70 with dt = h/100 (checked below). No choice reproduces 75.
"""
from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from etswarm.orchestrator.cli import main

HERE = Path(__file__).resolve().parent
SCENARIO = HERE / "example13.toml"
ADJACENCY = np.array([[0, 1, 1, 0], [1, 0, 1, 0], [1, 1, 0, 1], [0, 0, 1, 0]], dtype=float)
SIGMA = np.array([0.033, 0.033, 0.02, 0.06])
X0 = np.array([0.4773, -0.3392, 0.5, -0.6381])
H_S = 0.002


def independent(per_h: int, duration: float = 10.0, *, lag: bool) -> list[list[int]]:
    """Rule (2)-(3) written from the paper: every h (per_h samples of dt = h / per_h) every agent tests
    ||x_i(t_k^i) - x_i(t)||^2 > sigma_i ||sum_j (x_i(t) - x_j(t))||^2 on the current states. `lag`: the
    decision takes effect one sample after the check (etswarm's semantics); else at the check. Returns
    the samples of each agent's events (0 first)."""
    L = np.diag(ADJACENCY.sum(axis=1)) - ADJACENCY
    dt = H_S / per_h
    x, xh = X0.copy(), X0.copy()
    events: list[list[int]] = [[0] for _ in range(4)]
    pending: tuple[np.ndarray, np.ndarray] | None = None
    for k in range(1, int(round(duration / dt))):
        x = x + dt * (-L @ xh)
        if pending is not None:
            fired, value = pending
            xh = np.where(fired, value, xh)
            for i in np.flatnonzero(fired):
                events[i].append(k)
            pending = None
        if k % per_h == 0:
            e, z = xh - x, L @ x
            fired = e * e > SIGMA * z * z
            if lag:
                pending = (fired, x.copy())
            else:
                xh = np.where(fired, x, xh)
                for i in np.flatnonzero(fired):
                    events[i].append(k)
    return events


def _events(run: Path) -> dict[str, list[int]]:
    out: dict[str, list[int]] = {str(i): [] for i in range(1, 5)}
    with open(run / "events.csv", newline="") as fh:
        for row in csv.DictReader(fh):
            if row["kind"] != "sample":
                out[row["agent"]].append(int(row["sample"]))
    return out


def test_example13_against_table_1_and_an_independent_implementation(tmp_path: Path) -> None:
    assert main(["run", str(SCENARIO), "--engine", "inprocess", "--out", str(tmp_path / "run"), "--quiet"]) == 0
    r = json.loads((tmp_path / "run" / "results.json").read_text())
    assert r["complete"] and max(r["final_error"].values()) < 1e-5
    assert [c["held"] for c in r["trigger"]["conditions"]] == [True, True]  # Theorem 8: h <= 1/(2 lambda_n), sigma_max < 1/lambda_n^2
    assert r["design"]["lambda_n"] == pytest.approx(4.0)
    counts = [r["broadcasts"][str(i)] for i in range(1, 5)]
    assert counts[0] == 66 and counts[3] == 52  # Table 1, agents 1 and 4
    assert r["min_interval_s"]["1"] == pytest.approx(0.1320) and r["mean_interval_s"]["1"] == pytest.approx(0.1516, abs=5e-5)
    assert r["mean_interval_s"]["4"] == pytest.approx(0.1955, abs=3e-4) and r["min_interval_s"]["4"] == pytest.approx(0.1602)
    # every agent sends its state sample at every check: 5000 checks, the first one the initial broadcast
    assert r["state_samples"] == {str(i): 4999 for i in range(1, 5)} and r["messages"]["state_samples"] == 4 * 4999
    ours = _events(tmp_path / "run")
    assert max(np.diff(ours["1"])) * 0.0002 == pytest.approx(0.156) and max(np.diff(ours["4"])) * 0.0002 == pytest.approx(0.198)
    reference = independent(10, lag=True)
    assert [len(e) for e in reference] == counts == [66, 68, 69, 52]
    assert [ours[str(i + 1)] for i in range(4)] == reference  # the same samples, not only the same counts
    # the intervals are multiples of h but the first (the initial event to a decision one sample after a check)
    for e in ours.values():
        gaps = np.diff(e[1:])
        assert np.all(gaps % 10 == 0) and e[1] % 10 == 1


def test_the_hubs_count_depends_on_when_the_controls_change() -> None:
    assert [len(e) for e in independent(1, lag=False)] == [66, 68, 61, 52]  # the instantaneous rule (dt = h)
    assert [len(e) for e in independent(10, lag=False)] == [66, 68, 61, 52]
    assert [len(e) for e in independent(100, lag=True)] == [66, 68, 70, 52]


def test_both_engines_give_the_same_events_and_a_lossy_network_drops_state_samples_too(tmp_path: Path) -> None:
    short = SCENARIO.read_text().replace("duration = 10.0", "duration = 1.0")
    (tmp_path / "s.toml").write_text(short)
    lossy = short + '\n[netem]\nseed = 3\nloss = 0.2\n'
    (tmp_path / "lossy.toml").write_text(lossy)
    runs = {"inprocess": ["--engine", "inprocess"], "distributed": ["--agents-per-process", "2"]}
    for name, extra in runs.items():
        assert main(["run", str(tmp_path / "s.toml"), "--out", str(tmp_path / name), "--quiet", *extra]) == 0
    for name in ("trace.csv", "events.csv"):
        assert (tmp_path / "inprocess" / name).read_bytes() == (tmp_path / "distributed" / name).read_bytes()
    assert main(["run", str(tmp_path / "lossy.toml"), "--engine", "inprocess", "--out", str(tmp_path / "lossy"), "--quiet"]) == 0
    r = json.loads((tmp_path / "lossy" / "results.json").read_text())
    links = r["messages"]["per_link"].values()
    assert sum(c["dropped"] for c in links) > 0.15 * sum(c["sent"] for c in links)
    assert r["complete"] and max(r["final_error"].values()) < max(r["initial_error"].values())
