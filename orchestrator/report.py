"""Static report of a run folder: PNG figures in the manner of the dissertation and a markdown summary.

Figures (DIR/report/):
  errors.png        error norm per follower over time, log scale (cf. Fig. 4-6, 4-12, 5-5)
  components.png    consensus error components e_i1, e_i2 per follower (Fig. 4-3/4-4, 4-9/4-10), or for
                    containment the states x_i1, x_i2 of leaders and followers, symlog (Fig. 5-2/5-3)
  events.png        event raster, one row per follower, a mark at each broadcast (Fig. 4-5, 4-11, 5-4)
  messages.png      cumulative inter-agent messages per follower against continuous broadcast
  trajectories.png  paths in the state plane, when the state is 2-D
summary.md lists the per-agent numbers and the figures.
"""
from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import numpy as np
from etswarm.contracts.errors import Problem, ScenarioError
from etswarm.orchestrator.results import Results


def _load(run_dir: Path) -> tuple[dict[str, Any], list[str], np.ndarray, list[list[str]]]:
    problems = []
    for name in ("results.json", "trace.csv", "events.csv"):
        if not (run_dir / name).is_file():
            problems.append(Problem("DIR", str(run_dir), f"a run folder with {name} (written by etswarm run)"))
    if problems:
        raise ScenarioError(problems)
    name = "results.json"
    try:  # files a user may have edited or cut short: a clear refusal, not a traceback
        results = json.loads((run_dir / name).read_text(encoding="utf-8"))
        if not isinstance(results, dict) or "scenario" not in results:
            raise ValueError("no scenario key: not a results.json of etswarm run")
        Results.from_json(results)  # every key there
        name = "trace.csv"
        with open(run_dir / name, newline="", encoding="utf-8") as fh:
            rows = list(csv.reader(fh))
        header = rows[0]
        short = next((n for n, r in enumerate(rows[1:], start=2) if len(r) != len(header)), None)
        if short is not None:
            raise ValueError(f"line {short} has {len(rows[short - 1])} values, the header {len(header)}")
        data = np.array([[float(v) for v in r] for r in rows[1:]]) if len(rows) > 1 else np.zeros((0, len(header)))
        name = "events.csv"
        with open(run_dir / name, newline="", encoding="utf-8") as fh:
            events = list(csv.reader(fh))[1:]
    except (OSError, ValueError, IndexError) as exc:
        raise ScenarioError([Problem("DIR", str(run_dir), f"a run folder whose {name} etswarm can read ({exc})")]) from exc
    return results, header, data, events


def write_report(run_dir: Path) -> list[Path]:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:
        raise ScenarioError([Problem("etswarm report", "matplotlib", "matplotlib installed: pip install 'etswarm[report]'")]) from exc
    results, header, data, events = _load(run_dir)
    out = run_dir / "report"
    out.mkdir(exist_ok=True)
    col = {name: k for k, name in enumerate(header)}
    t = data[:, col["t"]] if data.size else np.array([])
    followers = list(results["broadcasts"])
    agents = sorted({name.split("_")[1] for name in header if name.startswith("x_")}, key=int)
    n = len([name for name in header if name.startswith(f"x_{agents[0]}_")]) if agents else 0
    leaders = [a for a in agents if a not in followers]
    title = f"{results['scenario']} ({results['engine']}, {results['clock']} clock)"
    written: list[Path] = []

    def save(fig: Any, name: str) -> None:
        fig.tight_layout()
        path = out / name
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)

    err_label = {"consensus": "consensus error ||x_i - x_0||", "containment": "containment error (5-3)"}.get(
        results["objective"], f"{results['objective']} error")
    fig, ax = plt.subplots(figsize=(8, 4.2))
    for i in followers:
        ax.semilogy(t, np.maximum(data[:, col[f"error_{i}"]], 1e-16), label=f"follower {i}")
    ax.set(xlabel="time (s)", ylabel=err_label, title=title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    save(fig, "errors.png")

    fig, axes = plt.subplots(n, 1, figsize=(8, 2.6 * n), sharex=True, squeeze=False)
    for c in range(n):
        ax = axes[c, 0]
        if results["objective"] == "consensus" and len(leaders) == 1:
            x0 = data[:, col[f"x_{leaders[0]}_{c}"]]
            for i in followers:
                ax.plot(t, data[:, col[f"x_{i}_{c}"]] - x0, label=f"follower {i}")
            ax.set_ylabel(f"e_i{c + 1} = x_i{c + 1} - x_0{c + 1}")
        else:
            for a in agents:
                style = "--" if a in leaders else "-"
                ax.plot(t, data[:, col[f"x_{a}_{c}"]], style, label=f"{'leader' if a in leaders else 'follower'} {a}")
            ax.set_yscale("symlog", linthresh=1.0)
            ax.set_ylabel(f"x_i{c + 1} (symlog)")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, ncol=3)
    axes[0, 0].set_title(title)
    axes[-1, 0].set_xlabel("time (s)")
    save(fig, "components.png")

    fig, ax = plt.subplots(figsize=(8, 0.6 + 0.55 * len(followers)))
    kinds = {"initial": "tab:green", "trigger": "tab:blue", "switch": "tab:orange", "heartbeat": "tab:red"}
    for row, i in enumerate(followers):
        for kind, color in kinds.items():
            times = [float(e[1]) for e in events if e[2] == i and e[3] == kind]
            if times:
                ax.vlines(times, row + 0.6, row + 1.4, colors=color, linewidth=0.6, label=kind)
    handles, labels = ax.get_legend_handles_labels()
    unique = dict(zip(labels, handles, strict=True))
    ax.legend(unique.values(), unique.keys(), loc="upper right", fontsize=7)
    ax.set_yticks(range(1, len(followers) + 1), [f"E{i}" for i in followers])
    ax.set(xlabel="time (s)", title=f"events: {title}", xlim=(0, results["duration"]))
    save(fig, "events.png")

    fig, ax = plt.subplots(figsize=(8, 4))
    for i in followers:
        times = sorted(float(e[1]) for e in events if e[2] == i)
        ax.step(times, np.arange(1, len(times) + 1), where="post", label=f"follower {i} ({len(times)})")
    ax.plot([0, results["duration"]], [0, results["continuous_broadcasts"]], "k:", label="continuous broadcast (one agent)")
    ax.set_yscale("log")
    ax.set(xlabel="time (s)", ylabel="inter-agent broadcasts so far", title=title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    save(fig, "messages.png")

    if n == 2:
        fig, ax = plt.subplots(figsize=(6, 5))
        for a in agents:
            style = "--" if a in leaders else "-"
            ax.plot(data[:, col[f"x_{a}_0"]], data[:, col[f"x_{a}_1"]], style, label=f"{'leader' if a in leaders else 'follower'} {a}")
            ax.plot(data[0, col[f"x_{a}_0"]], data[0, col[f"x_{a}_1"]], "o", color=ax.lines[-1].get_color())
        ax.set_xscale("symlog", linthresh=10.0)
        ax.set_yscale("symlog", linthresh=10.0)
        ax.set(xlabel="x_1 (symlog)", ylabel="x_2 (symlog)", title=f"trajectories: {results['scenario']}")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
        save(fig, "trajectories.png")

    lines = [f"# {results['scenario']}", "",
             f"{results['engine']} engine, {results['clock']} clock, {results['samples']}/{results['samples_planned']} samples of "
             f"{results['dt']} s, {'complete' if results['complete'] else 'INCOMPLETE: ' + str(results['error'])}; "
             f"threshold {results['threshold']['mode']}.", "",
             "| follower | broadcasts | switch | mean interval ms | min interval ms | initial error | final error |",
             "|---|---|---|---|---|---|---|"]
    for i in followers:
        mean, low = results["mean_interval_s"][i], results["min_interval_s"][i]
        lines.append(f"| {i} | {results['broadcasts'][i]} | {results['switch_broadcasts'][i]} | "
                     f"{'-' if mean is None else f'{1000 * mean:.1f}'} | {'-' if low is None else f'{1000 * low:.1f}'} | "
                     f"{_error((results['initial_error'] or {}).get(i))} | {_error((results['final_error'] or {}).get(i))} |")
    total = Results.from_json(results).total_messages()
    lines += ["", f"Inter-agent broadcasts: {total}; continuous broadcast would send {results['continuous_broadcasts'] * len(followers)}.",
              "", *[f"![{p.stem}]({p.name})" for p in written]]
    summary = out / "summary.md"
    summary.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return [*written, summary]


def _error(value: float | None) -> str:
    """An error norm of results.json; null there is a value beyond the floating-point range (a diverged run)."""
    return "not finite" if value is None else f"{value:.4g}"
