"""The Lyapunov bounds of Theorems 2.1-2.2 and the dwell time (2-48) for the switched arm, from the
printed parameters and our gains. What is computed, and how (numerically where marked):

- m1, m2 of (2-2): the smallest and the largest eigenvalue of M_i(q) over q2 on a grid of 3601 points
  in [0, 2 pi) and over both subsystems (numerical; M depends on q2 only);
- lambda_1 = min(1 / (2a), m1 / 2), lambda_2 = max(1, m2 / 2) (after (2-32));
- epsilon (2-20) and the condition (2-19) on k_n1..k_n4;
- the region of attraction's radius: r0 = (gamma_1^-1 o gamma_2)(||z(0)||) with (2-44), and the ball
  d_bar > (gamma_1^-1 o gamma_2)(gamma_3^-1(epsilon)) of Theorem 2.1 (closed forms; gamma_2 bounded by
  lambda_bar_2 ||z||^2 as in (2-45));
- alpha_2 = lambda_bar_2 (2-45) and alpha_3 = (1/2 - 1/(4 k_n4)) tanh^2(r) / r^2, the largest constant
  with alpha_3 ||z||^2 <= gamma_3(||z||) on ||z|| <= r (tanh^2(s) / s^2 decreases), r the radius of D_SG;
- beta_0 = alpha_3 / alpha_2 (2-49), beta* = beta_0 / 2 (our choice inside (0, beta_0));
- mu of (2-53), sup gamma_2 / gamma_1 over D_SG: evaluated on a grid of radii in (0, r] with the worst
  split of ||z||^2 between (e, eta) and y (numerical, 400 radii), y within 0.999 of D's bound (2-28)
  (the sup is infinite at the bound when a >= n: `_mu`); and the sharper mu from the two
  Lyapunov functions themselves, which differ only in 1/2 eta^T M_i eta: mu_sharp = max over q2 of the
  largest eigenvalue of M_i^-1 M_j (numerical, models/arm/plant.py inertia_ratio, about 2.05);
- tau* = ln(mu) / (beta_0 - beta*) for both mu.
These bounds are what the theorem guarantees, not what the arm does: at the printed parameters they
are very conservative (docs/arm.md), which the report says plainly.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from etswarm.models.arm.plant import Theta, inertia_eigenvalue_range, inertia_ratio

Y_FRACTION = 0.999  # mu's sup over y stops at this fraction of D's bound on |y_j| (see _mu)


@dataclass(frozen=True)
class ArmDesign:
    m1: float
    m2: float
    lambda_1: float
    lambda_2: float
    epsilon: float
    kn4_min: float  # (2-19): k_n4 must exceed this
    z0: float  # ||z(0)||
    r0: float  # (gamma_1^-1 o gamma_2)(||z(0)||)
    d_bar: float  # the lower bound of the subsystems' UUB radius (Theorem 2.1)
    r_sg: float  # radius of D_SG (2-42)
    a_required: float  # a that (2-43) and (2-46) would need
    alpha_2: float
    alpha_3: float
    beta_0: float
    beta_star: float
    mu: float  # (2-53) over D_SG
    mu_sharp: float  # lambda_max(M_i^-1 M_j)
    tau_star: float  # (2-48) with mu
    tau_star_sharp: float  # (2-48) with mu_sharp
    dwell: float | None  # the scenario's shortest dwell, seconds
    mu_y_fraction: float = Y_FRACTION  # mu's sup stops at this fraction of D's bound on |y_j| (_mu)

    def to_json(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def _acosh_exp(v: float) -> float:
    """cosh^-1(exp(v)) without overflow: for large v it is v + ln 2 (+ tiny)."""
    return math.acosh(math.exp(v)) if v < 700 else v + math.log(2.0)


def arm_design(thetas: tuple[Theta, ...], a: float, kn: tuple[float, float, float, float], z0: float, n: int = 2,
               dwell: float | None = None) -> ArmDesign:
    ranges = [inertia_eigenvalue_range(th) for th in thetas]
    m1, m2 = min(r[0] for r in ranges), max(r[1] for r in ranges)
    lam1, lam2 = min(1.0 / (2.0 * a), m1 / 2.0), max(1.0, m2 / 2.0)
    eps = sum(1.0 / (4.0 * k) for k in kn[:3])
    kn4_min = 1.0 / (4.0 * (0.5 - eps)) if eps < 0.5 else math.inf
    c3 = 0.5 - 1.0 / (4.0 * kn[3])
    lam2_bar = max(lam2, 1.0 / (2.0 * max(a - 0.0, 1e-300)))  # (2-45) before r0 is known; refined below
    r0 = _acosh_exp(lam2_bar * z0 * z0 / lam1)
    lam2_bar = max(lam2, 1.0 / (2.0 * (a - r0 * r0))) if a > r0 * r0 else math.inf
    z_eps = math.atanh(math.sqrt(eps / c3)) if 0 < eps < c3 else math.inf  # gamma_3^-1(epsilon)
    d_bar = _acosh_exp(lam2 * z_eps * z_eps / lam1) if math.isfinite(z_eps) else math.inf
    r_sg = max(r0, d_bar)
    a_required = max(math.sqrt(n) * r_sg, r0 * r0)
    alpha_2 = lam2_bar if math.isfinite(lam2_bar) else max(lam2, 1.0 / (2.0 * a))
    alpha_3 = c3 * math.tanh(r_sg) ** 2 / r_sg**2 if math.isfinite(r_sg) and r_sg > 0 else 0.0
    beta_0 = alpha_3 / alpha_2
    beta_star = beta_0 / 2.0
    mu = _mu(lam1, lam2, a, r_sg)
    mu_sharp = max(inertia_ratio(thetas[0], thetas[1]), inertia_ratio(thetas[1], thetas[0])) if len(thetas) > 1 else 1.0
    gap = beta_0 - beta_star
    return ArmDesign(m1, m2, lam1, lam2, eps, kn4_min, z0, r0, d_bar, r_sg, a_required, alpha_2, alpha_3, beta_0, beta_star,
                     mu, mu_sharp, math.log(mu) / gap if gap > 0 else math.inf, math.log(mu_sharp) / gap if gap > 0 else math.inf,
                     dwell)


def _mu(lam1: float, lam2: float, a: float, r: float, n: int = 2) -> float:
    """sup gamma_2 / gamma_1 over 0 < ||z|| <= r inside D of (2-28): at each radius the worst split of
    ||z||^2 between (e, eta), weighted lambda_2, and one component y_j, weighted 1 / (2 (a - y_j^2)).

    D bounds |y_j| below a / sqrt(n), and Gamma^-1 of (2-13) needs y_j^2 < a. Where a / sqrt(n) >= sqrt(a)
    (a >= n: the shipped a = 2, n = 2 sit on the edge) the sup is infinite at the open bound: the text's
    mu exists only with y kept off it, so it is taken over |y_j| <= Y_FRACTION min(a / sqrt(n), sqrt(a)),
    and mu grows without bound as Y_FRACTION -> 1 (results.json design: mu_y_fraction). For a < n the
    bound a / sqrt(n) is below sqrt(a) and the sup is finite; the same fraction is used alike."""
    top = min(r, 50.0) if math.isfinite(r) else 50.0
    bound = Y_FRACTION * min(a / math.sqrt(n), math.sqrt(a))
    best = 0.0
    for s in np.linspace(top / 400, top, 400):
        g1 = lam1 * (s + math.log1p(math.exp(-2 * s)) - math.log(2.0))  # lambda_1 ln cosh(s), stable
        ys = np.linspace(0.0, min(s, bound), 50)
        g2 = np.max(lam2 * (s * s - ys * ys) + 0.5 * ys * ys / (a - ys * ys))
        if g1 > 0:
            best = max(best, float(g2 / g1))
    return best
