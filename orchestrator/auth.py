"""Authentication of a local run: a secret per process, made for the run and gone with it.

Every process of a local run (orchestrator, plant, netem, each agent host) gets its own Zenoh user and
a random password; one dictionary of them all goes to every session, so that each listener (the hub,
and plant and netem on the direct path) refuses any session that does not present one of the run's
users (Zenoh's usrpwd authentication). The files live in `DIR/.auth/` (mode 0700, files 0600) while
the run lasts: the processes get the path of their own file (`--zenoh-config`), never the secret on a
command line. `monitor.json` there lets a tool of the same user watch the run (tests do).
"""
from __future__ import annotations

import json
import os
import secrets
import shutil
from dataclasses import dataclass
from pathlib import Path

MONITOR = ("monitor", "main")


@dataclass
class RunAuth:
    folder: Path

    @classmethod
    def create(cls, folder: Path, processes: list[tuple[str, str]]) -> RunAuth:
        if folder.exists():
            shutil.rmtree(folder)
        folder.mkdir(mode=0o700, parents=True)
        os.chmod(folder, 0o700)  # whatever the umask
        users = {key: (f"{key[0]}-{key[1]}", secrets.token_urlsafe(24)) for key in [("orchestrator", "main"), MONITOR, *processes]}
        dictionary = folder / "users.txt"
        _private(dictionary, "".join(f"{user}:{password}\n" for user, password in users.values()))
        for (role, name), (user, password) in users.items():
            conf = {"transport": {"auth": {"usrpwd": {"user": user, "password": password, "dictionary_file": str(dictionary)}}}}
            _private(folder / f"{role}-{name}.json", json.dumps(conf))
        return cls(folder)

    def file(self, role: str, name: str) -> str:
        return str(self.folder / f"{role}-{name}.json")

    def remove(self) -> None:
        shutil.rmtree(self.folder, ignore_errors=True)


def _private(path: Path, text: str) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w", encoding="utf-8") as fh:
        fh.write(text)
