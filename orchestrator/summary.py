"""The per-agent summary table printed at the end of a run."""
from __future__ import annotations

from typing import Any


def _ms(v: float | None) -> str:
    return "-" if v is None else f"{1000 * v:.1f}"


def summary(results: dict[str, Any]) -> str:
    ids = list(results["broadcasts"])
    state = "complete" if results["complete"] else f"INCOMPLETE ({results.get('error') or 'stopped'})"
    thr = results["threshold"]
    head = (f"{results['scenario']}: {results['engine']} engine, {results['clock']} clock, "
            f"{results['samples']}/{results['samples_planned']} samples, {state}")
    if thr["mode"]:
        head += f"; threshold {thr['mode']}"
    err_name = results.get("objective") or "final"
    lines = [head,
             f"  agent  broadcasts  switch  mean ms  min ms  {err_name} error: initial -> final",]
    total = 0
    heartbeats = results.get("heartbeat_broadcasts", {})
    for i in ids:
        b, sw = results["broadcasts"][i], results["switch_broadcasts"][i]
        total += b + sw + heartbeats.get(i, 0)
        e0 = (results["initial_error"] or {}).get(i)
        e1 = (results["final_error"] or {}).get(i)
        err = f"{e0:.4g} -> {e1:.4g}" if e0 is not None and e1 is not None else "-"
        lines.append(f"  {i:<6} {b:<11} {sw:<7} {_ms(results['mean_interval_s'][i]):<8} "
                     f"{_ms(results['min_interval_s'][i]):<7} {err}")
    continuous = results["continuous_broadcasts"] * len(ids)
    share = f"{100 * total / continuous:.2f}%" if continuous else "-"
    lines.append(f"  total  {total} inter-agent broadcasts; continuous broadcast would send {continuous} ({share})")
    if sum(heartbeats.values()):
        lines.append(f"  of which heartbeat re-broadcasts {sum(heartbeats.values())}")
    messages = results.get("messages")
    if messages:
        links = messages["per_link"].values()
        dropped = sum(int(c.get("dropped", 0)) for c in links)
        line = f"  deliveries {messages['delivered']} over {len(messages['per_link'])} links"
        if dropped:
            line += f", {dropped} dropped"
        if "plumbing" in results:
            line += f"; plumbing messages {sum(results['plumbing'].values())} (counted apart)"
        lines.append(line)
    if results.get("processes"):
        line = f"  {len(results['processes'])} processes besides the orchestrator, {results.get('data_path', '?')} data path"
        if results.get("netem_rounds") is not None:
            line += f"; netem routed {results['netem_rounds']} of {results['samples']} samples (the others: plant -> hosts -> plant)"
        lines.append(line)
    wall = results.get("wall")
    if wall and wall.get("missing_inputs") is not None:
        lines += _wall(wall, results["samples"] * len(ids))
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
