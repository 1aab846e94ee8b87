"""The integrators a nonlinear model's plant can use, against closed forms."""
from __future__ import annotations

import math

import numpy as np
import pytest
from etswarm.plant.integrators import NonlinearPlant, ivp_step, rk4_step
from etswarm.plant.linear import zoh


def decay(t: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
    return -x + u  # x' = -x + u: x(dt) = e^-dt x0 + (1 - e^-dt) u


def test_rk4_has_fourth_order_error_on_a_linear_system() -> None:
    x0, u, dt = np.array([2.0]), np.array([0.5]), 0.5
    exact = math.exp(-dt) * 2.0 + (1 - math.exp(-dt)) * 0.5
    errors = [abs(rk4_step(decay, 0.0, x0, u, dt, n)[0] - exact) for n in (2, 4, 8)]
    assert errors[0] < 1e-4  # halving the step divides the error by 2^4 (asymptotically: 17.8, 16.9 here)
    assert all(e1 / e2 == pytest.approx(16, rel=0.15) for e1, e2 in zip(errors, errors[1:], strict=False))


def test_rk4_and_solve_ivp_agree_with_the_exact_zero_order_hold() -> None:
    A, B = np.array([[0.0, 1.0], [-2.0, -0.3]]), np.array([[0.0], [1.0]])
    Ad, Bd = zoh(A, B, 0.1)
    x0, u = np.array([1.0, -0.5]), np.array([0.7])
    exact = Ad @ x0 + Bd @ u
    np.testing.assert_allclose(rk4_step(lambda t, x, v: A @ x + B @ v, 0.0, x0, u, 0.1, 10), exact, rtol=0, atol=1e-10)
    np.testing.assert_allclose(ivp_step(lambda t, x, v: A @ x + B @ v, 0.0, x0, u, 0.1), exact, rtol=0, atol=1e-9)


def test_time_varying_dynamics_get_the_time_of_the_sample() -> None:
    plant = NonlinearPlant(lambda t, x, u: np.array([math.cos(t)]), 0.1, {1: np.array([0.0])}, [1], 1, substeps=20)
    for _ in range(10):
        plant.step({1: np.zeros(1)})
    assert plant.states()[1][0] == pytest.approx(math.sin(1.0), abs=1e-9)  # x = integral of cos t


def test_the_plant_wants_every_followers_input_and_a_known_integrator() -> None:
    plant = NonlinearPlant(decay, 0.1, {0: np.array([1.0]), 1: np.array([1.0])}, [1], 1, integrator="ivp")
    with pytest.raises(ValueError, match=r"no input from followers \[1\]"):
        plant.step({})
    plant.step({1: np.array([1.0])})
    assert plant.states()[0][0] == pytest.approx(math.exp(-0.1), rel=1e-8)  # a leader: u = 0
    with pytest.raises(ValueError, match="integrator 'euler'"):
        NonlinearPlant(decay, 0.1, {}, [], 1, integrator="euler")
