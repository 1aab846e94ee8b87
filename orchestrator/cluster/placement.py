"""Where a run's processes go on daemons: the scenario's `[placement]` table (contracts/placement.py)
applied to the daemons that answered and their free slots. Pure: no daemons are asked here.

Agent hosts hold up to K agents (--agents-per-process) of one daemon each: the agents placed on a
daemon are grouped K by K, in id order; the agents no table places are grouped K by K and the groups
dealt to the daemons in turn (in --daemons order), passing over a daemon whose slots are full. Host
names h0, h1, ... follow their first agent id, so the names and the results do not depend on which
daemons answered first.
"""
from __future__ import annotations

from dataclasses import dataclass

from etswarm.contracts.placement import LOCAL, ROLES_PLACED, PlacementTable


@dataclass(frozen=True)
class Placement:
    hosts: dict[str, list[int]]  # host name -> agent ids
    machine: dict[tuple[str, str], str]  # (role, name) -> daemon name or "local"

    def by_machine(self) -> dict[str, list[tuple[str, str]]]:
        out: dict[str, list[tuple[str, str]]] = {}
        for key, where in self.machine.items():
            out.setdefault(where, []).append(key)
        return out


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
