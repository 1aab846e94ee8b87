"""A host's agents run ahead of the plant between events, for the event clock (runtime/event_clock.py).

Between two deliveries an agent of a model that allows the event clock (docs/distributed.md) depends
on nothing outside itself: its true state follows the plant's recursion under its own inputs, its
estimates and the leaders' states follow theirs. So an agent host can run the very sample of
docs/semantics.md (the bank's `sense` and `control`) on a replica of its agents' own dynamics and of
the leaders that may feed them, built by the model (`bank_plant`, or `local_plant` for one agent) with
the plant's arithmetic, and find the first sample at which one of them broadcasts if nothing reaches
them. Nothing here is a second copy of the math: the bank is the model's bank (agents computed as
arrays over the host's agents), the replica is the model's plant over fewer agents.

    ahead = BankAhead(bank, replica, wiring)  # or AgentAhead(agent, replica, i, wiring): one agent object
    ahead.start() -> broadcasts at 0          # sample 0, on the plant's true states
    ahead.commit()                            # step 5 done at `at`: u(at) is final
    ahead.run_ahead(n_samples)                # to the first broadcast (or the end); `at`, `out`, `inputs`
    ahead.rewind(k)                           # a delivery is due at k < at: back to k, sensed, not fired

The object does no I/O and reads no clock.
"""
from __future__ import annotations

import copy
from collections.abc import Callable, Mapping
from typing import Any, Protocol, runtime_checkable

import numpy as np
from etswarm.agent.bank import AgentBank, ObjectBank, SharesParts, Wiring
from etswarm.contracts.capabilities import PredictsNoState
from etswarm.contracts.messages import Broadcast
from etswarm.contracts.model import Agent
from etswarm.contracts.rows import Rows, take_rows
from etswarm.contracts.topology import AgentId

AgentWiring = Callable[[int], tuple[tuple[AgentId, ...], frozenset[AgentId]]]  # one agent's: sample -> (leaders fed, neighbours)
CHECKPOINT_EVERY = 16  # samples run ahead between two saved copies: a rewind re-runs fewer than this many
WINDOW_MIN, WINDOW_MAX = 32, 1 << 16  # how far an agent runs ahead without broadcasting before it reports anyway
# the next window, as a multiple of how far the agent got since its last commit, by what ended the stretch: its
# own broadcast or a delivery, which likely come as soon again; or its window, nothing having happened, after
# which it looks further. On consensus_fixed, one process per agent, 8 after either (before) against 2 and 8:
# run time 15.0 s against 12.8 s, CPU 23.3 s against 20.8 s, agent 1 sensing 82 498 samples against 66 842
# (medians of 3, alternated; a WINDOW_MIN of 8 saves 4% more CPU for 37% more rounds, no faster)
EVENT_GROWTH = 2
QUIET_GROWTH = 8


@runtime_checkable
class ImmutableArrays(Protocol):
    """`immutable_arrays = True`: the object replaces its arrays, never writes into one."""

    immutable_arrays: bool


class Replica(Protocol):
    """The model's plant over the agents run ahead (and those they are fed): `local_plant`, `bank_plant`."""

    def state(self, i: AgentId) -> np.ndarray: ...

    def step(self, inputs: Mapping[AgentId, np.ndarray]) -> None: ...


def snapshot(obj: Any, memo: dict[int, Any], light: bool | None = None) -> Any:
    """A copy of an agent or a replica that later calls cannot change. An object that declares
    `immutable_arrays = True` (it replaces its arrays, never writes into them) is copied one level of
    containers deep, sharing the arrays (microseconds); any other is deep-copied. `light`: that
    declaration, when the caller has looked it up already (a Protocol check costs microseconds)."""
    if light is None:
        light = replaces_arrays(obj)
    return _light(obj, memo) if light else copy.deepcopy(obj, dict(memo))


def replaces_arrays(obj: Any) -> bool:
    return isinstance(obj, ImmutableArrays) and bool(obj.immutable_arrays)


def _light(obj: Any, memo: dict[int, Any]) -> Any:
    new = copy.copy(obj)
    for name, value in vars(obj).items():
        if id(value) in memo or isinstance(value, (np.ndarray, int, float, str, tuple, frozenset, type(None))):
            continue
        if isinstance(value, (dict, list, set)):
            setattr(new, name, copy.copy(value))
        elif hasattr(value, "__dict__"):
            setattr(new, name, _light(value, memo))
    return new



class AgentAsBank(ObjectBank):
    """One agent object (the Agent interface) as a bank of one, with the snapshot semantics of the agent
    (`immutable_arrays`, `shared_parts`): the event clock runs every agent as a bank."""

    def __init__(self, agent: Agent, agent_id: AgentId) -> None:
        self.agent = agent
        self.ids = (agent_id,)

    @property
    def agents(self) -> dict[AgentId, Agent]:  # type: ignore[override]
        return {self.ids[0]: self.agent}

    @property
    def immutable_arrays(self) -> bool:
        return replaces_arrays(self.agent)

    def shared_parts(self) -> tuple[Any, ...]:
        return self.agent.shared_parts() if isinstance(self.agent, SharesParts) else ()

class BankAhead:
    """A host's agents as one bank (`bank.ids`), and the replica of their dynamics, committed at
    `committed`, sensed up to `at`, all at the same sample. `wiring(k)` is the bank's Wiring at k."""

    def __init__(self, bank: AgentBank, replica: Replica, wiring: Callable[[int], Wiring], nearby: bool = False) -> None:
        self.bank = bank
        self.replica = replica
        self.ids: tuple[AgentId, ...] = tuple(bank.ids)
        self.wiring = wiring
        # nearby (contracts/capabilities.py SensesNearby): the agents they are fed are not in the replica unless they are
        # in the bank; each senses the true states it is given for one sample (`sensed` at `sensed_at`), NaN for the others
        self.nearby = nearby
        self.sensed: dict[AgentId, np.ndarray] = {}
        self.sensed_at = -1
        self.unknown_at: set[AgentId] = set()  # the agents it was fed NaN for at `at`
        self.committed = -1  # the last sample whose final inputs u(committed) are known
        self.at = -1  # the sample it has sensed, steps 2-4 (>= committed)
        self.out: list[Broadcast] = []  # its broadcasts at `at`
        self.inputs: list[np.ndarray] = []  # u(committed) .. u(at - 1), a row per agent each
        self.samples_run = 0  # agent-samples sensed ahead (rewinds included): the work of the event clock
        self.rewound = 0  # agent-samples sensed again by rewinds
        self.window = WINDOW_MIN  # samples it runs ahead at most: a multiple of the distance at which it moved last
        self.interrupted = False  # a delivery ended the stretch since `committed` (a rewind)
        self.predicts = not (isinstance(replica, PredictsNoState) and not replica.predicts_state)  # the plant checks its states
        self._memo = {id(v): v for obj in (bank, replica) if isinstance(obj, SharesParts) for v in obj.shared_parts()}
        self._light = (replaces_arrays(bank), replaces_arrays(replica))  # (a copy of either is of its class)
        self._saved: list[tuple[int, Any, Any]] = []  # (sample s, bank, replica) after u(s), from `committed` on
        self._fed: dict[object, tuple[AgentId, ...]] = {}  # wiring key -> every agent fed to one of the bank's
        self._nan = np.full(int(np.shape(replica.state(self.ids[0]))[0]), np.nan)  # the state of an agent not sensed

    def _sense(self, k: int) -> list[Broadcast]:
        w = self.wiring(k)
        state = self.replica.state
        fed_ids = self._fed.get(w.key)
        if fed_ids is None:
            fed_ids = self._fed[w.key] = tuple(sorted({j for f in w.fed for j in f}))
        fed = self._nearby(k, fed_ids) if self.nearby else {j: state(j) for j in fed_ids}
        out = list(self.bank.sense(k, {i: state(i) for i in self.ids}, fed, w))
        self.samples_run += len(self.ids)
        return out

    def _nearby(self, k: int, fed_ids: tuple[AgentId, ...]) -> dict[AgentId, np.ndarray]:
        """The fed agents in the bank: their true states (the replica's); the others as given for k, else NaN."""
        given = self.sensed if k == self.sensed_at else {}
        state, mine, nan = self.replica.state, self.ids, self._nan
        self.unknown_at = {j for j in fed_ids if j not in mine and j not in given}
        return {j: state(j) if j in mine else given.get(j, nan) for j in fed_ids}

    def sense_with(self, k: int, sensed: dict[AgentId, np.ndarray]) -> None:
        """The true states of agents the bank's may be within the radius of at sample k (`nearby`): used
        when it senses k, now or again (`rewind`)."""
        self.sensed, self.sensed_at = sensed, k

    def _control(self) -> np.ndarray:
        return take_rows(self.bank.control(), self.ids)

    def _save(self) -> None:
        self._saved.append((self.at, snapshot(self.bank, self._memo, self._light[0]), snapshot(self.replica, self._memo, self._light[1])))

    def start(self) -> list[Broadcast]:
        """Sample 0 (every follower broadcasts its initial state)."""
        self.at, self.out = 0, self._sense(0)
        return self.out

    def commit(self) -> np.ndarray:
        """Step 6 at `at`, after its deliveries: u(at) is final and the bank is committed there."""
        if self.committed >= 0:  # how far it got this time, and what stopped it, set how far it looks next time
            quiet = not self.interrupted and not self.out and self.at == self.committed + self.window
            growth = QUIET_GROWTH if quiet else EVENT_GROWTH
            self.window = min(WINDOW_MAX, max(WINDOW_MIN, growth * (self.at - self.committed)))
        self.interrupted = False
        u = self._control()
        self.committed = self.at
        self.inputs = [u]
        self._saved.clear()
        self._save()
        return u

    def run_ahead(self, end: int, tight: bool = False) -> None:
        """Sense the samples after `committed` until one of its agents broadcasts, or to its window's last
        sample (sensed, no broadcast: it reports that nothing happens before, and goes on when the run
        gets there), or up to `end` (not sensed: nothing happens before it). Leaves `at` there, its
        broadcasts in `out` and u(committed) .. u(at - 1) in `inputs`: what the plant needs to step up
        to `at`. Where it stops changes no value, only how much a rewind can waste. `tight`: to the next
        sample only (an agent may sense another there, whose true state it will be given)."""
        self.out = self._advance(self.at + 1, end, stop=True, horizon=self.committed + (1 if tight else self.window))

    def rewind(self, k: int) -> None:
        """A delivery is due at k, committed < k <= at: back to the last copy saved before k and sensed up
        to k again (the same arithmetic in the same order gives the same values: no broadcast before `at`,
        and at `at` the same broadcasts; k = at senses k again, with the states `sense_with` gave it)."""
        name = f"agent {self.ids[0]}" if len(self.ids) == 1 else f"bank {self.ids[0]}..{self.ids[-1]}"
        if not self.committed < k <= self.at:
            raise ValueError(f"{name}: rewind to sample {k} outside ({self.committed}, {self.at}]")
        if not self._saved:
            raise ValueError(f"{name}: no rewind to sample {k} before its first commit")
        was_at, was_out = self.at, self.out
        while self._saved[-1][0] >= k:
            self._saved.pop()
        s, bank, replica = self._saved[-1]  # (kept: the same sample may be sensed again, `sense_with`)
        self.bank, self.replica = snapshot(bank, self._memo, self._light[0]), snapshot(replica, self._memo, self._light[1])
        self.at, self.inputs = s, self.inputs[: s - self.committed + 1]
        before = self.samples_run
        out = self._advance(s + 1, k + 1, stop=False, horizon=k)
        if self.at != k or (out and k < was_at):
            raise RuntimeError(f"{name}: broadcast at sample {self.at} on the rewind but at {was_at} ahead: not deterministic")
        if k == was_at and not _same(out, was_out):
            raise RuntimeError(f"{name}: other broadcasts at sample {k} when sensed again: its broadcasts depend on "
                               "what it senses (SensesNearby needs them not to)")
        self.rewound += self.samples_run - before
        self.interrupted = True
        self.out = out if k == was_at else []  # (u(k) waits for the deliveries of k)

    def _advance(self, first: int, end: int, stop: bool, horizon: int | None = None) -> list[Broadcast]:
        """Samples first .. end - 1, each a plant step with the last inputs and the bank's sample; stops
        at a broadcast, or sensed at `horizon`; without either, `at` = end when `stop` (else end - 1).
        Saves a copy every CHECKPOINT_EVERY samples when `stop`."""
        ids, inputs = self.ids, self.inputs
        for k in range(first, end):
            self.replica.step(Rows(ids, inputs[-1]))
            out = self._sense(k)
            self.at = k
            if out or k == horizon:
                return out
            inputs.append(self._control())
            if stop and (k - self.committed) % CHECKPOINT_EVERY == 0:
                self._save()
        if stop:
            self.at = end
        return []

    def state(self, i: AgentId) -> np.ndarray:
        """Agent i's true state at `at`, as the replica has it (the plant checks it)."""
        return np.asarray(self.replica.state(i))

    def inputs_of(self, i: AgentId) -> np.ndarray:
        """u_i(committed) .. u_i(at - 1), a row each."""
        a = self.ids.index(i)
        return np.array([u[a] for u in self.inputs], dtype=float)


class AgentAhead(BankAhead):
    """One agent object (the Agent interface) run ahead on its own: a BankAhead of it as a bank of one,
    with the agent's own view (`agent`, `inputs` as its vectors, `state()`)."""

    def __init__(self, agent: Agent, replica: Replica, agent_id: AgentId, wiring: AgentWiring, nearby: bool = False) -> None:
        self.id = agent_id
        self._agent_wiring = wiring
        self._wirings: dict[tuple[tuple[AgentId, ...], frozenset[AgentId]], Wiring] = {}
        super().__init__(AgentAsBank(agent, agent_id), replica, self._wiring_at, nearby)

    def _wiring_at(self, k: int) -> Wiring:
        key = self._agent_wiring(k)
        w = self._wirings.get(key)
        if w is None:
            w = self._wirings[key] = Wiring(key, (key[0],), (key[1],))
        return w

    @property
    def agent(self) -> Agent:
        """Its agent object as it stands (a rewind replaces it)."""
        return self.bank.agents[self.id]  # type: ignore[attr-defined]

    def state(self, i: AgentId | None = None) -> np.ndarray:  # type: ignore[override]
        return super().state(self.id if i is None else i)


def _same(a: list[Broadcast], b: list[Broadcast]) -> bool:
    return len(a) == len(b) and all(x.sender == y.sender and x.seq == y.seq and x.kind == y.kind and np.array_equal(x.state, y.state)
                                    for x, y in zip(a, b, strict=True))
