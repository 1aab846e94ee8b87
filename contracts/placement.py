"""Where a run's processes go when it runs on daemons (`etswarm run --daemons ...`): the scenario's
optional `[placement]` table, as the scenario holds it (orchestrator/cluster/placement.py places the processes).

```toml
[placement]
plant = "lab2"            # a daemon's name, or "local" (default: the orchestrator's machine)
netem = "local"
[placement.agents]        # follower ids or ranges per daemon; the others are dealt round robin
lab1 = "1-512"
lab2 = [513, "600-700"]
```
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
