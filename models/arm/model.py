"""The model of chapter 2: the switched two-link arm under robust output feedback (2-1)-(2-53), as a
networked loop. Two agents, both followers, on one graph with the edge [1, 2]:
- agent 1, the arm's node: its x0 is q(0); it publishes q over the link 1->2 (the sensing messages) and
  applies the torque that reaches it over 2->1 (the actuation messages), holding the last one;
- agent 2, the controller (models/arm/control.py): its x0 is the torque the arm holds before the first
  command arrives; it runs the filter (2-16) and the law (2-13) with theta_hat of the active subsystem.
netem carries both directions, so loss, delay and jitter apply to sensing and actuation
([netem.links."1->2"], [netem.links."2->1"]). The plant (models/arm/plant.py ArmPlant) switches between
theta_1 and theta_2 with the switching signal and checks at every sample the tracking error and the
Lyapunov function (2-33).

Its tables:
  [arm]        qdot0 (q'(0)), substeps (RK4 steps per sample), transient (seconds before the ultimate
               bound is measured), disturbance = { amplitude, frequency } (tau_d, off by default)
  [controller] a (>= 1), k (> 0, constant), p0 (optional; default k e(0), so y(0) = 0), kn = [k_n1..k_n4]
  [switching]  signal = "periodic" (period, first) or "random" (min_dwell, max_dwell, seed, first);
               require_dwell (refuse a dwell below tau* of (2-48) instead of warning)
  [sensing]    threshold (publish q only when it moved by more than this, in rad, max norm; 0: every
               sample), heartbeat (samples)
"""
from __future__ import annotations

import bisect
import math
import random
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from etswarm.contracts import fields as f
from etswarm.contracts.errors import Problem
from etswarm.contracts.topology import AgentId, Graph
from etswarm.models.arm.control import ARM, CONTROLLER, ArmNode, ControllerAgent, FilterState, Gains, desired
from etswarm.models.arm.plant import THETA_1, THETA_1_HAT, THETA_2, THETA_2_HAT, ArmPlant, ArmReplica, ControllerSeat

if TYPE_CHECKING:
    from etswarm.contracts.scenario import Scenario
    from etswarm.models.arm.design import ArmDesign

THETAS = (THETA_1, THETA_2)
ESTIMATES = (THETA_1_HAT, THETA_2_HAT)


@dataclass(frozen=True)
class Switching:
    signal: str
    period: float | None
    min_dwell: float | None
    max_dwell: float | None
    seed: int
    first: int  # 1 or 2
    require_dwell: bool


@dataclass(frozen=True)
class ArmParams:
    qdot0: np.ndarray
    substeps: int
    transient: float
    gains: Gains
    p0: np.ndarray | None
    kn: tuple[float, float, float, float]
    switching: Switching
    threshold: float
    heartbeat: int
    disturbance: tuple[np.ndarray, float] | None = None  # tau_d = amplitude * sin(frequency t), bounded (2-7)


class SwitchingSignal:
    """sigma(sample) -> 0 or 1 (subsystem 1 or 2), pure in the scenario."""

    def __init__(self, sw: Switching, dt: float, n_samples: int) -> None:
        self.starts: list[int] = [0]
        if sw.signal == "periodic":
            step = round((sw.period or 0) / dt)
            self.starts = list(range(0, n_samples + 1, step))
        else:
            rng = random.Random(f"{sw.seed}:switching")
            lo, hi = round((sw.min_dwell or 0) / dt), round((sw.max_dwell or 0) / dt)
            k = 0
            while k <= n_samples:
                k += rng.randint(lo, hi)
                self.starts.append(k)
        self.first = sw.first - 1

    def __call__(self, sample: int) -> int:
        return (self.first + bisect.bisect_right(self.starts, sample) - 1) % 2

    def switch_times(self, dt: float, n_samples: int) -> list[float]:
        """The switches that act: at a sample the run steps from (one at the last state, t = n dt, would not)."""
        return [k * dt for k in self.starts[1:] if k < n_samples]


class ArmSwitched:
    name = "arm_switched"
    tables = ("arm", "controller", "switching", "sensing")
    needs_leader = False
    paths_in_plane = False  # q and tau are no points in a plane: the generic 2-D paths are left out

    def record(self, s: Scenario, rec: Any, stream: Any) -> None:
        """The arm drawn as a two-link linkage over time (links of unit length: the text gives none),
        with the desired pose q_d beside it, under /trajectory/arm."""
        import rerun as rr

        q = rec.trace.states_of(ARM)
        for row, sample in enumerate(rec.trace.samples):
            t = sample * s.dt
            stream.set_time("sim_time", duration=t)
            stream.log("/trajectory/arm/actual", rr.LineStrips2D([_linkage(q[row])], colors=[(30, 90, 200)], radii=0.03))
            stream.log("/trajectory/arm/desired", rr.LineStrips2D([_linkage(desired(t)[0])], colors=[(160, 160, 160)], radii=0.015))

    def parse(self, raw: dict[str, Any], followers: tuple[AgentId, ...], out: list[Problem]) -> ArmParams | None:
        before = len(out)
        arm = f.table(raw, "arm", "", out, required=False) or {}
        f.check_keys(arm, "arm", {"qdot0", "substeps", "transient", "disturbance"}, set(), out)
        disturbance = _disturbance(arm.get("disturbance"), out)
        qdot0 = f.vector(arm["qdot0"], "arm.qdot0", out, length=2, name="q'(0)") if "qdot0" in arm else np.zeros(2)
        substeps = f.integer(arm, "substeps", "arm", out, default=4, minimum=1)
        if substeps is not None and substeps > MAX_SUBSTEPS:
            out.append(Problem("arm.substeps", substeps, f"at most {MAX_SUBSTEPS:,} RK4 steps a sample (more costs minutes a simulated second "
                                                         "and changes nothing a 4th-order step at dt / 4 does not resolve)"))
            substeps = None
        transient = f.number(arm, "transient", "arm", out, default=10.0, check=lambda v: v >= 0, expected="a time >= 0 in seconds")
        ctl = f.table(raw, "controller", "", out, required=True) or {}
        f.check_keys(ctl, "controller", {"a", "k", "p0", "kn"}, {"a", "k"}, out)
        a = f.number(ctl, "a", "controller", out, check=lambda v: v >= 1, expected="a number >= 1 (the bound (2-25) assumes a >= 1)")
        k = f.number(ctl, "k", "controller", out, check=lambda v: v > 0, expected="a positive gain")
        p0 = f.vector(ctl["p0"], "controller.p0", out, length=2, name="p(0)") if "p0" in ctl else None
        kn_raw = ctl.get("kn", [2.0, 2.0, 2.0, 3.0])
        kn = None
        if not isinstance(kn_raw, list) or len(kn_raw) != 4 or not all(f.is_number(v) and v > 0 for v in kn_raw):
            out.append(Problem("controller.kn", kn_raw, "[k_n1, k_n2, k_n3, k_n4], four positive gains of (2-18)"))
        else:
            kn = tuple(float(v) for v in kn_raw)
            eps = sum(1.0 / (4.0 * v) for v in kn[:3])
            if not eps < 0.5:
                out.append(Problem("controller.kn", kn_raw, f"epsilon = 1/(4 k_n1) + 1/(4 k_n2) + 1/(4 k_n3) < 1/2 (2-19), (2-20); it is {eps:.6g}"))
            elif not kn[3] > 1.0 / (4.0 * (0.5 - eps)):
                out.append(Problem("controller.kn", kn_raw, f"k_n4 > 1 / (4 (1/2 - epsilon)) = {1.0 / (4.0 * (0.5 - eps)):.6g} (2-19)"))
        sw = _switching(f.table(raw, "switching", "", out, required=True) or {}, out)
        sensing = f.table(raw, "sensing", "", out, required=False) or {}
        f.check_keys(sensing, "sensing", {"threshold", "heartbeat"}, set(), out)
        threshold = f.number(sensing, "threshold", "sensing", out, default=0.0, check=lambda v: v >= 0,
                             expected="an angle >= 0 in rad (0: publish q at every sample)")
        heartbeat = f.integer(sensing, "heartbeat", "sensing", out, default=0, minimum=0)
        if len(out) > before or any(v is None for v in (qdot0, substeps, transient, a, k, threshold, heartbeat, kn, sw)):
            return None
        return ArmParams(np.asarray(qdot0), int(substeps), float(transient), Gains(float(a), float(k)),  # type: ignore[arg-type]
                         None if p0 is None else np.asarray(p0), kn, sw, float(threshold), int(heartbeat),  # type: ignore[arg-type]
                         disturbance)

    def state_size(self, params: Any) -> int:
        return 2

    def problems(self, s: Scenario) -> list[Problem]:
        p: ArmParams = s.params
        out: list[Problem] = []
        if sorted(s.followers) != [ARM, CONTROLLER] or s.leaders:
            out.append(Problem("agents", [a.id for a in s.agents], "two agents, no leader: 1 (the arm's node, x0 = q(0)) and 2 (the controller, "
                               "x0 = the torque held before the first command)"))
            return out
        if len(s.graphs) != 1 or {tuple(sorted(e)) for e in next(iter(s.graphs.values())).edges} != {(1, 2)}:
            out.append(Problem("graphs", sorted(s.graphs), "one graph with the single edge [1, 2] (sensing 1->2, actuation 2->1)"))
        sw = p.switching
        for key in ("period", "min_dwell", "max_dwell"):
            v = getattr(sw, key)
            if v is not None and (not v / s.dt < 2**53 or round(v / s.dt) < 1 or abs(round(v / s.dt) * s.dt - v) > 1e-9 * max(1.0, v)):
                out.append(Problem(f"switching.{key}", v, f"a whole, positive number of samples of dt = {s.dt:g}"))

        slope = filter_slope(p.gains.a, p.gains.k)
        if s.dt * slope >= RK4_REAL_LIMIT:
            out.append(Problem("dt", s.dt, f"a sampling period below {RK4_REAL_LIMIT} / {slope:.4g} = {RK4_REAL_LIMIT / slope:.4g} s: the "
                               f"controller's filter (2-16) is stepped by RK4 once a sample, and its rate falls as steeply as "
                               f"-{slope:.4g} /s inside D (a = {p.gains.a:g}, k = {p.gains.k:g}); at this dt its step diverges"))
        e0 = desired(0.0)[0] - s.initial_states()[ARM]
        if p.p0 is not None:
            y0 = p.p0 - p.gains.k * e0
            bound = p.gains.a / math.sqrt(2)
            if not np.all(np.abs(y0) < bound):
                out.append(Problem("controller.p0", p.p0.tolist(), f"-a/sqrt(n) + k e_j(0) < p_j(0) < a/sqrt(n) + k e_j(0) (2-17): "
                                   f"|p_j(0) - k e_j(0)| < {bound:.6g}; it is {np.abs(y0).round(6).tolist()}"))
        if not out and sw.require_dwell:
            d = self.design(s)
            if d.dwell is not None and d.dwell < d.tau_star_sharp:
                out.append(Problem("switching", d.dwell, f"a dwell of at least tau* = ln(mu) / (beta_0 - beta*) = {d.tau_star_sharp:.4g} s "
                                   f"(2-48) with the sharp mu = {d.mu_sharp:.4g} (require_dwell = true asks for the guarantee)"))
        return out

    def warnings(self, s: Scenario) -> list[str]:
        p: ArmParams = s.params
        out = []
        if p.transient >= s.duration:
            out.append(f"arm.transient = {p.transient:g} s is not shorter than the run ({s.duration:g} s): no sample is left to measure "
                       "the ultimate bound on")
        bound = delay_bound(p.gains.k, p.gains.a)
        if s.dt >= bound:
            out.append(f"dt = {s.dt:g} s against the loop's delay: q reaches the controller a sample late and the torque comes "
                       f"back a sample later and is held for one (about 2.5 dt), while the filter (2-16) moves y at the rate "
                       f"k a = {p.gains.k * p.gains.a:g} /s; a first-order loop of rate lambda with a delay tau is unstable past "
                       f"lambda tau = pi / 2, so dt < pi / (5 k a) = {bound:.3g} s keeps the sampled loop near its design "
                       "(measured: k = 50, a = 2 runs at 6 ms and leaves D at 8 ms; k = 25 at 10 ms and not at 20 ms)")
        first = p.switching.period if p.switching.period is not None else p.switching.min_dwell  # the earliest a switch can come
        if first is not None and first >= s.duration:
            key = "period" if p.switching.period is not None else "min_dwell"
            out.append(f"switching.{key} = {first:g} s is not shorter than the run ({s.duration:g} s): no switch happens, the whole run is "
                       "one subsystem, and nothing of chapter 2's switched analysis is exercised")
        if p.switching.require_dwell:
            return out
        d = self.design(s)
        if d.dwell is not None and d.dwell < d.tau_star_sharp:
            out.append(f"the switching dwell {d.dwell:g} s is below tau* = {d.tau_star_sharp:.4g} s of (2-48) (sharp mu = {d.mu_sharp:.4g}; "
                       f"with (2-53)'s mu {d.tau_star:.4g} s): Theorem 2.2 does not cover this signal (switching.require_dwell = true refuses it)")
        return out

    def design(self, s: Scenario) -> ArmDesign:
        from etswarm.models.arm.design import arm_design

        p: ArmParams = s.params
        e0 = desired(0.0)[0] - s.initial_states()[ARM]
        edot0 = desired(0.0)[1] - p.qdot0
        y0 = (p.p0 if p.p0 is not None else p.gains.k * e0) - p.gains.k * e0
        eta0 = edot0 + np.tanh(e0) + p.gains.a * y0
        z0 = float(np.linalg.norm(np.concatenate([e0, eta0, y0])))
        sw = p.switching
        dwell = sw.period if sw.signal == "periodic" else sw.min_dwell
        return arm_design(THETAS, p.gains.a, p.kn, z0, dwell=dwell)

    def signal(self, s: Scenario) -> SwitchingSignal:
        return SwitchingSignal(s.params.switching, s.dt, s.n_samples)

    def agent_configs(self, s: Scenario, design: Any) -> dict[AgentId, dict[str, Any]]:
        return {i: {"id": i} for i in s.followers}

    def agents(self, s: Scenario, configs: list[dict[str, Any]]) -> dict[AgentId, Any]:
        p: ArmParams = s.params
        out: dict[AgentId, Any] = {}
        for c in configs:
            i = int(c["id"])
            if i == ARM:
                out[i] = ArmNode(p.threshold, p.heartbeat)
                out[i].tau = np.array(s.initial_states()[CONTROLLER], dtype=float)
            else:
                out[i] = ControllerAgent(p.gains, ESTIMATES, self.signal(s), s.dt, s.initial_states()[ARM], p.p0)
        return out

    def plant(self, s: Scenario) -> ArmPlant:
        p: ArmParams = s.params
        q0 = s.initial_states()[ARM]
        shadow = FilterState(p.gains, desired(0.0)[0] - q0, p.p0)
        plant = ArmPlant(s.dt, q0, p.qdot0, THETAS, self.signal(s), p.substeps, desired, shadow, p.gains.a, p.transient,
                         s.record_every, s.n_samples, _tau_d(p.disturbance))
        plant.tau = np.array(s.initial_states()[CONTROLLER], dtype=float)
        return plant

    def local_plant(self, s: Scenario, states: dict[AgentId, np.ndarray], agent: AgentId) -> ArmReplica | ControllerSeat:
        """The event clock's replica of `agent` from the plant's states at sample 0 (runtime/event_clock.py):
        the arm itself under its node's torque for agent 1 (the plant's step, bit for bit), a seat that
        integrates nothing for the controller, which senses only what the network brings it."""
        p: ArmParams = s.params
        if agent == CONTROLLER:
            return ControllerSeat(states[CONTROLLER])
        q0 = states[ARM]
        return ArmReplica(s.dt, q0, p.qdot0, THETAS, self.signal(s), p.substeps, desired, FilterState(p.gains, desired(0.0)[0] - q0, p.p0),
                          p.gains.a, p.transient, s.record_every, s.n_samples, _tau_d(p.disturbance))

    def metric(self, s: Scenario) -> ArmMetric:
        return ArmMetric(s.dt)

    def describe(self, s: Scenario, design: ArmDesign) -> dict[str, Any]:
        p: ArmParams = s.params
        sw = p.switching
        return {"objective": "tracking",
                "trigger": {"rule": "every_sample" if p.threshold == 0 else "moved", "threshold": p.threshold,
                            "heartbeat": p.heartbeat or None},
                "threshold": {"mode": None, "c": None},
                "design": {**design.to_json(), "a": p.gains.a, "k": p.gains.k, "kn": list(p.kn),
                           "switching": {"signal": sw.signal, "period": sw.period, "min_dwell": sw.min_dwell, "max_dwell": sw.max_dwell,
                                         "first": sw.first, "times": self.signal(s).switch_times(s.dt, s.n_samples)[:1000]}}}

    def error_name(self, s: Scenario) -> str:
        return "tracking error"

    def figures(self, s: Scenario, fig: Any) -> None:
        from etswarm.models.arm.figures import draw

        draw(s, fig)

    def compare(self, runs: list[tuple[Scenario, Any]], fig: Any) -> None:
        from etswarm.models.arm.figures import overlay

        overlay(runs, fig)


class ArmMetric:
    """The loop's tracking error ||q_d(t_k) - q(t_k)||, reported for both agents (they drive one error)."""

    def __init__(self, dt: float) -> None:
        self.dt = dt

    def errors_at(self, sample: int, states: Mapping[AgentId, np.ndarray], graph: Graph) -> dict[AgentId, float]:
        e = desired(sample * self.dt)[0] - states[ARM]
        norm = math.sqrt(float(e @ e))
        return {ARM: norm, CONTROLLER: norm}

    def errors(self, states: Mapping[AgentId, np.ndarray], graph: Graph) -> dict[AgentId, float]:
        raise TypeError("the arm's error needs the time: call errors_at(sample, states, graph)")


MAX_SUBSTEPS = 10_000
RK4_REAL_LIMIT = 2.785  # classical RK4 is stable for h * lambda in (-2.785, 0] on the real axis


def delay_bound(k: float, a: float) -> float:
    """The dt below which the loop's delay of about 2.5 samples (one to the controller, one back, one
    held) stays inside the margin of a first-order loop of the filter's rate k a: (k a)(2.5 dt) < pi / 2."""
    return math.pi / (5.0 * k * a)


def filter_slope(a: float, k: float) -> float:
    """The steepest fall of the filter's rate (2-16) in y inside D, max over y^2 < a and |tanh e| <= 1 of
    -d/dy [-(a - y^2)^2 (y - tanh e) - k (tanh e + a y)] = (a - y^2)^2 - 4 y (a - y^2) (y - tanh e) + k a
    (about a^2 + k a, at y = 0), on a grid: what RK4 at step dt must keep below its stability limit."""
    y = np.linspace(-math.sqrt(a), math.sqrt(a), 801)[1:-1, None]
    te = np.linspace(-1.0, 1.0, 41)[None, :]
    gap = a - y * y
    return float(np.max(gap * gap - 4.0 * y * gap * (y - te) + k * a))


def _disturbance(value: Any, out: list[Problem]) -> tuple[np.ndarray, float] | None:
    """[arm] disturbance = { amplitude = [d1, d2], frequency = w }: tau_d(t) = amplitude * sin(w t) (off by default)."""
    if value is None:
        return None
    if not isinstance(value, dict):
        out.append(Problem("arm.disturbance", value, "a table { amplitude = [d1, d2] (N m), frequency = rad/s }"))
        return None
    f.check_keys(value, "arm.disturbance", {"amplitude", "frequency"}, {"amplitude", "frequency"}, out)
    amp = f.vector(value["amplitude"], "arm.disturbance.amplitude", out, length=2, name="amplitude") if "amplitude" in value else None
    w = f.number(value, "frequency", "arm.disturbance", out, default=None, check=lambda v: v >= 0, expected="a frequency >= 0 in rad/s")
    return (np.asarray(amp), float(w)) if amp is not None and w is not None else None


def _tau_d(d: tuple[np.ndarray, float] | None) -> Callable[[float], np.ndarray] | None:
    if d is None:
        return None
    amp, w = d
    return lambda t: amp * math.sin(w * t)


def _linkage(q: np.ndarray) -> np.ndarray:
    """Base, elbow and tip of a two-link arm with unit links at joint angles q (drawing only)."""
    elbow = np.array([math.cos(q[0]), math.sin(q[0])])
    return np.array([[0.0, 0.0], elbow, elbow + [math.cos(q[0] + q[1]), math.sin(q[0] + q[1])]])


def _switching(table: Mapping[str, Any], out: list[Problem]) -> Switching | None:
    f.check_keys(table, "switching", {"signal", "period", "min_dwell", "max_dwell", "seed", "first", "require_dwell"}, {"signal"}, out)
    before = len(out)
    signal = f.string(table, "signal", "switching", out, default=None, choices=("periodic", "random"))
    positive = {"check": lambda v: v > 0, "expected": "a positive time in seconds"}
    period = f.number(table, "period", "switching", out, default=None, **positive)  # type: ignore[arg-type]
    lo = f.number(table, "min_dwell", "switching", out, default=None, **positive)  # type: ignore[arg-type]
    hi = f.number(table, "max_dwell", "switching", out, default=None, **positive)  # type: ignore[arg-type]
    seed = f.integer(table, "seed", "switching", out, default=0, minimum=0)
    first = f.integer(table, "first", "switching", out, default=1, minimum=1)
    require = table.get("require_dwell", False)
    if not isinstance(require, bool):
        out.append(Problem("switching.require_dwell", require, "true or false"))
    if first not in (1, 2):
        out.append(Problem("switching.first", first, "1 or 2: the subsystem active first"))
    if signal == "periodic" and period is None:
        out.append(Problem("switching.period", "<missing>", 'a period in seconds with signal = "periodic"'))
    if signal == "random":
        if lo is None or hi is None:
            out.append(Problem("switching.min_dwell", "<missing>", 'min_dwell and max_dwell in seconds with signal = "random"'))
        elif hi < lo:
            out.append(Problem("switching.max_dwell", hi, f">= min_dwell = {lo:g}"))
    if len(out) > before or signal is None:
        return None
    return Switching(signal, period, lo, hi, int(seed or 0), int(first or 1), bool(require))
