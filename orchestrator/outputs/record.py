"""What a run records and how it is written: results.json, trace.csv, events.csv (docs/results.md).

Both engines fill a Recorder with the same calls; files are written atomically (a temporary file in
the same folder, then os.replace), so a crash never leaves a truncated file behind.
"""
from __future__ import annotations

import json
import math
import os
import tempfile
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from etswarm.contracts.capabilities import TotalsItsError
from etswarm.contracts.errors import RunError
from etswarm.contracts.events import KIND_CODES, KIND_NAMES, EventLog
from etswarm.contracts.rows import Scalars, take_rows
from etswarm.contracts.scenario import Scenario
from etswarm.contracts.topology import AgentId
from etswarm.orchestrator.outputs.results import Results


class Trace:
    """The recorded samples, compact: one row of float64 per sample (the errors, then every agent's
    state), in chunks, instead of dicts of arrays (a quarter of the memory; bench/memory.py)."""

    CHUNK = 1024

    def __init__(self, agents: list[AgentId], state_size: int) -> None:
        self.agents = agents
        self.n = state_size
        self.error_ids: list[AgentId] | None = None  # the metric's, from the first sample
        self._error_tuple: tuple[AgentId, ...] = ()
        self.samples: list[int] = []
        self._chunks: list[np.ndarray] = []
        self._rows: np.ndarray | None = None  # rows(), until the next append

    def append(self, sample: int, errors: Mapping[AgentId, float], states: Mapping[AgentId, np.ndarray]) -> None:
        if self.error_ids is None:
            self.error_ids = list(errors)
            self._error_tuple = tuple(self.error_ids)
        at = len(self.samples) % self.CHUNK
        if at == 0:
            self._chunks.append(np.empty((self.CHUNK, len(self.error_ids) + len(self.agents) * self.n)))
        row = self._chunks[-1][at]
        e = len(self.error_ids)
        if isinstance(errors, Scalars) and (errors.ids is self._error_tuple or errors.ids == self._error_tuple):
            row[:e] = errors.values_array
            self._error_tuple = errors.ids  # the next sample's are likely the same tuple: compared by identity
        else:
            row[:e] = list(errors.values()) if list(errors) == self.error_ids else [errors[i] for i in self.error_ids]
        row[e:] = take_rows(states, self.agents).ravel()
        self.samples.append(sample)
        self._rows = None

    def __len__(self) -> int:
        return len(self.samples)

    def rows(self) -> np.ndarray:
        """Every recorded row, one array (samples x columns)."""
        if self._rows is None:
            self._rows = np.concatenate(self._chunks)[:len(self.samples)] if self._chunks else np.zeros((0, 0))
        return self._rows

    def row(self, index: int) -> tuple[int, dict[AgentId, float], dict[AgentId, np.ndarray]]:
        """(sample, errors, states) of one recorded sample (negative indices count from the end)."""
        index = range(len(self.samples))[index]
        values = self._chunks[index // self.CHUNK][index % self.CHUNK]
        ids = self.error_ids or []
        e = len(ids)
        return (self.samples[index], {i: float(values[k]) for k, i in enumerate(ids)},
                {a: values[e + k * self.n:e + (k + 1) * self.n].copy() for k, a in enumerate(self.agents)})

    def __iter__(self) -> Iterator[tuple[int, dict[AgentId, float], dict[AgentId, np.ndarray]]]:
        for index in range(len(self.samples)):
            yield self.row(index)

    def errors_of(self, agent: AgentId) -> np.ndarray:
        return self.rows()[:, (self.error_ids or []).index(agent)]

    def states_of(self, agent: AgentId) -> np.ndarray:
        e = len(self.error_ids or [])
        k = self.agents.index(agent)
        return self.rows()[:, e + k * self.n:e + (k + 1) * self.n]


@dataclass
class Recorder:
    scenario: Scenario
    events: EventLog = field(default_factory=EventLog)  # sample, sender, kind, seq: 13 bytes a broadcast
    trace: Trace = field(init=False)
    samples_done: int = 0
    listener: Any = None  # an object with sample() and broadcast() fed as the run goes (the live view)

    def __post_init__(self) -> None:
        self.trace = Trace([a.id for a in self.scenario.agents], self.scenario.state_size)

    def broadcast(self, sample: int, sender: AgentId, kind: str, seq: int) -> None:
        self.events.append(sample, sender, kind, seq)
        if self.listener is not None:
            self.listener.broadcast(sample, sender, kind, seq)

    def sample(self, sample: int, errors: Mapping[AgentId, float], states: Mapping[AgentId, np.ndarray]) -> None:
        """Record the true errors and states of a sample; raises Diverged (after recording it) when an
        error is no longer a finite number, in either engine at the same recorded sample."""
        self.trace.append(sample, errors, states)
        if self.listener is not None:
            self.listener.sample(sample, errors, states)
        if not (bool(np.isfinite(errors.values_array).all()) if isinstance(errors, Scalars) else all(map(math.isfinite, errors.values()))):
            lost = [i for i, e in errors.items() if not math.isfinite(e)]
            self.samples_done = sample
            raise Diverged(f"the run diverged: the error of follower{'s' if len(lost) > 1 else ''} "
                           f"{', '.join(map(str, lost))} left the floating-point range by sample {sample} "
                           f"(t = {sample * self.scenario.dt:g} s); the trace up to there is written")


class Diverged(RunError):
    """The true states overflowed: nothing after this sample would mean anything."""


def intervals(recorder: Recorder) -> tuple[dict[str, float | None], dict[str, float | None]]:
    """Mean and minimum time between consecutive broadcasts (of any kind but state samples, which are
    not events) of each follower."""
    dt = recorder.scenario.dt
    c = recorder.events.events_only().columns()
    order = np.lexsort((c["sample"], c["sender"]))  # by sender, then sample
    senders, samples = c["sender"][order], c["sample"][order].astype(np.int64)
    ids = np.array(recorder.scenario.followers, dtype=np.int64)
    starts, ends = np.searchsorted(senders, ids, side="left"), np.searchsorted(senders, ids, side="right")
    mean: dict[str, float | None] = {}
    low: dict[str, float | None] = {}
    for i, start, end in zip(recorder.scenario.followers, starts.tolist(), ends.tolist(), strict=True):
        ks = samples[start:end]
        gaps = np.diff(ks) * dt if len(ks) > 1 else np.array([])
        mean[str(i)] = float(gaps.mean()) if gaps.size else None
        low[str(i)] = float(gaps.min()) if gaps.size else None
    return mean, low


def build_results(s: Scenario, d: Any, rec: Recorder, *, engine: str, clock: str, run_id: str,
                  complete: bool, error: str | None = None, **engine_keys: Any) -> Results:
    """The Results of a run from its record; `engine_keys` are what the engine counted (messages, plumbing, ...)."""
    c = rec.events.columns()
    by_kind: dict[str, dict[str, int]] = {}
    size = 1 + max([*s.followers, int(c["sender"].max(initial=0))])
    for kind, codes in (("broadcast", [KIND_CODES["initial"], KIND_CODES["trigger"]]), ("switch", [KIND_CODES["switch"]]),
                        ("heartbeat", [KIND_CODES["heartbeat"]]), ("sample", [KIND_CODES["sample"]]), ("input", [KIND_CODES["input"]])):
        n = np.bincount(c["sender"][np.isin(c["kind"], codes)], minlength=size)
        by_kind[kind] = {str(i): int(n[i]) for i in s.followers}
    counts, switch_counts = by_kind["broadcast"], by_kind["switch"]
    mean, low = intervals(rec)
    first = rec.trace.row(0) if len(rec.trace) else None
    last = rec.trace.row(-1) if len(rec.trace) else None
    return Results(
        scenario=s.name, source=s.source, engine=engine, clock=clock, seed=s.seed, complete=complete, error=error,
        dt=s.dt, duration=s.duration, samples=rec.samples_done, samples_planned=s.n_samples, model=s.model.name,
        **_described(s, d),
        netem={"perfect": s.netem.perfect, "seed": s.netem.seed, "crashes": {str(i): k for i, k in s.netem.crashes.items()}},
        broadcasts=counts, switch_broadcasts=switch_counts, heartbeat_broadcasts=by_kind["heartbeat"],
        state_samples=by_kind["sample"] if any(by_kind["sample"].values()) else {},
        input_samples=by_kind["input"] if any(by_kind["input"].values()) else {},
        mean_interval_s=mean, min_interval_s=low,
        initial_error={str(i): v for i, v in first[1].items()} if first else None,
        final_error={str(i): v for i, v in last[1].items()} if last else None,
        final_error_time_s=last[0] * s.dt if last else None,
        time_to_10pct_s=time_to(s, rec.trace, 0.1), time_to_1pct_s=time_to(s, rec.trace, 0.01), total_error=_total(s, rec.trace),
        continuous_broadcasts=_samples_through(rec, c, complete),
        switches=[{"sample": w.sample, "t": w.sample * s.dt, "graph": w.graph} for w in s.topology.switches if w.sample < s.n_samples],
        run_id=run_id, source_path=_absolute(s.source), **engine_keys)


def _samples_through(rec: Recorder, events: dict[str, np.ndarray], complete: bool) -> int:
    """The samples a run got through, which continuous broadcast is counted over: all of them, or for a
    run that ended early the recorded ones and any after them its events show (the trace keeps every
    record_every-th sample; a role that failed at sample 16 has broadcast there)."""
    if complete or not len(events["sample"]):
        return rec.samples_done
    return max(rec.samples_done, int(events["sample"].max()) + 1)


def _absolute(source: str) -> str | None:
    path = Path(source)
    return str(path.resolve()) if path.is_file() else None


def error_series(s: Scenario, trace: Trace) -> tuple[np.ndarray, np.ndarray]:
    """The run's error at every recorded sample and the level it is measured against (its value at
    t = 0): the model's total (TotalsItsError), or else the largest follower error, against the largest
    initial one. The times to 10% and 1% of results.json, the summary, sweep rows and figures use it."""
    rows: np.ndarray = trace.rows()
    errors = rows[:, : len(trace.error_ids or ())]
    model = s.model
    series = (np.asarray(model.total_error(s, errors), dtype=float) if isinstance(model, TotalsItsError)
              else np.max(np.abs(errors), axis=1))
    return series, series[:1]


def time_to(s: Scenario, trace: Trace, fraction: float) -> float | None:
    """The recorded time from which the run's error (error_series) stays within `fraction` of its
    initial value (None: never, or nothing recorded)."""
    if len(trace) == 0 or not trace.error_ids:
        return None
    series, initial = error_series(s, trace)
    above = np.flatnonzero(~(series <= fraction * initial[0]))  # nan counts as above
    if above.size == 0:
        return 0.0
    if above[-1] == len(series) - 1:
        return None
    return float(trace.samples[above[-1] + 1] * s.dt)


def _total(s: Scenario, trace: Trace) -> dict[str, Any] | None:
    """The model's total error at the start and the end (TotalsItsError), for results.json."""
    if not isinstance(s.model, TotalsItsError) or len(trace) == 0 or not trace.error_ids:
        return None
    series, _ = error_series(s, trace)
    return {"name": s.model.total_error_name(s), "initial": float(series[0]), "final": float(series[-1])}


def _described(s: Scenario, d: Any) -> dict[str, Any]:
    """What the model says of its set-up: objective, trigger, threshold and design (null where it has none)."""
    out: dict[str, Any] = {"objective": "error", "trigger": None, "threshold": {"mode": None, "c": None}, "design": None}
    said = s.model.describe(s, d)
    out.update({key: said[key] for key in out if key in said})
    return out


def write_atomic(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_run(out: Path, results: Results, rec: Recorder, trace_form: str = "auto") -> None:
    """The trace (trace.csv, or trace.npz for a large one: orchestrator/outputs/tracefile.py) and events.csv
    first, results.json last: a results.json always has its files, and names the trace's."""
    from etswarm.orchestrator.outputs import tracefile

    s = rec.scenario
    trace = rec.trace
    names = tracefile.header(list(s.followers), [a.id for a in s.agents], s.state_size)
    form = tracefile.form_of(trace_form, len(trace), len(names))
    results.files["trace"] = tracefile.NAMES[form]
    error_ids = trace.error_ids or []
    e = len(error_ids)
    rows = trace.rows()
    errors = rows[:, [error_ids.index(i) for i in s.followers]] if len(trace) else np.zeros((0, len(s.followers)))
    states = rows[:, e:e + len(trace.agents) * trace.n] if len(trace) else np.zeros((0, len(trace.agents) * trace.n))
    t = np.array(trace.samples, dtype=np.int64) * s.dt
    if form == "npz":
        (out / "trace.csv").unlink(missing_ok=True)  # a folder run again: no trace of an earlier run beside this one
        tracefile.write_npz(out / "trace.npz", trace.samples, t, errors, states.reshape(len(trace), len(trace.agents), trace.n),
                            list(s.followers), list(trace.agents), names)
    else:
        (out / "trace.npz").unlink(missing_ok=True)
        write_atomic(out / "trace.csv", ",".join(names) + "\n" + "".join(tracefile.csv_lines(trace.samples, t, np.hstack([errors, states]))))
    write_atomic(out / "events.csv", "".join(_event_lines(rec.events, s.dt)))
    write_atomic(out / "results.json", json.dumps(finite(results.to_json()), indent=2, allow_nan=False) + "\n")


def _event_lines(events: EventLog, dt: float) -> Iterator[str]:
    """events.csv: sample, t, agent, kind, seq per broadcast, in the record's order."""
    yield "sample,t,agent,kind,seq\n"
    c = events.columns()
    if not len(c["sample"]):
        return
    kinds = np.array(KIND_NAMES, dtype=object)[c["kind"]].tolist()
    samples, at = np.unique(c["sample"], return_inverse=True)  # "sample,t," once per sample (a run has far fewer samples than events)
    r = float.__repr__
    starts = [f"{sample},{r(sample * dt)}," for sample in samples.tolist()]
    for start, sender, kind, seq in zip(map(starts.__getitem__, at.tolist()), c["sender"].tolist(), kinds, c["seq"].tolist(), strict=True):
        yield f"{start}{sender},{kind},{seq}\n"


def finite(value: Any) -> Any:
    """JSON has no inf or nan: they are written as null (a diverged run's last errors; docs/results.md)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite(v) for v in value]
    return value
