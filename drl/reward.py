"""The reward's ingredients: the objective ``J`` of eq. (10a) and closed-loop eigenvalue estimates.

``J`` itself lives in :mod:`toolbox.analysis.objective` (its two forms, the pairing of closed-loop
to open-loop eigenvalues); :func:`j_value` is the thin adapter the environments call, so that there
is one implementation of ``J`` in the project.

The black-box reward of the paper (§III-B) needs the closed-loop eigenvalues from measured data
only. :func:`dmd_eigenvalues` is exact DMD (eqs. (18)–(21), Tu et al. 2014) truncated to a fixed
rank, batched over a stack of windows so that the training environments estimate every
environment's spectrum in a few array calls. It computes the same poles as
:func:`toolbox.analysis.dmd.estimate_modes` with ``method="exact"`` and the same ``rank`` (the tests
check this to 1e-9), through the Gram matrices of the snapshots instead of an SVD:

``X X^T = U S^2 U^T`` gives the POD basis ``U_r`` and ``S_r`` of eq. (19), and
``F = U_r^T Y' V_r S_r^-1 = U_r^T (Y' X^T) U_r S_r^-2`` is the reduced operator of eq. (20),
because ``V_r = X^T U_r S_r^-1``. A ``(channels x channels)`` symmetric eigenproblem per window
replaces the SVD of a ``(channels x snapshots)`` matrix, about three times faster batched.

References
----------
J. H. Tu, C. W. Rowley, D. M. Luchtenburg, S. L. Brunton and J. N. Kutz, "On dynamic mode
decomposition: theory and applications", J. Comput. Dyn. 1(2), 2014.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray

from toolbox.analysis.objective import JForm, ObjectiveConfig, j_objective

__all__ = ["RANK_TOL", "dmd_eigenvalues", "j_value"]

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]

#: A window whose ``rank``-th singular value is below this fraction of the largest has too few
#: independent directions for the requested rank; its poles are reported as NaN.
RANK_TOL = 1e-6


@lru_cache(maxsize=16)
def _objective_config(form: JForm, alpha: float, beta: float) -> ObjectiveConfig:
    return ObjectiveConfig(alpha=alpha, beta=beta, form=form)


def j_value(
    closed_eigs: ArrayLike,
    open_eigs: ArrayLike,
    *,
    form: JForm = "intended",
    alpha: float = 1.0,
    beta: float = 1.0,
) -> float:
    """``J`` of eq. (10a) for closed-loop eigenvalues against the open-loop ones they pair with.

    Parameters
    ----------
    closed_eigs : array_like of complex, shape (n,)
        Closed-loop eigenvalues (exact, or estimated by DMD); those with ``Im >= 0`` enter.
    open_eigs : array_like of complex, shape (k,)
        The open-loop eigenvalues the sum runs over (``Im >= 0``), ``k`` at most the number of
        closed-loop ones with ``Im >= 0``.
    form : {"intended", "as_printed"}
        ``"intended"``: ``alpha sum |Re^2 - Re_hat^2| + beta sum Im^2``; ``"as_printed"``: the
        signed difference of eq. (10a). See :mod:`toolbox.analysis.objective`.
    alpha, beta : float
        Weights of the real-part and imaginary-part terms (``>= 0``).

    Returns
    -------
    float
        ``J`` (1/s^2 for unit weights).

    Notes
    -----
    Delegates to :func:`toolbox.analysis.objective.j_objective`, which pairs each open-loop
    eigenvalue with a distinct closed-loop one at minimum total distance.

    Examples
    --------
    >>> j_value([-2 + 1j, -2 - 1j], [-1 + 2j])          # |4 - 1| + 1
    4.0
    >>> j_value([-2 + 1j], [-1 + 2j], form="as_printed", beta=0.0)
    3.0
    """
    cfg = _objective_config(form, float(alpha), float(beta))
    return j_objective(closed_eigs, open_eigs, config=cfg).value


def dmd_eigenvalues(windows: ArrayLike, dt_s: float, *, rank: int) -> ComplexArray:
    """Continuous-time poles of each window by exact DMD at a fixed rank, batched.

    Parameters
    ----------
    windows : array_like, shape (batch, snapshots, channels)
        Real snapshots, time along axis 1 (one row per sample, as the environments store them),
        sampled every ``dt_s``; at least 3 snapshots.
    dt_s : float
        Sampling interval (s), positive.
    rank : int
        Number of poles, ``1 <= rank <= min(channels, snapshots - 1)``.

    Returns
    -------
    ndarray of complex, shape (batch, rank)
        ``lambda = log(mu) / dt_s`` of each window (principal branch), NaN for a window whose
        ``rank``-th singular value is not above ``RANK_TOL`` times the largest (too little
        data for that rank, e.g. an all-zero window).

    Raises
    ------
    ValueError
        For a wrong shape, a non-finite entry, or a rank out of range (the message names the
        argument).

    Notes
    -----
    With ``X = [y_0 .. y_{T-2}]`` and ``Y' = [y_1 .. y_{T-1}]`` (eq. (18)), the eigenvectors of
    ``X X^T`` for its ``rank`` largest eigenvalues ``s_i^2`` are the POD basis ``U_r`` of
    eq. (19), and ``F = U_r^T Y' X^T U_r diag(s^-2)`` equals the reduced operator of eq. (20);
    its eigenvalues ``mu`` (eq. (21a)) are the discrete poles. Same poles as
    ``toolbox.analysis.dmd.estimate_modes(Y, dt_s, method="exact", rank=rank)``; the order within a
    window is unspecified.

    Examples
    --------
    >>> t = 0.02 * np.arange(60)
    >>> z = np.exp((-0.3 + 4.0j) * t)
    >>> lam = dmd_eigenvalues(np.stack([z.real, z.imag], axis=1)[None], 0.02, rank=2)
    >>> np.round(np.sort_complex(lam[0]), 6)
    array([-0.3-4.j, -0.3+4.j])
    """
    w = np.asarray(windows, dtype=np.float64)
    if w.ndim != 3 or w.shape[1] < 3:
        raise ValueError(
            f"windows: expected shape (batch, snapshots >= 3, channels), got {w.shape}"
        )
    if not (np.isfinite(dt_s) and dt_s > 0):
        raise ValueError(f"dt_s: expected a finite value > 0, got {dt_s!r}")
    limit = min(w.shape[2], w.shape[1] - 1)
    if not (isinstance(rank, int | np.integer) and 1 <= rank <= limit):
        raise ValueError(f"rank: expected an integer in [1, {limit}], got {rank!r}")
    if not np.all(np.isfinite(w)):
        raise ValueError("windows: expected finite entries, got NaN or inf")
    x = w[:, :-1, :]  # (batch, T-1, c): rows are snapshots, i.e. X^T
    yp = w[:, 1:, :]
    xt = x.transpose(0, 2, 1)
    gram = xt @ x  # X X^T
    cross = yp.transpose(0, 2, 1) @ x  # Y' X^T
    s2, u = np.linalg.eigh(gram)  # ascending
    s2_r = s2[:, ::-1][:, :rank]
    u_r = u[:, :, ::-1][:, :, :rank]
    ok = s2_r[:, -1] > (RANK_TOL**2) * np.maximum(s2_r[:, 0], np.finfo(float).tiny)
    safe = np.where(ok[:, None], s2_r, 1.0)
    f = (u_r.transpose(0, 2, 1) @ cross @ u_r) / safe[:, None, :]
    mu = np.linalg.eigvals(f).astype(np.complex128)
    lam = np.empty(mu.shape, dtype=np.complex128)
    with np.errstate(divide="ignore"):
        lam.real = np.log(np.abs(mu)) / dt_s
    lam.imag = np.angle(mu) / dt_s
    lam[~ok] = np.nan
    return lam
