"""Static report of a run folder: figures a control engineer would put in a paper, and a markdown summary.

Figures (DIR/report/, PNG by default, or SVG or PDF with --format):
  errors.png        error norm per follower over time, log scale (cf. Fig. 4-6, 4-12, 5-5); on a
                    switching topology the switching signal above it and the switch times marked
  components.png    error components relative to the leader, e_ic = x_ic - x_0c (Fig. 4-3/4-4, 4-9/4-10),
                    or for containment each state component relative to the leaders' mean (Fig. 5-2/5-3)
  events.png        inter-event intervals tau_k against t per follower, as event-triggered papers plot
                    them, above a thin event raster (Fig. 4-5, 4-11, 5-4): in whole samples (no rounding
                    noise), a run of equal intervals as one segment, log scale when they span more than
                    a factor 10 (a model that sends every sample: one line at dt, and the title says so)
  messages.png      cumulative inter-agent broadcasts of all followers against continuous broadcast (a
                    ramp), linear axes, with the share reached at the end; one line per follower, one
                    for followers whose events are the same (they would hide each other)
  trajectories.png  paths in the state plane relative to the leader (or the leaders' mean), when the
                    state is 2-D: with A = [[1, 1], [0, 1]] absolute states grow like e^t and collapse
summary.md lists the per-agent numbers and the figures.
One colour per agent in every figure; legends sit beside the axes and fold into columns for 32+ agents.
"""
from __future__ import annotations

import csv
import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from etswarm.contracts.capabilities import ComparesRuns, DrawsFigures, HasReferences, StatesInPlane
from etswarm.contracts.errors import Problem, ScenarioError
from etswarm.orchestrator.outputs.results import Results


def _load(run_dir: Path) -> tuple[dict[str, Any], list[str], np.ndarray, list[list[str]]]:
    from etswarm.orchestrator.outputs.tracefile import read as read_trace
    from etswarm.orchestrator.outputs.tracefile import trace_path

    problems = []
    for name in ("results.json", "events.csv"):
        if not (run_dir / name).is_file():
            problems.append(Problem("DIR", str(run_dir), f"a run folder with {name} (written by etswarm run)"))
    if trace_path(run_dir) is None:
        problems.append(Problem("DIR", str(run_dir), "a run folder with trace.csv or trace.npz (written by etswarm run)"))
    if problems:
        raise ScenarioError(problems)
    name = "results.json"
    try:  # files a user may have edited or cut short: a clear refusal, not a traceback
        results = json.loads((run_dir / name).read_text(encoding="utf-8"))
        if not isinstance(results, dict) or "scenario" not in results:
            raise ValueError("no scenario key: not a results.json of etswarm run")
        Results.from_json(results)  # every key there
        trace = trace_path(run_dir)
        assert trace is not None
        name = trace.name
        table = read_trace(run_dir)
        header, data = table.header, table.data
        name = "events.csv"
        with open(run_dir / name, newline="", encoding="utf-8") as fh:
            events = [e for e in list(csv.reader(fh))[1:] if e[3:4] not in (["sample"], ["input"])]  # exchanged, not events (summary.md counts them)
    except (OSError, ValueError, IndexError) as exc:
        raise ScenarioError([Problem("DIR", str(run_dir), f"a run folder whose {name} etswarm can read ({exc})")]) from exc
    return results, header, data, events


FORMATS = ("png", "svg", "pdf")


def _colours(agents: list[str]) -> dict[str, Any]:
    """One colour per agent, the same in every figure: tab10 up to 10 agents, tab20 up to 20, then hues
    spread evenly round the hsv circle."""
    from matplotlib import colormaps

    if len(agents) <= 20:
        cmap = colormaps["tab10" if len(agents) <= 10 else "tab20"]
        return {a: cmap(k) for k, a in enumerate(agents)}  # a listed map: an integer picks its k-th colour
    cmap = colormaps["hsv"]
    return {a: cmap(k / len(agents)) for k, a in enumerate(agents)}


def _legend(ax: Any, count: int) -> None:
    """Beside the axes, never over the data; columns of 16 entries, small type past 12."""
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize=8 if count <= 12 else 6,
              ncol=max(1, -(-count // 16)), frameon=False)


def write_report(run_dir: Path, fmt: str = "png") -> list[Path]:
    if fmt not in FORMATS:
        raise ScenarioError([Problem("--format", fmt, f"one of {', '.join(FORMATS)}")])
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
    colour = _colours(agents)
    title = f"{results['scenario']} ({results['engine']}, {results['clock']} clock)"
    written: list[Path] = []
    width = 9.0 if len(followers) <= 12 else 10.5  # room for the legend beside the axes
    switches = [(float(w["t"]), str(w["graph"])) for w in results.get("switches", [])]
    switching = len({g for _, g in switches}) > 1
    consensus = results["objective"] == "consensus" and len(leaders) == 1

    save = _saver(out, fmt, plt, written)

    def mark_switches(ax: Any) -> None:
        for k, (when, _graph) in enumerate(switches[1:]):
            ax.axvline(when, color="0.5", linestyle=":", linewidth=0.8, label="topology switch" if k == 0 else None)

    s = _scenario(results)  # None: moved, edited, or a model of someone else's: the figures fall back to the leaders' mean
    targets = _model_references(s, data, col, followers, leaders, n) if not consensus and leaders else None

    def relative(c: int, agent: str | None = None) -> tuple[np.ndarray, str]:
        """The reference agent's component c is plotted against: the leader; for containment the
        follower's own target in the leaders' hull, -L_F^-1 L_L x_L of (5-3), when the scenario file can
        be read, else (and for leaders) the leaders' mean."""
        if consensus:
            return data[:, col[f"x_{leaders[0]}_{c}"]], f"x_0{c + 1}"
        if targets is not None:
            if agent in targets:
                return targets[agent][:, c], f"target_{c + 1}"
            return np.mean([targets[i][:, c] for i in targets], axis=0), f"target_{c + 1}"
        if leaders:
            return np.mean([data[:, col[f"x_{a}_{c}"]] for a in leaders], axis=0), f"mean of the leaders' x_{c + 1}"
        return np.zeros_like(t), "0"

    err_label = {"consensus": "consensus error ||x_i - x_0||", "containment": "containment error ||e_i|| (5-3)"}.get(
        results["objective"], f"{results['objective']} error")
    if switching:
        fig, (top, ax) = plt.subplots(2, 1, figsize=(width, 5.4), sharex=True, gridspec_kw={"height_ratios": [1, 4]})
        graphs = sorted({g for _, g in switches})
        times = [w for w, _ in switches] + [results["duration"]]
        levels = [graphs.index(g) for _, g in switches]
        top.step(times, levels + levels[-1:], where="post", color="k", linewidth=1.0)
        top.set_yticks(range(len(graphs)), graphs)
        top.set(ylabel="graph", title=f"{title}: switching signal and errors")
        top.grid(True, alpha=0.3)
    else:
        fig, ax = plt.subplots(figsize=(width, 4.4))
        ax.set_title(title)
    for i in followers:
        ax.semilogy(t, np.maximum(data[:, col[f"error_{i}"]], 1e-16), color=colour[i], linewidth=1.0, label=f"follower {i}")
    mark_switches(ax)
    ax.set(xlabel="time (s)", ylabel=err_label)
    ax.grid(True, which="both", alpha=0.3)
    _legend(ax, len(followers) + switching)
    save(fig, "errors")

    fig, axes = plt.subplots(n, 1, figsize=(width, 2.7 * n), sharex=True, squeeze=False)
    for c in range(n):
        ax = axes[c, 0]
        ref_name = relative(c)[1]
        for a in (followers if consensus or targets is not None else agents):
            dashed = a in leaders
            ax.plot(t, data[:, col[f"x_{a}_{c}"]] - relative(c, a)[0], "--" if dashed else "-", color=colour[a], linewidth=1.0,
                    label=f"{'leader' if dashed else 'follower'} {a}")
        mark_switches(ax)
        ax.set_ylabel(f"e_i{c + 1} = x_i{c + 1} - x_0{c + 1}" if consensus else f"x_i{c + 1} - {ref_name}" if leaders else f"x_i{c + 1}")
        ax.grid(True, alpha=0.3)
    _legend(axes[0, 0], len(followers if consensus or targets is not None else agents))
    what = ("error components" if consensus else "components relative to each follower's target" if targets is not None
            else "states relative to the leaders' mean" if leaders else "states")
    axes[0, 0].set_title(f"{title}: {what}")
    axes[-1, 0].set_xlabel("time (s)")
    save(fig, "components")

    dt = float(results["dt"])
    samples_of = _event_samples(events, followers)  # per follower: the samples of its events, ascending
    fig, (ax, raster) = plt.subplots(2, 1, figsize=(width, 5.0 + 0.12 * len(followers)), sharex=True,
                                     gridspec_kw={"height_ratios": [3, 1 + 0.05 * len(followers)]})
    gaps = [np.diff(samples_of[i]) for i in followers]
    spread = [int(g.min()) for g in gaps if g.size] + [int(g.max()) for g in gaps if g.size]
    for row, i in enumerate(followers):
        k = samples_of[i]
        if k.size > 1:  # a run of equal intervals drawn as one segment: every value is kept, not every point
            first, last = _runs(gaps[row])
            at = k[1:] * dt
            ax.plot(at[first], gaps[row][first] * dt, ".", markersize=2.5, color=colour[i], label=f"follower {i}")
            long = last > first
            if long.any():
                ax.hlines(gaps[row][first[long]] * dt, at[first[long]], at[last[long]], colors=[colour[i]], linewidth=1.2)
        raster.vlines(_thinned(k) * dt, row + 0.65, row + 1.35, colors=[colour[i]], linewidth=0.3)
    mark_switches(ax)
    if spread and max(spread) > 10 * min(spread):
        ax.set_yscale("log")
    else:  # intervals within a factor 10 (every sample, or a periodic rule): a linear axis in whole samples
        low, high = (min(spread), max(spread)) if spread else (1, 1)
        ax.set_ylim((low - 0.5) * dt, (high + 0.5) * dt)
    every_sample = bool(spread) and max(spread) == 1
    what = f"every follower broadcasts at every sample (dt = {dt * 1e3:g} ms)" if every_sample else "inter-event intervals and events"
    ax.set(ylabel="inter-event interval tau_k (s)", title=f"{title}: {what}")
    ax.grid(True, which="both", alpha=0.3)
    _legend(ax, len(followers) + switching)
    every = max(1, len(followers) // 16)
    raster.set_yticks([k + 1 for k in range(0, len(followers), every)], [f"follower {followers[k]}" for k in range(0, len(followers), every)],
                      fontsize=7)
    raster.set_ylim(0.4, len(followers) + 0.6)
    raster.set(xlabel="time (s)", xlim=(0, results["duration"]))
    save(fig, "events")

    fig, ax = plt.subplots(figsize=(width, 4.4))
    all_samples = np.sort(np.concatenate([samples_of[i] for i in followers])) if followers else np.zeros(0, dtype=np.int64)
    continuous = results["continuous_broadcasts"] * len(followers)
    ax.plot([0, results["samples"] * dt], [0, continuous], "k:", label="continuous broadcast (every follower, every sample)")
    at, count = _cumulative(all_samples)
    ax.step(at * dt, count, where="post", color="k", linewidth=1.6,
            label=f"all followers: {all_samples.size} ({100 * all_samples.size / continuous:.2f}% of continuous)" if continuous else "all followers")
    for group in _identical(followers, samples_of):  # followers with the same events share one line (they would hide each other)
        at, count = _cumulative(samples_of[group[0]])
        who = f"follower {group[0]}" if len(group) == 1 else f"followers {_ids(group)}"
        ax.step(at * dt, count, where="post", color=colour[group[0]], linewidth=0.9,
                label=f"{who} ({samples_of[group[0]].size}{' each' if len(group) > 1 else ''})")
    mark_switches(ax)
    ax.set_ylim(0, max(1.05 * max(all_samples.size, 1), 0.12 * continuous) if continuous else None)  # the ramp leaves the frame: the events stay readable
    ax.set(xlabel="time (s)", ylabel="inter-agent broadcasts so far", title=f"{title}: messages")
    ax.ticklabel_format(axis="y", style="plain", useOffset=False)
    ax.grid(True, alpha=0.3)
    _legend(ax, len(followers) + 2)
    save(fig, "messages")

    if n == 2 and not (s is not None and isinstance(s.model, StatesInPlane) and not s.model.paths_in_plane):
        fig, ax = plt.subplots(figsize=(width * 0.8, 5.6))
        name0, name1 = relative(0)[1], relative(1)[1]
        for a in (followers if consensus or targets is not None else agents):
            dashed = a in leaders
            xs, ys = data[:, col[f"x_{a}_0"]] - relative(0, a)[0], data[:, col[f"x_{a}_1"]] - relative(1, a)[0]
            ax.plot(xs, ys, "--" if dashed else "-", color=colour[a], linewidth=1.0, label=f"{'leader' if dashed else 'follower'} {a}")
            ax.plot(xs[:1], ys[:1], "o", color=colour[a], markersize=4)
        reference = "the leader" if consensus else "each follower's target" if targets is not None else "the leaders' mean" if leaders else None
        if reference is not None:
            ax.plot([0], [0], "k+", markersize=10, label=reference)
            ax.set(xlabel=f"x_1 - {name0}", ylabel=f"x_2 - {name1}", title=f"trajectories relative to {reference}: "
                   f"{results['scenario']} (o: start)")
        else:  # no leader: the states themselves
            ax.set(xlabel="x_1", ylabel="x_2", title=f"trajectories: {results['scenario']} (o: start)")
        ax.grid(True, alpha=0.3)
        _legend(ax, len(agents) + 1)
        save(fig, "trajectories")

    if s is not None and isinstance(s.model, DrawsFigures):  # the model's own figures (formation_stopgo: the plane, pair distances, link states)
        s.model.figures(s, Figures(results, header, col, t, data, events, colour, title, width, plt, save))

    lines = [f"# {results['scenario']}", "",
             f"{results['engine']} engine, {results['clock']} clock, {results['samples']}/{results['samples_planned']} samples of "
             f"{results['dt']} s, {'complete' if results['complete'] else 'INCOMPLETE: ' + str(results['error'])}"
             + (f"; threshold {results['threshold']['mode']}." if (results.get("threshold") or {}).get("mode") else "."), "",
             "| follower | broadcasts | switch | mean interval ms | min interval ms | initial error | final error |",
             "|---|---|---|---|---|---|---|"]
    for i in followers:
        mean, low = results["mean_interval_s"][i], results["min_interval_s"][i]
        lines.append(f"| {i} | {results['broadcasts'][i]} | {results['switch_broadcasts'][i]} | "
                     f"{'-' if mean is None else f'{1000 * mean:.1f}'} | {'-' if low is None else f'{1000 * low:.1f}'} | "
                     f"{_error((results['initial_error'] or {}).get(i))} | {_error((results['final_error'] or {}).get(i))} |")
    read = Results.from_json(results)
    total = read.total_messages()
    lines += ["", f"Inter-agent broadcasts: {total}; continuous broadcast would send {results['continuous_broadcasts'] * len(followers)}."]
    if read.state_samples:
        lines.append(f"State samples exchanged for the triggers (counted apart, not events): {read.total_state_samples()}.")
    if read.input_samples:
        lines.append(f"Inputs exchanged for the schedules (counted apart, not events): {read.total_input_samples()}.")
    lines += ["", *[f"![{p.stem}]({p.name})" for p in written]]
    summary = out / "summary.md"
    summary.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return [*written, summary]


@dataclass(frozen=True)
class Figures:
    """What a model's optional `figures(s, fig)` gets to draw its own figures beside the generic ones:
    the run's files read (trace columns by name in `col`, events rows), one colour per agent, the
    title, and `save(figure, name)`, which writes DIR/report/<name>.<format>."""

    results: dict[str, Any]
    header: list[str]
    col: dict[str, int]
    t: np.ndarray
    data: np.ndarray
    events: list[list[str]]
    colour: dict[str, Any]
    title: str
    width: float
    plt: Any
    save: Callable[[Any, str], None]


def write_comparison(run_dirs: list[Path], fmt: str = "png") -> list[Path]:
    """Figures that overlay the runs of `run_dirs` (one model, which compares runs: `ComparesRuns`),
    written to the first run's report folder as compare_*.<fmt>."""
    if fmt not in FORMATS:
        raise ScenarioError([Problem("--format", fmt, f"one of {', '.join(FORMATS)}")])
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs: list[tuple[Any, Figures]] = []
    out = run_dirs[0] / "report"
    out.mkdir(exist_ok=True)
    written: list[Path] = []

    save = _saver(out, fmt, plt, written, prefix="compare_")

    for run_dir in run_dirs:
        results, header, data, events = _load(run_dir)
        s = _scenario(results)
        if s is None:
            raise ScenarioError([Problem("--compare", str(run_dir), "a run whose scenario file can still be read (results.json's source)")])
        col = {name: k for k, name in enumerate(header)}
        t = data[:, col["t"]] if data.size else np.array([])
        agents = sorted({name.split("_")[1] for name in header if name.startswith("x_")}, key=int)
        runs.append((s, Figures(results, header, col, t, data, events, _colours(agents), str(results["scenario"]), 9.0, plt, save)))
    models = {s.model.name for s, _ in runs}
    if len(models) != 1:
        raise ScenarioError([Problem("--compare", [str(d) for d in run_dirs], f"runs of one model; these are of {sorted(models)}")])
    model = runs[0][0].model
    if not isinstance(model, ComparesRuns):
        raise ScenarioError([Problem("--compare", model.name, "a model that overlays runs (a compare(runs, fig) method, "
                                                              "contracts/capabilities.py ComparesRuns); this one draws each run alone")])
    model.compare(runs, runs[0][1])
    return written


def _saver(out: Path, fmt: str, plt: Any, written: list[Path], prefix: str = "") -> Callable[[Any, str], None]:
    """save(figure, name): DIR/report/<prefix><name>.<fmt>, the figure closed, its path noted in `written`."""
    def save(fig: Any, name: str) -> None:
        fig.tight_layout()
        path = out / f"{prefix}{name}.{fmt}"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    return save


def _event_samples(events: list[list[str]], followers: list[str]) -> dict[str, np.ndarray]:
    """Per follower, the samples of its events, ascending (one pass over the rows: a formation run has
    1.5 million; intervals as whole samples have none of the rounding noise of differences of times)."""
    if not events:
        return {i: np.zeros(0, dtype=np.int64) for i in followers}
    sample = np.fromiter((int(e[0]) for e in events), dtype=np.int64, count=len(events))
    agent = np.array([e[2] for e in events])
    out = {}
    for i in followers:
        out[i] = np.sort(sample[agent == i])
    return out


def _runs(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(first, last) index of every run of equal values."""
    edges = np.flatnonzero(np.diff(values) != 0)
    return np.r_[0, edges + 1], np.r_[edges, values.size - 1]


def _thinned(samples: np.ndarray, most: int = 20_000) -> np.ndarray:
    """The event samples to draw as raster ticks: all of them, or (beyond `most`) one per sample bucket
    that has any, which at the figure's resolution looks the same."""
    if samples.size <= most:
        return samples
    span = max(int(samples[-1]) + 1, 1)
    bucket = max(1, span // most)
    return np.unique(samples // bucket) * bucket


def _cumulative(samples: np.ndarray, most: int = 20_000) -> tuple[np.ndarray, np.ndarray]:
    """(sample, events so far) at the events, at most `most` points (exact at those kept, the last included)."""
    count = np.arange(1, samples.size + 1)
    if samples.size <= most:
        return samples, count
    keep = np.unique(np.r_[np.linspace(0, samples.size - 1, most).astype(np.intp), samples.size - 1])
    return samples[keep], count[keep]


def _identical(followers: list[str], samples_of: dict[str, np.ndarray]) -> list[list[str]]:
    """Followers grouped by identical event samples, in the order of their first member."""
    groups: dict[bytes, list[str]] = {}
    for i in followers:
        groups.setdefault(samples_of[i].tobytes(), []).append(i)
    return list(groups.values())


def _ids(group: list[str]) -> str:
    return ", ".join(group) if len(group) <= 6 else f"{group[0]}, {group[1]}, ... {group[-1]} ({len(group)})"


def _scenario(results: dict[str, Any]) -> Any:
    """The run's scenario from results.json's source, or None when it cannot be read (moved, edited)."""
    from etswarm.contracts.scenario import load

    for source in (results.get("source_path"), results["source"]):
        if source:
            try:
                return load(source, allow_long=True)
            except Exception:
                continue
    return None


def _model_references(s: Any, data: np.ndarray, col: dict[str, int], followers: list[str],
                      leaders: list[str], n: int) -> dict[str, np.ndarray] | None:
    """Each follower's reference over time from its model (HasReferences: the consensus model's point in
    the leaders' hull, x_F* = -L_F^-1 L_L x_L of (5-3)); None when the scenario (read from results.json's
    source) is missing, does not match, or its model has none."""
    if s is None or not isinstance(s.model, HasReferences):
        return None
    if [str(i) for i in s.followers] != followers or [str(a) for a in s.leaders] != leaders or not data.size:
        return None
    refs = s.model.references(s, lambda a: data[:, [col[f"x_{a}_{c}"] for c in range(n)]])
    return {str(i): refs[i] for i in s.followers}


def _error(value: float | None) -> str:
    """An error norm of results.json; null there is a value beyond the floating-point range (a diverged run)."""
    return "not finite" if value is None else f"{value:.4g}"
