"""The per-agent summary table printed at the end of a run."""
from __future__ import annotations

from typing import Any

from etswarm.orchestrator.results import Results


def _ms(v: float | None) -> str:
    return "-" if v is None else f"{1000 * v:.1f}"


def summary(r: Results) -> str:
    ids = list(r.broadcasts)
    state = "complete" if r.complete else f"INCOMPLETE ({r.error or 'stopped'})"
    head = f"{r.scenario}: {r.engine} engine, {r.clock} clock, {r.samples}/{r.samples_planned} samples, {state}"
    if r.threshold.get("mode"):
        head += f"; threshold {r.threshold['mode']}"
    lines = [head, f"  agent  broadcasts  switch  mean ms  min ms  {r.objective or 'final'} error: initial -> final"]
    for i in ids:
        e0 = (r.initial_error or {}).get(i)
        e1 = (r.final_error or {}).get(i)
        err = f"{e0:.4g} -> {e1:.4g}" if e0 is not None and e1 is not None else "-"
        lines.append(f"  {i:<6} {r.broadcasts[i]:<11} {r.switch_broadcasts.get(i, 0):<7} {_ms(r.mean_interval_s[i]):<8} "
                     f"{_ms(r.min_interval_s[i]):<7} {err}")
    total = r.total_messages()
    continuous = r.continuous_broadcasts * len(ids)
    share = f"{100 * total / continuous:.2f}%" if continuous else "-"
    lines.append(f"  total  {total} inter-agent broadcasts; continuous broadcast would send {continuous} ({share})")
    heartbeats = sum(r.heartbeat_broadcasts.values())
    if heartbeats:
        lines.append(f"  of which heartbeat re-broadcasts {heartbeats}")
    if r.messages:
        links = r.messages["per_link"].values()
        dropped = sum(int(c.get("dropped", 0)) for c in links)
        line = f"  deliveries {r.messages['delivered']} over {len(r.messages['per_link'])} links"
        if dropped:
            line += f", {dropped} dropped"
        if r.plumbing:
            line += f"; plumbing messages {sum(r.plumbing.values())} (counted apart)"
        lines.append(line)
    if r.processes:
        line = f"  {len(r.processes)} processes besides the orchestrator, {r.data_path or '?'} data path"
        if r.netem_rounds is not None:
            line += f"; netem routed {r.netem_rounds} of {r.samples} samples (the others: plant -> hosts -> plant)"
        lines.append(line)
    if r.wall and r.wall.get("missing_inputs") is not None:
        lines += _wall(r.wall, r.samples * len(ids))
    return "\n".join(lines)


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
