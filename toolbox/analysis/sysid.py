"""Identification of the poles of a ringdown: ERA and optimized DMD with bagging (BOP-DMD).

Two estimators that complement the one-step regressions of :mod:`toolbox.analysis.dmd`:

- :func:`era`: the eigensystem realization algorithm (Juang and Pappa 1985) applied to the
  free response ``y_k = C A^k x_0``, which is a sequence of Markov parameters; the poles come
  from the shift invariance of the extended observability matrix (Kung's realization), not
  from a regression of one snapshot on the previous one.
- :func:`optimized_dmd` and :func:`bop_dmd`: the nonlinear least-squares fit of a sum of
  damped exponentials ``Y ~ Phi diag(exp(lambda t)) b`` by variable projection (Askham and
  Kutz 2018), and its bagging (Sashidhar and Kutz 2022), which averages the fits on random
  subsets of the snapshots and gives an uncertainty of each pole. The fit is unbiased under
  measurement noise, where exact DMD is not; it takes a few ms per window.

All return :class:`toolbox.analysis.dmd.DmdResult`, poles sorted by descending real part, so that
the estimators are interchangeable. PyDMD's ``BOPDMD`` (2025.8.1) was measured against this
implementation (see ``benchmarks/README.md``): 1.3 s per 19 x 100 window at rank 4 without
bagging and 25 s with 20 trials, against a few ms here, with the same poles; it is not used.

References
----------
J.-N. Juang and R. S. Pappa, "An eigensystem realization algorithm for modal parameter
identification and model reduction", J. Guid. Control Dyn. 8(5), 1985.

S. Y. Kung, "A new identification and model reduction algorithm via singular value
decomposition", Proc. 12th Asilomar Conf. Circuits, Systems and Computers, 1978.

T. Askham and J. N. Kutz, "Variable projection methods for an optimized dynamic mode
decomposition", SIAM J. Appl. Dyn. Syst. 17(1), 2018.

D. Sashidhar and J. N. Kutz, "Bagging, optimized dynamic mode decomposition for robust, stable
forecasting with spatial and temporal uncertainty quantification", Phil. Trans. R. Soc. A 380,
2022.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from toolbox.analysis.dmd import (
    DmdInputError,
    DmdResult,
    _complex,
    _continuous,
    _default_delays,
    _delay_embed,
    _frozen,
    _optional_count,
    _positive_finite,
    _snapshot_matrix,
    _thin_svd,
    estimate_modes,
    pair_eigenvalues,
)
from toolbox.analysis.svd_rank import svht_rank

__all__ = ["BopDmdResult", "bop_dmd", "era", "optimized_dmd"]

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]


def _rank_or_svht(
    rank: int | None, s: FloatArray, shape: tuple[int, int], *, minimum: int = 2
) -> int:
    numerical = int(np.count_nonzero(s > 1e-10 * s[0])) if s.size and s[0] > 0 else 0
    if numerical == 0:
        raise DmdInputError("Y: expected data of numerical rank >= 1, got all-zero snapshots")
    if rank is None:
        return svht_rank(s, shape, minimum=minimum)
    if rank > numerical:
        raise DmdInputError(
            f"rank: rank above the data rank: expected at most the numerical rank {numerical}, "
            f"got {rank}"
        )
    return rank


def _sorted_result(
    mu: ComplexArray,
    modes: ComplexArray,
    amplitudes: ComplexArray,
    *,
    method: str,
    dt_s: float,
    delays: int,
    singular_values: FloatArray,
) -> DmdResult:
    lam = _continuous(mu, dt_s)
    order = np.lexsort((-lam.imag, -lam.real))
    modes = modes[:, order]
    norms = np.linalg.norm(modes, axis=0)
    projected = modes / np.where(norms > 0, norms, 1.0)
    return DmdResult(
        eigenvalues=_frozen(lam[order]),
        discrete_eigenvalues=_frozen(mu[order]),
        modes=_frozen(np.ascontiguousarray(modes)),
        projected_modes=_frozen(np.ascontiguousarray(projected)),
        amplitudes=_frozen(amplitudes[order]),
        rank=int(mu.size),
        method=method,
        dt_s=dt_s,
        delays=delays,
        singular_values=_frozen(singular_values),
    )


# --------------------------------------------------------------------------------------------------
# ERA
# --------------------------------------------------------------------------------------------------


def era(
    Y: ArrayLike,
    dt_s: float,
    *,
    rank: int | None = None,
    block_rows: int | None = None,
) -> DmdResult:
    r"""Poles and mode shapes of a ringdown by the eigensystem realization algorithm.

    Parameters
    ----------
    Y : array_like, shape (channels, snapshots)
        The free response, one column per sample (at least 3), equally spaced by ``dt_s``.
    dt_s : float
        Sampling interval (s).
    rank : int or None
        Model order (number of poles). ``None``: the optimal hard threshold of the singular
        values of the block Hankel matrix (:func:`toolbox.analysis.svd_rank.svht_rank`), at least 2.
    block_rows : int or None
        Block rows ``p`` of the Hankel matrix; ``None``: as the delays of ``"hankel"`` DMD,
        ``max(2, snapshots // (channels + 1))`` (about square), raised to ``channels (p - 1) >=
        rank`` when ``rank`` is given.

    Returns
    -------
    DmdResult
        ``method == "era"``; ``delays`` is ``p``; ``singular_values`` those of the Hankel
        matrix; ``modes`` are ``C w_i`` scaled so that ``modes @ diag(mu**k) @ amplitudes``
        reconstructs ``Y[:, k]``.

    Notes
    -----
    With the block Hankel matrix ``H`` (block ``(i, j)`` = ``Y[:, i + j]``), its SVD truncated
    to the rank ``H = U_r S_r V_r^T``, the extended observability matrix is
    ``Gamma = U_r S_r^{1/2}`` and the state sequence ``S_r^{1/2} V_r^T``. The state matrix solves
    the shift invariance ``Gamma_up A = Gamma_down`` (``Gamma`` without its last and its first
    block row) in least squares; ``C`` is the first block row of ``Gamma``. On noise-free data of
    ``n`` poles the rank is ``n`` and the poles are exact.

    Examples
    --------
    >>> t = 0.02 * np.arange(80)
    >>> z = np.exp((-0.3 + 4.0j) * t)
    >>> res = era(np.vstack((z.real, z.imag)), 0.02)
    >>> np.round(res.eigenvalues, 8)
    array([-0.3+4.j, -0.3-4.j])
    """
    data = _snapshot_matrix(Y, name="Y")
    dt = _positive_finite(dt_s, name="dt_s")
    r_in = _optional_count(rank, name="rank")
    p_in = _optional_count(block_rows, name="block_rows")
    channels, snapshots = data.shape
    if p_in is None:
        p = _default_delays(channels, snapshots, None)
        if r_in is not None:
            p = max(p, 1 + -(-r_in // channels))
        p = min(p, snapshots - 1)
    else:
        p = p_in
    if p < 2 or p > snapshots - 1:
        raise DmdInputError(
            f"block_rows: expected an integer in [2, snapshots - 1 = {snapshots - 1}], got {p}"
        )
    H = _delay_embed(data, p) if p <= snapshots - 2 else _hankel(data, p)
    U, s, Vh = _thin_svd(H)
    r = _rank_or_svht(r_in, s, H.shape)
    if r > channels * (p - 1):
        raise DmdInputError(
            f"rank: expected at most channels * (block_rows - 1) = {channels * (p - 1)}, got {r}"
        )
    root = np.sqrt(s[:r])
    gamma = U[:, :r] * root
    A = np.linalg.lstsq(gamma[:-channels], gamma[channels:], rcond=None)[0]
    mu, w = np.linalg.eig(A)
    mu, w = _complex(mu), _complex(w)
    x0 = root * Vh[:r, 0]
    amplitudes = _complex(np.linalg.solve(w, x0.astype(w.dtype)))
    modes = _complex(gamma[:channels] @ w)
    return _sorted_result(mu, modes, amplitudes, method="era", dt_s=dt, delays=p,
                          singular_values=s)  # fmt: skip


def _hankel(data: NDArray[np.inexact], p: int) -> NDArray[np.inexact]:
    """Block Hankel matrix with ``p`` block rows (``snapshots - p + 1`` columns)."""
    width = data.shape[1] - p + 1
    return np.vstack([data[:, j : j + width] for j in range(p)])


# --------------------------------------------------------------------------------------------------
# Optimized DMD by variable projection
# --------------------------------------------------------------------------------------------------


def _varpro(
    Zt: ComplexArray, t: FloatArray, alpha: ComplexArray, *, max_iter: int, tol: float
) -> tuple[ComplexArray, ComplexArray]:
    """Levenberg–Marquardt on ``min_alpha ||(I - Phi Phi^+) Zt||_F`` (Kaufman's Jacobian)."""
    r = alpha.size

    def evaluate(a: ComplexArray) -> tuple[float, ComplexArray, ComplexArray, ComplexArray]:
        phi = np.exp(np.outer(t, a))
        q, rr = np.linalg.qr(phi)
        coef = q.conj().T @ Zt
        res = Zt - q @ coef
        return (
            float(np.vdot(res, res).real),
            res,
            _complex(phi),
            _complex(np.linalg.solve(rr, coef)),
        )

    cost, res, phi, B = evaluate(alpha)
    lm = 1e-3
    for _ in range(max_iter):
        # d(Phi B)/d alpha_i = (t * phi_i) b_i^T, projected on the complement of range(Phi)
        d = (t[None, :, None] * phi.T[:, :, None]) * B[:, None, :]  # (r, T, k)
        q, _ = np.linalg.qr(phi)
        d = d - np.einsum("tj,ijk->itk", q, np.einsum("tj,itk->ijk", q.conj(), d))
        Jc = -d.reshape(r, -1).T  # complex Jacobian wrt Re alpha; wrt Im alpha: 1j * Jc
        J = np.block([[Jc.real, -Jc.imag], [Jc.imag, Jc.real]])
        rv = np.concatenate((res.real.ravel(), res.imag.ravel()))
        g = J.T @ rv
        JtJ = J.T @ J
        diag = np.diag(JtJ).copy()
        improved = False
        for _ in range(8):
            step = np.linalg.solve(JtJ + lm * np.diag(diag + 1e-15), -g)
            trial = alpha + step[:r] + 1j * step[r:]
            c_new, res_new, phi_new, B_new = evaluate(trial)
            if c_new < cost:
                improved = True
                converged = (cost - c_new) <= tol * max(cost, 1e-300) or float(
                    np.abs(step).max()
                ) <= tol * (1.0 + float(np.abs(alpha).max()))
                alpha, cost, res, phi, B = trial, c_new, res_new, phi_new, B_new
                lm = max(lm / 3.0, 1e-12)
                break
            lm *= 4.0
        if not improved or converged:
            break
    return alpha, B


def _initial_alpha(Z: NDArray[np.inexact], dt: float, r: int) -> ComplexArray:
    mu = estimate_modes(Z, dt, method="exact", rank=r).discrete_eigenvalues
    mu = np.where(np.abs(mu) > 1e-6, mu, 1e-6)
    return _continuous(_complex(mu), dt)


def _fit(
    data: NDArray[np.inexact], t: FloatArray, Ur: NDArray[np.inexact], alpha0: ComplexArray,
    *, max_iter: int, tol: float,
) -> tuple[ComplexArray, ComplexArray, ComplexArray]:  # fmt: skip
    """Poles, unit modes and amplitudes of the fit of ``data`` at times ``t`` (``t[0]`` = 0)."""
    Zt = _complex((Ur.conj().T @ data).T)
    alpha, B = _varpro(Zt, t, alpha0, max_iter=max_iter, tol=tol)
    modes = Ur @ B.T  # (channels, r): column i is phi_i b_i
    amplitudes = np.linalg.norm(modes, axis=0)
    return alpha, _complex(modes / np.where(amplitudes > 0, amplitudes, 1.0)), _complex(amplitudes)


def optimized_dmd(
    Y: ArrayLike,
    dt_s: float,
    *,
    rank: int | None = None,
    max_iter: int = 30,
    tol: float = 1e-10,
) -> DmdResult:
    r"""Optimized DMD: the least-squares fit of ``rank`` damped exponentials to the snapshots.

    Parameters
    ----------
    Y : array_like, shape (channels, snapshots)
        Snapshots, one column per sample (at least 3), spaced by ``dt_s``.
    dt_s : float
        Sampling interval (s).
    rank : int or None
        Number of poles; ``None``: the optimal hard threshold of the singular values of the
        delay-embedded ``Y`` (the block Hankel matrix of :func:`era`), at least 2 and at most
        the numerical rank of ``Y``.
    max_iter : int
        Levenberg–Marquardt iterations at most.
    tol : float
        Stop when the relative decrease of the residual is below ``tol``.

    Returns
    -------
    DmdResult
        ``method == "optdmd"``; ``modes`` have unit norm and ``amplitudes`` their scale, so that
        ``modes @ diag(mu**k) @ amplitudes`` reconstructs ``Y[:, k]``.

    Notes
    -----
    With ``U_r`` the ``rank`` leading left singular vectors of ``Y`` and ``Z = U_r^H Y``, the
    poles minimize ``||Z^T - Phi(lambda) B||_F`` with ``Phi_{k i} = exp(lambda_i t_k)``; ``B`` is
    eliminated (variable projection, Golub and Pereyra), the Jacobian is Kaufman's, the
    iteration Levenberg–Marquardt from the poles of exact DMD (Askham and Kutz 2018). Every
    snapshot enters as data, none as a regressor, so that measurement noise does not bias the
    damping.

    Examples
    --------
    >>> t = 0.02 * np.arange(80)
    >>> z = np.exp((-0.3 + 4.0j) * t)
    >>> res = optimized_dmd(np.vstack((z.real, z.imag)), 0.02)
    >>> np.round(res.eigenvalues, 8)
    array([-0.3+4.j, -0.3-4.j])
    """
    data = _snapshot_matrix(Y, name="Y")
    dt = _positive_finite(dt_s, name="dt_s")
    r_in = _optional_count(rank, name="rank")
    n_iter = _optional_count(max_iter, name="max_iter")
    stop = _positive_finite(tol, name="tol")
    U, s, _ = _thin_svd(data)
    if r_in is None:
        # the threshold of the delay-embedded data (as ERA): a matrix with few channels has too
        # few singular values for the median rule
        p = _default_delays(data.shape[0], data.shape[1], None)
        H = _delay_embed(data, p)
        s_h = np.linalg.svd(H, compute_uv=False)
        numerical = int(np.count_nonzero(s > 1e-10 * s[0])) if s[0] > 0 else 0
        if numerical == 0:
            raise DmdInputError("Y: expected data of numerical rank >= 1, got all-zero snapshots")
        r = min(svht_rank(s_h, H.shape, minimum=2), numerical)
    else:
        r = _rank_or_svht(r_in, s, data.shape)
    t = np.asarray(dt * np.arange(data.shape[1]), dtype=np.float64)
    alpha0 = _initial_alpha(data, dt, min(r, data.shape[1] - 1))
    alpha, modes, b = _fit(data, t, U[:, :r], alpha0, max_iter=n_iter or 30, tol=stop)
    return _sorted_result(np.exp(alpha * dt), modes, b, method="optdmd", dt_s=dt, delays=1,
                          singular_values=s)  # fmt: skip


@dataclass(frozen=True)
class BopDmdResult:
    """Bagged optimized DMD: the fit on all snapshots and the statistics of the bagged fits.

    Attributes
    ----------
    fit : DmdResult
        :func:`optimized_dmd` on every snapshot (its poles start every trial).
    eigenvalues : ndarray of complex, shape (rank,)
        Mean over the trials of the poles matched to ``fit.eigenvalues`` (same order), 1/s.
    eigenvalue_std : ndarray of complex, shape (rank,)
        Standard deviation over the trials of the real and of the imaginary part (as
        ``std(Re) + 1j std(Im)``).
    trials : int
        Number of bagged fits.
    """

    fit: DmdResult
    eigenvalues: ComplexArray
    eigenvalue_std: ComplexArray
    trials: int


def bop_dmd(
    Y: ArrayLike,
    dt_s: float,
    *,
    rank: int | None = None,
    trials: int = 20,
    trial_fraction: float = 0.6,
    seed: int = 0,
    max_iter: int = 30,
) -> BopDmdResult:
    """Bagging, optimized DMD (Sashidhar and Kutz 2022): the mean and spread of the poles.

    Parameters
    ----------
    Y : array_like, shape (channels, snapshots)
        Snapshots spaced by ``dt_s``.
    dt_s : float
        Sampling interval (s).
    rank : int or None
        As in :func:`optimized_dmd`.
    trials : int
        Number of bagged fits.
    trial_fraction : float
        Fraction of the snapshots drawn (without replacement, kept in time order) per trial,
        in ``(0, 1]``.
    seed : int
        Seed of the draws.
    max_iter : int
        Levenberg–Marquardt iterations per fit.

    Returns
    -------
    BopDmdResult

    Notes
    -----
    Every trial fits the same POD basis ``U_r`` on its own subset of times, starting from the
    poles of the full fit; its poles are matched to those of the full fit at minimum total
    distance (:func:`toolbox.analysis.dmd.pair_eigenvalues`) before averaging.
    """
    data = _snapshot_matrix(Y, name="Y")
    dt = _positive_finite(dt_s, name="dt_s")
    n_trials = _optional_count(trials, name="trials") or 1
    frac = _positive_finite(trial_fraction, name="trial_fraction")
    if frac > 1.0:
        raise DmdInputError(f"trial_fraction: expected a value in (0, 1], got {frac!r}")
    n_iter = _optional_count(max_iter, name="max_iter") or 30
    fit = optimized_dmd(data, dt, rank=rank, max_iter=n_iter)
    r = fit.rank
    U = _thin_svd(data)[0][:, :r]
    t = np.asarray(dt * np.arange(data.shape[1]), dtype=np.float64)
    size = max(r + 1, int(math.floor(frac * data.shape[1])))
    size = min(size, data.shape[1])
    rng = np.random.default_rng(seed)
    alpha0 = _complex(np.where(np.isfinite(fit.eigenvalues), fit.eigenvalues, -1.0 / dt))
    samples = np.empty((n_trials, r), dtype=np.complex128)
    for k in range(n_trials):
        idx = np.sort(rng.choice(data.shape[1], size=size, replace=False))
        alpha, _, _ = _fit(data[:, idx], t[idx], U, alpha0, max_iter=n_iter, tol=1e-10)
        samples[k] = alpha[pair_eigenvalues(alpha, alpha0).indices]
    mean = samples.real.mean(axis=0) + 1j * samples.imag.mean(axis=0)
    std = samples.real.std(axis=0) + 1j * samples.imag.std(axis=0)
    return BopDmdResult(fit=fit, eigenvalues=_frozen(_complex(mean)),
                        eigenvalue_std=_frozen(_complex(std)), trials=n_trials)  # fmt: skip
