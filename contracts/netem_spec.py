"""The [netem] table of a scenario: link impairments and scripted faults (docs/netem.md)."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from etswarm.contracts import fields as f
from etswarm.contracts.errors import Problem
from etswarm.contracts.topology import AgentId, Graph


@dataclass(frozen=True)
class GilbertElliott:
    p: float  # good -> bad
    r: float  # bad -> good
    one_minus_h: float  # loss probability in the bad state
    one_minus_k: float  # loss probability in the good state


@dataclass(frozen=True)
class UpDown:
    p_up: float
    period_samples: int


@dataclass(frozen=True)
class LinkSpec:
    loss: float = 0.0
    gemodel: GilbertElliott | None = None
    duplicate: float = 0.0
    delay: int = 0  # samples, virtual clock
    delay_ms: float = 0.0  # wall clock
    jitter_ms: float = 0.0
    updown: UpDown | None = None

    @property
    def perfect(self) -> bool:
        return (self.loss == 0 and self.gemodel is None and self.duplicate == 0 and self.delay == 0
                and self.delay_ms == 0 and self.jitter_ms == 0 and self.updown is None)


@dataclass(frozen=True)
class Window:
    """A scripted fault over samples [start, stop): the links it cuts."""

    start: int
    stop: int
    kind: str  # "link_down" or "partition"
    pairs: frozenset[frozenset[AgentId]] = frozenset()  # link_down: the pairs cut
    group: frozenset[AgentId] = frozenset()  # partition: cut off from everyone else

    def cuts(self, sender: AgentId, receiver: AgentId, sample: int) -> bool:
        if not self.start <= sample < self.stop:
            return False
        if self.kind == "partition":
            return (sender in self.group) != (receiver in self.group)
        return frozenset((sender, receiver)) in self.pairs


@dataclass(frozen=True)
class NetemSpec:
    default: LinkSpec = LinkSpec()
    links: dict[tuple[AgentId, AgentId], LinkSpec] = field(default_factory=dict)  # directed overrides
    windows: tuple[Window, ...] = ()
    seed: int = 0
    crashes: dict[AgentId, int] = field(default_factory=dict)  # scripted agent crashes: agent -> sample

    def spec(self, sender: AgentId, receiver: AgentId) -> LinkSpec:
        return self.links.get((sender, receiver), self.default)

    @property
    def perfect(self) -> bool:
        return self.default.perfect and all(s.perfect for s in self.links.values()) and not self.windows

    def clock_problems(self, clock: str) -> list[Problem]:
        """Delays of the other clock: in samples (`delay`) only the virtual clock applies them, in
        milliseconds (`delay_ms`, `jitter_ms`) only the wall clock; ignoring one silently would mislead.
        A link is named only where it sets its own value (links inherit the [netem] defaults)."""
        keys: tuple[str, ...]
        if clock in ("virtual", "event"):  # the event clock runs the virtual clock's samples
            keys, expected = ("delay_ms", "jitter_ms"), ("0 on the virtual clock, which delays in samples (netem.delay); "
                                                         "milliseconds apply with --clock wall")
        else:
            keys, expected = ("delay",), ("0 on the wall clock, which delays in milliseconds (netem.delay_ms, jitter_ms); "
                                          "samples apply on the virtual clock")
        out = [Problem(f"netem.{key}", getattr(self.default, key), expected) for key in keys if getattr(self.default, key)]
        for (a, b), spec in sorted(self.links.items()):
            out += [Problem(f'netem.links."{a}->{b}".{key}', getattr(spec, key), expected) for key in keys
                    if getattr(spec, key) and getattr(spec, key) != getattr(self.default, key)]
        return out




LINK_KEYS = {"loss", "gemodel", "duplicate", "delay", "delay_ms", "jitter_ms", "updown"}
PROB = {"check": lambda v: 0.0 <= v <= 1.0, "expected": "a probability in [0, 1]"}
NONNEG = {"check": lambda v: v >= 0.0, "expected": "a number >= 0"}


def _link(table: f.Table, path: str, dt: float, base: LinkSpec, out: list[Problem], n_samples: int) -> LinkSpec:
    loss = f.number(table, "loss", path, out, default=base.loss, **PROB)  # type: ignore[arg-type]
    duplicate = f.number(table, "duplicate", path, out, default=base.duplicate, **PROB)  # type: ignore[arg-type]
    delay = base.delay
    if "delay" in table:
        value = table["delay"]
        if isinstance(value, bool) or not isinstance(value, (int, float)) or value < 0 or int(value) != value:
            out.append(Problem(f"{path}.delay", value, "a whole number of samples >= 0 (the virtual clock delays by samples)"))
        elif value >= n_samples:
            out.append(Problem(f"{path}.delay", value, f"fewer samples than the run has ({n_samples:,}): a longer delay delivers nothing"))
        else:
            delay = int(value)
    run_ms = n_samples * dt * 1000.0
    within = {"check": lambda v: 0.0 <= v < run_ms, "expected": f"milliseconds >= 0 and shorter than the run ({run_ms:g} ms)"}
    delay_ms = f.number(table, "delay_ms", path, out, default=base.delay_ms, **within)  # type: ignore[arg-type]
    jitter_ms = f.number(table, "jitter_ms", path, out, default=base.jitter_ms, **within)  # type: ignore[arg-type]
    gemodel = base.gemodel
    if "gemodel" in table:
        ge = table["gemodel"]
        if not isinstance(ge, list) or len(ge) != 4 or not all(f.is_number(v) and 0 <= v <= 1 for v in ge):
            out.append(Problem(f"{path}.gemodel", ge, "[p, r, 1-h, 1-k] as in tc netem's gemodel, four probabilities in [0, 1]"))
        else:
            gemodel = GilbertElliott(*(float(v) for v in ge))
    updown = base.updown
    if "updown" in table:
        ud = table["updown"]
        if not isinstance(ud, dict):
            out.append(Problem(f"{path}.updown", ud, "a table { p_up = probability, period = seconds }"))
        else:
            f.check_keys(ud, f"{path}.updown", {"p_up", "period"}, {"p_up", "period"}, out)
            p_up = f.number(ud, "p_up", f"{path}.updown", out, default=None, **PROB)  # type: ignore[arg-type]
            period = f.number(ud, "period", f"{path}.updown", out, default=None, check=lambda v: v > 0 and v / dt < 2**53,
                              expected="a positive number of seconds")
            if period is not None:
                samples = round(period / dt)
                if samples < 1 or abs(samples * dt - period) > 1e-9 * max(1.0, period):
                    out.append(Problem(f"{path}.updown.period", period, f"a whole, positive number of samples of dt = {dt}"))
                elif p_up is not None:
                    updown = UpDown(p_up, samples)
    return LinkSpec(loss if loss is not None else base.loss, gemodel, duplicate if duplicate is not None else base.duplicate,
                    delay, delay_ms if delay_ms is not None else base.delay_ms,
                    jitter_ms if jitter_ms is not None else base.jitter_ms, updown)


def _window(t: Any, path: str, dt: float, n_samples: int, out: list[Problem]) -> tuple[int, int] | None:
    if not isinstance(t, list) or len(t) != 2 or not all(f.is_number(v) for v in t) or not 0 <= t[0] < t[1] or not t[1] / dt < 2**53:
        out.append(Problem(path, t, "[t1, t2] in seconds with 0 <= t1 < t2"))
        return None
    return round(t[0] / dt), min(n_samples, round(t[1] / dt))


def parse_netem(raw: dict[str, Any], followers: list[AgentId], graphs: dict[str, Graph], dt: float, n_samples: int,
                seed: int, out: list[Problem]) -> NetemSpec:
    table = f.table(raw, "netem", "", out, required=False)
    if table is None:
        return NetemSpec(seed=seed)
    f.check_keys(table, "netem", LINK_KEYS | {"links", "faults", "seed"}, set(), out)
    default = _link(table, "netem", dt, LinkSpec(), out, n_samples)
    netem_seed = f.integer(table, "seed", "netem", out, default=seed, minimum=0)
    directed = {pair for g in graphs.values() for pair in g.pairs()}  # (sender, receiver), arcs one way
    neighbours = {frozenset(pair) for pair in directed}
    known = set(followers)
    links: dict[tuple[AgentId, AgentId], LinkSpec] = {}
    for key, body in (f.table(table, "links", "netem", out, required=False) or {}).items():
        path = f"netem.links.{key}"
        pair = _link_key(key)
        if pair is None:
            out.append(Problem(path, key, "a link written \"i->j\" (one direction) or \"i-j\" (both directions)"))
            continue
        (i, j), both = pair
        if i not in known or j not in known:
            out.append(Problem(path, key, f"a link between followers; {i if i not in known else j} is not a follower"))
            continue
        if frozenset((i, j)) not in neighbours:
            out.append(Problem(path, key, f"a link between neighbours in some graph; {i} and {j} never are"))
            continue
        if not both and (i, j) not in directed:
            out.append(Problem(path, key, f"a link some graph has; {j} never hears {i} (an arc goes {j} -> {i} only: write \"{j}->{i}\")"))
            continue
        if not isinstance(body, dict):
            out.append(Problem(path, body, f"a table with keys among {', '.join(sorted(LINK_KEYS))}"))
            continue
        f.check_keys(body, path, LINK_KEYS, set(), out)
        spec = _link(body, path, dt, default, out, n_samples)
        links[(i, j)] = spec
        if both:
            links[(j, i)] = spec
    windows: list[Window] = []
    crashes: dict[AgentId, int] = {}
    faults = table.get("faults", [])
    if not isinstance(faults, list) or not all(isinstance(x, dict) for x in faults):
        out.append(Problem("netem.faults", faults, "an array of tables ([[netem.faults]] with kind and t)"))
        faults = []
    for k, fault in enumerate(faults):
        path = f"netem.faults[{k}]"
        kind = f.string(fault, "kind", path, out, default=None, choices=("link_down", "partition", "crash"))
        if kind == "link_down":
            f.check_keys(fault, path, {"kind", "link", "t"}, {"kind", "link", "t"}, out)
            pair = _link_key(str(fault.get("link", "")))
            if pair is None or frozenset(pair[0]) not in neighbours:
                out.append(Problem(f"{path}.link", fault.get("link"), "\"i-j\" where i and j are neighbours in some graph"))
                continue
            span = _window(fault.get("t"), f"{path}.t", dt, n_samples, out)
            if span:
                windows.append(Window(span[0], span[1], "link_down", pairs=frozenset({frozenset(pair[0])})))
        elif kind == "partition":
            f.check_keys(fault, path, {"kind", "agents", "t"}, {"kind", "agents", "t"}, out)
            group = fault.get("agents")
            if not isinstance(group, list) or not group or not all(isinstance(a, int) and a in known for a in group):
                out.append(Problem(f"{path}.agents", group, "a non-empty list of follower ids"))
                continue
            span = _window(fault.get("t"), f"{path}.t", dt, n_samples, out)
            if span:
                windows.append(Window(span[0], span[1], "partition", group=frozenset(group)))
        elif kind == "crash":
            f.check_keys(fault, path, {"kind", "agent", "t"}, {"kind", "agent", "t"}, out)
            agent = fault.get("agent")
            t = f.number(fault, "t", path, out, default=None, check=lambda v: 0 <= v < n_samples * dt,
                         expected=f"a time in seconds inside the run, 0 <= t < {n_samples * dt:g}")
            if not isinstance(agent, int) or agent not in known:
                out.append(Problem(f"{path}.agent", agent, "the id of a follower"))
            elif t is not None:
                crashes[agent] = round(t / dt)
        elif kind is None and "kind" not in fault:
            out.append(Problem(f"{path}.kind", "<missing>", "one of 'link_down', 'partition', 'crash'"))
    return NetemSpec(default, links, tuple(windows), netem_seed if netem_seed is not None else seed, crashes)


def _link_key(key: str) -> tuple[tuple[int, int], bool] | None:
    for sep, both in (("->", False), ("-", True)):
        parts = key.split(sep)
        if len(parts) == 2 and all(p.strip().isdigit() for p in parts):
            return (int(parts[0]), int(parts[1])), both
    return None
