"""Fit per-follower given thresholds c_i so that mean inter-event intervals approach target values.

    python scripts/fit_thresholds.py scenarios/consensus_fixed.toml 44 24 80 17

A multiplicative fixed-point iteration on the in-process engine: c_i <- c_i (target_i / mean_i)^0.8.
It is how the shipped scenarios' c_i were chosen (docs/scenarios.md); it prints each iteration.
"""
from __future__ import annotations

import dataclasses
import sys

from etswarm.contracts.scenario import load
from etswarm.orchestrator.engines import inprocess
from etswarm.orchestrator.engines.collector import Collector
from etswarm.orchestrator.outputs.record import Recorder, build_results


def main(argv: list[str]) -> int:
    path, targets_ms = argv[0], [float(v) for v in argv[1:]]
    s = load(path)
    d = s.model.design(s)
    targets = dict(zip(s.followers, targets_ms, strict=True))
    trigger = s.params.trigger
    c = {i: trigger.estimate.c.get(i, 0.05) for i in s.followers}
    for it in range(12):
        spec = dataclasses.replace(trigger.estimate, threshold="given", c=dict(c))
        trial = s.replace(params=dataclasses.replace(s.params, trigger=dataclasses.replace(trigger, spec=spec)))
        rec = Recorder(trial)
        inprocess.run(trial, d, Collector(trial, rec))
        res = build_results(trial, d, rec, engine="inprocess", clock="virtual", run_id="fit", complete=True)
        mean = {i: 1000 * (res.mean_interval_s[str(i)] or 0.0) for i in s.followers}
        assert res.initial_error is not None and res.final_error is not None
        ratio = {i: res.initial_error[str(i)] / res.final_error[str(i)] for i in s.followers}
        print(it, {i: round(c[i], 5) for i in c}, {i: round(v, 1) for i, v in mean.items()},
              "reduction", {i: round(v, 1) for i, v in ratio.items()}, flush=True)
        c = {i: c[i] * (targets[i] / max(mean[i], 1.0)) ** 0.8 for i in c}
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
