"""The conditions of the literature's theorems, checked from a scenario: each one a named inequality
with the value the scenario gives and the bound the theorem needs. A run outside them is allowed with
one warning line per broken condition (`etswarm validate`, `etswarm run`); results.json records every
condition under trigger.conditions; `strict = true` in [trigger] refuses the scenario instead. Pure.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Condition:
    """`name` (what it bounds, as the scenario names it) = `value`, which `theorem` needs to satisfy `bound`."""

    name: str
    value: float
    bound: str  # the inequality, with its number: "< 1 / d_max = 0.5"
    held: bool
    theorem: str  # the paper's statement it comes from

    def line(self) -> str:
        state = "holds" if self.held else "broken"
        return f"{self.name} = {self.value:.6g}: {self.theorem} needs {self.name} {self.bound} ({state})"

    def to_json(self) -> dict[str, Any]:
        return {"name": self.name, "value": self.value, "bound": self.bound, "held": self.held, "theorem": self.theorem}


def laplacian_spectrum(L: np.ndarray) -> tuple[float, float]:
    """lambda_2 (the algebraic connectivity) and lambda_n (the largest eigenvalue) of a symmetric Laplacian."""
    from etswarm.models.consensus.sampled_loop import symmetric_eigenvalues

    lam = np.sort(symmetric_eigenvalues(L))
    return (float(lam[1]) if len(lam) > 1 else 0.0), float(lam[-1])


def below(name: str, value: float, limit: float, theorem: str, *, strict: bool = True, label: str = "") -> Condition:
    """value < limit (or <= with strict False)."""
    held = value < limit if strict else value <= limit
    return Condition(name, value, f"{'<' if strict else '<='} {label + ' = ' if label else ''}{limit:.6g}", bool(held), theorem)


def between(name: str, value: float, low: float, high: float, theorem: str) -> Condition:
    """low < value < high."""
    return Condition(name, value, f"strictly between {low:g} and {high:g}", bool(low < value < high), theorem)


def yang_time_decay(spec: Any, rate: float, theorem: str, label: str) -> list[Condition]:
    """Yang et al. 2016 Theorem 1 for time_decay: 0 < alpha < the closed-loop rate (`label` says which), and
    c0 = 0 for asymptotic consensus (c0 > 0 gives only a bounded error)."""
    return [below("trigger.alpha", spec["alpha"], rate, theorem, label=label),
            Condition("trigger.c0", spec["c0"], "= 0 (c0 > 0: the error stays bounded, it does not vanish)", spec["c0"] == 0, theorem)]


def strict_problems(conditions: list[Condition], has_conditions: bool, none_why: str) -> list[Any]:
    """What `strict = true` refuses: every broken condition, or a rule with none to check (`none_why`)."""
    from etswarm.contracts.errors import Problem

    out = [Problem(c.name, c.value, f"{c.bound}: {c.theorem} (strict = true refuses a run outside it)") for c in conditions if not c.held]
    if not has_conditions:
        out.append(Problem("trigger.strict", True, f"a rule whose theorem's conditions etswarm checks ({none_why})"))
    return out


def warnings(conditions: list[Condition]) -> list[str]:
    """One line per broken condition."""
    return [f"outside the theorem's conditions: {c.line()}" for c in conditions if not c.held]


def closed_loop_rate(A: np.ndarray, BK: np.ndarray, eigenvalues: np.ndarray) -> float:
    """-max Re eig(A - lambda BK) over the graph eigenvalues `lambda` (complex for a directed graph): the
    decay rate of the error dynamics e' = (I (x) A - H (x) BK) e under u_i = K sum_j (x_j - x_i), and the
    bound Yang et al. 2016 Theorem 1 puts on alpha (with their u_i = cK_Y sum_j a_ij (x_i - x_j), BK = -c B K_Y
    and Pi = I (x) A + c Delta (x) B K_Y over the nonzero eigenvalues Delta of L)."""
    worst = max(float(np.max(np.linalg.eigvals(A - lam * BK).real)) for lam in np.atleast_1d(eigenvalues))
    return -worst
