"""Write the TOML subset scenarios use (tables, arrays of tables, lists, numbers, strings)."""
from __future__ import annotations

import re
from typing import Any

BARE = re.compile(r"[A-Za-z0-9_-]+")  # a TOML bare key: written without quotes


def _key(k: Any) -> str:
    text = str(k)
    return text if BARE.fullmatch(text) else _value(text)


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + " }"
    if isinstance(v, float):
        return repr(v)
    return str(v)


def _is_table_array(v: Any) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)


def dumps(data: dict[str, Any], header: str = "") -> str:
    lines = [f"# {line}" for line in header.splitlines()]

    def emit(prefix: str, table: dict[str, Any]) -> None:
        for k, v in table.items():
            if not isinstance(v, dict) and not (prefix == "" and _is_table_array(v)):
                lines.append(f"{_key(k)} = {_value(v)}")
        for k, v in table.items():
            name = f"{prefix}.{_key(k)}" if prefix else _key(k)
            if isinstance(v, dict):
                lines.append(f"\n[{name}]")
                emit(name, v)
            elif prefix == "" and _is_table_array(v):
                for item in v:
                    lines.append(f"\n[[{name}]]")
                    for ik, iv in item.items():
                        lines.append(f"{_key(ik)} = {_value(iv)}")

    emit("", data)
    return "\n".join(lines) + "\n"
