"""The trace as trace.npz: the same numbers as trace.csv, exported byte for byte, read by report, and
chosen by size."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from etswarm.orchestrator.cli import main
from etswarm.orchestrator.outputs import tracefile

from tests.helpers import small, write


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tmp = tmp_path_factory.mktemp("trace")
    path = write(tmp, small(1.0))
    for form in ("csv", "npz"):
        assert main(["run", str(path), "--engine", "inprocess", "--trace", form, "--out", str(tmp / form), "--quiet"]) == 0
    assert main(["run", str(path), "--engine", "inprocess", "--trace", "npz", "--out", str(tmp / "npz2"), "--quiet"]) == 0
    return tmp


def test_npz_holds_the_csv_numbers_and_exports_to_its_bytes(runs: Path) -> None:
    assert not (runs / "npz" / "trace.csv").exists() and not (runs / "csv" / "trace.npz").exists()
    a, b = tracefile.read(runs / "csv"), tracefile.read(runs / "npz")
    assert a.header == b.header and a.data.shape == b.data.shape and np.array_equal(a.data, b.data)
    with np.load(runs / "npz" / "trace.npz") as z:  # plain numpy reads it, in its columns
        assert z["states"].shape == (len(z["sample"]), len(z["agents"]), 2) and z["errors"].shape[1] == len(z["followers"])
    assert main(["export", str(runs / "npz")]) == 0
    assert (runs / "npz" / "trace.csv").read_bytes() == (runs / "csv" / "trace.csv").read_bytes()
    assert (runs / "npz" / "events.csv").read_bytes() == (runs / "csv" / "events.csv").read_bytes()
    assert (runs / "npz" / "trace.npz").read_bytes() == (runs / "npz2" / "trace.npz").read_bytes()  # one seed, one file
    assert '"trace": "trace.npz"' in (runs / "npz2" / "results.json").read_text()


def test_auto_writes_npz_above_the_limit_only() -> None:
    assert tracefile.form_of("auto", 2001, 14) == "csv"
    assert tracefile.form_of("auto", 1001, 772) == "npz"  # a 256-follower ring for 1 s
    assert tracefile.form_of("csv", 10**6, 10**3) == "csv"
    with pytest.raises(ValueError, match="--trace 'parquet'"):
        tracefile.form_of("parquet", 1, 1)


def test_a_cut_npz_is_refused_by_name(runs: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad"
    bad.mkdir()
    for name in ("results.json", "events.csv"):
        (bad / name).write_bytes((runs / "npz2" / name).read_bytes())
    (bad / "trace.npz").write_bytes((runs / "npz2" / "trace.npz").read_bytes()[:500])
    assert main(["report", str(bad)]) == 2
    assert "trace.npz" in capsys.readouterr().err
    assert main(["export", str(runs / "csv")]) == 2  # no npz there
    assert "no trace.npz" in capsys.readouterr().err
