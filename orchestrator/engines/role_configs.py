"""Which roles a run has and what each is told: the same for the distributed and the in-process engine."""
from __future__ import annotations

from typing import Any

from etswarm.contracts.messages import Config
from etswarm.contracts.role_config import RoleConfig
from etswarm.contracts.scenario import Scenario

ProcessKey = tuple[str, str]  # (role, name)
PLANT: ProcessKey = ("plant", "plant")
NETEM: ProcessKey = ("netem", "netem")


def hosts_of(s: Scenario, per_process: int, remote: frozenset[int] = frozenset()) -> dict[str, list[int]]:
    """Local hosts h0, h1, ... of up to per_process agents; each remote agent i alone in host a<i>."""
    ids = [i for i in s.followers if i not in remote]
    hosts = {f"h{k // per_process}": ids[k:k + per_process] for k in range(0, len(ids), per_process)}
    hosts.update({remote_host(i): [i] for i in sorted(remote)})
    return hosts


def remote_host(agent: int) -> str:
    return f"a{agent}"


def role_configs(s: Scenario, d: Any, hosts: dict[str, list[int]], clock: str, token: str = "") -> dict[ProcessKey, Config]:
    """Each role's configuration, with the processes it publishes to (it awaits their "up" tokens) and
    the run's capability `token` (runtime/admission.py)."""
    base = RoleConfig(s.raw, {h: tuple(ids) for h, ids in hosts.items()}, clock, token, s.base_dir)
    host_keys = tuple(("agent", h) for h in hosts)
    configs = {PLANT: Config(base, host_keys), NETEM: Config(base, (*host_keys, PLANT))}
    agents = s.model.agent_configs(s, d)
    for host, ids in hosts.items():
        configs[("agent", host)] = Config(base.with_agents([agents[i] for i in ids]), (PLANT, NETEM))
    return configs
