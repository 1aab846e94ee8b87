"""The figures of chapter 3 for `etswarm report` (formation_stopgo's `figures` hook), as Figs. 3-3 to 3-5:
  formation_plane    paths in the plane with the obstacles and their collision disks delta_1, start (o)
                     and end (square) of every agent, and the formation graph drawn at the end (Fig. 3-3)
  pair_distances     d_ij(t) of every formation pair against its target |c_ij| (dashed, its colour), R_s and
                     R_s - delta_2 (Fig. 3-4), and the
                     smallest agent-agent and agent-obstacle distances against delta_1
  link_states        up (green) / down (red) of every formation link over time (Fig. 3-5), netem's process
  stop_go            what each agent did, from the run's own record: the samples where the plant saw
                     u_i = 0 (stopped in V_u, or at rest) in red
                     from the seed (netem/timeline.py, what netem ran)
  formation_error    the formation error, the sum over pairs of ||q_i - q_j - c_ij|| (the model's total_error, which
                     results.json's time_to_10pct_s is of), with its 10% line and that time
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from etswarm.models.formation.model import pairs_total
from etswarm.netem.timeline import link_states

if TYPE_CHECKING:
    from etswarm.contracts.scenario import Scenario


def draw(s: Scenario, fig: Any) -> None:
    p = s.params
    g = p.gains
    plt, col, data, t = fig.plt, fig.col, fig.data, fig.t
    if not data.size:
        return
    ids = [str(i) for i in s.followers]
    q = {i: data[:, [col[f"x_{i}_0"], col[f"x_{i}_1"]]] for i in ids}
    pairs = sorted({(min(a, b), max(a, b)) for a, b in p.offsets})
    obstacles = np.asarray(p.obstacles, dtype=float).reshape(-1, 2)

    f, ax = plt.subplots(figsize=(9.5, 5.2))
    angle = np.linspace(0.0, 2.0 * np.pi, 120)
    for k, (ox, oy) in enumerate(obstacles):
        ax.plot(ox, oy, "kx", markersize=8, label="obstacle" if k == 0 else None)
        ax.plot(ox + g.delta_1 * np.cos(angle), oy + g.delta_1 * np.sin(angle), "k:", linewidth=0.8,
                label=f"collision disk delta_1 = {g.delta_1:g}" if k == 0 else None)
    for i in ids:
        ax.plot(q[i][:, 0], q[i][:, 1], color=fig.colour[i], linewidth=1.1, label=f"agent {i}")
        ax.plot(*q[i][0], "o", color=fig.colour[i], markersize=5)
        ax.plot(*q[i][-1], "s", color=fig.colour[i], markersize=6)
    for k, (a, b) in enumerate(pairs):
        qa, qb = q[str(a)][-1], q[str(b)][-1]
        ax.plot([qa[0], qb[0]], [qa[1], qb[1]], "k-", linewidth=0.7, alpha=0.6, label="formation pairs at the end" if k == 0 else None)
    ax.set(xlabel="q_x", ylabel="q_y", title=f"{fig.title}: paths (o start, square end)", aspect="equal")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    fig.save(f, "formation_plane")

    f, (top, low) = plt.subplots(2, 1, figsize=(fig.width, 6.4), sharex=True, gridspec_kw={"height_ratios": [3, 2]})
    for a, b in pairs:
        d = np.hypot(*(q[str(a)] - q[str(b)]).T)
        line, = top.plot(t, d, linewidth=1.0, label=f"d_{a}{b}")
        target = float(np.hypot(*p.offsets[a, b]))  # |c_ij|: the distance in the desired formation, as Fig. 3-4 compares
        top.axhline(target, color=line.get_color(), linestyle=(0, (2, 3)), linewidth=0.8,
                    label=f"|c_{a}{b}| = {target:.4g}")
    top.axhline(g.R_s, color="r", linewidth=1.0, label=f"R_s = {g.R_s:g}")
    top.axhline(g.R_s - g.delta_2, color="r", linestyle="--", linewidth=0.8, label=f"R_s - delta_2 = {g.R_s - g.delta_2:g}")
    top.set(ylabel="formation-pair distance", title=f"{fig.title}: distances")
    top.grid(True, alpha=0.3)
    top.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    n = len(ids)
    agent_min = np.min([np.hypot(*(q[ids[a]] - q[ids[b]]).T) for a in range(n) for b in range(a + 1, n)], axis=0) if n > 1 else None
    if agent_min is not None:
        low.plot(t, agent_min, "k-", linewidth=1.0, label="closest two agents")
    if obstacles.size:
        obstacle_min = np.min([np.hypot(*(q[i] - o).T) for i in ids for o in obstacles], axis=0)
        low.plot(t, obstacle_min, "b-", linewidth=1.0, label="closest agent and obstacle")
    low.axhline(g.delta_1, color="r", linestyle=":", linewidth=1.0, label=f"delta_1 = {g.delta_1:g}")
    low.set(xlabel="time (s)", ylabel="smallest distance")
    low.set_ylim(bottom=0.0)
    low.grid(True, alpha=0.3)
    low.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    fig.save(f, "pair_distances")

    states = link_states(s)
    f, ax = plt.subplots(figsize=(fig.width, 0.6 + 0.45 * max(1, len(states))))
    end = s.n_samples
    for row, (_pair, changes) in enumerate(sorted(states.items())):
        for k, (start, state) in enumerate(changes):
            stop = changes[k + 1][0] if k + 1 < len(changes) else end
            ax.broken_barh([(start * s.dt, (stop - start) * s.dt)], (row + 0.6, 0.8), color="tab:green" if state == "up" else "tab:red")
    ax.set_yticks([row + 1 for row in range(len(states))], [f"link {pair}" for pair in sorted(states)])
    ax.set(xlabel="time (s)", xlim=(0, fig.results["duration"]), title=f"{fig.title}: formation links up (green) / down (red)")
    ax.grid(True, axis="x", alpha=0.3)
    fig.save(f, "link_states")

    stopped = (fig.results.get("checks") or {}).get("stopped") or {}
    if stopped:  # what the agents did, from the run's own record: the plant saw u_i = 0 (3-9)
        f, ax = plt.subplots(figsize=(fig.width, 0.6 + 0.45 * max(1, len(stopped))))
        for row, (_agent, runs) in enumerate(sorted(stopped.items(), key=lambda kv: int(kv[0]))):
            ax.broken_barh([(0.0, fig.results["duration"])], (row + 0.6, 0.8), color="tab:green", alpha=0.35)
            ax.broken_barh([(a * s.dt, (b - a + 1) * s.dt) for a, b in runs], (row + 0.6, 0.8), color="tab:red")
        ax.set_yticks([row + 1 for row in range(len(stopped))], [f"agent {a}" for a in sorted(stopped, key=int)])
        ax.set(xlabel="time (s)", xlim=(0, fig.results["duration"]),
               title=f"{fig.title}: Stop-Go as run: moving (green) / stopped, u_i = 0 (red)")
        ax.grid(True, axis="x", alpha=0.3)
        fig.save(f, "stop_go")

    f, ax = plt.subplots(figsize=(fig.width, 4.0))
    total = pairs_total(data[:, [col[f"error_{i}"] for i in ids]])  # the model's total error: results.json's times to 10% / 1% are of it
    ax.plot(t, total, "k-", linewidth=1.2, label="sum over pairs of ||q_i - q_j - c_ij||")
    ax.axhline(0.1 * total[0], color="0.5", linestyle="--", linewidth=0.8, label="10% of the initial value")
    t10 = fig.results.get("time_to_10pct_s")
    if t10 is not None:
        ax.axvline(t10, color="0.5", linestyle=":", linewidth=0.8, label=f"within 10% from t = {t10:.3g} s (results.json)")
    ax.set(xlabel="time (s)", ylabel="formation error", title=f"{fig.title}: formation error")
    ax.set_ylim(bottom=0.0)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper right", fontsize=8, frameon=False)
    fig.save(f, "formation_error")
