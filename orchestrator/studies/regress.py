"""Message-count regression: compare a run's inter-agent messages and errors with a baseline."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from etswarm.orchestrator.outputs.results import Results

BASELINE_SCHEMA = 1
DEFAULT_ERROR_REL = {"virtual": 1e-9, "wall": 0.25}
DEFAULT_MESSAGES_PCT = {"virtual": 0.0, "wall": 5.0}


@dataclass(frozen=True)
class Tolerance:
    messages: int  # absolute, per agent
    messages_pct: float  # percent of the baseline, per agent
    error_rel: float  # relative, per agent's final error

    def allowed(self, baseline: int) -> float:
        return baseline + max(self.messages, baseline * self.messages_pct / 100.0)


def tolerances(stored: dict[str, Any], clock: str, *, messages: int | None = None, messages_pct: float | None = None,
               error_rel: float | None = None) -> Tolerance:
    """The tolerance of a comparison on `clock`: the command line's, else the baseline's for that clock,
    else the clock's default. A baseline keeps one tolerance per clock (`tolerance.virtual`,
    `tolerance.wall`); a flat `tolerance` table, as earlier versions wrote, is the virtual clock's."""
    kept = per_clock(stored).get(clock, {})
    return Tolerance(
        messages=messages if messages is not None else int(kept.get("messages", 0)),
        messages_pct=messages_pct if messages_pct is not None else float(kept.get("messages_pct", DEFAULT_MESSAGES_PCT[clock])),
        error_rel=error_rel if error_rel is not None else float(kept.get("error_rel", DEFAULT_ERROR_REL[clock])))


def per_clock(stored: dict[str, Any]) -> dict[str, dict[str, Any]]:
    return {"virtual": stored} if "messages" in stored else dict(stored)


def entry(results: Results, file: str) -> dict[str, Any]:
    return {"file": file, "engine": results.engine, "clock": results.clock, "messages": results.messages_per_agent(),
            "total_messages": results.total_messages(), "final_error": results.final_error}


def compare(name: str, base: dict[str, Any], results: Results, tol: Tolerance) -> tuple[bool, list[str]]:
    """(passed, readable lines) for one scenario."""
    lines: list[str] = []
    ok = True
    if not results.complete or results.final_error is None:
        return False, [f"  the run did not complete: {results.error}"]
    if results.violations:
        return False, [f"  the run broke the model's checks: {why}" for why in results.violations]
    now = results.messages_per_agent()
    if set(now) != set(base["messages"]):
        return False, [f"  followers differ: baseline has {sorted(base['messages'])}, the run has {sorted(now)}"]
    better = []
    for i in sorted(now, key=int):
        was, got = int(base["messages"][i]), now[i]
        limit = tol.allowed(was)
        if got > limit:
            ok = False
            pct = 100.0 * (got - was) / was if was else float("inf")
            lines.append(f"  agent {i}: messages {got} > baseline {was} (+{got - was}, {pct:+.1f}%; allowed up to {limit:g})")
        elif got < was:
            better.append(f"{i}: {was} -> {got}")
        e_was, e_got = float(base["final_error"][i]), float(results.final_error[i])
        if e_got > e_was * (1.0 + tol.error_rel) + 1e-12:
            ok = False
            lines.append(f"  agent {i}: final error {e_got:.6g} > baseline {e_was:.6g} "
                         f"({100.0 * (e_got - e_was) / e_was:+.2f}%; allowed {100 * tol.error_rel:g}%)")
    total_was, total_got = sum(int(v) for v in base["messages"].values()), sum(now.values())
    lines.append(f"  total messages {total_got} (baseline {total_was}, {total_got - total_was:+d})")
    if better:
        lines.append(f"  fewer messages than the baseline ({', '.join(better)}): `--update` records the improvement")
    return ok, lines
