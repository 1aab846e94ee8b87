"""One error hierarchy; the CLI's one boundary (orchestrator/cli.py) maps it to exit codes (docs/cli.md).

Every exception class etswarm defines derives from EtswarmError and carries its exit code: bad input
(ScenarioError, PluginError) 2, a run that failed (RunError, Diverged, Stopped, Crashed, ...) 1, an
interrupted study run 130. The one exception outside it is orchestrator/signals.py's Interrupted (exit 130),
which like KeyboardInterrupt must not be an Exception (tests/test_structure.py holds this)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

EXIT_OK = 0
EXIT_FAILED = 1  # a run failed, or a regression was found
EXIT_BAD_INPUT = 2
EXIT_INTERRUPTED = 130


class EtswarmError(Exception):
    """Base of every error etswarm raises on purpose."""

    exit_code = EXIT_FAILED


@dataclass(frozen=True)
class Problem:
    """One thing wrong with an input: where, what was found, what is expected."""

    path: str
    value: Any
    expected: str

    def __str__(self) -> str:
        return f"{self.path}: {_show(self.value)} -- {self.expected}"


def _show(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 120 else text[:117] + "..."


class ScenarioError(EtswarmError, ValueError):
    """A scenario (or a command-line value) is invalid; carries every problem found."""

    exit_code = EXIT_BAD_INPUT

    def __init__(self, problems: list[Problem], source: str = "") -> None:
        """`problems` found in `source`; with none, `source` is the whole message ("FILE: not found")."""
        self.problems = list({str(p): p for p in reversed(problems)}.values())[::-1]  # each problem once, in the order found
        self.source = source
        head = f"{source}: " if source and self.problems else source
        super().__init__(head + "; ".join(str(p) for p in self.problems))

    def __reduce__(self) -> tuple[Any, ...]:
        """Pickled with its problems (a process pool or a Dask worker hands it back whole, not as the
        characters of its message)."""
        return (type(self), (self.problems, self.source))

    def lines(self) -> list[str]:
        if not self.problems:
            return [self.source]
        prefix = f"{self.source}: " if self.source else ""
        return [prefix + str(p) for p in self.problems]


class RunError(EtswarmError):
    """A run could not complete (a process died or hung, a timeout, ...)."""

    exit_code = EXIT_FAILED
