"""Trigger rules over a bank: one test for all the agents of a host at a sample (models/consensus/bank.py).

`stack(rules)` takes the agents' rule objects (models/consensus/triggers.py, models/consensus/literature_rules.py, or a
user's) and gives one object whose `fires` answers for every candidate agent at once. The rules whose
test is a formula of the sample's values are computed as arrays, with the very operations of their
scalar `fires` (so the decisions are the scalar rule's, bit for bit); a stateful rule, a rule that
needs the vectors (self_triggered_held) and any rule of the user's own are asked agent by agent.
"""
from __future__ import annotations

import copy
import math
from collections.abc import Callable, Sequence
from typing import Any, Protocol, runtime_checkable

import numpy as np
from etswarm.models.consensus.literature_rules import MixedTrigger, PeriodicEventTrigger, TimeDecayTrigger
from etswarm.models.consensus.triggers import ContinuousTrigger, EstimateTrigger, PeriodicTrigger


class BankRule(Protocol):
    def fires(self, sample: int, t: float, error_norms: np.ndarray, z_norms: np.ndarray, errors: np.ndarray, z: np.ndarray,
              states: np.ndarray, candidates: np.ndarray) -> np.ndarray:
        """Which agents broadcast at this sample, among the `candidates` (a boolean array; the others
        sent a switch broadcast already and are not asked: a stateful rule is not advanced for them)."""
        ...


@runtime_checkable
class FiresOnVectors(Protocol):
    """A rule that decides from the vectors e_i, z_hat_i and x_i, not from their norms (self_triggered_held)."""

    def fires_vec(self, sample: int, error: np.ndarray, z: np.ndarray, state: np.ndarray) -> bool: ...


class Relative:
    """||e_i|| > c_i ||z_hat_i|| (+ c0_i): the estimate rule (4-20) and Garcia's mixed rule, per agent."""

    def __init__(self, c: np.ndarray, c0: np.ndarray | None = None, every: int = 1) -> None:
        self.c, self.c0, self.every = c, c0, every

    def fires(self, sample: int, t: float, error_norms: np.ndarray, z_norms: np.ndarray, errors: np.ndarray, z: np.ndarray,
              states: np.ndarray, candidates: np.ndarray) -> np.ndarray:
        if sample % self.every:
            return np.zeros(len(error_norms), dtype=bool)
        threshold = self.c * z_norms if self.c0 is None else self.c * z_norms + self.c0
        out: np.ndarray = (error_norms > threshold) & candidates
        return out


class Absolute:
    """||e_i|| > c0 + c1 exp(-alpha t), one threshold for all agents at a sample (time_decay)."""

    def __init__(self, c0: float, c1: float, alpha: float) -> None:
        self.c0, self.c1, self.alpha = c0, c1, alpha

    def fires(self, sample: int, t: float, error_norms: np.ndarray, z_norms: np.ndarray, errors: np.ndarray, z: np.ndarray,
              states: np.ndarray, candidates: np.ndarray) -> np.ndarray:
        out: np.ndarray = (error_norms > self.c0 + self.c1 * math.exp(-self.alpha * t)) & candidates
        return out


class Scheduled:
    """Every agent at every `period`-th sample (periodic; continuous with period 1)."""

    def __init__(self, period: int) -> None:
        self.period = period

    def fires(self, sample: int, t: float, error_norms: np.ndarray, z_norms: np.ndarray, errors: np.ndarray, z: np.ndarray,
              states: np.ndarray, candidates: np.ndarray) -> np.ndarray:
        return candidates.copy() if sample % self.period == 0 else np.zeros(len(candidates), dtype=bool)


class PerAgent:
    """Each candidate agent's own rule object, asked in ascending id order. A copy of it is a deep copy:
    the rules may keep state (dynamic's eta, self_triggered_held's schedule), and a saved copy of a bank
    (agent/lookahead.py) must not change when the live one goes on."""

    def __init__(self, rules: Sequence[Any]) -> None:
        self.rules = tuple(rules)
        # which rules decide on vectors, asked once: isinstance on a runtime-checkable Protocol costs tens of
        # microseconds, once per agent and sample on a host's critical path otherwise
        self.on_vectors = tuple(isinstance(rule, FiresOnVectors) for rule in self.rules)

    def __copy__(self) -> PerAgent:
        return copy.deepcopy(self)

    def fires(self, sample: int, t: float, error_norms: np.ndarray, z_norms: np.ndarray, errors: np.ndarray, z: np.ndarray,
              states: np.ndarray, candidates: np.ndarray) -> np.ndarray:
        out = np.zeros(len(self.rules), dtype=bool)
        for a in np.flatnonzero(candidates):
            rule = self.rules[a]
            if self.on_vectors[a]:
                out[a] = bool(rule.fires_vec(sample, errors[a], z[a], states[a]))
            else:
                out[a] = bool(rule.fires(sample, t, float(error_norms[a]), float(z_norms[a])))
        return out


def _estimate(rules: Sequence[EstimateTrigger]) -> BankRule:
    return Relative(np.array([r.c for r in rules], dtype=float))


def _mixed(rules: Sequence[MixedTrigger]) -> BankRule:
    return Relative(np.array([r.c for r in rules], dtype=float), np.array([r.c0 for r in rules], dtype=float))


def _periodic_event(rules: Sequence[PeriodicEventTrigger]) -> BankRule | None:
    if len({r.period for r in rules}) != 1:
        return None
    return Relative(np.array([r.c for r in rules], dtype=float), every=rules[0].period)


def _time_decay(rules: Sequence[TimeDecayTrigger]) -> BankRule | None:
    if len({(r.c0, r.c1, r.alpha) for r in rules}) != 1:
        return None
    return Absolute(rules[0].c0, rules[0].c1, rules[0].alpha)


def _periodic(rules: Sequence[PeriodicTrigger]) -> BankRule | None:
    return Scheduled(rules[0].period) if len({r.period for r in rules}) == 1 else None


def _continuous(rules: Sequence[ContinuousTrigger]) -> BankRule:
    return Scheduled(1)


STACKED: dict[type, Callable[[Any], BankRule | None]] = {
    EstimateTrigger: _estimate, MixedTrigger: _mixed, PeriodicEventTrigger: _periodic_event, TimeDecayTrigger: _time_decay,
    PeriodicTrigger: _periodic, ContinuousTrigger: _continuous}


def stack(rules: Sequence[Any]) -> BankRule:
    """One rule for the agents of a bank, from each agent's rule object (in the bank's order)."""
    kinds = {type(r) for r in rules}
    make = STACKED.get(next(iter(kinds))) if len(kinds) == 1 else None
    stacked = make(rules) if make is not None else None
    return stacked if stacked is not None else PerAgent(rules)


def stateless(rule: BankRule) -> bool:
    """Whether the stacked rule keeps no state of its own (a saved copy of its bank may share it)."""
    return not isinstance(rule, PerAgent)
