"""The link model, its seeding, scripted faults, and the same drops in both engines."""
from __future__ import annotations

import copy
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from etswarm.contracts.messages import Broadcast
from etswarm.contracts.netem_spec import GilbertElliott, LinkSpec, NetemSpec, UpDown, Window
from etswarm.contracts.topology import Graph, Switch, Topology
from etswarm.netem.links import Link
from etswarm.netem.network import Network
from etswarm.orchestrator.cli import main

from tests.helpers import small, write


def draws(spec: LinkSpec, n: int = 20000, seed: int = 7) -> list[tuple[str | None, int]]:
    link = Link(1, 2, spec, seed)
    return [link.transmit(k) for k in range(n)]


def test_iid_loss_rate_and_seeding() -> None:
    out = draws(LinkSpec(loss=0.3))
    lost = sum(cause == "loss" for cause, _ in out) / len(out)
    assert abs(lost - 0.3) < 4 * math.sqrt(0.3 * 0.7 / len(out))
    assert out == draws(LinkSpec(loss=0.3))  # one seed, one sequence
    assert out != draws(LinkSpec(loss=0.3), seed=8)


def test_gilbert_elliott_bursts() -> None:
    """p = 0.05, r = 0.25, 1-h = 1, 1-k = 0: the stationary loss is p / (p + r), bursts last 1/r."""
    out = [cause == "burst" for cause, _ in draws(LinkSpec(gemodel=GilbertElliott(0.05, 0.25, 1.0, 0.0)), 60000)]
    assert abs(sum(out) / len(out) - 0.05 / 0.30) < 0.02
    bursts, run = [], 0
    for lost in out:
        if lost:
            run += 1
        elif run:
            bursts.append(run)
            run = 0
    assert abs(np.mean(bursts) - 1 / 0.25) < 0.3


def test_updown_half_up_redrawn_once_a_period() -> None:
    """Chapter 3: every link up with probability 0.5, redrawn at 1 Hz (1000 samples of 1 ms)."""
    spec = LinkSpec(updown=UpDown(0.5, 1000))
    links = [Link(i, j, spec, 3) for i in range(1, 11) for j in range(i + 1, 11)]
    for sample in (0, 2500, 7100):
        up = sum(link.up(sample) for link in links) / len(links)
        assert 0.3 < up < 0.7
    for link in links:  # constant within a period
        assert len({link.up(k) for k in range(4000, 5000, 97)}) == 1
    changes = sum(links[0].up(e * 1000) != links[0].up((e + 1) * 1000) for e in range(400))
    assert 150 < changes < 250  # a fresh draw each period: changes about half the time
    assert Link(1, 2, spec, 3).up(1234) == Link(2, 1, spec, 3).up(1234)  # a pair is up or down both ways


def test_duplication_delay_and_asymmetry_in_the_network() -> None:
    g = Graph.from_pairs("G", [(1, 2)], [(0, 1)])
    topo = Topology({"G": g}, [Switch(0, "G")])
    spec = NetemSpec(default=LinkSpec(), links={(1, 2): LinkSpec(delay=3, duplicate=1.0)}, seed=1)
    net = Network(topo, spec)
    x = np.zeros(2)
    out0 = net.route(0, [Broadcast(1, 0, 0, "initial", x), Broadcast(2, 0, 0, "initial", x)])
    assert [(d.receiver, d.broadcast.sender) for d in out0] == [(1, 2)]  # 2->1 unimpaired, 1->2 delayed
    assert net.route(1, []) == [] and net.route(2, []) == []
    late = net.route(3, [])
    assert [(d.receiver, d.delay) for d in late] == [(2, 3), (2, 3)]  # the original and its copy
    c = net.links[(1, 2)]
    assert (c.sent, c.delivered, c.delayed, c.duplicated, c.dropped) == (1, 2, 1, 1, 0)


def test_scripted_windows_cut_only_inside() -> None:
    w = Window(10, 20, "partition", group=frozenset({1, 2}))
    assert w.cuts(1, 3, 10) and w.cuts(3, 2, 19) and not w.cuts(1, 2, 15) and not w.cuts(1, 3, 20)
    d = Window(0, 5, "link_down", pairs=frozenset({frozenset({1, 2})}))
    assert d.cuts(2, 1, 4) and not d.cuts(1, 3, 4) and not d.cuts(1, 2, 5)


def lossy(duration: float = 2.0, **netem: Any) -> dict[str, Any]:
    data = small(duration)
    data["netem"] = netem
    return data


def run(path: Path, out: Path, *extra: str) -> dict[str, Any]:
    assert main(["run", str(path), "--out", str(out), "--quiet", *extra]) == 0
    return json.loads((out / "results.json").read_text())


def test_same_seed_same_drops_in_both_engines_and_every_run(tmp_path: Path) -> None:
    data = lossy(2.0, loss=0.3, delay=2, duplicate=0.05, links={"1->2": {"gemodel": [0.1, 0.3, 1.0, 0.0]}})
    path = write(tmp_path, data)
    a = run(path, tmp_path / "a", "--engine", "inprocess")
    b = run(path, tmp_path / "b", "--engine", "inprocess")
    d = run(path, tmp_path / "d", "--engine", "distributed", "--agents-per-process", "2")
    assert a["messages"]["per_link"] == b["messages"]["per_link"] == d["messages"]["per_link"]
    assert a["broadcasts"] == d["broadcasts"] and a["final_error"] == d["final_error"]
    assert (tmp_path / "a" / "trace.csv").read_bytes() == (tmp_path / "d" / "trace.csv").read_bytes()
    # netem routed the samples with broadcasts and, on top, samples where only delayed copies fell due
    broadcast_samples = {line.split(",")[0] for line in (tmp_path / "d" / "events.csv").read_text().splitlines()[1:]}
    assert d["netem_rounds"] > len(broadcast_samples)
    links = a["messages"]["per_link"]
    assert links["1->2"]["dropped_by"]["burst"] > 0 and links["2->1"]["dropped_by"]["loss"] > 0
    assert all(c["delayed"] == c["sent"] - c["dropped"] for c in links.values())
    other = copy.deepcopy(data)
    other["netem"]["seed"] = 99
    c = run(write(tmp_path, other, "other.toml"), tmp_path / "c", "--engine", "inprocess")
    assert c["messages"]["per_link"] != a["messages"]["per_link"]


def test_loss_03_runs_to_completion(tmp_path: Path) -> None:
    res = run(write(tmp_path, lossy(3.0, loss=0.3)), tmp_path / "o")
    assert res["complete"] and res["engine"] == "distributed"
    sent = sum(c["sent"] for c in res["messages"]["per_link"].values())
    dropped = sum(c["dropped"] for c in res["messages"]["per_link"].values())
    assert abs(dropped / sent - 0.3) < 0.05


def test_link_down_and_partition_windows(tmp_path: Path) -> None:
    data = lossy(2.0, faults=[{"kind": "link_down", "link": "1-2", "t": [0.5, 1.0]},
                              {"kind": "partition", "agents": [4], "t": [1.0, 1.5]}])
    res = run(write(tmp_path, data), tmp_path / "o", "--engine", "inprocess")
    links = res["messages"]["per_link"]
    assert links["1->2"]["dropped_by"]["fault"] > 0 and links["2->1"]["dropped_by"]["fault"] > 0
    assert links["1->4"]["dropped_by"]["fault"] > 0 and links["4->1"]["dropped_by"]["fault"] > 0
    events = [line.split(",") for line in (tmp_path / "o" / "events.csv").read_text().splitlines()[1:]]
    sends_in_window = sum(1 for k, _t, agent, _kind, _q in events if agent in ("1", "2") and 500 <= int(k) < 1000)
    assert links["1->2"]["dropped_by"]["fault"] + links["2->1"]["dropped_by"]["fault"] <= sends_in_window


@pytest.mark.parametrize("engine", ["inprocess", "distributed"])
def test_scripted_crash_ends_the_run(tmp_path: Path, engine: str, capsys: pytest.CaptureFixture[str]) -> None:
    path = write(tmp_path, lossy(2.0, faults=[{"kind": "crash", "agent": 3, "t": 0.5}]))
    assert main(["run", str(path), "--out", str(tmp_path / "o"), "--quiet", "--engine", engine]) == 1
    res = json.loads((tmp_path / "o" / "results.json").read_text())
    assert res["complete"] is False and res["samples"] <= 500 + 10
    assert "agent 3" in res["error"] or "(agent 3)" in res["error"]


def test_heartbeat_mitigation_rebroadcasts(tmp_path: Path) -> None:
    data = lossy(2.0, loss=0.5)
    data["trigger"]["heartbeat"] = 50
    res = run(write(tmp_path, data), tmp_path / "o", "--engine", "inprocess")
    assert all(v > 0 for v in res["heartbeat_broadcasts"].values())
    events = [line.split(",") for line in (tmp_path / "o" / "events.csv").read_text().splitlines()[1:]]
    for agent in ("1", "2", "3", "4"):
        ks = sorted(int(k) for k, _t, a, _kind, _q in events if a == agent)
        assert max(np.diff(ks)) <= 50


@pytest.mark.parametrize("netem, words", [
    ({"loss": 1.5}, "netem.loss: 1.5 -- a probability in [0, 1]"),
    ({"delay": -1}, "netem.delay: -1 -- a whole number of samples >= 0"),
    ({"delay": 2.5}, "netem.delay: 2.5 -- a whole number of samples"),
    ({"links": {"2-3": {"loss": 0.1}}}, "netem.links.2-3: '2-3' -- a link between neighbours in some graph"),
    ({"links": {"1->9": {"loss": 0.1}}}, "9 is not a follower"),
    ({"gemodel": [0.1, 0.2, 0.3]}, "netem.gemodel: [0.1, 0.2, 0.3] -- [p, r, 1-h, 1-k]"),
    ({"updown": {"p_up": 2, "period": 1.0}}, "netem.updown.p_up: 2 -- a probability in [0, 1]"),
    ({"faults": [{"kind": "partition", "agents": [1, 8], "t": [1, 2]}]}, "netem.faults[0].agents"),
    ({"faults": [{"kind": "link_down", "link": "1-2", "t": [2, 1]}]}, "netem.faults[0].t: [2, 1] -- [t1, t2]"),
    ({"duplicat": 0.1}, "netem.duplicat: 0.1 -- unknown key"),
])
def test_netem_validation(tmp_path: Path, capsys: pytest.CaptureFixture[str], netem: dict[str, Any], words: str) -> None:
    path = write(tmp_path, lossy(1.0, **netem))
    assert main(["validate", str(path)]) == 2
    assert words in capsys.readouterr().err


def test_wall_clock_delays_in_milliseconds(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = write(tmp_path, lossy(2.0, delay_ms=4.0, jitter_ms=2.0))
    assert main(["run", str(path), "--engine", "inprocess", "--out", str(tmp_path / "v"), "--quiet"]) == 2  # ms mean nothing here
    err = capsys.readouterr().err
    assert "netem.delay_ms: 4.0 -- 0 on the virtual clock, which delays in samples (netem.delay)" in err
    assert "netem.jitter_ms: 2.0 -- 0 on the virtual clock" in err and not (tmp_path / "v").exists()
    samples = write(tmp_path, lossy(2.0, delay=3, links={"1->2": {"delay": 5}}), "samples.toml")
    assert main(["run", str(samples), "--clock", "wall", "--out", str(tmp_path / "w"), "--quiet"]) == 2  # and samples nothing here
    err = capsys.readouterr().err
    assert "netem.delay: 3 -- 0 on the wall clock, which delays in milliseconds" in err
    assert 'netem.links."1->2".delay: 5 -- 0 on the wall clock' in err and '"2->1"' not in err
    res = run(path, tmp_path / "o", "--clock", "wall", "--engine", "inprocess")  # (processes on the wall clock: test_distributed.py)
    assert res["complete"] and res["clock"] == "wall" and res["engine"] == "inprocess"
    links = res["messages"]["per_link"]
    assert all(c["delayed"] == c["sent"] > 0 for c in links.values())
    assert sum(c["delivered"] for c in links.values()) == sum(c["sent"] for c in links.values())
