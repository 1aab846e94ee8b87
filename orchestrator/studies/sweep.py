"""Parameter sweeps: a grid over dotted scenario keys, one run per setting, one table of outcomes."""
from __future__ import annotations

import copy
import itertools
import math
import tomllib
from collections.abc import Sequence
from typing import Any

from etswarm.contracts.errors import Problem, ScenarioError
from etswarm.orchestrator.outputs.results import Results


def parse_set(text: str) -> tuple[str, list[Any]]:
    """'netem.loss=0,0.1,0.3' -> ('netem.loss', [0, 0.1, 0.3]); values read as TOML scalars."""
    key, sep, values = text.partition("=")
    if not sep or not key.strip() or not values.strip():
        raise ScenarioError([Problem("--set", text, "KEY=V1,V2,... such as netem.loss=0,0.1,0.3")])
    out = []
    for value in values.split(","):
        value = value.strip()
        try:
            out.append(tomllib.loads(f"v = {value}")["v"])
        except tomllib.TOMLDecodeError:
            out.append(value)
    return key.strip(), out


def set_path(raw: dict[str, Any], key: str, value: Any) -> None:
    node = raw
    parts = key.split(".")
    for part in parts[:-1]:
        child = node.get(part)
        if child is None:
            child = node[part] = {}
        if not isinstance(child, dict):
            raise ScenarioError([Problem("--set", key, f"a path through tables; {part} is not a table")])
        node = child
    node[parts[-1]] = value


def unused_keys(sets: Sequence[tuple[str, list[Any]]], settings: Sequence[dict[str, Any]], agents: Sequence[str],
                raw: dict[str, Any] | None = None) -> list[tuple[str, str]]:
    """Swept keys of the trigger table whose values all give the agents the same configuration
    (`agents`: each combination's agent configurations as JSON, in `settings` order), each as
    (the --set, what wins over it and how to change it): another key overrides them (threshold =
    "certified" takes the certified c_i, a [trigger.agents] value wins over [trigger]'s), so the rows
    that differ only there would be one run repeated."""
    out = []
    for key, values in sets:
        if not key.startswith("trigger.") or len(values) < 2:
            continue
        groups: dict[str, set[str]] = {}  # the other keys' values -> the agents' configurations seen with them
        for setting, conf in zip(settings, agents, strict=True):
            groups.setdefault(repr(sorted((k, repr(v)) for k, v in setting.items() if k != key)), set()).add(conf)
        if all(len(confs) == 1 for confs in groups.values()):
            out.append((f"{key}={','.join(map(str, values))}", winner(raw or {}, key)))
    return out


def winner(raw: dict[str, Any], key: str) -> str:
    """What overrides trigger key `key` in the scenario, and how to make the sweep reach the agents."""
    table = raw.get("trigger")
    trigger: dict[str, Any] = table if isinstance(table, dict) else {}
    leaf = key.split(".")[-1]
    found = []
    if key == "trigger.c" and trigger.get("threshold") == "certified":
        found.append('trigger.threshold = "certified" wins (every agent takes its certified c_i of (4-20)): add '
                     "--set trigger.threshold=given to sweep the given c")
    listed = trigger.get("agents")
    agents: dict[str, Any] = listed if isinstance(listed, dict) else {}
    owners = sorted((str(i) for i, body in agents.items() if isinstance(body, dict) and leaf in body), key=lambda i: (len(i), i))
    if key.count(".") == 1 and owners:
        found.append(f"trigger.agents.{{{','.join(owners)}}}.{leaf} win over [trigger] {leaf}: sweep trigger.agents.<id>.{leaf}, "
                     "or remove those keys")
    return "; and ".join(found) or "another key of the scenario overrides it, or the model does not read it"


def grid(raw: dict[str, Any], sets: Sequence[tuple[str, list[Any]]]) -> list[tuple[dict[str, Any], dict[str, Any]]]:
    """Every combination: (the setting {key: value}, the modified raw scenario)."""
    keys = [k for k, _ in sets]
    out = []
    for values in itertools.product(*(v for _, v in sets)):
        data = copy.deepcopy(raw)
        setting = dict(zip(keys, values, strict=True))
        for k, v in setting.items():
            set_path(data, k, v)
        out.append((setting, data))
    return out


def outcome(results: Results, trace_rows: list[list[str]], header: list[str]) -> dict[str, Any]:
    cols = [k for k, name in enumerate(header) if name.startswith("error_")]
    norms = [math.sqrt(sum(float(r[c]) ** 2 for c in cols)) for r in trace_rows]
    links = results.messages.get("per_link", {})
    return {
        "complete": results.complete,
        "final_error_max": max(results.final_error.values()) if results.final_error else None,
        "final_error_norm": norms[-1] if norms else None,
        "initial_error_norm": norms[0] if norms else None,
        "time_to_10pct_s": results.time_to_10pct_s,  # the run's own (orchestrator/outputs/record.py error_series): one definition
        "time_to_1pct_s": results.time_to_1pct_s,
        "broadcasts": results.total_messages(),
        "heartbeats": sum(results.heartbeat_broadcasts.values()),
        "deliveries": sum(int(c.get("delivered", 0)) for c in links.values()),
        "dropped": sum(int(c.get("dropped", 0)) for c in links.values()),
        "as_run": as_run(results.threshold),
    }


def as_run(threshold: Any) -> str:
    """The threshold a run used, as its results.json says (the model's own `threshold` block): what the
    point really ran with, whatever the swept key was ("given c = 0.015, 0.02237, 0.0789, 0.02036";
    one value when every agent had it). "-" for a model without one."""
    if not isinstance(threshold, dict) or not threshold:
        return "-"
    parts = [str(threshold["mode"])] if isinstance(threshold.get("mode"), str) else []
    for key, value in threshold.items():
        if key == "mode":
            continue
        if isinstance(value, dict) and value:
            values = [f"{v:.4g}" if isinstance(v, float) else str(v) for v in value.values()]
            shown = values[0] if len(set(values)) == 1 else ", ".join(values[:6]) + (f", ... ({len(values)})" if len(values) > 6 else "")
            parts.append(f"{key} = {shown}")
        elif isinstance(value, (int, float, str)) and not isinstance(value, bool):
            parts.append(f"{key} = {value:.4g}" if isinstance(value, float) else f"{key} = {value}")
    return " ".join(parts) or "-"


def failed_outcome(error: str) -> dict[str, Any]:
    """The row of a point whose run raised (the others go on; the next start runs it again)."""
    return {"complete": False, "error": error, "final_error_max": None, "final_error_norm": None, "initial_error_norm": None,
            "time_to_10pct_s": None, "time_to_1pct_s": None, "broadcasts": None, "heartbeats": None, "deliveries": None,
            "dropped": None, "as_run": "-"}


def table(rows: list[tuple[dict[str, Any], dict[str, Any]]]) -> str:
    def t(v: float | None) -> str:
        return "not reached" if v is None else f"{v:.2f}"

    keys = list(rows[0][0]) if rows else []
    head = ("| " + " | ".join(keys) + " | final error (norm) | time to 10% s | time to 1% s | broadcasts | of which heartbeats | deliveries "
            "| dropped | threshold as run |")
    lines = [head, "|" + "---|" * (len(keys) + 8)]
    for setting, o in rows:
        if "error" in o:
            lines.append("| " + " | ".join(str(setting[k]) for k in keys) + f" | FAILED: {o['error'][:120]} | - | - | - | - | - | - | - |")
            continue
        err = "-" if o["final_error_norm"] is None else f"{o['final_error_norm']:.4g}"
        lines.append("| " + " | ".join(str(setting[k]) for k in keys)
                     + f" | {err}{'' if o['complete'] else ' (incomplete)'} | {t(o['time_to_10pct_s'])} | {t(o['time_to_1pct_s'])}"
                     f" | {o['broadcasts']} | {o['heartbeats']} | {o['deliveries']} | {o['dropped']} | {o.get('as_run', '-')} |")
    return "\n".join(lines)
