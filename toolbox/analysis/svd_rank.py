"""Rank of noisy snapshot data: the optimal hard threshold of the singular values.

A DMD or ERA window of noisy measurements has full numerical rank; a fixed truncation rank
(the paper's 4) either drops poles that are in the data or fits noise. Gavish and Donoho (2014)
show that for a low-rank matrix in white noise the singular-value hard threshold
``tau = lambda*(beta) sqrt(n) sigma`` (noise level ``sigma`` known) or
``tau = omega(beta) median(s)`` (unknown) is optimal in mean-square error, ``beta`` being the
aspect ratio of the matrix; the rank is the number of singular values above ``tau``.

References
----------
M. Gavish and D. L. Donoho, "The optimal hard threshold for singular values is 4/sqrt(3)",
IEEE Trans. Inf. Theory 60(8), 2014.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["RankSelectionError", "optimal_hard_threshold", "svht_rank"]

FloatArray = NDArray[np.float64]


class RankSelectionError(ValueError):
    """An input of the rank selection is invalid (the message names it, expected vs got)."""


def _shape(value: object) -> tuple[int, int]:
    if (
        not isinstance(value, tuple)
        or len(value) != 2
        or not all(isinstance(v, int | np.integer) and not isinstance(v, bool) for v in value)
        or min(value) < 1
    ):
        raise RankSelectionError(f"shape: expected (rows, columns), both >= 1, got {value!r}")
    return int(value[0]), int(value[1])


def _singular_values(value: ArrayLike) -> FloatArray:
    s = np.asarray(value, dtype=np.float64)
    if s.ndim != 1 or s.size == 0:
        raise RankSelectionError(
            f"singular_values: expected a non-empty 1-D array, got shape {s.shape}"
        )
    if not np.isfinite(s).all() or (s < 0).any():
        raise RankSelectionError("singular_values: expected finite values >= 0")
    return s


def _omega(beta: float) -> float:
    """Gavish–Donoho's polynomial fit of ``omega(beta)`` (unknown noise, their eq. (5))."""
    return 0.56 * beta**3 - 0.95 * beta**2 + 1.82 * beta + 1.43


def _lambda_star(beta: float) -> float:
    """``lambda*(beta)`` of the known-noise threshold (Gavish–Donoho, eq. (11))."""
    return math.sqrt(2 * (beta + 1) + 8 * beta / ((beta + 1) + math.sqrt(beta**2 + 14 * beta + 1)))


def optimal_hard_threshold(
    singular_values: ArrayLike, shape: tuple[int, int], *, noise_sigma: float | None = None
) -> float:
    """The optimal hard threshold ``tau`` of the singular values of a noisy matrix.

    Parameters
    ----------
    singular_values : array_like, shape (k,)
        Singular values of the matrix (any order), ``k = min(shape)`` for the unknown-noise rule.
    shape : (int, int)
        Shape ``(rows, columns)`` of the matrix.
    noise_sigma : float or None
        Standard deviation of the white noise of each entry, when known; ``None``: estimated
        from the median singular value.

    Returns
    -------
    float
        ``tau``; singular values above it are signal.

    Raises
    ------
    RankSelectionError
        For an invalid argument (named in the message).

    Notes
    -----
    With ``beta = min(shape) / max(shape)``: known noise ``tau = lambda*(beta) sqrt(max(shape))
    sigma``, ``lambda*(beta) = sqrt(2 (beta + 1) + 8 beta / (beta + 1 + sqrt(beta^2 + 14 beta
    + 1)))``; unknown noise ``tau = omega(beta) median(s)``, ``omega(beta) ~ 0.56 beta^3 - 0.95
    beta^2 + 1.82 beta + 1.43`` (Gavish and Donoho 2014, eqs. (5), (11)); for a square matrix
    ``lambda* = 4 / sqrt(3)`` and ``omega = 2.858``.

    Examples
    --------
    >>> round(optimal_hard_threshold([1.0, 1.0, 1.0], (3, 3)), 3)
    2.86
    """
    s = _singular_values(singular_values)
    rows, cols = _shape(shape)
    beta = min(rows, cols) / max(rows, cols)
    if noise_sigma is None:
        return _omega(beta) * float(np.median(s))
    valid = isinstance(noise_sigma, int | float) and math.isfinite(noise_sigma)
    if not (valid and noise_sigma > 0):
        raise RankSelectionError(
            f"noise_sigma: expected a positive finite number or None, got {noise_sigma!r}"
        )
    return _lambda_star(beta) * math.sqrt(max(rows, cols)) * float(noise_sigma)


def svht_rank(
    singular_values: ArrayLike,
    shape: tuple[int, int],
    *,
    noise_sigma: float | None = None,
    rank_tol: float = 1e-10,
    minimum: int = 1,
) -> int:
    """Number of singular values above the optimal hard threshold (:func:`optimal_hard_threshold`).

    Parameters
    ----------
    singular_values : array_like, shape (k,)
        Singular values of the matrix.
    shape : (int, int)
        Its shape ``(rows, columns)``.
    noise_sigma : float or None
        Known noise level, or ``None`` (estimated).
    rank_tol : float
        Singular values ``<= rank_tol * max(s)`` never count (the numerical rank caps the rank;
        on noise-free data the median rule gives a threshold at rounding level).
    minimum : int
        Lower bound of the returned rank (e.g. 2 for one oscillatory pair), at most the
        numerical rank.

    Returns
    -------
    int
        The rank, ``>= min(minimum, numerical rank)``.

    Examples
    --------
    >>> svht_rank([10.0, 5.0, 0.1, 0.1, 0.1], (5, 50))
    2
    """
    s = _singular_values(singular_values)
    if isinstance(minimum, bool) or not isinstance(minimum, int | np.integer) or minimum < 1:
        raise RankSelectionError(f"minimum: expected an integer >= 1, got {minimum!r}")
    tau = optimal_hard_threshold(s, shape, noise_sigma=noise_sigma)
    numerical = int(np.count_nonzero(s > rank_tol * s.max()))
    rank = int(np.count_nonzero(s > tau))
    return min(max(rank, int(minimum)), numerical) if numerical else 0
