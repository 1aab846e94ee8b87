"""What the orchestrator tells each role of a run, typed: the body of its Config message (contracts/messages.py).

The engines build one per process (orchestrator/engines/role_configs.py); a role process gets it from
the orchestrator's queryable, the in-process engine hands it over. `RoleConfig.of(body)` checks every
field's type and bound and names what is wrong (it came over the wire); the roles read its fields,
never the raw map.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from etswarm.contracts.keys import check_name

if TYPE_CHECKING:
    from etswarm.contracts.scenario import Scenario

CLOCK_NAMES = ("virtual", "wall", "event")
ID_BOUND = 1 << 31  # agent ids (the event record holds them as int32)
TOKEN_BOUND = 256  # characters of the run's capability token
HOSTS_BOUND = 1_000_000


@dataclass(frozen=True)
class RoleConfig:
    scenario: dict[str, Any]  # the scenario's raw tables (each role parses them with parsed(), unchecked: the orchestrator checked them)
    hosts: dict[str, tuple[int, ...]]  # every agent host of the run and its agents' ids, in name order of creation
    clock: str = "virtual"
    token: str = ""  # the run's capability (runtime/admission.py)
    base_dir: str | None = None  # the scenario's folder (a user's model or rule is imported from there)
    agents: tuple[dict[str, Any], ...] = field(default_factory=tuple)  # an agent host's: each agent's configuration (the model's agent_configs)

    def body(self) -> dict[str, Any]:
        """What the Config message carries (msgpack: lists, not tuples)."""
        out: dict[str, Any] = {"scenario": self.scenario, "base_dir": self.base_dir, "hosts": {h: list(ids) for h, ids in self.hosts.items()},
                               "clock": self.clock, "token": self.token}
        if self.agents:
            out["agents"] = list(self.agents)
        return out

    def with_agents(self, agents: list[dict[str, Any]]) -> RoleConfig:
        return RoleConfig(self.scenario, self.hosts, self.clock, self.token, self.base_dir, tuple(agents))

    def parsed(self) -> Scenario:
        """The scenario, parsed without its semantic checks (the orchestrator made them)."""
        from etswarm.contracts.scenario import parse

        return parse(self.scenario, "<from orchestrator>", check=False, base_dir=self.base_dir)

    @classmethod
    def of(cls, body: Mapping[str, Any]) -> RoleConfig:
        """A Config message's body, every field checked; ValueError naming the field, the value and what is expected."""
        if not isinstance(body, Mapping):
            raise ValueError(f"configuration: expected a map, found {type(body).__name__}")
        scenario = body.get("scenario")
        if not isinstance(scenario, dict):
            raise ValueError(f"configuration field scenario: expected the scenario's tables as a map, found {type(scenario).__name__}")
        base_dir = body.get("base_dir")
        if base_dir is not None and not isinstance(base_dir, str):
            raise ValueError(f"configuration field base_dir: expected a folder's path or none, found {base_dir!r:.80}")
        clock = body.get("clock") or "virtual"
        if clock not in CLOCK_NAMES:
            raise ValueError(f"configuration field clock: expected one of {', '.join(CLOCK_NAMES)}, found {clock!r:.80}")
        token = body.get("token", "")
        if not isinstance(token, str) or len(token) > TOKEN_BOUND:
            raise ValueError(f"configuration field token: expected a text of at most {TOKEN_BOUND} characters")
        raw_hosts = body.get("hosts")
        if not isinstance(raw_hosts, Mapping) or len(raw_hosts) > HOSTS_BOUND:
            raise ValueError(f"configuration field hosts: expected a map of host names to agent ids, found {type(raw_hosts).__name__}")
        hosts: dict[str, tuple[int, ...]] = {}
        for name, ids in raw_hosts.items():
            try:
                check_name("host", name)
            except (ValueError, TypeError) as exc:
                raise ValueError(f"configuration field hosts: {exc}") from None
            if not isinstance(ids, (list, tuple)) or not all(isinstance(i, int) and not isinstance(i, bool) and 0 <= i < ID_BOUND for i in ids):
                raise ValueError(f"configuration field hosts.{name}: expected agent ids 0..2^31, found {ids!r:.80}")
            hosts[name] = tuple(ids)
        agents = body.get("agents", [])
        if not isinstance(agents, (list, tuple)) or not all(isinstance(a, dict) for a in agents):
            raise ValueError("configuration field agents: expected a list of the agents' configurations (maps)")
        return cls(scenario, hosts, clock, token, base_dir, tuple(agents))
