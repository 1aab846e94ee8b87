"""The per-agent summary table printed at the end of a run: what a user asks first, in their words."""
from __future__ import annotations

from typing import Any

from etswarm.orchestrator.outputs.results import Results


def _ms(v: float | None) -> str:
    return "-" if v is None else f"{1000 * v:.1f}"


IRREGULAR = {"delivery": "deliveries", "process": "processes"}


def plural(n: int, word: str) -> str:
    """"1 graph", "3 graphs", "2 deliveries"."""
    return f"{n} {word if n == 1 else IRREGULAR.get(word, word + 's')}"


def summary(r: Results, timing: bool = True) -> str:
    """The table; `timing` False leaves out the wall time (a recording must not depend on the machine)."""
    ids = list(r.broadcasts)
    state = "complete" if r.complete else f"INCOMPLETE ({r.error or 'stopped'})"
    head = f"{r.scenario}: {r.engine} engine, {r.clock} clock, {r.samples}/{r.samples_planned} samples, {state}"
    if r.threshold.get("mode"):
        head += f"; threshold {r.threshold['mode']}"
    switching = len({w["graph"] for w in r.switches}) > 1 or any(r.switch_broadcasts.values())
    error = f"{r.objective or 'final'} error: initial -> final"
    lines = [head, f"  agent  broadcasts  {'switch  ' if switching else ''}mean ms  min ms  {error}"]
    for i in ids:
        e0 = (r.initial_error or {}).get(i)
        e1 = (r.final_error or {}).get(i)
        err = f"{e0:.4g} -> {e1:.4g}" if e0 is not None and e1 is not None else "-"
        switch = f"{r.switch_broadcasts.get(i, 0):<7} " if switching else ""
        lines.append(f"  {i:<6} {r.broadcasts[i]:<11} {switch}{_ms(r.mean_interval_s[i]):<8} {_ms(r.min_interval_s[i]):<7} {err}")
    total = r.total_messages()
    continuous = r.continuous_broadcasts * len(ids)
    share = f"{100 * total / continuous:.2f}%" if continuous else "-"
    lines.append(f"  total  {total} inter-agent broadcasts; continuous broadcast would send {continuous} ({share})")
    if r.state_samples:
        lines.append(f"  plus {r.total_state_samples()} state samples sent to neighbours for their triggers (counted apart, not events)")
    if r.input_samples:
        lines.append(f"  plus {r.total_input_samples()} inputs sent to neighbours for their schedules (counted apart, not events)")
    heartbeats = sum(r.heartbeat_broadcasts.values())
    if heartbeats:
        lines.append(f"  of which heartbeat re-broadcasts {heartbeats}")
    if r.messages and r.messages.get("per_link") and (r.complete or r.messages["delivered"]):
        links = r.messages["per_link"].values()
        dropped = sum(int(c.get("dropped", 0)) for c in links)
        line = f"  {plural(int(r.messages['delivered']), 'delivery')} over {plural(len(links), 'link')}"
        if dropped:
            line += f", {dropped} dropped"
        lines.append(line)
    lines += _convergence(r)
    lines += [f"  {line}" for line in (r.checks or {}).get("summary", [])]
    lines += [f"  VIOLATED: {why}" for why in r.violations]
    if timing:
        lines.append(_timing(r))
    if r.wall and r.wall.get("missing_inputs") is not None:
        lines += _wall(r.wall, r.samples * len(ids))
    return "\n".join(lines)


GREW = 2.0  # the largest final error above this many times the largest initial one: the summary warns


def _convergence(r: Results) -> list[str]:
    """How fast the error fell, and a warning when it grew or the threshold is past the certified one."""
    out = []
    total = r.total_error
    if total is not None:
        line = f"  {total['name']}: {total['initial']:.4g} -> {total['final']:.3g}"
        if r.time_to_10pct_s is not None:
            line += f", within 10% of its initial value from t = {r.time_to_10pct_s:.3g} s"
        out.append(line)
    elif r.time_to_10pct_s is not None:
        out.append(f"  every error within 10% of the largest initial one from t = {r.time_to_10pct_s:.3g} s")
    if r.time_to_10pct_s is None and r.samples and r.initial_error:  # said plainly, not only left out
        what = (f"the {total['name'].split(',')[0]} is above 10% of its initial value" if total is not None
                else "some follower's error is above 10% of the largest initial one")
        out.append(f"  not converged: at the end of the run (t = {r.samples * r.dt:.3g} s) {what}")
    grew = sorted(i for i, v in (r.final_error or {}).items()
                  if v is not None and (r.initial_error or {}).get(i) is not None and v > r.initial_error[i])  # type: ignore[index]
    if grew and r.initial_error:
        out.append(f"  {len(grew)} of {len(r.initial_error)} followers' errors grew over the run"
                   + (f" ({', '.join(grew[:8])}{', ...' if len(grew) > 8 else ''})" if len(grew) < len(r.initial_error) else ""))
    e0 = max((v for v in (r.initial_error or {}).values() if v is not None), default=None)
    e1 = max((v for v in (r.final_error or {}).values() if v is not None), default=None)
    if e0 is not None and e1 is not None and e1 > GREW * e0:  # a transient overshoot of consensus stays below
        out.append(f"  warning: the error grew ({e0:.4g} -> {e1:.4g}, the largest of any follower): the run did not converge")
    certified = (r.design or {}).get("c_certified") or {}
    given = r.threshold.get("c") or {}
    if r.threshold.get("mode") == "given" and certified:
        ratios = [given[i] / certified[i] for i in given if certified.get(i)]
        if ratios and max(ratios) > 1:
            out.append(f"  note: the given c is up to {max(ratios):.3g}x the certified c of (4-20): convergence is not "
                       "guaranteed (--threshold certified uses the certified one)")
    return out


def _timing(r: Results) -> str:
    line = f"  wall time {r.wall_time_s:.1f} s"
    run_s = r.wall_time_s - (r.startup_s or 0.0)
    if r.samples and run_s > 0:
        line += f", {r.samples / run_s:,.0f} samples/s"
    if r.samples and r.puts is not None:  # what a sample cost on the wire: every put of every process
        line += f", {r.puts / r.samples:,.2f} messages published per sample, {r.total_messages() / r.samples:,.3g} broadcasts per sample"
    if r.processes:
        line += f"; {plural(len(r.processes), 'process')} besides the orchestrator, {r.data_path or '?'} data path"
        ahead = [p for p in r.processes if p.get("samples_run_ahead") is not None]
        if ahead and r.samples:  # the event clock's look-ahead: what the hosts sensed against what the run needed
            sensed, rewound = sum(p["samples_run_ahead"] for p in ahead), sum(p["samples_rewound"] for p in ahead)
            needed = sum(len(p["agents"]) for p in ahead) * r.samples
            line += (f"\n  look-ahead: the hosts sensed {sensed:,} agent-samples for {needed:,} ({sensed / needed:.2f}x), "
                     f"{rewound:,} of them again after a rewind")
    for name, where in (r.daemons or {}).items():
        line += (f"\n  daemon {name} ({where['host']}): {plural(len(where['processes']), 'process')}, "
                 f"agents {_ranges(where['agents']) or 'none'}")
    local = [p["name"] for p in r.processes or [] if p.get("machine") == "local"] if r.daemons else []
    if local:
        line += f"\n  on the orchestrator's machine: {', '.join(local)}"
    return line


def _ranges(ids: list[int]) -> str:
    """1-32, 40, 45-47"""
    out: list[str] = []
    for i in sorted(ids):
        if out and out[-1].split("-")[-1] == str(i - 1):
            out[-1] = f"{out[-1].split('-')[0]}-{i}"
        else:
            out.append(str(i))
    return ", ".join(out)


HELD_WARN = 0.05  # share of follower-samples integrated with a held input above which the summary warns


def _wall(wall: dict[str, Any], follower_samples: int) -> list[str]:
    """Wall clock: how late the run was, and a warning when the loop did not close within one period."""
    held = int(wall["missing_inputs"])
    share = held / follower_samples if follower_samples else 0.0
    lines = [f"  wall clock: {wall['late_samples']} samples started more than dt late (max lag {_ms(wall['max_lag_s'])} ms); "
             f"{held} of {follower_samples} follower-samples integrated with a held input ({100 * share:.1f}%)"]
    if share > HELD_WARN:
        lines.append(f"  warning: inputs missed their period on more than {HELD_WARN:.0%} of follower-samples, so these counts "
                     "are not the virtual clock's; host the agents together (--agents-per-process) or lengthen dt")
    return lines
