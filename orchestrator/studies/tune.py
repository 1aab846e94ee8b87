"""Per-agent thresholds: the c_i of the estimate trigger (4-20) that minimise the run's inter-agent
messages subject to a final error (and optionally a time to 10%), found over in-process runs.

1. The best single c: a bisection on log c for the largest c shared by every follower whose run meets
   the target (messages fall and the error grows with c; the bisection assumes it, and keeps the best
   point it saw that meets the target whatever happens).
2. From there, SciPy's COBYLA (derivative free, with inequality constraints: message counts are
   integers, so the objective is piecewise constant) on log c_i, each within a factor 1000 of the
   single c: the messages, subject to the error (and time) targets. The best point it evaluated that
   meets the targets is the answer.
Every evaluation is a full run of the scenario on the in-process engine (deterministic, so the best
point found is reproduced exactly by running the scenario written out). The final error is the
largest follower error averaged over the last 10% of the run (the error at one instant says little
where it oscillates).
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

Evaluation = tuple[int, float, float | None]  # messages, final error, time to 10% (None: never)


@dataclass
class Tuner:
    evaluate: Callable[[dict[int, float]], Evaluation]  # per-follower c -> what the run gave
    followers: list[int]
    target_error: float
    target_t10: float | None = None
    seen: dict[tuple[float, ...], Evaluation] = field(default_factory=dict)
    log: list[str] = field(default_factory=list)

    def run(self, c: dict[int, float]) -> Evaluation:
        key = tuple(round(c[i], 12) for i in self.followers)
        if key not in self.seen:
            self.seen[key] = self.evaluate(c)
        return self.seen[key]

    def meets(self, ev: Evaluation) -> bool:
        _m, err, t10 = ev
        return err <= self.target_error and (self.target_t10 is None or (t10 is not None and t10 <= self.target_t10))

    def single(self, c0: float, steps: int = 14) -> tuple[float, Evaluation]:
        """The largest shared c that meets the target, by bisection on log c in [c0 / 1000, c0 * 1000]."""
        lo, hi = math.log(c0) - math.log(1000.0), math.log(c0) + math.log(1000.0)
        at_lo = self.run(dict.fromkeys(self.followers, math.exp(lo)))
        if not self.meets(at_lo):
            raise ValueError(f"even c = {math.exp(lo):.3g} for every follower misses the target (final error {at_lo[1]:.4g}, "
                             f"time to 10% {at_lo[2]}): loosen --target-error or --target-t10")
        best = (math.exp(lo), at_lo)
        for _ in range(steps):
            mid = 0.5 * (lo + hi)
            ev = self.run(dict.fromkeys(self.followers, math.exp(mid)))
            if self.meets(ev):
                lo = mid
                if ev[0] <= best[1][0]:
                    best = (math.exp(mid), ev)
            else:
                hi = mid
        return best

    def _c(self, x: np.ndarray) -> dict[int, float]:
        return {i: float(math.exp(v)) for i, v in zip(self.followers, x, strict=True)}

    def per_agent(self, c_single: float, max_runs: int) -> tuple[dict[int, float], Evaluation]:
        """COBYLA (derivative free, with inequality constraints) on log c_i: minimise the messages
        subject to target - error >= 0 (and target_t10 - t10 >= 0), from the best single c."""
        from scipy.optimize import minimize

        x0 = np.full(len(self.followers), math.log(c_single))
        span = math.log(1000.0)
        cons = [{"type": "ineq", "fun": lambda x: 1.0 - self.run(self._c(x))[1] / self.target_error}]
        if self.target_t10 is not None:
            t10 = self.target_t10
            cons.append({"type": "ineq", "fun": lambda x: 1.0 - (self.run(self._c(x))[2] or 10 * t10) / t10})
        cons += [{"type": "ineq", "fun": lambda x, k=k: span - abs(x[k] - x0[k])} for k in range(len(x0))]
        scale = max(self.run(self._c(x0))[0], 1)
        minimize(lambda x: self.run(self._c(x))[0] / scale, x0, method="COBYLA", constraints=cons,
                 options={"maxiter": max_runs, "rhobeg": 0.7, "tol": 1e-3})
        best_key, best_ev = min(((k, ev) for k, ev in self.seen.items() if self.meets(ev)), key=lambda kv: (kv[1][0], kv[1][1]))
        return dict(zip(self.followers, best_key, strict=True)), best_ev
