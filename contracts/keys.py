"""Every Zenoh key expression of a run, built here and nowhere else.

All keys of a run live under etswarm/<run id>/ so that two runs on one machine (or one hub) never mix;
the daemons', which live across runs, under etswarm-lab/ (`LabKeys`).
"""
from __future__ import annotations

import re
import secrets
from dataclasses import dataclass

PREFIX = "etswarm"
LAB_ROOT = "etswarm-lab"  # outside etswarm/<run id>/: daemons live across runs
_SAFE = re.compile(r"^[A-Za-z0-9_-]{1,64}$")


def new_run_id() -> str:
    return secrets.token_hex(6)


def check_name(kind: str, value: str) -> str:
    if not _SAFE.match(value):
        raise ValueError(f"{kind} {value!r}: expected 1-64 characters of letters, digits, '_' or '-'")
    return value


def process_of(key: object) -> tuple[str, str]:
    """(role, name) of a per-process key: config, alive and up keys end in <role>/<name>."""
    role, name = str(key).split("/")[-2:]
    return role, name


def under(root: str) -> str:
    """Every key below `root` (a run's root or the lab's), for access-control rules."""
    return f"{root}/**"


class LabKeys:
    """The daemons' keys (orchestrator/cluster/): one liveliness token and one queryable per daemon."""

    @staticmethod
    def daemon(name: str) -> str:
        """Liveliness token of a daemon: present while it runs."""
        return f"{LAB_ROOT}/daemons/{name}"

    @staticmethod
    def daemons() -> str:
        return f"{LAB_ROOT}/daemons/*"

    @staticmethod
    def daemons_all() -> str:
        """Every daemon's token and queryables (what an orchestrator's session may reach of the lab)."""
        return f"{LAB_ROOT}/daemons/**"

    @staticmethod
    def query(name: str, what: str) -> str:
        """The daemon's queryable: info (name, cores, slots), spawn and end (signed)."""
        return f"{LAB_ROOT}/daemons/{name}/{what}"

    @staticmethod
    def name_of(key: object) -> str:
        """The daemon a token or queryable key is of."""
        return str(key).split("/")[2]


@dataclass(frozen=True)
class Keys:
    run: str

    def __post_init__(self) -> None:
        check_name("run id", self.run)

    @property
    def root(self) -> str:
        return f"{PREFIX}/{self.run}"

    # -- control and plumbing -------------------------------------------------------------------
    def config(self, role: str, name: str) -> str:
        """Queryable: the configuration of one process (orchestrator -> process)."""
        return f"{self.root}/cfg/{role}/{name}"

    def config_all(self) -> str:
        return f"{self.root}/cfg/**"

    def alive(self, role: str, name: str) -> str:
        """Liveliness token of one process."""
        return f"{self.root}/alive/{role}/{name}"

    def alive_all(self) -> str:
        return f"{self.root}/alive/**"

    def up(self, role: str, name: str) -> str:
        """Liveliness token: this process's subscriptions are declared (it may still be waiting for others)."""
        return f"{self.root}/up/{role}/{name}"

    def up_all(self) -> str:
        return f"{self.root}/up/**"

    def control(self) -> str:
        """go / stop from the orchestrator to every process."""
        return f"{self.root}/ctl"

    def sense(self, host: str) -> str:
        """Plant -> agent host: x_i(t_k) of its agents and the leader states they are fed."""
        return f"{self.root}/sense/{host}"

    def sense_all(self) -> str:
        return f"{self.root}/sense/*"

    def actuate(self, host: str) -> str:
        """Agent host -> plant: u_i(t_k) of its agents."""
        return f"{self.root}/actuate/{host}"

    def actuate_all(self) -> str:
        return f"{self.root}/actuate/*"

    def round(self) -> str:
        """Plant -> netem barrier: route sample k, with how many broadcasts each host sent at k."""
        return f"{self.root}/round"

    def routed(self) -> str:
        """Netem -> every host and the plant barrier: how many deliveries each receiver gets at sample k."""
        return f"{self.root}/routed"

    def ahead(self, host: str) -> str:
        """Agent host -> netem (event clock): its agents' next event and the broadcasts they send there."""
        return f"{self.root}/ahead/{host}"

    def ahead_all(self) -> str:
        return f"{self.root}/ahead/*"

    def routed_to(self, host: str) -> str:
        """Netem -> one agent host (event clock): the round it broadcast or got deliveries in, or the end."""
        return f"{self.root}/routed/{host}"

    def routed_to_all(self) -> str:
        return f"{self.root}/routed/*"

    def advance(self) -> str:
        """Netem -> plant (event clock): the sample the run has got to."""
        return f"{self.root}/advance"

    def telemetry(self) -> str:
        """Plant -> orchestrator: true states at the recorded samples."""
        return f"{self.root}/telemetry"

    def report(self, role: str, name: str) -> str:
        """Every process -> orchestrator, once, at the end: its counters."""
        return f"{self.root}/report/{role}/{name}"

    def report_all(self) -> str:
        return f"{self.root}/report/**"

    # -- inter-agent messages -------------------------------------------------------------------
    def broadcasts(self, host: str) -> str:
        """Agent host -> network emulation: its agents' broadcasts of one sample (Broadcasts)."""
        return f"{self.root}/msg/{host}"

    def broadcast_all(self) -> str:
        return f"{self.root}/msg/*"

    def inbox(self, receiver: int) -> str:
        """Network emulation -> agent: one delivery on one link."""
        return f"{self.root}/inbox/{receiver}"

    def inbox_all(self) -> str:
        return f"{self.root}/inbox/*"
