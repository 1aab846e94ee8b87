"""What the plant steps with on the event clock: per agent, the inputs its host computed ahead.

A host reports an agent's inputs u(since) .. u(since + n - 1) each time the agent moves (it broadcast
or got a delivery at `since`); a later report starts where the agent moved again, and replaces whatever
the earlier one said from there on (the agent was rewound to that sample). The plant reads the samples
in order and forgets what it has read. Pure: no I/O, no clock.
"""
from __future__ import annotations

from collections import deque

import numpy as np


class InputTape:
    def __init__(self, agent: int) -> None:
        self.agent = agent
        self._blocks: deque[tuple[int, np.ndarray]] = deque()  # (since, rows), in order, not overlapping

    def write(self, since: int, rows: np.ndarray) -> None:
        """u over [since, since + len(rows)); cuts what an earlier block said from `since` on."""
        blocks = self._blocks
        while blocks and blocks[-1][0] >= since:
            blocks.pop()
        if blocks:
            start, last = blocks[-1]
            blocks[-1] = (start, last[: since - start])
        blocks.append((since, rows))

    def read(self, sample: int) -> np.ndarray:
        """u(sample); samples are read in increasing order."""
        blocks = self._blocks
        while blocks and sample >= blocks[0][0] + len(blocks[0][1]):
            blocks.popleft()
        if not blocks or sample < blocks[0][0]:
            covered = f"{blocks[0][0]}..{blocks[0][0] + len(blocks[0][1]) - 1}" if blocks else "nothing"
            raise ValueError(f"agent {self.agent}: no input for sample {sample} (the reports cover {covered})")
        start, rows = blocks[0]
        return rows[sample - start]
