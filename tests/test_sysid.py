"""toolbox.analysis.sysid: ERA and optimized DMD recover the poles of sums of damped sinusoids."""

from __future__ import annotations

import doctest

import numpy as np
import pytest

import toolbox.analysis.sysid
from toolbox.analysis.dmd import DmdInputError, estimate_modes, pair_eigenvalues
from toolbox.analysis.sysid import bop_dmd, era, optimized_dmd

DT_S = 0.02
UPPER = np.array([-0.2 + 3.7j, -0.9 + 6.3j, -0.3 + 10.0j])
POLES = np.concatenate([UPPER, UPPER.conj()])


def damped_sinusoids(channels: int = 8, snapshots: int = 120, seed: int = 0) -> np.ndarray:
    """``y_c(t) = sum_i a_ci exp(sigma_i t) cos(omega_i t + phi_ci)``: 3 modes, random shapes."""
    rng = np.random.default_rng(seed)
    t = DT_S * np.arange(snapshots)
    shapes = rng.standard_normal((channels, 3)) + 1j * rng.standard_normal((channels, 3))
    return (shapes @ np.exp(np.outer(UPPER, t))).real


Y = damped_sinusoids()


def test_doctests() -> None:
    assert doctest.testmod(toolbox.analysis.sysid).failed == 0


@pytest.mark.parametrize("fit", [era, optimized_dmd])
def test_noise_free_poles_exact_at_the_right_rank(fit: object) -> None:
    res = fit(Y, DT_S)  # type: ignore[operator]
    assert res.rank == 6  # chosen by the optimal hard threshold
    assert pair_eigenvalues(res.eigenvalues, POLES).abs_errors.max() < 1e-6


@pytest.mark.parametrize("fit", [era, optimized_dmd])
def test_reconstruction(fit: object) -> None:
    res = fit(Y, DT_S, rank=6)  # type: ignore[operator]
    k = np.arange(Y.shape[1])
    rec = res.modes @ (res.amplitudes[:, None] * res.discrete_eigenvalues[:, None] ** k)
    assert np.abs(rec - Y).max() < 1e-8 * np.abs(Y).max()


def test_era_block_rows_and_errors() -> None:
    res = era(Y, DT_S, rank=6, block_rows=10)
    assert res.delays == 10 and res.method == "era"
    assert pair_eigenvalues(res.eigenvalues, POLES).abs_errors.max() < 1e-6
    with pytest.raises(DmdInputError, match="block_rows"):
        era(Y, DT_S, block_rows=Y.shape[1])
    with pytest.raises(DmdInputError, match="rank above the data rank"):
        era(Y, DT_S, rank=8)
    with pytest.raises(DmdInputError, match="channels \\* \\(block_rows - 1\\)"):
        era(Y[:2], DT_S, rank=3, block_rows=2)
    with pytest.raises(DmdInputError, match="all-zero"):
        era(np.zeros((2, 10)), DT_S)


def test_optimized_dmd_is_less_biased_than_exact_dmd_under_measurement_noise() -> None:
    rng = np.random.default_rng(1)
    err_opt, err_exact = [], []
    for _ in range(10):
        noisy = Y + 0.05 * rng.standard_normal(Y.shape)
        err_opt.append(np.abs(pair_eigenvalues(optimized_dmd(noisy, DT_S, rank=6).eigenvalues,
                                               POLES).abs_errors.real).mean())  # fmt: skip
        exact = estimate_modes(noisy, DT_S, rank=6).eigenvalues
        err_exact.append(pair_eigenvalues(exact, POLES).abs_errors.mean())
    assert np.median(err_opt) < 0.05 * np.median(err_exact)


def test_bop_dmd_mean_and_spread() -> None:
    rng = np.random.default_rng(2)
    noisy = Y + 0.02 * rng.standard_normal(Y.shape)
    a = bop_dmd(noisy, DT_S, rank=6, trials=8, seed=3)
    b = bop_dmd(noisy, DT_S, rank=6, trials=8, seed=3)
    assert np.array_equal(a.eigenvalues, b.eigenvalues) and a.trials == 8
    assert pair_eigenvalues(a.eigenvalues, POLES).abs_errors.max() < 0.05
    assert (a.eigenvalue_std.real > 0).all() and (a.eigenvalue_std.real < 0.05).all()
    clean = bop_dmd(Y, DT_S, rank=6, trials=4)
    assert np.abs(clean.eigenvalue_std).max() < 1e-6
    with pytest.raises(DmdInputError, match="trial_fraction"):
        bop_dmd(Y, DT_S, rank=6, trial_fraction=1.5)
    with pytest.raises(DmdInputError, match="trials"):
        bop_dmd(Y, DT_S, rank=6, trials=0)
