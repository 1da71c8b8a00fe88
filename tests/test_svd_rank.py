"""toolbox.analysis.svd_rank: the Gavish–Donoho optimal hard threshold."""

from __future__ import annotations

import doctest

import numpy as np
import pytest

import toolbox.analysis.svd_rank
from toolbox.analysis.svd_rank import RankSelectionError, optimal_hard_threshold, svht_rank


def test_doctests() -> None:
    assert doctest.testmod(toolbox.analysis.svd_rank).failed == 0


def test_square_constants() -> None:
    # Gavish & Donoho: lambda*(1) = 4 / sqrt(3); omega(1) ~ 2.858 (fit 2.86)
    assert optimal_hard_threshold([1.0], (50, 50), noise_sigma=1.0) == pytest.approx(
        4 / np.sqrt(3) * np.sqrt(50)
    )
    assert optimal_hard_threshold([2.0, 1.0, 0.5], (3, 3)) == pytest.approx(2.86)


def test_rank_of_low_rank_plus_noise() -> None:
    rng = np.random.default_rng(0)
    low = rng.standard_normal((60, 5)) @ rng.standard_normal((5, 200))
    noisy = low + 0.05 * rng.standard_normal(low.shape)
    s = np.linalg.svd(noisy, compute_uv=False)
    assert svht_rank(s, noisy.shape) == 5
    assert svht_rank(s, noisy.shape, noise_sigma=0.05) == 5
    # noise-free: capped by the numerical rank
    assert svht_rank(np.linalg.svd(low, compute_uv=False), low.shape) == 5
    assert svht_rank(s[:1] * [1.0], (60, 200), minimum=2) == 1  # minimum capped by the data


def test_errors() -> None:
    with pytest.raises(RankSelectionError, match="shape"):
        optimal_hard_threshold([1.0], (0, 3))
    with pytest.raises(RankSelectionError, match="singular_values"):
        optimal_hard_threshold([], (3, 3))
    with pytest.raises(RankSelectionError, match="singular_values"):
        optimal_hard_threshold([-1.0], (3, 3))
    with pytest.raises(RankSelectionError, match="noise_sigma"):
        optimal_hard_threshold([1.0], (3, 3), noise_sigma=0.0)
    with pytest.raises(RankSelectionError, match="minimum"):
        svht_rank([1.0], (3, 3), minimum=0)
