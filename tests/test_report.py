"""etswarm report: readable PNGs and a summary from a run folder."""
from __future__ import annotations

from pathlib import Path

import pytest
from etswarm.orchestrator.cli import main

from tests.helpers import small, write

mpimg = pytest.importorskip("matplotlib.image", reason="etswarm report needs the report extra: pip install -e '.[report]'")


@pytest.mark.parametrize("name", ["consensus_fixed", "consensus_switching", "containment"])
def test_report_writes_figures_and_summary(tmp_path: Path, capsys: pytest.CaptureFixture[str], name: str) -> None:
    from tests.helpers import raw

    data = raw(name)
    data["duration"] = 2.0
    if "topology" in data:
        data["topology"]["schedule"] = [e for e in data["topology"]["schedule"] if e["t"] < 2.0]
    path = write(tmp_path, data)
    assert main(["run", str(path), "--engine", "inprocess", "--out", str(tmp_path / "o"), "--quiet"]) == 0
    assert main(["report", str(tmp_path / "o")]) == 0
    out = tmp_path / "o" / "report"
    for png in ("errors", "components", "events", "messages", "trajectories"):
        image = mpimg.imread(out / f"{png}.png")
        assert image.shape[0] > 300 and image.shape[1] > 500 and image.std() > 0.01  # a real picture, not blank
    summary = (out / "summary.md").read_text()
    assert summary.startswith(f"# {name}") and "| follower | broadcasts |" in summary and "![events](events.png)" in summary
    assert main(["report", str(tmp_path / "o"), "--format", "svg"]) == 0  # for a paper
    svg = (out / "messages.svg").read_text()
    assert svg.lstrip().startswith("<?xml") and "continuous broadcast" in svg and "follower 1" in svg


def test_report_on_a_folder_without_a_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["report", str(tmp_path)]) == 2
    assert "a run folder with results.json" in capsys.readouterr().err


def test_report_on_files_cut_short_or_edited(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = write(tmp_path, small(0.5))
    assert main(["run", str(path), "--engine", "inprocess", "--out", str(tmp_path / "o"), "--quiet"]) == 0
    trace = tmp_path / "o" / "trace.csv"
    lines = trace.read_text().splitlines()
    trace.write_text("\n".join([*lines, "1,2"]) + "\n")
    assert main(["report", str(tmp_path / "o")]) == 2
    assert f"a run folder whose trace.csv etswarm can read (line {len(lines) + 1} has 2 values" in capsys.readouterr().err
    (tmp_path / "o" / "results.json").write_text("{")
    assert main(["report", str(tmp_path / "o")]) == 2
    assert "a run folder whose results.json etswarm can read (Expecting property name" in capsys.readouterr().err


def test_report_of_a_distributed_run(tmp_path: Path) -> None:
    path = write(tmp_path, small(1.0))
    assert main(["run", str(path), "--out", str(tmp_path / "o"), "--quiet", "--agents-per-process", "4"]) == 0
    assert main(["report", str(tmp_path / "o")]) == 0
    assert (tmp_path / "o" / "report" / "events.png").stat().st_size > 10_000


def test_report_compare_overlays_the_arms_two_switching_signals(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Section 2.6 compares the two switching signals: `report DIR --compare OTHER` draws both runs' e_j
    and tau_j on the axes of each joint; a model that draws each run alone, or runs of two models, are
    refused with the reason."""
    from tests.helpers import raw

    runs = []
    for name in ("arm_switch_1s", "arm_switch_3s"):
        data = raw(name)
        data["duration"] = 3.0
        data["arm"]["transient"] = 1.0
        path = write(tmp_path, data, f"{name}.toml")
        assert main(["run", str(path), "--engine", "inprocess", "--out", str(tmp_path / name), "--quiet"]) == 0
        runs.append(tmp_path / name)
    capsys.readouterr()
    assert main(["report", str(runs[0]), "--compare", str(runs[1])]) == 0
    written = capsys.readouterr().out.split()
    for figure in ("compare_errors", "compare_torques"):
        png = runs[0] / "report" / f"{figure}.png"
        assert str(png) in written and png.stat().st_size > 10_000
    consensus = write(tmp_path, small(0.2), "c.toml")
    assert main(["run", str(consensus), "--engine", "inprocess", "--out", str(tmp_path / "c"), "--quiet"]) == 0
    assert main(["report", str(runs[0]), "--compare", str(tmp_path / "c")]) == 2
    assert "runs of one model; these are of ['arm_switched', 'linear_consensus']" in capsys.readouterr().err
    assert main(["report", str(tmp_path / "c"), "--compare", str(tmp_path / "c")]) == 2
    assert "a model that overlays runs" in capsys.readouterr().err
