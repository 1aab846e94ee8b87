"""The suite's processes keep their bytecode.

With PYTHONDONTWRITEBYTECODE set (this machine's environment sets it) no process caches what it
compiles, so each of the suite's thousands of processes (role processes, `etswarm` commands, pool
workers) compiles etswarm's sources again: about 0.1 s of CPU per process, measured on a role
process's imports (0.34-0.42 s of user time against 0.25-0.30 s with a cache). The suite caches the
bytecode outside the source tree instead (PYTHONPYCACHEPREFIX, one folder per user under the temporary
directory); a user's own PYTHONPYCACHEPREFIX is kept.
"""
from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

os.environ.pop("PYTHONDONTWRITEBYTECODE", None)
os.environ.setdefault("PYTHONPYCACHEPREFIX", str(Path(tempfile.gettempdir()) / f"etswarm-tests-pycache-{os.getuid()}"))
sys.dont_write_bytecode = False
sys.pycache_prefix = os.environ["PYTHONPYCACHEPREFIX"]
