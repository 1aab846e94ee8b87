"""Checks that need the whole parsed scenario: assumptions of chapters 4 and 5 and the given gains."""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from etswarm.contracts.errors import Problem
from etswarm.models.consensus import design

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
    out += sampling_problems(s, delta_min)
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


def sampling_problems(s: Scenario, delta_min: float) -> list[Problem]:
    """The sampled closed loop under continuous broadcast must be stable at dt (models/consensus/sampled_loop.py):
    else the run diverges whatever the trigger does."""
    from etswarm.models.consensus.sampled_loop import sampled_loop, stable_dt

    p = s.params
    P = p.gains.P if p.gains.P is not None else design.design_p(p.A, p.B, delta_min, p.gains.margin)
    K = p.B.T @ P
    hs = design.follower_matrices(s)
    loop = sampled_loop(p.A, p.B, K, s.dt, hs)
    if loop.stable:
        return []
    smaller = stable_dt(p.A, p.B, K, s.dt, hs)
    fix = (f"a dt of {smaller:.3g} s or less would do, or more leader edges (a larger lambda_min of H gives smaller gains)"
           if smaller else "no smaller dt helps: check the gains")
    return [Problem("dt", s.dt, f"a sampling period at which the sampled closed loop is stable even with a broadcast at every "
                                f"sample; with K = B^T P its spectral radius at dt = {s.dt:g} s is {loop.radius:.6g} >= 1 "
                                f"(graph {loop.graph}, eigenvalue {loop.eigenvalue:.4g} of H): the run would diverge; {fix}")]


def _fmt(k: dict[str, float]) -> str:
    return ", ".join(f"{name} = {np.format_float_positional(v, precision=6)}" for name, v in k.items())
