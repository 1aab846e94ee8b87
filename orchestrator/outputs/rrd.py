"""DIR/run.rrd: a Rerun recording of a run, with a default blueprint (rerun-sdk 0.41).

Recording id = run id; no wall-clock log time, so a virtual-clock file is deterministic. Dense
histories (errors, states, cumulative messages, the event raster) go in as columns (send_columns) on
the `sim_time` timeline; sparse things (topology switches, link state changes) are logged row by row.

Entities:
  /error/<id>                consensus (4-4) or containment (5-3) error of each follower (Scalars)
  /state/<id>                the components of x_i over time (Scalars, one series per component)
  /relative/<id>             with leaders: the components of x_i minus its reference (the leader's state, or
                             its containment target): what converges, where the absolute states of
                             A = [[1, 1], [0, 1]] grow like e^t; the blueprint shows these instead of /state
  /trajectory/<id>           the 2-D path of each follower relative to the leader (chapter 4) or to its
                             containment target -L_F^-1 L_L x_L (chapter 5), for n = 2 (LineStrips2D, static):
                             absolute states of A = [[1, 1], [0, 1]] grow like e^t and collapse onto a line
  /events/<id>               one point at the agent's index each time it broadcasts (SeriesPoints)
  /intervals/<id>            the inter-event interval tau_k at each broadcast after the first (SeriesPoints)
  /messages/cumulative       inter-agent broadcasts so far (Scalars)
                             (these three: a run of more than orchestrator/outputs/thinning.py MOST_POINTS
                             samples has them a point per bin of samples: the formation's 1.5 million
                             broadcasts took 63 MB of run.rrd, 4.2 MB so)
  /topology                  the follower graph and its leaders as it switches (GraphNodes, GraphEdges)
  /links/<i>-<j>             up / down / absent for every pair of possible neighbours (StateChange)
  /summary                   the per-agent summary (TextLog, static)
A model may add its own entities with an optional `record(s, rec, stream)` (formation_stopgo: the
animated scene under /trajectory/scene, models/formation/scene.py).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from etswarm.contracts.capabilities import HasReferences, NamesItsError, Records, StatesInPlane
from etswarm.contracts.scenario import Scenario
from etswarm.netem.timeline import link_states
from etswarm.orchestrator.outputs import thinning
from etswarm.orchestrator.outputs.record import Recorder
from etswarm.orchestrator.outputs.results import Results

TIMELINE = "sim_time"


SERIES_PER_ENTITY = 32  # followers above which errors, states, events and intervals are one entity each of many series
TAB10 = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189), (140, 86, 75), (227, 119, 194),
         (127, 127, 127), (188, 189, 34), (23, 190, 207)]  # matplotlib's tab10: the report's colours (outputs/figures.py)


def agent_colours(s: Scenario) -> dict[int, tuple[int, int, int]]:
    """One colour per agent, the report's: tab10 by the agent's place among all the run's agents (up to
    10 agents; beyond, Rerun picks, as the report spreads hues)."""
    ids = sorted(a.id for a in s.agents)
    return {i: TAB10[k] for k, i in enumerate(ids)} if len(ids) <= len(TAB10) else {}


def error_name(s: Scenario) -> str:
    """What the model calls its error ("consensus error", ...): its optional error_name(s), or "error"."""
    return str(s.model.error_name(s)) if isinstance(s.model, NamesItsError) else "error"


def reference_name(s: Scenario) -> str | None:
    """What a follower's state is shown relative to: the model's reference (HasReferences), else the
    leader when there is one, else None (the states as they are)."""
    if isinstance(s.model, HasReferences):
        return s.model.reference_name(s)
    return "the leader" if len(s.leaders) == 1 else None


def blueprint(s: Scenario) -> rrb.Blueprint:
    err = error_name(s)
    spatial = [rrb.Spatial2DView(origin="/trajectory", name="state trajectories")] if s.state_size == 2 else []
    reference = reference_name(s)
    states = (rrb.TimeSeriesView(origin="/relative", name=f"states relative to {reference}") if reference is not None
              else rrb.TimeSeriesView(origin="/state", name="states"))
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(rrb.TimeSeriesView(origin="/error", name=f"{err} per follower"), *spatial),
            rrb.Horizontal(rrb.TimeSeriesView(origin="/intervals", name="inter-event intervals (s)"),
                           rrb.TimeSeriesView(origin="/events", name="event raster (one row per agent)"),
                           rrb.GraphView(origin="/topology", name="topology")),
            rrb.Horizontal(rrb.TimeSeriesView(origin="/messages", name="cumulative inter-agent messages"),
                           rrb.StateTimelineView(origin="/links", name="link states"),
                           states),
        ),
        rrb.TimePanel(timeline=TIMELINE),
        collapse_panels=True,
    )


def _relative_paths(s: Scenario, rec: Recorder) -> dict[int, np.ndarray]:
    """Each follower's recorded states minus its reference: the model's (HasReferences), else the
    leader's when there is one leader; absolute otherwise."""
    paths = {i: rec.trace.states_of(i) for i in s.followers}
    if isinstance(s.model, HasReferences):
        refs = s.model.references(s, rec.trace.states_of)
        return {i: x - refs[i] for i, x in paths.items()}
    if len(s.leaders) == 1:
        x0 = rec.trace.states_of(s.leaders[0])
        return {i: x - x0 for i, x in paths.items()}
    return paths


def write_recording(path: Path, s: Scenario, rec: Recorder, results: Results, run_id: str) -> None:
    stream = rr.RecordingStream("etswarm", recording_id=run_id)
    stream.set_log_time_enabled(False)
    tmp = path.with_name(f".{path.name}.tmp")
    stream.save(str(tmp), default_blueprint=blueprint(s))
    dt = s.dt
    times = np.array(rec.trace.samples) * dt
    batched = len(s.followers) > SERIES_PER_ENTITY
    colour = agent_colours(s)
    if len(times):
        time_col = rr.TimeColumn(TIMELINE, duration=times)
        if batched:  # one entity of many series: a chunk each instead of one per agent (1024 agents: 2.6 s -> a few ms)
            errors = np.stack([rec.trace.errors_of(i) for i in s.followers], axis=1)
            stream.log("/error", rr.SeriesLines(names=[f"follower {i}" for i in s.followers]), static=True)
            stream.send_columns("/error", indexes=[time_col], columns=rr.Scalars.columns(scalars=errors))
            states = np.concatenate([rec.trace.states_of(a.id) for a in s.agents], axis=1)
            stream.log("/state", rr.SeriesLines(names=[f"x_{a.id}_{c + 1}" for a in s.agents for c in range(s.state_size)]), static=True)
            stream.send_columns("/state", indexes=[time_col], columns=rr.Scalars.columns(scalars=states))
        else:
            for i in s.followers:
                if i in colour:
                    stream.log(f"/error/{i}", rr.SeriesLines(colors=[colour[i]], names=[f"follower {i}"]), static=True)
                stream.send_columns(f"/error/{i}", indexes=[time_col],
                                    columns=rr.Scalars.columns(scalars=rec.trace.errors_of(i)))
            for a in s.agents:
                xs = rec.trace.states_of(a.id)
                stream.send_columns(f"/state/{a.id}", indexes=[time_col], columns=rr.Scalars.columns(scalars=xs))
        paths = _relative_paths(s, rec)
        if reference_name(s) is not None:
            if batched:
                relative = np.concatenate([paths[i] for i in s.followers], axis=1)
                stream.log("/relative", rr.SeriesLines(names=[f"x_{i}_{c + 1} - ref" for i in s.followers for c in range(s.state_size)]),
                           static=True)
                stream.send_columns("/relative", indexes=[time_col], columns=rr.Scalars.columns(scalars=relative))
            else:
                for i in s.followers:
                    colours = [colour[i]] * s.state_size if i in colour else None
                    stream.log(f"/relative/{i}", rr.SeriesLines(colors=colours, names=[f"x_{i}_{c + 1} - ref" for c in range(s.state_size)]),
                               static=True)
                    stream.send_columns(f"/relative/{i}", indexes=[time_col], columns=rr.Scalars.columns(scalars=paths[i]))
        if s.state_size == 2 and not (isinstance(s.model, StatesInPlane) and not s.model.paths_in_plane):  # a model whose states are no points says so
            if batched:
                stream.log("/trajectory", rr.LineStrips2D(list(paths.values()), labels=[f"follower {i}" for i in paths]), static=True)
            else:
                for i, path_i in paths.items():
                    stream.log(f"/trajectory/{i}", rr.LineStrips2D([path_i], labels=[f"follower {i}"],
                                                                   colors=[colour[i]] if i in colour else None), static=True)
    events = rec.events.events_only().sorted().columns()  # state samples are no events (results.json counts them)
    width = thinning.bin_width(s.n_samples)  # more samples than thinning.MOST_POINTS: event series a point per bin
    if len(events["sample"]):
        cum_k, cum_n = thinning.cumulative(events["sample"], width)
        stream.send_columns("/messages/cumulative", indexes=[rr.TimeColumn(TIMELINE, duration=cum_k * dt)],
                            columns=rr.Scalars.columns(scalars=cum_n))
    if len(events["sample"]) and batched:  # the raster and the intervals as one entity each
        keep = thinning.raster(events["sender"], events["sample"], width)
        row_of = {i: row for row, i in enumerate(s.followers, start=1)}
        rows = np.array([row_of.get(int(i), 0) for i in events["sender"][keep]], dtype=float)
        stream.log("/events", rr.SeriesPoints(names=["agent (row)"], marker_sizes=[1.5]), static=True)
        stream.send_columns("/events", indexes=[rr.TimeColumn(TIMELINE, duration=events["sample"][keep] * dt)],
                            columns=rr.Scalars.columns(scalars=rows))
        order = np.lexsort((events["sample"], events["sender"]))
        senders, ks = events["sender"][order], events["sample"][order]
        later = np.r_[False, senders[1:] == senders[:-1]]  # a broadcast after the same sender's previous one
        if later.any():
            gaps = (ks[1:] - ks[:-1])[later[1:]]
            kept = thinning.intervals(senders[later], ks[later], gaps, width)
            at, gaps = ks[later][kept] * dt, gaps[kept] * dt
            by_time = np.argsort(at, kind="stable")
            stream.log("/intervals", rr.SeriesPoints(names=["inter-event interval"], marker_sizes=[1.5]), static=True)
            stream.send_columns("/intervals", indexes=[rr.TimeColumn(TIMELINE, duration=at[by_time])],
                                columns=rr.Scalars.columns(scalars=gaps[by_time].astype(float)))
    elif len(events["sample"]):
        for row, i in enumerate(s.followers, start=1):
            ks = events["sample"][events["sender"] == i]
            colours = [colour[i]] if i in colour else None
            stream.log(f"/events/{i}", rr.SeriesPoints(colors=colours, names=[f"agent {i}"], marker_sizes=[2.0]), static=True)
            if ks.size:
                shown = ks[thinning.raster(np.zeros_like(ks), ks, width)]
                stream.send_columns(f"/events/{i}", indexes=[rr.TimeColumn(TIMELINE, duration=shown * dt)],
                                    columns=rr.Scalars.columns(scalars=np.full(shown.size, float(row))))
            if ks.size > 1:
                gaps = np.diff(ks)
                kept = thinning.intervals(np.zeros(len(gaps), dtype=ks.dtype), ks[1:], gaps, width)
                stream.log(f"/intervals/{i}", rr.SeriesPoints(colors=colours, names=[f"agent {i}"], marker_sizes=[1.5]), static=True)
                stream.send_columns(f"/intervals/{i}", indexes=[rr.TimeColumn(TIMELINE, duration=ks[1:][kept] * dt)],
                                    columns=rr.Scalars.columns(scalars=gaps[kept] * dt))
    nodes = [str(a.id) for a in s.agents]
    labels = [f"{'L' if a.role == 'leader' else 'F'}{a.id}" for a in s.agents]
    for switch in s.topology.switches:
        if switch.sample >= s.n_samples:
            continue
        stream.set_time(TIMELINE, duration=switch.sample * dt)
        g = s.graphs[switch.graph]
        stream.log("/topology", rr.GraphNodes(nodes, labels=labels))
        stream.log("/topology", rr.GraphEdges([(str(i), str(j)) for i, j in sorted(g.edges)]
                                              + [(str(a), str(b)) for a, b in sorted(g.arcs)]
                                              + [(str(a), str(b)) for a, b in sorted(g.leader_edges)], graph_type="directed"))
    for pair, changes in link_states(s).items():
        for k, state in changes:
            stream.set_time(TIMELINE, duration=k * dt)
            stream.log(f"/links/{pair}", rr.StateChange(state=state))
    if isinstance(s.model, Records):  # the model's own entities (formation_stopgo: the animated scene)
        s.model.record(s, rec, stream)
    from etswarm.orchestrator.outputs.summary import summary

    stream.log("/summary", rr.TextLog(summary(results, timing=False)), static=True)
    stream.disconnect()
    tmp.replace(path)
