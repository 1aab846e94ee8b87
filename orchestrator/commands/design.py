"""etswarm design FILE: a scenario's design, as the model's table (TabulatesDesign) or as JSON."""
from __future__ import annotations

import argparse
import json
from typing import Any

from etswarm.contracts.capabilities import TabulatesDesign
from etswarm.contracts.errors import EXIT_OK
from etswarm.contracts.scenario import Scenario, load


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("design", help="print the model's design of a scenario (chapters 4-5: P, K, k1..k3, beta, certified c_i)",
                       description="Design (or verify) the gains of a scenario and print the model's table of them, or JSON "
                                   "(chapters 4-5: P, K, the constants of 4.3.5, the certified c of (4-20) and the sampled "
                                   "loop's spectral radius).")
    p.add_argument("file", metavar="FILE", help="scenario TOML file")
    p.add_argument("--json", action="store_true", help="print the table as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    s = load(args.file)
    d = s.model.design(s)
    if d is None:
        print(f"{s.name}: model {s.model.name} brings no design")
    elif args.json:
        print(json.dumps(design_json(s, d), indent=2))
    elif isinstance(s.model, TabulatesDesign):
        print(s.model.design_table(s, d))
    else:  # a model without a table of its own: its design's JSON as lines of text
        print(f"design of {s.name} (model {s.model.name}; --json for JSON)")
        for key, value in design_json(s, d).items():
            if key != "scenario":
                print(f"  {key:<24} {_text(value)}")
    return EXIT_OK


def design_json(s: Scenario, d: Any) -> dict[str, object]:
    out: dict[str, object] = {"scenario": s.name, **d.to_json()}
    threshold = s.model.describe(s, d).get("threshold") or {}
    if threshold.get("mode") is not None:
        out["threshold"] = threshold
    return out


def _text(value: Any) -> str:
    """A JSON value on one line, numbers to 6 significant digits."""
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, list):
        return "[" + ", ".join(_text(v) for v in value) + "]"
    if isinstance(value, dict):
        return ", ".join(f"{k} = {_text(v)}" for k, v in value.items())
    return str(value)
