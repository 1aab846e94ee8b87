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


def test_expm_fixed_agrees_with_scipy_and_is_the_same_under_every_blas_kernel() -> None:
    """The discretisation gives the same bits on every machine (OpenBLAS picks its kernels by CPU, and
    scipy's expm came out one ulp apart on an AVX-512 and an AVX2 machine): here under two kernels,
    each in its own interpreter, and within a few ulps of scipy.linalg.expm."""
    import os
    import subprocess
    import sys

    from etswarm.contracts.sampling import expm_fixed
    from scipy.linalg import expm

    rng = np.random.default_rng(7)
    for n in (1, 2, 3, 5):
        for scale in (1e-3, 0.1, 1.0):
            M = rng.normal(size=(n, n)) * scale
            assert np.allclose(expm_fixed(M), expm(M), rtol=1e-12 if scale < 1 else 1e-10, atol=0)
    assert np.array_equal(expm_fixed(np.zeros((3, 3))), np.eye(3))
    code = ("import numpy as np; from etswarm.contracts.sampling import zoh; "
            "A = np.array([[1.0, 1.0], [0.0, 1.0]]); B = np.array([[0.0], [1.0]]); "
            "print(b''.join(m.tobytes() for m in zoh(A, B, 1e-3)).hex())")
    outs = {kernel: subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                                   env={**os.environ, "OPENBLAS_CORETYPE": kernel}).stdout for kernel in ("Prescott", "Haswell")}
    assert len(set(outs.values())) == 1 and all(outs.values()), outs
