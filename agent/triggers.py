"""Trigger rules: when does a follower broadcast? All are pure functions of the sample's values."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol


class TriggerRule(Protocol):
    @property
    def name(self) -> str: ...

    def fires(self, sample: int, error_norm: float, z_norm: float) -> bool:
        """True when agent must broadcast at this sample (estimate error e_i, z_hat_i of (4-8))."""
        ...


@dataclass(frozen=True)
class EstimateTrigger:
    """(4-19)/(4-20), (4-57), (5-22) on samples: fire when ||e_i|| > c_i ||z_hat_i|| (strict, SPEC 2)."""

    c: float
    name: str = "estimate"

    def fires(self, sample: int, error_norm: float, z_norm: float) -> bool:
        return error_norm > self.c * z_norm


@dataclass(frozen=True)
class ContinuousTrigger:
    """Baseline: broadcast at every sample."""

    name: str = "continuous"

    def fires(self, sample: int, error_norm: float, z_norm: float) -> bool:
        return True


@dataclass(frozen=True)
class PeriodicTrigger:
    """Baseline: broadcast every `period` samples (k mod period = 0)."""

    period: int
    name: str = "periodic"

    def fires(self, sample: int, error_norm: float, z_norm: float) -> bool:
        return sample % self.period == 0


def make_rule(rule: str, c: float | None, period: int | None) -> TriggerRule:
    if rule == "estimate":
        if c is None:
            raise ValueError("the estimate trigger needs a threshold c")
        return EstimateTrigger(c)
    if rule == "continuous":
        return ContinuousTrigger()
    if rule == "periodic":
        if period is None:
            raise ValueError("the periodic trigger needs a period in samples")
        return PeriodicTrigger(period)
    raise ValueError(f"unknown trigger rule {rule!r}; expected estimate, continuous or periodic")
