"""What a process admits off the wire: a decoded message checked against the key it came on and the
facts of its run, before any role sees it (docs/security.md). Pure: no I/O, no clock.

The codec (contracts/codec.py) checks each field's type; this checks meaning:
- the message is of the kind its key carries (a Sense on a sense/ key, ...);
- its sender is the key's owner (a Broadcast on msg/3 comes from agent 3, an Actuate on actuate/h1
  from host h1 and only for h1's agents, a Report on report/plant/plant from the plant, a Delivery on
  inbox/3 for agent 3);
- every agent id is one of the run's, every state has the run's state size and every input the
  plant's input size, every sample number is in the run's range [0, n_samples];
- a Control or a Report carries the run's capability (a random token the orchestrator puts in every
  process's configuration): a stop, a go or an end-of-run report comes from the run or is dropped.
A message of the right kind, owner and shape whose content is made up cannot be told from a real one
here: authentication and access control (orchestrator/cluster/auth.py) keep such senders out.
"""
from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, cast

import numpy as np
from etswarm.contracts import codec
from etswarm.contracts.columns import KIND_INDEX, BroadcastColumns, DeliveryColumns
from etswarm.contracts.lab import LAB_KINDS
from etswarm.contracts.messages import (
    EXCHANGE_KINDS,
    Actuate,
    Advance,
    Advances,
    Ahead,
    Broadcast,
    Broadcasts,
    Control,
    Delivery,
    Inputs,
    InputsBatch,
    Message,
    Report,
    Round,
    Routed,
    Sense,
    Telemetries,
    Telemetry,
)
from etswarm.contracts.rows import Rows

KIND_OF_TOPIC: dict[str, type | tuple[type, ...]] = {
    "bcast": Broadcasts, "inbox": Delivery, "sense": Sense, "actuate": (Actuate, InputsBatch), "round": Round, "routed": Routed, "ahead": Ahead,
    "advance": Advances, "telemetry": (Telemetry, Telemetries), "report": Report, "control": Control}


@dataclass(frozen=True)
class Facts:
    """What a receiver knows of its run before the first message: enough to judge every message."""

    hosts: dict[str, frozenset[int]]
    followers: frozenset[int]
    agents: frozenset[int]  # leaders and followers
    n_samples: int
    state_size: int
    input_size: int | None = None  # known to the plant, the only receiver of inputs
    token: str | None = None  # the run's capability; None: not known yet (a stop is then honoured)
    fed: frozenset[int] | None = None  # whose states a Sense may carry beside the host's own (None: the leaders)
    exchanged: str | None = None  # what the model's agents send besides their events: "sample", "input" (EXCHANGE_KINDS) or nothing

    @classmethod
    def bare(cls) -> Facts:
        """Before a process is configured: nothing known (only control messages arrive then)."""
        return cls({}, frozenset(), frozenset(), 0, 0)

    @classmethod
    def of(cls, s: Any, hosts: Mapping[str, Iterable[int]], input_size: int | None = None, token: str | None = None) -> Facts:
        from etswarm.contracts.capabilities import Exchanges
        from etswarm.contracts.model import fed_any

        exchanged = s.model.exchanges(s) if isinstance(s.model, Exchanges) else None
        return cls({h: frozenset(ids) for h, ids in hosts.items()}, frozenset(s.followers), frozenset(a.id for a in s.agents),
                   s.n_samples, s.state_size, input_size, token, fed_any(s), exchanged)


def admit(topic: str, key: str, payload: bytes, facts: Facts) -> tuple[Message | None, str | None]:
    """A payload off `key` for the subscription `topic`: (its message, None) when it decodes and is
    admitted, else (None, why)."""
    try:
        msg = codec.decode(payload)
    except codec.DecodeError as exc:
        return None, str(exc)
    if type(msg) in LAB_KINDS:  # one codec carries both; a run's keys carry only the run's messages
        return None, f"a {type(msg).__name__}, a message of the lab's daemons, not of a run"
    why = problem(topic, key, msg, facts)
    return (cast(Message, msg), None) if why is None else (None, why)


class Dropped(Counter[str]):
    """Payloads dropped, per key below the run's root."""

    def note(self, key: str, root: str) -> tuple[str, bool]:
        """Count one on `key`; (the key below the root, whether it is the first there: log it then)."""
        where = key.removeprefix(root + "/")
        self[where] += 1
        return where, self[where] == 1


def problem(topic: str, key: str, msg: Any, facts: Facts) -> str | None:
    """Why `msg`, decoded off `key` for the subscription `topic`, is not admitted (None: it is)."""
    expected = KIND_OF_TOPIC.get(topic)
    if expected is not None and not isinstance(msg, expected):
        names = " or ".join(t.__name__ for t in (expected if isinstance(expected, tuple) else (expected,)))
        return f"a {type(msg).__name__} where a {names} belongs"
    tail = key.split("/")
    check = CHECKS.get(topic)
    return check(msg, tail, facts) if check is not None else None


def _sample(n: int, facts: Facts, end_allowed: bool = False) -> str | None:
    top = facts.n_samples if end_allowed else facts.n_samples - 1
    return None if 0 <= n <= top else f"sample {n} outside the run's samples 0..{top}"


def _states(states: Mapping[int, Any], ids: Iterable[int], size: int | None, what: str) -> str | None:
    allowed = ids if isinstance(ids, (set, frozenset)) else set(ids)
    if isinstance(states, Rows) and (size is None or states.matrix.shape[1] == size) and allowed.issuperset(states.ids):
        return None  # (a matrix of states: its rows checked at once; anything wrong is found and named below)
    for i, x in states.items():
        if i not in allowed:
            return f"{what} of agent {i}, not one of {sorted(allowed)[:8]}"
        if size is not None and x.shape != (size,):
            return f"{what} of agent {i} of size {x.shape[0]}, expected {size}"
    return None


def _broadcast(b: Broadcast, facts: Facts) -> str | None:
    if b.sender not in facts.followers:
        return f"sender {b.sender} is not a follower of the run"
    if b.kind in EXCHANGE_KINDS and b.kind != facts.exchanged:
        return f"a message of kind {b.kind!r} in a run whose agents exchange {'none' if facts.exchanged is None else repr(facts.exchanged)}"
    return _sample(b.sample, facts) or _states({b.sender: b.state}, facts.followers, facts.state_size, "state")


def _owner(tail: list[str], value: Any, what: str) -> str | None:
    return None if tail[-1] == str(value) else f"{what} {value!r} on the key of {tail[-1]!r}"


def _of_host(host: str, sample: int, tail: list[str], facts: Facts) -> tuple[frozenset[int], str | None]:
    """A host's message of one sample: on its own key, of a host of the run, of a sample of the run.
    Returns the host's agents and the reason it is refused (None: it is not)."""
    wrong = _owner(tail, host, "host") or _sample(sample, facts)
    if wrong:
        return frozenset(), wrong
    ids = facts.hosts.get(host)
    if ids is None:
        return frozenset(), f"host {host!r} is not a host of the run"
    return ids, None


def _bcast(msg: Broadcasts, tail: list[str], facts: Facts) -> str | None:
    """A host's broadcasts of one sample: on its own key, of its own agents, each once, of that sample."""
    ids, wrong = _of_host(msg.host, msg.sample, tail, facts)
    if wrong:
        return wrong
    if isinstance(msg.items, BroadcastColumns) and _broadcast_columns_pass(msg.items, ids, msg.sample, facts):
        return None
    senders = [b.sender for b in msg.items]
    events = [b.sender for b in msg.items if b.kind not in EXCHANGE_KINDS]
    samples = len(senders) - len(events)
    if len(set(events)) != len(events) or not set(senders) <= ids or (samples and len({b.sender for b in msg.items if b.kind in EXCHANGE_KINDS}) != samples):
        return (f"broadcasts of agents {senders[:8]}: host {msg.host}'s agents, each at most once a sample"
                f"{f' (and one of kind {facts.exchanged!r})' if facts.exchanged else ''}")
    return _broadcasts_of(msg.items, msg.host, ids, msg.sample, f"host {msg.host}'s broadcasts", facts)


def _broadcasts_of(items: Sequence[Broadcast], host: str, ids: frozenset[int], sample: int, where: str, facts: Facts) -> str | None:
    """Broadcasts a host sends together (at one sample, or its agents' next event): each of its own
    agents, of that sample, and a valid broadcast of the run."""
    for b in items:
        if b.sender not in ids:
            return f"a broadcast of agent {b.sender}, not host {host}'s"
        if b.sample != sample:
            return f"a broadcast of sample {b.sample} in {where} of sample {sample}"
        wrong = _broadcast(b, facts)
        if wrong:
            return wrong
    return None


# -- columns (contracts/columns.py): every row checked at once ------------------------------------------
# Each returns True only when every row passes what the checks above ask of it one object at a time;
# on False those checks run and name the reason, so a message is refused for the same reason either way.
EXCHANGE_CODES = np.array([KIND_INDEX[k] for k in EXCHANGE_KINDS], dtype=np.int8)


def _exchange_rows(kinds: np.ndarray, facts: Facts) -> np.ndarray | None:
    """The rows of an exchange kind (a state sample, an input); None when one is not the run's."""
    rows = np.isin(kinds, EXCHANGE_CODES)
    if rows.any() and (facts.exchanged is None or not (kinds[rows] == KIND_INDEX[facts.exchanged]).all()):
        return None
    return rows


@lru_cache(maxsize=256)
def _table(ids: frozenset[int]) -> np.ndarray:
    return np.array(sorted(ids), dtype=np.int64)


def _all_in(values: np.ndarray, ids: frozenset[int]) -> bool:
    table = _table(ids)
    if not len(table):
        return not len(values)
    at = np.minimum(np.searchsorted(table, values), len(table) - 1)
    return bool((table[at] == values).all())


def _ascending(values: np.ndarray) -> bool:
    return bool((values[1:] > values[:-1]).all())


def _broadcast_columns_pass(c: BroadcastColumns, ids: frozenset[int], sample: int, facts: Facts) -> bool:
    """_bcast and _broadcasts_of on columns: of that sample, of the host's agents (followers), an event
    and an exchanged message (state sample, input) at most once each per agent (a bank sends them in
    ascending sender order), the run's state size, exchanged messages only of the kind the run exchanges."""
    if c.sample != sample or c.states.shape != (len(c), facts.state_size) or _sample(sample, facts) is not None:
        return False
    samples = _exchange_rows(c.kinds, facts)
    if samples is None:
        return False
    return (_ascending(c.senders[~samples]) and _ascending(c.senders[samples]) and _all_in(c.senders, ids)
            and _all_in(c.senders, facts.followers))


def _delivery_columns_pass(c: DeliveryColumns, ids: frozenset[int], sample: int, facts: Facts) -> bool:
    """_routed's loop on columns: for the host's agents, due at the marker's sample and not before their
    broadcast's, from followers, of the run's samples and state size, exchanged messages only of the run's kind."""
    if c.states.shape != (len(c), facts.state_size) or not (c.due == sample).all() or (c.due < c.sent).any():
        return False
    if len(c) and not (0 <= int(c.sent.min()) and int(c.sent.max()) <= facts.n_samples - 1):
        return False
    if _exchange_rows(c.kinds, facts) is None:
        return False
    return _all_in(c.receivers, ids) and _all_in(c.senders, facts.followers)


def _due(d: Delivery) -> str | None:
    return f"due at sample {d.due}, before its broadcast's sample {d.broadcast.sample}" if d.due < d.broadcast.sample else None


def _inbox(msg: Delivery, tail: list[str], facts: Facts) -> str | None:
    return _due(msg) or _owner(tail, msg.receiver, "receiver") or _broadcast(msg.broadcast, facts)


def _sense(msg: Sense, tail: list[str], facts: Facts) -> str | None:
    ids = facts.hosts.get(tail[-1])
    if ids is None:
        return f"sensing for host {tail[-1]!r}, not a host of the run"
    if msg.sample == facts.n_samples:
        return None if not msg.states and not msg.leaders else "an end marker with states in it"
    if set(msg.states) != ids:
        return f"states of agents {sorted(msg.states)[:8]}, expected host {tail[-1]}'s {sorted(ids)[:8]}"
    return (_sample(msg.sample, facts) or _states(msg.states, ids, facts.state_size, "state")
            or _states(msg.leaders, _fed(facts), facts.state_size,
                       "leader state" if _fed(facts) == facts.agents - facts.followers else "sensed state"))


def _fed(facts: Facts) -> frozenset[int]:
    return facts.fed if facts.fed is not None else facts.agents - facts.followers


def _actuate(msg: Actuate | InputsBatch, tail: list[str], facts: Facts) -> str | None:
    if isinstance(msg, InputsBatch):
        return _owner(tail, msg.host, "host") or next((why for m in msg.items if (why := _inputs(m, tail, facts)) is not None), None)
    ids, wrong = _of_host(msg.host, msg.sample, tail, facts)
    if wrong:
        return wrong
    extra = set(msg.counts) - ids
    return f"counts of agents {sorted(extra)[:8]}, not host {msg.host}'s" if extra else _states(msg.inputs, ids, facts.input_size, "input")


def _round(msg: Round, _tail: list[str], facts: Facts) -> str | None:
    extra = set(msg.counts) - set(facts.hosts)
    return f"counts of hosts {sorted(extra)[:8]}, not of the run" if extra else _sample(msg.sample, facts, end_allowed=True)


def _routed(msg: Routed, tail: list[str], facts: Facts) -> str | None:
    extra = set(msg.counts) - facts.followers
    if extra:
        return f"counts of agents {sorted(extra)[:8]}, not followers of the run"
    if msg.tight or msg.asks or msg.sensed:  # the event clock's, on routed/<host>, for agents that sense each other nearby
        wrong = _near(msg, facts.hosts.get(tail[-1], frozenset()), tail[-1], facts)
        if wrong:
            return wrong
    if msg.deliveries:  # the event clock's, on routed/<host>: for that host's agents, of that sample
        ids = facts.hosts.get(tail[-1], frozenset())
        fine = isinstance(msg.deliveries, DeliveryColumns) and _delivery_columns_pass(msg.deliveries, ids, msg.sample, facts)
        for d in () if fine else msg.deliveries:
            if d.receiver not in ids or d.due != msg.sample:
                return f"a delivery for agent {d.receiver} due at {d.due} in host {tail[-1]}'s marker of sample {msg.sample}"
            wrong = _due(d) or _broadcast(d.broadcast, facts)
            if wrong:
                return wrong
    if any(k <= msg.sample for k in msg.due):
        return f"deliveries due at {sorted(msg.due)[:8]}, not after its sample {msg.sample}"
    return _sample(msg.sample, facts, end_allowed=True)  # (the event clock's end marker is of the sample count)


def _near(msg: Routed, ids: frozenset[int], host: str, facts: Facts) -> str | None:
    for what, agents in (("tight", msg.tight), ("asks", msg.asks)):
        extra = set(agents) - ids
        if extra or len(set(agents)) != len(agents):
            return f"{what} {sorted(agents)[:8]}: host {host}'s agents, each once"
    if msg.asks and (msg.tight or msg.sensed or msg.deliveries or msg.counts):
        return "a request for states (asks) with a round's contents"
    return _states(msg.sensed, facts.followers, facts.state_size, "sensed state")


def _ahead(msg: Ahead, tail: list[str], facts: Facts) -> str | None:
    wrong = _owner(tail, msg.host, "host") or _sample(msg.after, facts, end_allowed=True) or _sample(msg.next, facts, end_allowed=True)
    if wrong:
        return wrong
    if msg.states:
        wrong = _states(msg.states, facts.hosts.get(msg.host, frozenset()), facts.state_size, "state")
        if wrong:
            return wrong
    return _broadcasts_of(msg.broadcasts, msg.host, facts.hosts.get(msg.host, frozenset()), msg.next, "a report", facts)


def _inputs(msg: Inputs, tail: list[str], facts: Facts) -> str | None:
    wrong = _owner(tail, msg.host, "host") or _sample(msg.after, facts, end_allowed=True)
    if wrong:
        return wrong
    ids = facts.hosts.get(msg.host, frozenset())
    for what, agents in (("inputs", msg.inputs), ("predictions", msg.predicted)):
        extra = set(agents) - ids
        if extra:
            return f"{what} of agents {sorted(extra)[:8]}, not host {msg.host}'s"
    for i, (since, rows) in msg.inputs.items():
        if since + len(rows) > facts.n_samples:
            return f"inputs of agent {i} over samples {since}..{since + len(rows) - 1}, past the run's {facts.n_samples - 1}"
        if facts.input_size is not None and len(rows) and rows.shape[1] != facts.input_size:
            return f"inputs of agent {i} of size {rows.shape[1]}, expected {facts.input_size}"
    for i, (k, x) in msg.predicted.items():
        wrong = _sample(k, facts) or _states({i: x}, ids, facts.state_size, "predicted state")
        if wrong:
            return wrong
    return None


def _advances(msg: Advances, _tail: list[str], facts: Facts) -> str | None:
    return next((why for m in msg.items if (why := _advance(m, facts)) is not None), None)


def _advance(msg: Advance, facts: Facts) -> str | None:
    extra = (set(msg.counts) | set(msg.reports)) - set(facts.hosts)
    return f"hosts {sorted(extra)[:8]}, not of the run" if extra else _sample(msg.sample, facts, end_allowed=True)


def _telemetry(msg: Telemetry | Telemetries, tail: list[str], facts: Facts) -> str | None:
    if isinstance(msg, Telemetries):
        return next((why for t in msg.items if (why := _telemetry(t, tail, facts)) is not None), None)
    if set(msg.states) != facts.agents:
        return f"states of agents {sorted(msg.states)[:8]}, expected every agent of the run"
    return _sample(msg.sample, facts, end_allowed=True) or _states(msg.states, facts.agents, facts.state_size, "state")


def _token(token: str, facts: Facts) -> str | None:
    return None if facts.token is None or token == facts.token else "without the run's capability"


def _report(msg: Report, tail: list[str], facts: Facts) -> str | None:
    if tail[-2:] != [msg.role, msg.name]:
        return f"a report of {msg.role}/{msg.name} on the key of {'/'.join(tail[-2:])}"
    return _token(msg.token, facts)


def _control(msg: Control, _tail: list[str], facts: Facts) -> str | None:
    return _token(msg.token, facts)


CHECKS: dict[str, Any] = {"bcast": _bcast, "inbox": _inbox, "sense": _sense, "actuate": _actuate, "round": _round,
                          "routed": _routed, "ahead": _ahead, "advance": _advances, "telemetry": _telemetry, "report": _report,
                          "control": _control}
