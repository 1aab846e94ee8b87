"""Processes that join a run from elsewhere (`etswarm agent|plant|netem --connect ... --run ...`):
which data path they force, how they are told to join, and what start-up is waiting for."""
from __future__ import annotations

import sys
from collections.abc import Iterable

from etswarm.orchestrator.processes import Process

DATA_PATHS = ("auto", "direct", "hub")


def hub_only_because(remote: bool, zenoh_file: str | None) -> str | None:
    """Why a run has to take the hub path (None: the direct path works): remote processes reach the run
    through the hub only, and a --zenoh-config's TLS or authentication covers the hub's link only."""
    if zenoh_file:
        return "--zenoh-config (its TLS or authentication covers the hub's link only)"
    if remote:
        return "remote processes (they reach the run through the hub)"
    return None


def choose_data_path(asked: str, processes: Iterable[Process], zenoh_file: str | None) -> str:
    """direct when every process runs here on plain links; hub otherwise (hub_only_because)."""
    why = hub_only_because(any(p.remote for p in processes), zenoh_file)
    if asked == "direct" and why:
        raise ValueError(f"--data-path direct: not possible with {why}; expected --data-path hub or auto")
    if asked == "auto":
        return "hub" if why else "direct"
    return asked


def announce(processes: Iterable[Process], endpoint: str, run_id: str, lease_s: float) -> None:
    """Tell the user which processes to start elsewhere, and how."""
    remote = [p for p in processes if p.remote]
    if remote:
        print(f"etswarm: run {run_id} on {endpoint}: waiting for {len(remote)} remote process(es) to join:", file=sys.stderr)
        for proc in remote:
            print(f"  {proc.join_command(endpoint, run_id, lease_s)}", file=sys.stderr)


def not_ready(processes: Iterable[Process], endpoint: str, run_id: str, lease_s: float) -> list[str]:
    """Who the start-up is waiting for, the cause first: a process that is up only waits for another one."""
    why = []
    for p in processes:
        if p.ready:
            continue
        if p.up:
            why.append(f"{p.describe()}: up, waiting for the processes it talks to")
        elif p.remote:
            why.append(f"{p.describe()}: has not joined ({p.join_command(endpoint, run_id, lease_s)})")
        else:
            why.append(f"{p.describe()}: did not come up")
    return sorted(why, key=lambda line: ": up, waiting" in line)
