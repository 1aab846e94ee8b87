"""The figures of chapter 2 for `etswarm report` (arm_switched's `figures` hook), as Figs. 2-1 to 2-7:
  arm_switching  the switching signal sigma(t) (Figs. 2-1, 2-2)
  arm_errors     tracking errors e1, e2 of both axes (Figs. 2-3, 2-4), switch times marked
  arm_torques    the torques applied on both axes (Figs. 2-5, 2-6): they jump at the switches
  arm_lyapunov   V of (2-33), log scale, with its jumps at the switches (Fig. 2-7)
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
    for name, values, label, unit, what in (("arm_errors", e, "e{j} = q_d{j} - q{j}", "e{j} (rad)", "tracking errors"),
                                            ("arm_torques", tau, "tau{j} applied", "tau{j} (N m)", "control inputs")):
        f, axes = plt.subplots(2, 1, figsize=(fig.width, 5.2), sharex=True)
        for j, ax in enumerate(axes):
            ax.plot(t, values[:, j], color=f"C{j}", linewidth=1.0, label=label.format(j=j + 1))
            mark(ax)
            ax.set(ylabel=unit.format(j=j + 1))
            ax.grid(True, alpha=0.3)
            ax.legend(loc="upper right", fontsize=8, frameon=False)
        axes[0].set_title(f"{fig.title}: {what}")
        axes[-1].set_xlabel("time (s)")
        fig.save(f, name)

    lyap = (fig.results.get("checks") or {}).get("lyapunov") or {}
    if lyap.get("t"):
        f, ax = plt.subplots(figsize=(fig.width, 4.0))
        ax.semilogy(lyap["t"], np.maximum(np.array(lyap["V"], dtype=float), 1e-16), "k-", linewidth=1.0, label="V_sigma of (2-33)")
        jumps = (fig.results.get("checks") or {}).get("jumps") or []
        if jumps:
            ax.plot([j["t"] for j in jumps], [max(j["after"], 1e-16) for j in jumps], "r.", markersize=4, label="V just after a switch")
        mark(ax)
        ax.set(xlabel="time (s)", ylabel="V", title=f"{fig.title}: Lyapunov function")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(loc="upper right", fontsize=8, frameon=False)
        fig.save(f, "arm_lyapunov")
