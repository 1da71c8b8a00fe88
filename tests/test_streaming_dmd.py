"""toolbox.analysis.streaming_dmd: the recursive sliding-window DMD equals full-rank exact DMD."""

from __future__ import annotations

import doctest

import numpy as np
import pytest

import toolbox.analysis.streaming_dmd
from toolbox.analysis.dmd import DmdInputError
from toolbox.analysis.streaming_dmd import SlidingDmd


def test_doctests() -> None:
    assert doctest.testmod(toolbox.analysis.streaming_dmd).failed == 0


@pytest.mark.parametrize("delays", [1, 3])
def test_operator_equals_least_squares_of_the_window(delays: int) -> None:
    rng = np.random.default_rng(0)
    data = rng.standard_normal((300, 6))
    W = 50
    dmd = SlidingDmd(channels=6, window=W, dt_s=0.02, delays=delays, refresh=1000)
    for k, row in enumerate(data):
        dmd.step(row)
        if k + 1 < W:
            assert dmd.operator is None
            continue
        if k % 41 == 0 or k == data.shape[0] - 1:
            w = data[k - W + 1 : k + 1].T
            cols = W - delays + 1
            H = np.vstack([w[:, j : j + cols] for j in range(delays)])
            A = H[:, 1:] @ np.linalg.pinv(H[:, :-1])
            assert dmd.operator is not None
            assert np.abs(dmd.operator - A).max() < 1e-9


def test_poles_of_damped_sinusoids_exact() -> None:
    t = 0.02 * np.arange(200)
    upper = np.array([-0.2 + 3.7j, -0.6 + 7.0j])
    rng = np.random.default_rng(1)
    shapes = rng.standard_normal((4, 2)) + 1j * rng.standard_normal((4, 2))
    y = (shapes @ np.exp(np.outer(upper, t))).real
    dmd = SlidingDmd(channels=4, window=80, dt_s=0.02)
    for row in y.T:
        poles = dmd.update(row)
    assert poles is not None
    want = np.sort_complex(np.concatenate([upper, upper.conj()]))
    assert np.abs(np.sort_complex(poles) - want).max() < 1e-6
    lam, modes = dmd.eig()
    assert modes.shape == (4, 4) and np.isfinite(lam).all()


def test_errors() -> None:
    with pytest.raises(DmdInputError, match="window"):
        SlidingDmd(channels=10, window=10, dt_s=0.02)
    with pytest.raises(DmdInputError, match="ridge"):
        SlidingDmd(channels=2, window=10, dt_s=0.02, ridge=-1.0)
    dmd = SlidingDmd(channels=2, window=10, dt_s=0.02)
    with pytest.raises(DmdInputError, match="snapshot"):
        dmd.step([1.0, 2.0, 3.0])
    with pytest.raises(DmdInputError, match="full window"):
        dmd.poles()
    with pytest.raises(DmdInputError, match="full window"):
        dmd.eig()
