"""The plant's exact zero-order hold against SciPy's discretisation and a closed form."""
from __future__ import annotations

import numpy as np
import pytest
from etswarm.plant.linear import LinearPlant, zoh
from scipy.signal import cont2discrete

A = np.array([[1.0, 1.0], [0.0, 1.0]])
B = np.array([[0.0], [1.0]])


@pytest.mark.parametrize("dt", [1e-3, 0.05, 1.0])
def test_zoh_equals_cont2discrete(dt: float) -> None:
    Ad, Bd = zoh(A, B, dt)
    ref = cont2discrete((A, B, np.eye(2), np.zeros((2, 1))), dt, method="zoh")
    assert np.allclose(Ad, ref[0], rtol=1e-14, atol=1e-15) and np.allclose(Bd, ref[1], rtol=1e-14, atol=1e-15)


def test_zoh_closed_form_of_the_chapter_4_agent() -> None:
    dt = 0.1
    Ad, Bd = zoh(A, B, dt)
    e = np.exp(dt)
    assert np.allclose(Ad, [[e, dt * e], [0.0, e]], rtol=1e-14)
    # Bd = int_0^dt expm(A s) B ds = [int s e^s, int e^s] = [(dt - 1) e^dt + 1, e^dt - 1]
    assert np.allclose(Bd[:, 0], [(dt - 1) * e + 1, e - 1], rtol=1e-13)


def test_leaders_integrate_without_input_and_followers_need_one() -> None:
    p = LinearPlant(A, B, 0.5, {0: np.array([1.0, 1.0]), 1: np.array([0.0, 0.0])}, [1])
    with pytest.raises(ValueError, match="no input from followers \\[1\\]"):
        p.step({})
    p.step({1: np.array([2.0])})
    Ad, Bd = zoh(A, B, 0.5)
    assert np.array_equal(p.state(0), Ad @ np.array([1.0, 1.0]))
    assert np.array_equal(p.state(1), Bd @ np.array([2.0]))
    assert p.sample == 1
