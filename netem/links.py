"""The link model: what happens to one delivery on one directed link (pure, seeded, no clock).

Per directed link i->j:
- i.i.d. loss with probability `loss`;
- Gilbert-Elliott burst loss with tc netem's `gemodel p r 1-h 1-k`: a two-state Markov chain stepped
  once per packet (good -> bad with p, bad -> good with r), a packet lost with probability 1-k in the
  good state and 1-h in the bad one;
- duplication with probability `duplicate` (the copy arrives with the original; the receiver ignores it
  as stale, it is counted);
- delay of `delay` samples (virtual clock) or `delay_ms` +- `jitter_ms` (wall clock).
Per unordered pair {i, j}: a Bernoulli up/down process, up with probability `p_up`, redrawn every
`period` seconds (chapter 3: 0.5 and 1 s); the state of epoch e is a pure function of (seed, pair, e).
Scripted faults: a link down, or a partition, over [t1, t2).

Every random draw of link i->j comes from its own stream seeded with (seed, "i->j"), drawn in the
order of the messages on that link; both engines route in the same order, so one seed gives the same
drops in both engines and in every run.
"""
from __future__ import annotations

import random
from dataclasses import dataclass, field

from etswarm.contracts.netem_spec import LinkSpec
from etswarm.contracts.reports import LinkReport
from etswarm.contracts.topology import AgentId

DROP_CAUSES = ("loss", "burst", "down", "fault")


@dataclass
class LinkCounters:
    sent: int = 0
    delivered: int = 0
    dropped: int = 0
    delayed: int = 0
    duplicated: int = 0
    dropped_by: dict[str, int] = field(default_factory=lambda: dict.fromkeys(DROP_CAUSES, 0))

    def report(self) -> LinkReport:
        return LinkReport(self.sent, self.delivered, self.dropped, self.delayed, self.duplicated, dict(self.dropped_by))


class Link:
    """The state of one directed link: its random stream and its Gilbert-Elliott state."""

    def __init__(self, sender: AgentId, receiver: AgentId, spec: LinkSpec, seed: int) -> None:
        self.spec = spec
        self.seed = seed
        self.pair = (min(sender, receiver), max(sender, receiver))
        self.rng = random.Random(f"{seed}:{sender}->{receiver}")
        self.bad = False
        self._epoch = (-1, True)  # (epoch, up) last drawn: the draw is pure, so it is kept for the epoch

    def up(self, sample: int) -> bool:
        """The Bernoulli up/down state of the pair at this sample (pure in seed, pair and epoch)."""
        ud = self.spec.updown
        if ud is None:
            return True
        epoch = sample // ud.period_samples
        if self._epoch[0] != epoch:
            self._epoch = (epoch, random.Random(f"{self.seed}:updown:{self.pair[0]}-{self.pair[1]}:{epoch}").random() < ud.p_up)
        return self._epoch[1]

    def transmit(self, sample: int) -> tuple[str | None, int]:
        """(drop cause or None, number of copies delivered) for one packet sent at `sample`."""
        spec = self.spec
        if not self.up(sample):
            return "down", 0
        if spec.gemodel is not None:
            ge = spec.gemodel
            # tc netem: the state is advanced, then the packet is judged in the new state
            self.bad = (self.rng.random() >= ge.r) if self.bad else (self.rng.random() < ge.p)
            if self.rng.random() < (ge.one_minus_h if self.bad else ge.one_minus_k):
                return "burst", 0
        if spec.loss > 0 and self.rng.random() < spec.loss:
            return "loss", 0
        copies = 2 if spec.duplicate > 0 and self.rng.random() < spec.duplicate else 1
        return None, copies

    def delay_samples(self) -> int:
        return self.spec.delay

    def delay_seconds(self) -> float:
        """Wall clock: delay_ms +- jitter_ms (uniform), never negative."""
        jitter = self.spec.jitter_ms
        value = self.spec.delay_ms + (self.rng.uniform(-jitter, jitter) if jitter > 0 else 0.0)
        return max(0.0, value) / 1000.0
