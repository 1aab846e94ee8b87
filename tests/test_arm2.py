"""The two-link arm of chapter 2 (models/arm/plant.py): closed forms, energy, and the printed numbers."""
from __future__ import annotations

import numpy as np
import pytest
from etswarm.contracts.sampling import zoh
from etswarm.models.arm.plant import THETA_1, THETA_2, Theta, dynamics, inertia, inertia_eigenvalue_range, inertia_ratio, kinetic_energy
from etswarm.plant.integrators import rk4_step


def test_with_p3_zero_the_arm_is_linear_and_rk4_matches_its_exact_discretisation() -> None:
    """p3 = 0: M is constant and V_m = 0, so x' = A x + B tau with A = [[0, I], [0, -M^-1 F]], B = [[0], [M^-1]]."""
    th = Theta(3.473, 0.196, 0.0, 5.3, 1.1)
    M, F = inertia(0.3, th), np.diag([th.fd1, th.fd2])
    Minv = np.linalg.inv(M)
    A = np.block([[np.zeros((2, 2)), np.eye(2)], [np.zeros((2, 2)), -Minv @ F]])
    B = np.vstack([np.zeros((2, 2)), Minv])
    dt, tau = 1e-3, np.array([0.7, -0.2])
    Ad, Bd = zoh(A, B, dt)
    f = dynamics(th)
    x_rk, x_exact = np.array([0.1, -0.4, 0.5, 1.0]), np.array([0.1, -0.4, 0.5, 1.0])
    for k in range(2000):
        x_rk = rk4_step(f, k * dt, x_rk, tau, dt, substeps=4)
        x_exact = Ad @ x_exact + Bd @ tau
    assert np.allclose(x_rk, x_exact, rtol=0, atol=1e-10), x_rk - x_exact


@pytest.mark.parametrize("th", [THETA_1, THETA_2])
def test_without_friction_or_torque_the_kinetic_energy_is_conserved(th: Theta) -> None:
    free = Theta(th.p1, th.p2, th.p3, 0.0, 0.0)
    f = dynamics(free)
    x = np.array([0.0, 0.5, 2.0, -3.0])
    e0 = kinetic_energy(x, free)
    for k in range(3000):
        x = rk4_step(f, k * 1e-3, x, np.zeros(2), 1e-3, substeps=4)
    assert kinetic_energy(x, free) == pytest.approx(e0, rel=1e-9)
    assert abs(x[1] - 0.5) > 0.5  # it moved: the Coriolis terms were exercised


def test_friction_only_takes_energy_out() -> None:
    f = dynamics(THETA_1)
    x = np.array([0.0, 0.5, 2.0, -3.0])
    energies = [kinetic_energy(x, THETA_1)]
    for k in range(500):
        x = rk4_step(f, k * 1e-3, x, np.zeros(2), 1e-3, substeps=2)
        energies.append(kinetic_energy(x, THETA_1))
    assert all(b <= a + 1e-12 for a, b in zip(energies, energies[1:], strict=False)) and energies[-1] < 0.5 * energies[0]


def test_the_printed_inertia_bounds_and_the_sharper_mu() -> None:
    """The eigenvalues of M over q2 lie in [0.146, 4.01] (theta_1) and [0.246, 4.55] (theta_2); the
    largest eigenvalue of M_i^-1 M_j over q2 is about 2.05."""
    lo1, hi1 = inertia_eigenvalue_range(THETA_1)
    lo2, hi2 = inertia_eigenvalue_range(THETA_2)
    assert (round(lo1, 3), round(hi1, 2)) == (0.146, 4.01) and (round(lo2, 3), round(hi2, 2)) == (0.246, 4.55)
    mu = max(inertia_ratio(THETA_1, THETA_2), inertia_ratio(THETA_2, THETA_1))
    assert mu == pytest.approx(2.05, abs=0.01)


def test_the_disturbance_enters_as_2_1_writes_it() -> None:
    """(2-1): M q'' + V_m q' + G + F q' + tau_d = tau, so tau_d acts as a torque of the opposite sign."""
    d = np.array([2.0, -0.5])
    x, tau = np.array([0.3, -0.7, 1.1, 0.4]), np.array([1.5, 0.2])
    pushed = dynamics(THETA_1, lambda t: d)(0.0, x, tau)
    assert np.allclose(pushed, dynamics(THETA_1)(0.0, x, tau - d), rtol=0, atol=1e-14)


def test_the_written_out_dynamics_are_the_matrix_equation() -> None:
    """f's Cramer's rule in floats against M(q)^-1 (tau - tau_d - V_m q' - F q') by numpy, on random states."""
    import math

    from etswarm.models.arm.plant import coriolis

    rng = np.random.default_rng(2)
    for th in (THETA_1, THETA_2):
        f = dynamics(th, lambda t: np.array([0.3 * math.sin(t), -0.1]))
        for _ in range(500):
            x, tau, t = rng.normal(size=4) * 3, rng.normal(size=2) * 5, float(rng.uniform(0, 10))
            qd = x[2:]
            rhs = tau - coriolis(x[1], qd, th) @ qd - np.diag([th.fd1, th.fd2]) @ qd - np.array([0.3 * math.sin(t), -0.1])
            expected = np.concatenate([qd, np.linalg.solve(inertia(x[1], th), rhs)])
            assert np.allclose(f(t, x, tau), expected, rtol=1e-13, atol=1e-13)
