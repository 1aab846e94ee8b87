"""Where a run's processes go when it runs on daemons (`etswarm run --daemons ...`): the scenario's
optional `[placement]` table and the placement itself. Pure: no daemons are asked here.

```toml
[placement]
plant = "lab2"            # a daemon's name, or "local" (default: the orchestrator's machine)
netem = "local"
[placement.agents]        # follower ids or ranges per daemon; the others are dealt round robin
lab1 = "1-512"
lab2 = [513, "600-700"]
```

Agent hosts hold up to K agents (--agents-per-process) of one daemon each: the agents placed on a
daemon are grouped K by K, in id order; the agents no table places are grouped K by K and the groups
dealt to the daemons in turn (in --daemons order), passing over a daemon whose slots are full. Host
names h0, h1, ... follow their first agent id, so the names and the results do not depend on which
daemons answered first.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from etswarm.contracts.errors import Problem

LOCAL = "local"
ROLES_PLACED = ("plant", "netem")


@dataclass(frozen=True)
class PlacementTable:
    agents: dict[str, tuple[int, ...]] = field(default_factory=dict)  # daemon -> follower ids
    plant: str = LOCAL
    netem: str = LOCAL

    def daemons_named(self) -> set[str]:
        return {*self.agents, *(d for d in (self.plant, self.netem) if d != LOCAL)}


@dataclass(frozen=True)
class Placement:
    hosts: dict[str, list[int]]  # host name -> agent ids
    machine: dict[tuple[str, str], str]  # (role, name) -> daemon name or "local"

    def by_machine(self) -> dict[str, list[tuple[str, str]]]:
        out: dict[str, list[tuple[str, str]]] = {}
        for key, where in self.machine.items():
            out.setdefault(where, []).append(key)
        return out


def _ids(value: Any, path: str, followers: set[int], out: list[Problem]) -> list[int]:
    items = value if isinstance(value, list) else [value]
    ids: list[int] = []
    for k, item in enumerate(items):
        where = f"{path}[{k}]" if isinstance(value, list) else path
        if type(item) is int:
            got = [item]
        elif isinstance(item, str) and item.replace(" ", "").count("-") == 1 and all(p.strip().isdigit() for p in item.split("-")):
            low, high = (int(p) for p in item.split("-"))
            got = list(range(low, high + 1)) if low <= high else []
            if not got:
                out.append(Problem(where, item, "a range LOW-HIGH with LOW <= HIGH"))
        else:
            out.append(Problem(where, item, "a follower id, a range such as \"1-32\", or an array of them"))
            continue
        unknown = [i for i in got if i not in followers]
        if unknown:
            out.append(Problem(where, item, f"follower ids of the scenario; {', '.join(map(str, unknown[:5]))} "
                                            f"{'is' if len(unknown) == 1 else 'are'} not"))
        ids += [i for i in got if i in followers]
    return ids


def parse_table(raw: Any, followers: tuple[int, ...], out: list[Problem]) -> PlacementTable | None:
    """The [placement] table, checked (problems go to `out`)."""
    if not isinstance(raw, dict):
        out.append(Problem("placement", raw, "a table with plant, netem and agents"))
        return None
    for key in raw:
        if key not in ("agents", *ROLES_PLACED):
            out.append(Problem(f"placement.{key}", raw[key], "one of agents, plant, netem"))
    where: dict[str, str] = {}
    for role in ROLES_PLACED:
        value = raw.get(role, LOCAL)
        if not isinstance(value, str) or not value:
            out.append(Problem(f"placement.{role}", value, "a daemon's name, or \"local\" (the orchestrator's machine)"))
            value = LOCAL
        where[role] = value
    agents: dict[str, tuple[int, ...]] = {}
    table = raw.get("agents", {})
    if not isinstance(table, dict):
        out.append(Problem("placement.agents", table, "a table of daemon name = follower ids or ranges"))
        table = {}
    placed: dict[int, str] = {}
    for daemon, value in table.items():
        if daemon == LOCAL:
            out.append(Problem(f"placement.agents.{daemon}", value, "a daemon's name (agents of a run on daemons run on daemons)"))
            continue
        ids = _ids(value, f"placement.agents.{daemon}", set(followers), out)
        for i in ids:
            if i in placed and placed[i] != daemon:
                out.append(Problem(f"placement.agents.{daemon}", value, f"each follower on one daemon; {i} is on {placed[i]} too"))
            placed[i] = daemon
        agents[daemon] = tuple(sorted(set(ids)))
    return PlacementTable(agents, where["plant"], where["netem"])


def place(followers: tuple[int, ...], table: PlacementTable, daemons: list[str], free: dict[str, int],
          per_process: int) -> tuple[Placement | None, str | None]:
    """The placement on `daemons` (in their order, `free` slots each), or None and why it cannot be."""
    missing = sorted(table.daemons_named() - set(daemons))
    if missing:
        return None, f"[placement] names daemon(s) {', '.join(missing)} that the run does not use (--daemons)"
    left = dict(free)
    machine: dict[tuple[str, str], str] = {}
    for role in ROLES_PLACED:
        where = getattr(table, role)
        machine[role, role] = where
        if where != LOCAL:
            left[where] -= 1
    groups: list[tuple[str, list[int]]] = []
    for daemon in daemons:
        ids = list(table.agents.get(daemon, ()))
        groups += [(daemon, ids[k:k + per_process]) for k in range(0, len(ids), per_process)]
    for daemon, _group in groups:
        left[daemon] -= 1
    placed = {i for ids in table.agents.values() for i in ids}
    rest = [i for i in followers if i not in placed]
    turn = 0
    for k in range(0, len(rest), per_process):
        for _ in range(len(daemons)):
            daemon = daemons[turn % len(daemons)]
            turn += 1
            if left[daemon] > 0:
                break
        else:
            daemon = ""
        if not daemon:
            need = len(groups) + (len(rest) - k + per_process - 1) // per_process + sum(d != LOCAL for d in (table.plant, table.netem))
            return None, (f"{need} processes do not fit the free slots ({', '.join(f'{d} {free[d]}' for d in daemons)}): "
                          "raise --agents-per-process, start more daemons, or give them more --slots")
        left[daemon] -= 1
        groups.append((daemon, rest[k:k + per_process]))
    full = [d for d in daemons if left[d] < 0]
    if full:
        return None, f"[placement] puts more processes on {', '.join(full)} than its free slots ({', '.join(f'{d} {free[d]}' for d in full)})"
    hosts: dict[str, list[int]] = {}
    for n, (daemon, ids) in enumerate(sorted(groups, key=lambda g: g[1][0])):
        hosts[f"h{n}"] = ids
        machine["agent", f"h{n}"] = daemon
    return Placement(hosts, machine), None
