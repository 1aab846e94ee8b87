"""Finding a model or a trigger rule by the name a scenario gives it.

A name without a colon is one etswarm ships ("linear_consensus", "estimate"); "module:attribute" is
the user's own code, imported from the environment or, failing that, from the scenario's folder (added
at the end of sys.path, so that it can never stand in for an installed module). Whatever goes wrong
(no such module, no such attribute, an object that lacks the interface, an import that raises) is a
PluginError naming the scenario key, the import path and the fix, never a traceback.
"""
from __future__ import annotations

import importlib
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from etswarm.contracts.errors import EXIT_BAD_INPUT, EtswarmError


class PluginError(EtswarmError, ValueError):
    """A plug-in a scenario names (model, trigger rule) that cannot be found or loaded."""

    exit_code = EXIT_BAD_INPUT

    def __init__(self, key: str, name: str, why: str) -> None:
        super().__init__(f"{key}: {name!r} -- {why}")
        self.key, self.name, self.why = key, name, why

    def __reduce__(self) -> tuple[Any, ...]:
        return (type(self), (self.key, self.name, self.why))  # whole across a process pool or a Dask worker


_withheld: set[Path] = set()  # scenario folders whose code is not imported (etswarm validate without --trust-folder)


def search_in(folder: str | None, trust: bool = True) -> None:
    """Let plug-ins be imported from `folder` (a scenario's folder), after everything installed; with
    `trust` False none of its code is imported: a plug-in found there is refused, naming the file."""
    if not folder:
        return
    where = Path(folder).resolve()
    if not trust:
        _withheld.add(where)
        return
    _withheld.discard(where)
    if str(where) not in sys.path:
        sys.path.append(str(where))


def _withheld_file(module_name: str) -> Path | None:
    """The file of a withheld folder that `module_name` would be imported from (None: none would)."""
    import importlib.util

    top = module_name.split(".")[0]
    for folder in _withheld:
        for candidate in (folder / f"{top}.py", folder / top / "__init__.py", folder / top):
            if candidate.exists():
                try:
                    spec = importlib.util.find_spec(top)  # finds, imports nothing
                except (ImportError, ValueError):
                    spec = None
                origin = Path(spec.origin).resolve() if spec is not None and spec.origin else None
                if spec is None or (origin is not None and origin.is_relative_to(folder)):
                    return candidate
    return None


def load(key: str, name: str, builtins: dict[str, Callable[[], Any]], calls: tuple[str, ...]) -> Any:
    """The object `name` designates: a builtin, or `module:attribute` (a class is instantiated with no
    arguments). It must have every one of `calls`."""
    if not isinstance(name, str) or not name:
        raise PluginError(key, str(name), f"a name: one of {', '.join(sorted(builtins))}, or 'module:attribute' of your own code")
    if ":" not in name:
        if name not in builtins:
            from etswarm.contracts.fields import did_you_mean

            raise PluginError(key, name, f"{did_you_mean(name, builtins)}one of {', '.join(sorted(builtins))}, or 'module:attribute' of your own code")
        return builtins[name]()
    module_name, _, attribute = name.partition(":")
    if not module_name or not attribute or not all(part.isidentifier() for part in [*module_name.split("."), *attribute.split(".")]):
        raise PluginError(key, name, "'module:attribute' with Python identifiers, such as 'mypkg.flock:Model'")
    module = _import(key, name, module_name)
    obj: Any = module
    for part in attribute.split("."):
        if not hasattr(obj, part):
            raise PluginError(key, name, f"module {module_name} ({getattr(module, '__file__', '?')}) has no attribute {attribute!r}")
        obj = getattr(obj, part)
    if isinstance(obj, type):
        try:
            obj = obj()
        except Exception as exc:
            raise PluginError(key, name, f"{attribute}() with no arguments raised {type(exc).__name__}: {exc}") from None
    missing = [c for c in calls if not hasattr(obj, c)]
    if missing:
        raise PluginError(key, name, f"an object with {', '.join(calls)}; it has no {', '.join(missing)} (docs/models.md)")
    return obj


def _import(key: str, name: str, module_name: str) -> Any:
    withheld = _withheld_file(module_name)
    if withheld is not None:
        raise PluginError(key, name, f"code trusted before it runs: {module_name} would be imported from the scenario's folder "
                                     f"({withheld}), and validate runs no code from there unless given --trust-folder "
                                     "(etswarm run imports it)")
    try:
        return importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name is not None and (module_name + ".").startswith(exc.name + "."):
            raise PluginError(key, name, f"an importable module: {module_name} is neither installed nor in the scenario's folder "
                                         f"(pip install it, or put {module_name.split('.')[0]}.py beside the scenario)") from None
        raise PluginError(key, name, f"module {module_name} could not import {exc.name}: {exc}") from None
    except Exception as exc:
        raise PluginError(key, name, f"module {module_name} raised {type(exc).__name__} on import: {exc}") from None
