"""Progress of a run (samples done, rate, ETA): a bar on a terminal; off one (a CI log, a pipe), one
line every LINE_EVERY_S seconds, so that a long run is not silent."""
from __future__ import annotations

import sys
import time
from typing import TextIO

LINE_EVERY_S = 10.0


class ProgressBar:
    def __init__(self, total: int, label: str, stream: TextIO | None = None, enabled: bool | None = None) -> None:
        self.total = max(1, total)
        self.label = label
        self.stream = stream or sys.stderr
        terminal = self.stream.isatty()
        self.enabled = terminal if enabled is None else enabled
        self.lines = enabled is None and not terminal  # off a terminal, unless told: periodic lines
        self.start = time.monotonic()
        self._last = 0.0
        self._line_at = self.start

    def __call__(self, done: int) -> None:
        if self.lines:
            now = time.monotonic()
            if now - self._line_at >= LINE_EVERY_S and done < self.total:
                self._line_at = now
                rate = done / max(now - self.start, 1e-9)
                eta = (self.total - done) / rate if rate > 0 else float("inf")
                self.stream.write(f"{self.label}: {done}/{self.total} samples, {rate:,.0f} samples/s, ETA {eta:.0f} s\n")
                self.stream.flush()
            return
        if not self.enabled:
            return
        now = time.monotonic()
        if now - self._last < 0.2 and done < self.total:
            return
        self._last = now
        rate = done / max(now - self.start, 1e-9)
        eta = (self.total - done) / rate if rate > 0 else 0.0
        filled = int(30 * done / self.total)
        self.stream.write(f"\r{self.label} [{'#' * filled}{'.' * (30 - filled)}] {done}/{self.total} "
                          f"{rate:,.0f} samples/s ETA {eta:4.1f}s ")
        self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()
