"""`etswarm design FILE` for chapters 4 and 5: the design's table (docs/scenarios.md, "How the certified
threshold is chosen"): lambda_min, P, K, the constants of 4.3.5, the certified c of (4-20) and the
sampled loop's spectral radius, per follower the c that runs against the certified one."""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from etswarm.models.consensus.design import DEFAULT_SIGMA, Design, follower_matrices

if TYPE_CHECKING:
    from etswarm.contracts.scenario import Scenario


def _m(a: np.ndarray) -> str:
    return "[" + "; ".join(", ".join(f"{v:.6g}" for v in row) for row in np.atleast_2d(a)) + "]"


def _radius(s: Scenario, d: Design) -> str:
    """The spectral radius of the sampled closed loop under continuous broadcast (models/consensus/sampled_loop.py)."""
    from etswarm.models.consensus.sampled_loop import sampled_loop

    loop = sampled_loop(s.params.A, s.params.B, d.K, s.dt, follower_matrices(s))
    return f"{loop.radius:.9g} at dt = {s.dt:g} s (< 1 required: the loop with a broadcast at every sample)"


def table(s: Scenario, d: Design) -> str:
    theory = "chapter 4, (4-20)/(4-57)" if d.theory == "chapter4" else "chapter 5, (5-22)"
    label = "H" if d.theory == "chapter4" else "L_F"
    lines = [f"design of {s.name} ({theory})"]
    for name, lam in d.lambda_min.items():
        lines.append(f"  lambda_min({label} of {name})  {lam:.4f}")
    lines += [
        f"  delta_min                {d.delta_min:.4f}",
        f"  P ({d.P_source})            {_m(d.P)}",
        f"  Riccati residual eig     {', '.join(f'{v:.4g}' for v in d.riccati_eigenvalues)}  (< 0 required)",
        f"  K = B^T P                {_m(d.K)}",
        f"  delta_1                  {d.delta1:.6g}",
    ]
    lines += [f"  {name:<24} {value:.6g}" for name, value in d.k.items()]
    lines += [f"  beta                     {d.beta:.6g}",
              f"  c_bar = max(c0, c1)      {d.c_bar:.6g}",
              f"  sampled loop radius      {_radius(s, d)}",
              "  agent  sigma   certified c     bound on interval (s)   c that runs      x certified"]
    threshold = s.model.describe(s, d)["threshold"]
    run_c = threshold["c"] or {}
    trigger = s.params.trigger
    for i in s.followers:
        ran = f"{run_c[str(i)]:.6g} ({threshold['mode']})" if str(i) in run_c else f"- (rule {trigger.rule})"
        ratio = f"{run_c[str(i)] / d.c_certified[i]:.3g}" if str(i) in run_c and d.c_certified[i] > 0 else "-"
        sigma = trigger.estimate.sigma.get(i, DEFAULT_SIGMA)
        lines.append(f"  {i:<6} {sigma:<7.3g} {d.c_certified[i]:<15.6g} {d.tau_bound_s[i]:<23.6g} {ran:<16} {ratio}")
    ratios = [run_c[str(i)] / d.c_certified[i] for i in s.followers if str(i) in run_c and d.c_certified[i] > 0]
    if ratios and max(ratios) > 1:
        lines.append(f"  note: the c that runs is up to {max(ratios):.3g}x the certified c: (4-20) then guarantees nothing; "
                     "the run may still converge (its summary says whether the error fell)")
    lines += [f"  note: {n}" for n in d.notes]
    return "\n".join(lines)
