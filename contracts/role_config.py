"""What the orchestrator tells each role of a run, typed: the body of its Config message (contracts/messages.py).

The engines build one per process (orchestrator/engines/role_configs.py); a role process gets it from
the orchestrator's queryable, the in-process engine hands it over. Every field is declared with its
type and bound (contracts/bounded.py), so the codec decodes a Config off the wire into a RoleConfig
or raises DecodeError naming the field, the value and what is expected; the roles read its fields,
never a raw map.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar

from etswarm.contracts.bounded import NAME, Field, Int, Maybe, Plain, Seq, Table, Text, check_declared

if TYPE_CHECKING:
    from etswarm.contracts.scenario import Scenario

CLOCK_NAMES = ("virtual", "wall", "event")
ID_BOUND = 1 << 31  # agent ids (the event record holds them as int32)
TOKEN_BOUND = 256  # characters of the run's capability token
HOSTS_BOUND = 1_000_000
AGENTS_BOUND = 1 << 20  # of one host
PATH_BOUND = 4096  # characters of a folder's path
# the scenario's tables and the agents' configurations: plain data (TOML's, and the model's agent_configs)
TABLES = Plain(depth=32, items=1 << 24, integers=1 << 64)
AGENT_CONFIG = Plain(depth=32, items=1 << 20, integers=1 << 64, integer_keys=True)  # (e.g. a value per neighbour id)
NAME_OF = Text(200, what="a name")


@check_declared
@dataclass(frozen=True)
class RoleConfig:
    scenario: dict[str, Any]  # the scenario's raw tables (each role parses them with parsed(), unchecked: the orchestrator checked them)
    hosts: dict[str, tuple[int, ...]]  # every agent host of the run and its agents' ids, in name order of creation
    clock: str = "virtual"
    token: str = ""  # the run's capability (runtime/admission.py)
    base_dir: str | None = None  # the scenario's folder (a user's model or rule is imported from there)
    agents: tuple[dict[str, Any], ...] = field(default_factory=tuple)  # an agent host's: each agent's configuration (the model's agent_configs)
    FIELDS: ClassVar[Mapping[str, Field]] = {
        "scenario": Table(NAME_OF, TABLES, 1000),
        "hosts": Table(NAME, Seq(Int(0, ID_BOUND), AGENTS_BOUND), HOSTS_BOUND),
        "clock": Text(choices=CLOCK_NAMES),
        "token": Text(TOKEN_BOUND, what="a text"),
        "base_dir": Maybe(Text(PATH_BOUND, what="a folder's path")),
        "agents": Seq(Table(NAME_OF, AGENT_CONFIG, 10_000), AGENTS_BOUND),
    }

    def with_agents(self, agents: list[dict[str, Any]]) -> RoleConfig:
        return RoleConfig(self.scenario, self.hosts, self.clock, self.token, self.base_dir, tuple(agents))

    def parsed(self) -> Scenario:
        """The scenario, parsed without its semantic checks (the orchestrator made them)."""
        from etswarm.contracts.scenario import parse

        return parse(self.scenario, "<from orchestrator>", check=False, base_dir=self.base_dir)
