"""The figures of chapter 2 for `etswarm report` (arm_switched's `figures` hook), as Figs. 2-1 to 2-7:
  arm_switching  the switching signal sigma(t) (Figs. 2-1, 2-2)
  arm_errors     tracking errors e1, e2 of both axes (Figs. 2-3, 2-4), switch times marked, and each axis's
                 largest |e_j| of the run (the plant's, at every sample: the curve is the recorded samples)
  arm_torques    the torques applied on both axes (Figs. 2-5, 2-6): they jump at the switches; the peaks
                 marked as for the errors
  arm_lyapunov   V of (2-33), log scale, with its jumps at the switches (Fig. 2-7), and below it each
                 jump's ratio V_after / V_before on a linear axis against the bound mu (a jump of 0.6%
                 does not show on the log scale)
and, for `etswarm report DIR --compare OTHER` (the model's `compare`), the runs overlaid per axis, as
section 2.6 compares the two switching signals of Figs. 2-3 to 2-6:
  compare_errors   e_j of every run on the axis of joint j, with the run's switching period named
  compare_torques  tau_j likewise
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from etswarm.models.arm.control import desired

if TYPE_CHECKING:
    from etswarm.contracts.scenario import Scenario


def draw(s: Scenario, fig: Any) -> None:
    plt, col, data, t = fig.plt, fig.col, fig.data, fig.t
    if not data.size:
        return
    model = s.model
    sigma = model.signal(s)  # type: ignore[attr-defined]
    switches = sigma.switch_times(s.dt, s.n_samples)
    samples = np.round(t / s.dt).astype(int)

    def mark(ax: Any) -> None:
        for k, when in enumerate(switches):
            ax.axvline(when, color="0.6", linestyle=":", linewidth=0.6, label="switch" if k == 0 else None)

    f, ax = plt.subplots(figsize=(fig.width, 2.6))
    ax.step(t, [sigma(int(k)) + 1 for k in samples], where="post", color="k", linewidth=1.0)
    ax.set(xlabel="time (s)", ylabel="subsystem sigma(t)", yticks=[1, 2], title=f"{fig.title}: switching signal")
    ax.grid(True, alpha=0.3)
    fig.save(f, "arm_switching")

    qd = np.array([desired(float(x))[0] for x in t])
    e = qd - data[:, [col["x_1_0"], col["x_1_1"]]]
    tau = data[:, [col["x_2_0"], col["x_2_1"]]]
    checks = fig.results.get("checks") or {}
    peaks = checks.get("peaks") or {}
    for name, values, label, unit, what, peak_key, word in (
            ("arm_errors", e, "e{j} = q_d{j} - q{j}", "e{j} (rad)", "tracking errors", "error", "largest |e{j}|"),
            ("arm_torques", tau, "tau{j} applied", "tau{j} (N m)", "control inputs", "tau", "largest |tau{j}|")):
        f, axes = plt.subplots(2, 1, figsize=(fig.width, 5.2), sharex=True)
        for j, ax in enumerate(axes):
            ax.plot(t, values[:, j], color=f"C{j}", linewidth=1.0, label=label.format(j=j + 1))
            for peak in peaks.get(peak_key, []):
                if peak["axis"] == j + 1:  # the plant's, at every sample (the curve: the recorded ones)
                    ax.plot(peak["t"], peak["value"], "kv" if peak["value"] < 0 else "k^", markersize=5,
                            label=f"{word.format(j=j + 1)} {abs(peak['value']):.4g} at t = {peak['t']:.4g} s (every sample)")
            mark(ax)
            ax.set(ylabel=unit.format(j=j + 1))
            ax.grid(True, alpha=0.3)
            ax.legend(loc="upper right", fontsize=8, frameon=False)
        axes[0].set_title(f"{fig.title}: {what}")
        axes[-1].set_xlabel("time (s)")
        fig.save(f, name)

    lyap = checks.get("lyapunov") or {}
    if lyap.get("t"):
        jumps = checks.get("jumps") or []
        f, axes = plt.subplots(2 if jumps else 1, 1, figsize=(fig.width, 6.0 if jumps else 4.0), squeeze=False,
                               gridspec_kw={"height_ratios": [3, 2] if jumps else [1]})
        ax = axes[0][0]
        ax.semilogy(lyap["t"], np.maximum(np.array(lyap["V"], dtype=float), 1e-16), "k-", linewidth=1.0, label="V_sigma of (2-33)")
        if jumps:
            ax.plot([j["t"] for j in jumps], [max(j["after"], 1e-16) for j in jumps], "r.", markersize=4, label="V just after a switch")
        mark(ax)
        ax.set(ylabel="V", title=f"{fig.title}: Lyapunov function")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(loc="upper right", fontsize=8, frameon=False)
        if jumps:
            low = axes[1][0]
            ratio = [j["ratio"] for j in jumps]
            low.stem([j["t"] for j in jumps], ratio, bottom=1.0, basefmt="k-", linefmt="r-", markerfmt="r.")
            mu = (fig.results.get("design") or {}).get("mu_sharp")
            top = max(max(ratio), 1.0)
            if mu is not None and mu <= 2 * top:
                low.axhline(mu, color="r", linestyle="--", linewidth=0.8, label=f"bound mu = {mu:.3g}")
            low.set(ylabel="V after / V before", xlim=ax.get_xlim())
            low.set_title(f"the jumps: at most {max(ratio):.4g}x" + (f" (the bound mu = {mu:.3g})" if mu is not None else ""), fontsize=9)
            low.grid(True, alpha=0.3)
            if mu is not None and mu <= 2 * top:
                low.legend(loc="upper right", fontsize=8, frameon=False)
            ax.sharex(low)
            low.set_xlabel("time (s)")
        else:
            ax.set_xlabel("time (s)")
        fig.save(f, "arm_lyapunov")


def _signal_label(s: Scenario) -> str:
    sw = s.params.switching
    if sw.period is not None:
        return f"{s.name} (a switch every {sw.period:g} s)"
    return f"{s.name} (dwell {sw.min_dwell:g}-{sw.max_dwell:g} s)" if sw.min_dwell is not None else s.name


def overlay(runs: list[tuple[Scenario, Any]], fig: Any) -> None:
    """Each run's tracking errors and torques on the same axes, one pair of axes per joint."""
    plt = fig.plt
    for name, what, unit in (("errors", "tracking errors e_j = q_dj - q_j", "e{j} (rad)"), ("torques", "torques tau_j applied", "tau{j} (N m)")):
        f, axes = plt.subplots(2, 1, figsize=(fig.width, 5.2), sharex=True)
        for k, (s, run) in enumerate(runs):
            if not run.data.size:
                continue
            if name == "errors":
                qd = np.array([desired(float(x))[0] for x in run.t])
                values = qd - run.data[:, [run.col["x_1_0"], run.col["x_1_1"]]]
            else:
                values = run.data[:, [run.col["x_2_0"], run.col["x_2_1"]]]
            switches = s.model.signal(s).switch_times(s.dt, s.n_samples)  # type: ignore[attr-defined]
            for j, ax in enumerate(axes):
                ax.plot(run.t, values[:, j], color=f"C{k}", linewidth=1.0, alpha=0.85, label=_signal_label(s))
                for when in switches:  # each run's switches in its colour
                    ax.axvline(when, color=f"C{k}", linestyle=":", linewidth=0.6, alpha=0.6)
        for j, ax in enumerate(axes):
            ax.set(ylabel=unit.format(j=j + 1))
            ax.grid(True, alpha=0.3)
            ax.legend(loc="upper right", fontsize=8, frameon=False)
        axes[0].set_title(f"{what}: {' against '.join(s.name for s, _ in runs)}")
        axes[1].set(xlabel="time (s)")
        fig.save(f, name)
