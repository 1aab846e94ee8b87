"""The one check every plant makes before a step: an input from every follower (pure)."""
from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

from etswarm.contracts.topology import AgentId


def require_inputs(followers: Iterable[AgentId], inputs: Mapping[AgentId, Any], sample: int) -> None:
    """ValueError naming the followers whose u_i(t_k) is missing at `sample`."""
    missing = set(followers) - inputs.keys()
    if missing:
        raise ValueError(f"plant at sample {sample}: no input from followers {sorted(missing)}")
