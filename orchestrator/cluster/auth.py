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
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from etswarm.contracts.keys import Keys, under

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
        own["put"] += [keys.sense_all(), keys.round(), keys.telemetry()]
    elif role == "netem":
        own["put"] += [keys.inbox_all(), keys.routed(), keys.routed_to_all(), keys.advance()]
    elif role == "agent":
        own["put"] += [keys.actuate(name), keys.ahead(name), keys.broadcasts(name)]  # (event clock: Inputs on actuate)
    elif role == "monitor":
        own = {}
    return {message: exprs for message, exprs in own.items() if exprs}


@dataclass(frozen=True)
class Subject:
    """Who Zenoh's access control recognises on a link (`match`: usernames or zids) and what it may put."""

    id: str
    match: dict[str, list[str]]
    owned: dict[str, list[str]]


def process_subjects(keys: Keys, processes: dict[tuple[str, str], list[int]], zids: dict[tuple[str, str], str]) -> list[Subject]:
    """Each process by its user name and, for links it opens to another listener, by its Zenoh id."""
    out = []
    for (role, name), agents in processes.items():
        user, own = user_of(role, name), owned_keys(keys, role, name, agents)
        out.append(Subject(user, {"usernames": [user]}, own))
        if (role, name) in zids:
            out.append(Subject(f"{user}@zid", {"zids": [zids[role, name]]}, own))
    return out


def merged_owned(*owned: dict[str, list[str]]) -> dict[str, list[str]]:
    """Several `owned_keys` tables as one: each message's key expressions, each once, in order."""
    out: dict[str, list[str]] = {}
    for table in owned:
        for message, exprs in table.items():
            have = out.setdefault(message, [])
            have += [e for e in exprs if e not in have]
    return out


def union(keys: Keys, processes: dict[tuple[str, str], list[int]]) -> dict[str, list[str]]:
    """What a link that carries the messages of all `processes` may bring in: a router's link to
    another site (the processes behind it were checked one by one at their own first hop)."""
    return merged_owned(*(owned_keys(keys, role, name, agents) for (role, name), agents in processes.items()))


def any_agent(keys: Keys) -> dict[str, list[str]]:
    """What any agent host may bring in (a site router's link, whose hosts are not known when the hub opens)."""
    own = owned_keys(keys, "agent", "*", [])
    own["put"] = [*own["put"], keys.broadcast_all()]
    return own


def access_control(roots: list[str], subjects: list[Subject]) -> dict[str, Any]:
    """Zenoh's access_control block: deny by default; every subject may watch and be forwarded to
    under `roots`, and bring in only what its `owned` says."""
    keyed = [under(root) for root in roots]
    rules: list[dict[str, Any]] = [
        {"id": "observe", "permission": "allow", "flows": ["ingress", "egress"], "messages": OBSERVE, "key_exprs": keyed},
        {"id": "forward", "permission": "allow", "flows": ["egress"], "messages": FORWARD, "key_exprs": keyed}]
    policies: list[dict[str, Any]] = []
    for subject in subjects:
        own = [{"id": f"{subject.id}/{message}", "permission": "allow", "flows": ["ingress"], "messages": [message], "key_exprs": exprs}
               for message, exprs in subject.owned.items()]
        rules += own
        if own:
            policies.append({"rules": [rule["id"] for rule in own], "subjects": [subject.id]})
    policies.append({"rules": ["observe", "forward"], "subjects": [s.id for s in subjects]})
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            "subjects": [{"id": s.id, **s.match} for s in subjects], "policies": policies}


@dataclass
class RunAuth:
    folder: Path
    zid: str = ""  # the orchestrator's Zenoh id (a daemon's site router names its link to the hub by it)

    @classmethod
    def create(cls, folder: Path, keys: Keys, processes: dict[tuple[str, str], list[int]],
               listeners: set[tuple[str, str]], *, password: Callable[[str], str] | None = None,
               extra_users: dict[str, str] | None = None, extra_subjects: list[Subject] | None = None,
               roots: list[str] | None = None, merge: dict[str, Any] | None = None) -> RunAuth:
        """`processes`: (role, name) -> its agents, for every process started for the run; `listeners`:
        those whose sessions listen (they carry the access control). A run across daemons gives the
        lab's `password` (user -> password, the same on every machine), the users of the other sites'
        routers (`extra_users`: user -> password) with what their links may bring in
        (`extra_subjects`), the lab's keys in `roots`, and the user's TLS settings to `merge`."""
        private_folder(folder, fresh=True)
        everyone = {ORCHESTRATOR: [], MONITOR: [], **processes}
        make = password or (lambda _user: secrets.token_urlsafe(24))
        users = {key: (user_of(*key), make(user_of(*key))) for key in everyone}
        dictionary = folder / "users.txt"
        write_dictionary(dictionary, [*users.values(), *(extra_users or {}).items()])
        zids = {key: new_zid() for key in everyone}
        acl = access_control(roots or [keys.root], [*process_subjects(keys, everyone, zids), *(extra_subjects or [])])
        for key, (user, pw) in users.items():
            conf: dict[str, Any] = {"id": zids[key], **usrpwd(user, pw, dictionary)}
            if key in listeners or key == ORCHESTRATOR:
                conf["access_control"] = acl
            if key == ORCHESTRATOR and merge:
                conf = merged(merge, conf)
            write_private(folder / f"{key[0]}-{key[1]}.json", json.dumps(conf))
        return cls(folder, zids[ORCHESTRATOR])

    def file(self, role: str, name: str) -> str:
        return str(self.folder / f"{role}-{name}.json")

    def remove(self) -> None:
        shutil.rmtree(self.folder, ignore_errors=True)


def merged(base: dict[str, Any], ours: dict[str, Any]) -> dict[str, Any]:
    """`ours` over a user's Zenoh settings, table by table (a user's TLS beside the run's auth)."""
    out = dict(base)
    for key, value in ours.items():
        out[key] = merged(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out


def new_zid() -> str:
    """A random Zenoh id: 32 hex digits, the first not 0 (Zenoh refuses leading zeros)."""
    return secrets.choice("123456789abcdef") + secrets.token_hex(16)[1:]


def usrpwd(user: str, password: str, dictionary: Path | None = None) -> dict[str, Any]:
    """Zenoh settings that authenticate as `user`; with a dictionary, the listener's users too."""
    auth: dict[str, Any] = {"user": user, "password": password}
    if dictionary is not None:
        auth["dictionary_file"] = str(dictionary)
    return {"transport": {"auth": {"usrpwd": auth}}}


def private_folder(folder: Path, fresh: bool = False) -> None:
    """A folder only its owner may enter (whatever the umask); `fresh`: emptied first."""
    if fresh and folder.exists():
        shutil.rmtree(folder)
    folder.mkdir(mode=0o700, parents=True, exist_ok=True)
    os.chmod(folder, 0o700)


def write_private(path: Path, text: str) -> None:
    """A file only its owner may read, written whole."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w", encoding="utf-8") as fh:
        fh.write(text)
    os.chmod(path, 0o600)


def write_dictionary(path: Path, users: list[tuple[str, str]]) -> None:
    """Zenoh's usrpwd dictionary file: one user:password a line."""
    write_private(path, "".join(f"{user}:{pw}\n" for user, pw in users))
