"""Authentication and least privilege for a local run: a secret per process, made for the run and gone with it.

Every process of a local run (orchestrator, plant, netem, each agent host) gets its own Zenoh user
"<role>-<name>" and a random password; one dictionary of them all goes to every session, so that each
listener (the hub, and plant and netem on the direct path) refuses any session that does not present
one of the run's users (Zenoh's usrpwd authentication). The listeners also carry Zenoh's access
control, per user: deny by default, everyone may subscribe and watch liveliness, and each user may
put only on the keys its role owns (`owned_keys`), declare only its own liveliness tokens and query
only its own configuration. Zenoh knows the user only on the listening end of a link (the opener
authenticates, the listener does not), so the rules go to the listeners only, and a listener that
also opens links (plant and netem connect to the hub, netem to the plant) tells who answered by the
Zenoh id each process is given here, random and as private as its password. The files live in `DIR/.auth/` (mode 0700, files
0600) while the run lasts: the processes get the path of their own file (`--zenoh-config`), never the
secret on a command line. `monitor-main.json` there lets a tool of the same user watch the run (tests
do); the monitor may read and may put nothing.
"""
from __future__ import annotations

import json
import os
import secrets
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from etswarm.contracts.keys import Keys

ORCHESTRATOR = ("orchestrator", "main")
MONITOR = ("monitor", "main")
OBSERVE = ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"]
FORWARD = ["put", "delete", "query", "reply", "declare_queryable", "liveliness_token", *OBSERVE]


def user_of(role: str, name: str) -> str:
    return f"{role}-{name}"


def owned_keys(keys: Keys, role: str, name: str, agents: list[int]) -> dict[str, list[str]]:
    """What one process may do besides watching: Zenoh ACL message -> the key expressions it may use."""
    own = {"liveliness_token": [keys.alive(role, name), keys.up(role, name)],
           "query": [keys.config(role, name)], "put": [keys.report(role, name)]}
    if role == "orchestrator":
        own.update(put=[keys.control()], query=[], declare_queryable=[keys.config_all()], reply=[keys.config_all()])
    elif role == "plant":
        own["put"] += [f"{keys.root}/sense/*", keys.round(), keys.telemetry()]
    elif role == "netem":
        own["put"] += [f"{keys.root}/inbox/*", keys.routed(), f"{keys.root}/routed/*", keys.advance()]
    elif role == "agent":
        own["put"] += [keys.actuate(name), keys.ahead(name), *(keys.broadcast(i) for i in agents)]  # (event clock: Inputs on actuate)
    elif role == "monitor":
        own = {}
    return {message: exprs for message, exprs in own.items() if exprs}


def access_control(keys: Keys, processes: dict[tuple[str, str], list[int]], zids: dict[tuple[str, str], str]) -> dict[str, Any]:
    """Zenoh's access_control block of a run's listeners: deny by default, `owned_keys` per user."""
    root = [f"{keys.root}/**"]
    rules: list[dict[str, Any]] = [
        {"id": "observe", "permission": "allow", "flows": ["ingress", "egress"], "messages": OBSERVE, "key_exprs": root},
        {"id": "forward", "permission": "allow", "flows": ["egress"], "messages": FORWARD, "key_exprs": root}]
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []
    for (role, name), agents in processes.items():
        user = user_of(role, name)
        subjects += [{"id": user, "usernames": [user]}, {"id": f"{user}@zid", "zids": [zids[role, name]]}]
        own = [{"id": f"{user}/{message}", "permission": "allow", "flows": ["ingress"], "messages": [message], "key_exprs": exprs}
               for message, exprs in owned_keys(keys, role, name, agents).items()]
        rules += own
        if own:
            policies.append({"rules": [rule["id"] for rule in own], "subjects": [user, f"{user}@zid"]})
    policies.append({"rules": ["observe", "forward"], "subjects": [s["id"] for s in subjects]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}


@dataclass
class RunAuth:
    folder: Path

    @classmethod
    def create(cls, folder: Path, keys: Keys, processes: dict[tuple[str, str], list[int]],
               listeners: set[tuple[str, str]]) -> RunAuth:
        """`processes`: (role, name) -> its agents, for every process started for the run; `listeners`:
        those whose sessions listen (they carry the access control)."""
        if folder.exists():
            shutil.rmtree(folder)
        folder.mkdir(mode=0o700, parents=True)
        os.chmod(folder, 0o700)  # whatever the umask
        everyone = {ORCHESTRATOR: [], MONITOR: [], **processes}
        users = {key: (user_of(*key), secrets.token_urlsafe(24)) for key in everyone}
        dictionary = folder / "users.txt"
        _private(dictionary, "".join(f"{user}:{password}\n" for user, password in users.values()))
        zids = {key: new_zid() for key in everyone}
        acl = access_control(keys, everyone, zids)
        for key, (user, password) in users.items():
            usrpwd = {"user": user, "password": password, "dictionary_file": str(dictionary)}
            conf: dict[str, Any] = {"id": zids[key], "transport": {"auth": {"usrpwd": usrpwd}}}
            if key in listeners or key == ORCHESTRATOR:
                conf["access_control"] = acl
            _private(folder / f"{key[0]}-{key[1]}.json", json.dumps(conf))
        return cls(folder)

    def file(self, role: str, name: str) -> str:
        return str(self.folder / f"{role}-{name}.json")

    def remove(self) -> None:
        shutil.rmtree(self.folder, ignore_errors=True)


def new_zid() -> str:
    """A random Zenoh id: 32 hex digits, the first not 0 (Zenoh refuses leading zeros)."""
    return secrets.choice("123456789abcdef") + secrets.token_hex(16)[1:]


def _private(path: Path, text: str) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w", encoding="utf-8") as fh:
        fh.write(text)
