"""The recording's event series thinned to a point per bin (orchestrator/outputs/thinning.py): what a
figure of that width shows is kept (each sender's presence per bin, its smallest and largest interval
per bin, the cumulative count at each bin's end), nothing is thinned below MOST_POINTS samples, and a
formation-like run (every agent at every sample) is recorded in a fraction of the points, read back
with rerun's own reader."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from etswarm.orchestrator.cli import main
from etswarm.orchestrator.outputs import thinning
from hypothesis import given, settings
from hypothesis import strategies as st
from rerun.chunk import RrdReader

from tests.helpers import small, write

events = st.lists(st.tuples(st.integers(0, 4), st.integers(0, 999)), min_size=1, max_size=400, unique=True)


@settings(max_examples=200, deadline=None)
@given(events, st.integers(1, 50))
def test_thinning_keeps_what_a_bin_shows(pairs: list[tuple[int, int]], width: int) -> None:
    pairs.sort(key=lambda p: (p[1], p[0]))  # as the recording has them: by sample
    senders = np.array([p[0] for p in pairs])
    samples = np.array([p[1] for p in pairs])
    k, n = thinning.cumulative(samples, width)
    assert n[-1] == len(samples) and np.all(np.diff(n) > 0) and np.all(np.diff(k) >= 0)
    assert np.array_equal(n, [np.sum(samples <= x) for x in k])  # the true count at each point kept
    assert len(k) == len(set(samples // width))
    kept = thinning.raster(senders, samples, width)
    assert set(zip(senders[kept], samples[kept] // width, strict=True)) == set(zip(senders, samples // width, strict=True))
    assert len(kept) == len(set(zip(senders, samples // width, strict=True)))
    for s in set(senders.tolist()):
        ks = samples[senders == s]
        if len(ks) > 1:
            gaps = np.diff(ks)
            keep = thinning.intervals(np.zeros(len(gaps), dtype=int), ks[1:], gaps, width)
            for b in set((ks[1:] // width).tolist()):
                inside = gaps[ks[1:] // width == b]
                shown = gaps[keep][ks[1:][keep] // width == b]
                assert shown.min() == inside.min() and shown.max() == inside.max() and len(shown) <= 2


def test_below_the_budget_nothing_is_thinned() -> None:
    samples = np.arange(0, thinning.MOST_POINTS)
    assert thinning.bin_width(thinning.MOST_POINTS) == 1 and thinning.bin_width(thinning.MOST_POINTS + 1) == 2
    assert np.array_equal(thinning.raster(np.zeros_like(samples), samples, 1), np.arange(len(samples)))


def points(rrd: Path, entity: str) -> int:
    return sum(c.to_record_batch().num_rows for c in RrdReader(str(rrd)).stream().filter(content=entity, is_static=False).to_chunks())


def test_a_run_that_broadcasts_at_every_sample_is_recorded_a_point_per_bin(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Periodic broadcasts at every sample (the formation's shape): 4 agents x 3000 samples. With a budget
    of 500 bins the series hold a point per bin; results.json and events.csv keep every broadcast."""
    data = small(3.0)
    data["trigger"] = {"rule": "periodic", "period": 1}  # samples
    path = write(tmp_path, data)
    monkeypatch.setattr(thinning, "MOST_POINTS", 500)
    assert main(["run", str(path), "--engine", "inprocess", "--out", str(tmp_path / "o"), "--quiet"]) == 0
    res = json.loads((tmp_path / "o" / "results.json").read_text())
    total = sum(res["broadcasts"].values()) + sum(res["switch_broadcasts"].values())
    assert res["samples"] == 3000 and total >= 4 * 2999
    rrd = tmp_path / "o" / "run.rrd"
    assert points(rrd, "/messages/cumulative") == 500
    for i in ("1", "2", "3", "4"):
        assert points(rrd, f"/events/{i}") == 500 and points(rrd, f"/intervals/{i}") == 500  # every interval one sample: one a bin
    lines = (tmp_path / "o" / "events.csv").read_text().splitlines()
    assert len(lines) - 1 >= total
