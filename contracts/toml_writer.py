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


def with_table_replaced(text: str, name: str, data: dict[str, Any], header: str = "") -> str | None:
    """`text` (a TOML file) with its table `name` and that table's sub-tables replaced by `data[name]`,
    written at the end: every other line, comments included, stays as the user wrote it. None when the
    file defines the table otherwise (inline, or by dotted keys) and the result would not read back as `data`."""
    import re
    import tomllib

    header_re = re.compile(r"^\s*\[\[?\s*([A-Za-z0-9_.\"' -]+?)\s*\]\]?\s*(#.*)?$")
    kept: list[str] = []
    pending: list[str] = []  # comments at the end of a replaced table: they may introduce the next table
    inside = False
    for line in text.splitlines():
        match = header_re.match(line)
        if match:
            table = match.group(1).replace('"', "").replace("'", "").replace(" ", "")
            now_inside = table == name or table.startswith(name + ".")
            if inside and not now_inside:
                kept += pending
            pending, inside = [], now_inside
        if not inside:
            kept.append(line)
        elif not line.strip() or line.lstrip().startswith("#"):
            pending.append(line)
        else:
            pending = []
    while kept and not kept[-1].strip():
        kept.pop()
    body = dumps({name: data[name]}).strip("\n")
    out = "".join(f"# {line}\n" for line in header.splitlines()) + "\n".join(kept) + "\n\n" + body + "\n"
    try:
        return out if tomllib.loads(out) == data else None
    except tomllib.TOMLDecodeError:
        return None
