"""The animated 2-D scene of a formation_stopgo recording (its `record` hook), in the recording's
2-D view beside the paths: at every recorded sample the agents (points), the formation links (green
up, red down, from netem's seeded up/down process) and, static, the obstacles with their collision
disks delta_1.
  /trajectory/scene/agents     Points2D
  /trajectory/scene/links      LineStrips2D, one strip per formation pair
  /trajectory/scene/obstacles  Points2D and /trajectory/scene/disks LineStrips2D (static)
"""
from __future__ import annotations

import bisect
from typing import TYPE_CHECKING, Any

import numpy as np
from etswarm.netem.timeline import link_states

if TYPE_CHECKING:
    from etswarm.contracts.scenario import Scenario

UP, DOWN = (40, 160, 40), (200, 40, 40)


def log_scene(s: Scenario, rec: Any, stream: Any) -> None:
    import rerun as rr

    p = s.params
    obstacles = np.asarray(p.obstacles, dtype=float).reshape(-1, 2)
    if obstacles.size:
        angle = np.linspace(0.0, 2.0 * np.pi, 60)
        stream.log("/trajectory/scene/obstacles", rr.Points2D(obstacles, radii=0.5, colors=[(0, 0, 0)]), static=True)
        stream.log("/trajectory/scene/disks", rr.LineStrips2D([o + p.gains.delta_1 * np.c_[np.cos(angle), np.sin(angle)]
                                                               for o in obstacles], colors=[(120, 120, 120)]), static=True)
    ids = list(s.followers)
    states = {i: rec.trace.states_of(i) for i in ids}
    changes = link_states(s)
    pairs = sorted({(min(a, b), max(a, b)) for a, b in p.offsets})
    starts = {pair: [k for k, _ in changes.get(f"{pair[0]}-{pair[1]}", [(0, "up")])] for pair in pairs}
    for row, sample in enumerate(rec.trace.samples):
        stream.set_time("sim_time", duration=sample * s.dt)
        q = np.array([states[i][row] for i in ids])
        stream.log("/trajectory/scene/agents", rr.Points2D(q, radii=0.6, labels=[str(i) for i in ids]))
        colours = []
        for pair in pairs:
            history = changes.get(f"{pair[0]}-{pair[1]}", [(0, "up")])
            state = history[bisect.bisect_right(starts[pair], sample) - 1][1]
            colours.append(UP if state == "up" else DOWN)
        strips = [np.array([states[a][row], states[b][row]]) for a, b in pairs]
        stream.log("/trajectory/scene/links", rr.LineStrips2D(strips, colors=colours))
