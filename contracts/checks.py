"""Checks that need the whole parsed scenario: assumptions of chapters 4 and 5 and the given gains."""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from etswarm.contracts import design
from etswarm.contracts.errors import Problem

if TYPE_CHECKING:
    from etswarm.contracts.scenario import Scenario


def semantic_problems(s: Scenario) -> list[Problem]:
    out: list[Problem] = []
    if not design.stabilizable(s.params.A, s.params.B):
        out.append(Problem("dynamics", {"A": s.params.A.tolist(), "B": s.params.B.tolist()},
                           "a stabilizable pair (A, B) (Assumptions 4.1, 5.1); an unstable mode of A is not reachable from B"))
    for name, graph in s.graphs.items():
        cut = graph.unreached_followers(s.followers)
        if cut:
            out.append(Problem(f"graphs.{name}", sorted(cut),
                               "every follower with a path from a leader (Assumptions 4.2, 4.4, 5.2); "
                               f"followers {sorted(cut)} have none: add an edge or a leader_edge"))
    if out:
        return out
    lams = design.lambda_mins(s)
    delta_min = min(lams.values())
    if s.params.gains.P is not None:
        for why in design.p_problems(s.params.gains.P, s.params.A, s.params.B, delta_min):
            out.append(Problem("gains.P", s.params.gains.P.tolist(), why + " (Riccati inequality (4-5)/(4-50)/(5-7))"))
    if out:
        return out
    if s.params.trigger.rule == "estimate" and s.params.trigger.estimate.threshold == "certified":
        if len(s.leaders) > 1 and len(s.graphs) > 1:
            out.append(Problem("trigger.threshold", "certified",
                               "threshold = 'given' for several leaders on switching graphs: chapter 5 certifies a fixed topology only"))
            return out
        d = design.design(s)
        if not d.feasible:
            out.append(Problem("trigger.threshold", "certified",
                               f"a feasible certified threshold; with delta1 = {d.delta1:.6g}, beta = {d.beta:.6g} and "
                               f"k = {_fmt(d.k)} no c > 0 exists ({'; '.join(d.notes) or 'see etswarm design'})"))
    return out


def _fmt(k: dict[str, float]) -> str:
    return ", ".join(f"{name} = {np.format_float_positional(v, precision=6)}" for name, v in k.items())
