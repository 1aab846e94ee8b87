"""The conditions of the literature's theorems as a model reports them: each one a named inequality with
the value the scenario gives and the bound the theorem needs. A run outside them is allowed with one
warning line per broken condition (`etswarm validate`, `etswarm run`); results.json records every
condition under trigger.conditions; `strict = true` in [trigger] refuses the scenario instead. The
models compute their theorems' numbers (models/*/); this module is how they say them. Pure.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any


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


def below(name: str, value: float, limit: float, theorem: str, *, strict: bool = True, label: str = "") -> Condition:
    """value < limit (or <= with strict False)."""
    held = value < limit if strict else value <= limit
    return Condition(name, value, f"{'<' if strict else '<='} {label + ' = ' if label else ''}{limit:.6g}", bool(held), theorem)


def between(name: str, value: float, low: float, high: float, theorem: str) -> Condition:
    """low < value < high."""
    return Condition(name, value, f"strictly between {low:g} and {high:g}", bool(low < value < high), theorem)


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
