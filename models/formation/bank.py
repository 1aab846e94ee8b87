"""The formation agents of chapter 3 as a bank: Stop-Go navigation (3-9) of every agent a host holds,
computed as arrays over its agents and their formation neighbours.

Per sample (docs/semantics.md), for all the bank's agents at once:
- `sense`: takes their true positions q_i(t_k) and, from the plant, the true positions of the other
  agents (onboard proximity sensing: only those within delta_1 count in the collision terms,
  Assumption 3.5); each publishes its position as a sensing message, at every sample
  (`publish = "every_sample"`, the dissertation's setting) or only when it has moved more than
  `threshold` since its last publication (`publish = "moved"`, beyond the dissertation), and in any case
  after `heartbeat` samples of silence;
- `receive`: a neighbour's position reaches agent i over the (j, i) link (netem's up/down process); it
  is refused, and counted as a "range" drop of that link, when d_ij >= R_s (the link fails out of range);
- `control`: u_i = -Gamma grad phi_i (3-9), (3-10) while agent i senses every formation neighbour, else 0.
  "Senses j" means that j is within delta_1 (sensed onboard, Assumption 3.5: its true position is used)
  or that a position of j arrived at most `hold` samples ago (hold = 0: at this sample); with
  `publish = "moved"` a silent neighbour's last position is held, so hold must cover the heartbeat.

Each agent's formation neighbours are slots of a row (padded to the bank's widest row), its other
agents and the obstacles another row of slots; models/formation/navigation.py computes every row
along its slots in order, so an agent's bits do not depend on which agents share its bank. No I/O,
no clock.
"""
from __future__ import annotations

import math
from collections.abc import Collection, Iterable, Mapping, Sequence

import numpy as np
from etswarm.agent.bank import BankAgent, Wiring
from etswarm.agent.publishing import consecutive
from etswarm.contracts.columns import KIND_INDEX, BroadcastColumns, DeliveryColumns
from etswarm.contracts.messages import Broadcast, Delivery
from etswarm.contracts.rows import Index, Rows, take_rows
from etswarm.contracts.topology import AgentId
from etswarm.models.formation.navigation import NavigationGains, navigation_rows

PUBLISH = ("every_sample", "moved")
NEVER = -(2**62)  # heard_at of a slot never heard from: no hold reaches back to it
INITIAL, TRIGGER, HEARTBEAT = KIND_INDEX["initial"], KIND_INDEX["trigger"], KIND_INDEX["heartbeat"]


class FormationBank:
    """Agents `ids`, each with its desired offsets c_ij = q_i* - q_j* to its formation neighbours
    (`offsets[i][j]`), the point obstacles and the gains of (3-5)-(3-9). It replaces its arrays, never
    writes into one (`receive` writes into copies), so a saved copy may share them (agent/lookahead.py)."""

    immutable_arrays = True

    def __init__(self, ids: Sequence[AgentId], offsets: Mapping[AgentId, Mapping[AgentId, Sequence[float]]],
                 obstacles: Sequence[Sequence[float]], gains: NavigationGains, *, publish: str = "every_sample",
                 threshold: float = 0.0, heartbeat: int = 0, hold: int = 0) -> None:
        if list(ids) != sorted(set(ids)) or not ids:
            raise ValueError(f"FormationBank: agent ids ascending and distinct, not {list(ids)}")
        if publish not in PUBLISH:
            raise ValueError(f"publish {publish!r}: expected one of {', '.join(PUBLISH)}")
        self.ids = tuple(ids)
        self.index = Index(self.ids)
        m = len(self.ids)
        self.g = gains
        self.every = publish == "every_sample"
        self.threshold, self.heartbeat, self.hold = threshold, heartbeat, hold
        rows = [sorted((int(j), np.asarray(c, dtype=float)) for j, c in offsets.get(i, {}).items()) for i in self.ids]
        width = max((len(r) for r in rows), default=0)
        self.neighbour = np.full((m, width), -1, dtype=np.int64)  # formation neighbour of each slot (-1: padding)
        self.offsets = np.zeros((m, width, 2))
        self.slot: dict[tuple[int, AgentId], int] = {}  # (agent row, neighbour) -> slot
        for a, row in enumerate(rows):
            for s, (j, c) in enumerate(row):
                self.neighbour[a, s], self.offsets[a, s], self.slot[a, j] = j, c, s
        self.in_formation = self.neighbour >= 0
        self.obstacles = np.asarray(obstacles, dtype=float).reshape(len(obstacles), 2)
        self._fixed = np.concatenate([self.obstacles, np.zeros((1, 2))])
        self.sample = -1
        self.q = np.zeros((m, 2))
        self.heard = np.zeros((m, width, 2))  # the last position received in each slot
        self.heard_at = np.full((m, width), NEVER, dtype=np.int64)  # the sample it arrived
        self.newest = np.full((m, width), -1, dtype=np.int64)  # the newest seq applied per slot
        self.close = np.zeros((m, width), dtype=bool)  # formation neighbours within delta_1 at this sample
        self.close_at = np.zeros((m, width, 2))  # their true positions
        self.others = np.zeros((m, 0, 2))  # every other agent fed, then the obstacles
        self.in_others = np.zeros((m, 0), dtype=bool)
        self.moving = np.zeros(m, dtype=bool)  # in V_f (3-9) at this sample
        self.moving_samples = np.zeros(m, dtype=np.int64)
        self._counted = np.full(m, -1, dtype=np.int64)
        self.last_sent: np.ndarray | None = None  # the positions published last
        self.last_broadcast = np.zeros(m, dtype=np.int64)
        self.seq = np.zeros(m, dtype=np.int64)
        self.stale_counts = np.zeros(m, dtype=np.int64)
        self.out_of_range: dict[tuple[int, AgentId], int] = {}
        self._id_array = np.array(self.ids, dtype=np.int64)
        self._initial, self._trigger = np.full(m, INITIAL, dtype=np.int8), np.full(m, TRIGGER, dtype=np.int8)
        self._padding = ~self.in_formation
        self._u: np.ndarray | None = None  # this sample's inputs while nothing arrived since they were computed
        self._wiring_key: object = None
        self._fed_ids: tuple[AgentId, ...] = ()
        self._other_rows = np.zeros((m, 0), dtype=np.intp)
        self._neighbour_rows = np.zeros((m, width), dtype=np.intp)
        self._neighbour_fed = np.zeros((m, width), dtype=bool)

    # -- steps 2 to 4 --------------------------------------------------------------------------
    def sense(self, sample: int, states: Mapping[AgentId, np.ndarray], fed: Mapping[AgentId, np.ndarray], wiring: Wiring,
              *, allow_gap: bool = False) -> Sequence[Broadcast]:
        consecutive(self.ids[0] if len(self.ids) == 1 else f"bank {self.ids[0]}..{self.ids[-1]}", sample, self.sample,  # type: ignore[arg-type]
                    allow_gap)
        self.sample = sample
        self.q = q = take_rows(states, self.ids, 2)
        if wiring.key != self._wiring_key:
            self._wire(wiring)
        P = np.concatenate([take_rows(fed, self._fed_ids, 2), self._fixed])  # the fed positions, the obstacles, a zero row
        self.others = P[self._other_rows]
        self.close_at = at = P[self._neighbour_rows]
        d = np.hypot(q[:, None, 0] - at[..., 0], q[:, None, 1] - at[..., 1])
        self.close = self._neighbour_fed & (d <= self.g.delta_1)  # sensed onboard (Assumption 3.5)
        self._u = None
        return self._publish(q)

    def _wire(self, wiring: Wiring) -> None:
        """Rows into the fed positions: every agent's others, and its formation neighbours among them."""
        self._wiring_key = wiring.key
        self._fed_ids = tuple(sorted({j for leaders in wiring.fed for j in leaders}))
        row = {j: r for r, j in enumerate(self._fed_ids)}
        width = max((len(f) for f in wiring.fed), default=0)
        m, first_obstacle = len(self.ids), len(self._fed_ids)
        self._other_rows = np.zeros((m, width + len(self.obstacles)), dtype=np.intp)  # rows of [fed positions; obstacles]
        self.in_others = np.zeros(self._other_rows.shape, dtype=bool)
        for a, leaders in enumerate(wiring.fed):
            self._other_rows[a, : len(leaders)] = [row[j] for j in leaders]
            self.in_others[a, : len(leaders)] = True
        self._other_rows[:, width:] = first_obstacle + np.arange(len(self.obstacles))
        self.in_others[:, width:] = True
        fed_of = [set(leaders) for leaders in wiring.fed]
        self._neighbour_fed = np.array([[j >= 0 and int(j) in fed_of[a] for j in nb] for a, nb in enumerate(self.neighbour)],
                                       dtype=bool).reshape(self.neighbour.shape)
        zero = first_obstacle + len(self.obstacles)  # where a neighbour not fed points (its slot is not `close`)
        self._neighbour_rows = np.array([[row.get(int(j), zero) for j in nb] for nb in self.neighbour],
                                        dtype=np.intp).reshape(self.neighbour.shape)

    def _publish(self, q: np.ndarray) -> BroadcastColumns:
        """"initial" the first time, "trigger" when moved more than `threshold` since the last
        publication (always with every_sample), "heartbeat" after `heartbeat` silent samples."""
        m = len(q)
        if self.last_sent is None or self.every:
            kinds = self._initial if self.last_sent is None else self._trigger
            self.last_sent = q
            self.last_broadcast = np.full(m, self.sample, dtype=np.int64)
            seqs, self.seq = self.seq, self.seq + 1
            return BroadcastColumns(self.sample, self._id_array, seqs, kinds, q)
        else:
            moved = np.hypot(q[:, 0] - self.last_sent[:, 0], q[:, 1] - self.last_sent[:, 1]) > self.threshold
            beat = ~moved & (self.sample - self.last_broadcast >= self.heartbeat) if self.heartbeat else np.zeros(m, dtype=bool)
            who = moved | beat
            if not np.count_nonzero(who):  # (most samples: nobody publishes)
                return BroadcastColumns(self.sample, self._id_array[:0], self.seq[:0], self._trigger[:0], q[:0])
            kinds = np.where(moved, TRIGGER, HEARTBEAT).astype(np.int8)
        self.last_sent = np.where(who[:, None], q, self.last_sent)
        self.last_broadcast = np.where(who, self.sample, self.last_broadcast)
        rows = np.flatnonzero(who)
        seqs = self.seq[rows]
        self.seq = self.seq + who
        return BroadcastColumns(self.sample, self._id_array[rows], seqs, kinds[rows], q[rows])

    # -- step 5 --------------------------------------------------------------------------------
    def receive(self, deliveries: Sequence[Delivery]) -> int:
        rows: Iterable[tuple[int, int, int, int, np.ndarray]]
        if isinstance(deliveries, DeliveryColumns):
            rows = zip(deliveries.receivers.tolist(), deliveries.senders.tolist(), deliveries.seqs.tolist(), deliveries.due.tolist(),
                       deliveries.states, strict=True)
        else:
            rows = ((d.receiver, d.broadcast.sender, d.broadcast.seq, d.due, d.broadcast.state) for d in deliveries)
        applied = 0
        if len(deliveries):  # (copies: a saved copy of the bank shares the arrays it had)
            self.newest, self.stale_counts = self.newest.copy(), self.stale_counts.copy()
            self.heard, self.heard_at = self.heard.copy(), self.heard_at.copy()
        for receiver, sender, seq, due, state in rows:
            if due != self.sample:
                raise ValueError(f"agent {receiver}: delivery due at sample {due} applied at sample {self.sample}")
            a = self.index[receiver]
            s = self.slot.get((a, sender))
            if s is None or self.newest[a, s] >= seq:  # not a formation neighbour, or a copy / an older message
                self.stale_counts[a] += 1
                continue
            self.newest[a, s] = seq
            qx, qy = self.q[a].tolist()
            sx, sy = state.tolist()
            if math.hypot(qx - sx, qy - sy) >= self.g.R_s:  # the link fails while d_ij >= R_s
                self.out_of_range[a, sender] = self.out_of_range.get((a, sender), 0) + 1
                continue
            self.heard[a, s] = state
            self.heard_at[a, s] = self.sample
            self._u = None
            applied += 1
        return applied

    # -- step 6 --------------------------------------------------------------------------------
    def senses_all(self) -> np.ndarray:
        """i in V_f: every formation neighbour within delta_1, or a position of it arrived within `hold` samples."""
        return np.all(self._padding | self.close | (self.sample - self.heard_at <= self.hold), axis=1)

    def control(self, only: Collection[AgentId] | None = None) -> Mapping[AgentId, np.ndarray]:
        """(3-9): -Gamma grad phi_i in V_f, 0 in V_u."""
        u = self._u
        if u is None:
            self._u = u = self._inputs()
        if only is None:
            return Rows(self.ids, u, self.index)
        chosen = tuple(i for i in sorted(only) if i in self.index)
        return Rows(chosen, u[[self.index[i] for i in chosen]])

    def _inputs(self) -> np.ndarray:
        self.moving = moving = self.senses_all()
        if not np.count_nonzero(moving):  # (V_u, all of them: u = 0)
            return np.zeros((len(self.ids), 2))
        first = moving & (self._counted != self.sample)  # control() may be asked twice a sample (a provisional input first)
        if first.any():
            self.moving_samples = self.moving_samples + first
            self._counted = np.where(moving, self.sample, self._counted)
        u = np.zeros((len(self.ids), 2))
        go = np.flatnonzero(moving)
        if len(go) == len(u):
            at = np.where(self.close[..., None], self.close_at, self.heard)
            u = -self.g.Gamma * navigation_rows(self.q, at, self.offsets, self.in_formation, self.others, self.in_others, self.g).gradient
        elif len(go):
            at = np.where(self.close[go][..., None], self.close_at[go], self.heard[go])
            nav = navigation_rows(self.q[go], at, self.offsets[go], self.in_formation[go], self.others[go], self.in_others[go], self.g)
            u[go] = -self.g.Gamma * nav.gradient
        return u

    def stale(self) -> dict[AgentId, int]:
        return {i: int(self.stale_counts[a]) for a, i in enumerate(self.ids)}

    def link_drops(self) -> dict[str, dict[str, int]]:
        """The "range" drops of each link j -> i (its messages refused at d_ij >= R_s)."""
        return {f"{j}->{self.ids[a]}": {"range": n} for (a, j), n in sorted(self.out_of_range.items())}

    def near(self, agent: AgentId) -> list[np.ndarray]:
        """The agents and obstacles within delta_1 of `agent` at this sample (its collision terms)."""
        a = self.index[agent]
        d = np.hypot(self.q[a, 0] - self.others[a, :, 0], self.q[a, 1] - self.others[a, :, 1])
        return [self.others[a, o] for o in np.flatnonzero(self.in_others[a] & (d <= self.g.delta_1))]


class StopGoAgent(BankAgent):
    """One formation agent on its own: a FormationBank of one, with what it senses open to inspection."""

    bank: FormationBank

    def __init__(self, agent_id: AgentId, offsets: Mapping[AgentId, Sequence[float]], obstacles: Sequence[Sequence[float]],
                 gains: NavigationGains, *, publish: str = "every_sample", threshold: float = 0.0, heartbeat: int = 0,
                 hold: int = 0) -> None:
        super().__init__(FormationBank([agent_id], {agent_id: offsets}, obstacles, gains, publish=publish, threshold=threshold,
                                       heartbeat=heartbeat, hold=hold))

    @classmethod
    def of(cls, bank: FormationBank) -> StopGoAgent:
        agent = cls.__new__(cls)
        BankAgent.__init__(agent, bank)
        return agent

    def senses_all(self) -> bool:
        return bool(self.bank.senses_all()[0])

    @property
    def moving(self) -> bool:
        return bool(self.bank.moving[0])

    @property
    def moving_samples(self) -> int:
        return int(self.bank.moving_samples[0])

    @property
    def near(self) -> list[np.ndarray]:
        return self.bank.near(self.id)
