"""Small scenario builders shared by the tests."""
from __future__ import annotations

import copy
import tomllib
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ROOT / "scenarios"


def raw(name: str = "consensus_fixed") -> dict[str, Any]:
    """The raw TOML dict of a shipped scenario, to modify in a test."""
    with open(SCENARIOS / f"{name}.toml", "rb") as fh:
        return tomllib.load(fh)


def small(duration: float = 2.0, **changes: Any) -> dict[str, Any]:
    """consensus_fixed shortened to `duration` seconds, with top-level changes applied."""
    data = copy.deepcopy(raw())
    data["duration"] = duration
    data.update(changes)
    return data


def to_toml(data: dict[str, Any]) -> str:
    """A minimal TOML writer for the shapes scenarios use (tables, arrays of tables, lists, numbers)."""
    lines: list[str] = []

    def value(v: Any) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        if isinstance(v, dict):
            return "{ " + ", ".join(f'"{k}" = {value(x)}' for k, x in v.items()) + " }"
        return repr(v)

    def emit(prefix: str, table: dict[str, Any]) -> None:
        simple = {k: v for k, v in table.items() if not isinstance(v, dict)
                  and not (isinstance(v, list) and v and all(isinstance(x, dict) for x in v) and prefix == "")}
        for k, v in simple.items():
            lines.append(f'"{k}" = {value(v)}')
        for k, v in table.items():
            if isinstance(v, dict):
                name = f"{prefix}.\"{k}\"" if prefix else f'"{k}"'
                lines.append(f"[{name}]")
                emit(name, v)
            elif prefix == "" and isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
                for item in v:
                    lines.append(f'[["{k}"]]')
                    for ik, iv in item.items():
                        lines.append(f'"{ik}" = {value(iv)}')

    emit("", data)
    return "\n".join(lines) + "\n"


def write(tmp_path: Path, data: dict[str, Any], name: str = "s.toml") -> Path:
    path = tmp_path / name
    path.write_text(to_toml(data), encoding="utf-8")
    return path
