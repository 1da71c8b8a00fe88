"""Dynamic mode decomposition (DMD) of PMU snapshots: the paper's eqs. (18)–(21).

The DRL controller sees the grid as a black box; the eigenvalues its reward needs are estimated
from the measured generator angles and speeds by DMD. Given ``Y`` of shape
``(channels, snapshots)`` sampled every ``dt_s`` seconds, ``X = Y[:, :-1]`` and ``Y' = Y[:, 1:]``
(eq. (18)) are related by a linear map ``Y' ≈ A X`` whose eigenvalues ``mu`` are the discrete
poles; ``lambda = log(mu) / dt_s`` are the continuous ones.

Four estimators are offered by name (``method``):

- ``"exact"``: exact DMD (Tu et al. 2014), eqs. (18)–(21), with the exact modes ``Y' V S^-1 w``
  as well as the paper's projected modes ``U w`` (eq. (21b)).
- ``"tls"``: total-least-squares DMD (Hemati et al. 2017), which removes the bias that noise in
  ``X`` gives the damping of exact DMD.
- ``"fb"``: forward–backward DMD (Dawson et al. 2016), the geometric mean of the forward and the
  inverted backward operators, which cancels the same bias to first order.
- ``"hankel"``: exact DMD on delay-embedded snapshots, for few channels (fewer channels than
  the number of poles sought).

On a 20 x 100 window exact DMD takes about 0.15 ms, FB 0.25 ms and TLS 0.45 ms
(``benchmarks/bench_dmd.py``).

References
----------
P. J. Schmid, "Dynamic mode decomposition of numerical and experimental data", J. Fluid Mech.
656, 2010.

J. H. Tu, C. W. Rowley, D. M. Luchtenburg, S. L. Brunton and J. N. Kutz, "On dynamic mode
decomposition: theory and applications", J. Comput. Dyn. 1(2), 2014.

M. S. Hemati, C. W. Rowley, E. A. Deem and L. N. Cattafesta, "De-biasing the dynamic mode
decomposition for applied Koopman spectral analysis of noisy datasets", Theor. Comput. Fluid
Dyn. 31, 2017.

S. T. M. Dawson, M. S. Hemati, M. O. Williams and C. W. Rowley, "Characterizing and correcting
for the effect of sensor noise in the dynamic mode decomposition", Exp. Fluids 57, 2016.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal, NamedTuple, TypeVar, get_args

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import linear_sum_assignment

__all__ = [
    "METHODS",
    "DmdInputError",
    "DmdResult",
    "EigenvaluePairing",
    "Method",
    "estimate_modes",
    "pair_eigenvalues",
]

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]
IntArray = NDArray[np.int64]
#: Snapshot data and what is computed from it: real (PMU measurements) or complex.
DataArray = NDArray[np.inexact[Any]]
_ArrayT = TypeVar("_ArrayT", bound=NDArray[Any])

Method = Literal["exact", "tls", "fb", "hankel"]
#: The valid values of ``method``, in the order the documentation lists them.
METHODS: tuple[str, ...] = get_args(Method)

#: Default relative tolerance of the numerical rank: singular values ``> RANK_TOL * sigma_max``.
RANK_TOL = 1e-10


class DmdInputError(ValueError):
    """An input of the DMD routines is invalid (the message names it, expected vs got)."""


# --------------------------------------------------------------------------------------------------
# Result
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class DmdResult:
    """The poles, modes and amplitudes estimated by :func:`estimate_modes`.

    All arrays are read-only. The ``rank`` poles are sorted by descending real part (least
    damped first); a complex-conjugate pair, whose real parts are equal, has its member with
    positive imaginary part first.

    Attributes
    ----------
    eigenvalues : ndarray of complex, shape (rank,)
        Continuous-time poles ``lambda = log(mu) / dt_s`` (1/s), principal branch of the log:
        ``-pi/dt_s < Im lambda <= pi/dt_s``. A pole beyond the Nyquist frequency
        ``1 / (2 dt_s)`` Hz aliases into that band. ``mu = 0`` gives ``-inf``.
    discrete_eigenvalues : ndarray of complex, shape (rank,)
        Eigenvalues ``mu`` of the reduced operator ``F`` (eq. (21a)), per sample.
    modes : ndarray of complex, shape (channels, rank)
        Exact DMD modes ``Phi = Y' V S^-1 w`` (Tu et al.), one column per pole; for ``"hankel"``
        the rows of the first delay block, i.e. of the measured channels. Columns have the
        scale they come with (no normalisation); ``amplitudes`` are fitted to that scale.
    projected_modes : ndarray of complex, shape (channels, rank)
        The paper's modes ``U w`` (eq. (21b)), unit 2-norm before any restriction to the first
        delay block. In the column space of ``X``; equal in direction to ``modes`` on
        noise-free data from a linear system.
    amplitudes : ndarray of complex, shape (rank,)
        ``b``, the least-squares fit ``modes @ b ≈ Y[:, 0]`` (for ``"hankel"``: the stacked
        modes fitted to the first stacked snapshot, i.e. to ``Y[:, :delays]``), so that
        ``modes @ diag(mu**k) @ b`` reconstructs snapshot ``k``.
    rank : int
        Number of poles (the truncation rank of the SVD of eq. (19)).
    method : str
        One of :data:`METHODS`.
    dt_s : float
        Sampling interval (s).
    delays : int
        Number of delay blocks stacked (``1`` for the methods other than ``"hankel"``).
    singular_values : ndarray of float, shape (min(rows, columns),)
        All singular values of the snapshot matrix ``X`` of eq. (19), descending (for
        ``"hankel"`` of the delay-embedded ``X``); the numerical rank is counted on them.
    """

    eigenvalues: ComplexArray
    discrete_eigenvalues: ComplexArray
    modes: ComplexArray
    projected_modes: ComplexArray
    amplitudes: ComplexArray
    rank: int
    method: str
    dt_s: float
    delays: int
    singular_values: FloatArray

    @property
    def natural_freq_hz(self) -> FloatArray:
        """Natural frequency ``|lambda| / (2 pi)`` (Hz), as python-control's ``damp``."""
        return np.abs(self.eigenvalues) / (2.0 * np.pi)

    @property
    def damped_freq_hz(self) -> FloatArray:
        """Damped (oscillation) frequency ``Im lambda / (2 pi)`` (Hz), signed."""
        return self.eigenvalues.imag / (2.0 * np.pi)

    @property
    def zeta(self) -> FloatArray:
        """Damping ratio ``zeta = -Re lambda / |lambda|``, a fraction.

        python-control's convention: a stable real pole has ``zeta = 1`` (``lambda = -inf``,
        from ``mu = 0``, included), an unstable real pole ``zeta = -1``; a pole at the origin
        has no damping ratio (``nan``).
        """
        lam = self.eigenvalues
        magnitude = np.abs(lam)
        out = np.full(magnitude.shape, np.nan)
        np.divide(-lam.real, magnitude, out=out, where=(magnitude > 0.0) & np.isfinite(magnitude))
        infinite_real = np.isinf(lam.real) & (lam.imag == 0.0)
        out[infinite_real] = -np.sign(lam.real[infinite_real])
        return out


class EigenvaluePairing(NamedTuple):
    """Result of :func:`pair_eigenvalues`; unpacks as ``(indices, abs_errors)``."""

    indices: IntArray
    """``indices[j]`` is the index of the estimated eigenvalue matched to ``reference[j]``."""
    abs_errors: FloatArray
    """``|estimated[indices[j]] - reference[j]|``."""


# --------------------------------------------------------------------------------------------------
# Input validation: one helper per input kind
# --------------------------------------------------------------------------------------------------


def _snapshot_matrix(value: ArrayLike, *, name: str) -> DataArray:
    """``value`` as a finite 2-D float64 or complex128 array of >= 3 snapshots, or raise."""
    array = np.asarray(value)
    if array.ndim != 2:
        raise DmdInputError(
            f"{name}: expected a 2-D array (channels, snapshots), got {array.ndim} dimension(s) "
            f"with shape {array.shape}"
        )
    if array.dtype.kind not in "biufc":
        raise DmdInputError(f"{name}: expected numbers, got dtype {array.dtype}")
    data: DataArray = array.astype(
        np.complex128 if array.dtype.kind == "c" else np.float64, copy=False
    )
    if data.shape[1] < 3:
        raise DmdInputError(f"{name}: expected at least 3 snapshots (columns), got {data.shape[1]}")
    if data.shape[0] < 1:
        raise DmdInputError(f"{name}: expected at least 1 channel (row), got 0")
    finite = np.isfinite(data)
    if not finite.all():
        channel, snapshot = np.argwhere(~finite)[0]
        raise DmdInputError(
            f"{name}: expected finite values, got {data[channel, snapshot]!r} at channel "
            f"{channel}, snapshot {snapshot} (0-based; the first non-finite entry)"
        )
    return data


def _positive_finite(value: object, *, name: str) -> float:
    """``value`` as a positive finite float, or raise."""
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise DmdInputError(f"{name}: expected a positive finite number, got {value!r}")
    number = float(value)
    if not (math.isfinite(number) and number > 0.0):
        raise DmdInputError(f"{name}: expected a positive finite number, got {number!r}")
    return number


def _optional_count(value: object, *, name: str) -> int | None:
    """``value`` as an int >= 1, ``None`` passed through, or raise."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise DmdInputError(f"{name}: expected an integer >= 1 or None, got {value!r}")
    if value < 1:
        raise DmdInputError(f"{name}: expected an integer >= 1 or None, got {int(value)}")
    return int(value)


def _method(value: object) -> Method:
    """``value`` as one of :data:`METHODS`, or raise listing them."""
    if not isinstance(value, str) or value not in METHODS:
        valid = ", ".join(repr(m) for m in METHODS)
        raise DmdInputError(f"method: expected one of {valid}, got {value!r}")
    method: Method = value  # type: ignore[assignment]
    return method


def _eigenvalue_vector(value: ArrayLike, *, name: str) -> ComplexArray:
    """``value`` as a finite 1-D complex128 array, or raise."""
    array = np.asarray(value)
    if array.ndim != 1:
        raise DmdInputError(f"{name}: expected a 1-D array, got shape {array.shape}")
    if array.dtype.kind not in "biufc":
        raise DmdInputError(f"{name}: expected numbers, got dtype {array.dtype}")
    vector = array.astype(np.complex128, copy=False)
    finite = np.isfinite(vector)
    if not finite.all():
        k = int(np.flatnonzero(~finite)[0])
        raise DmdInputError(f"{name}: expected finite values, got {vector[k]!r} at index {k}")
    return vector


def _truncation_rank(
    rank: int | None, singular_values: FloatArray, *, rows: int, columns: int, rank_tol: float
) -> int:
    """The SVD truncation rank: ``rank``, or the numerical rank when ``None``; checked."""
    if rank is not None:
        if rank > columns:
            raise DmdInputError(
                f"Y: rank {rank} needs at least {rank} snapshot pairs (X columns), got "
                f"{columns}: fewer snapshots than needed for the rank"
            )
        if rank > rows:
            raise DmdInputError(
                f"rank: expected at most min(rows of X, columns of X) = {min(rows, columns)}, "
                f"got {rank}"
            )
    sigma_max = singular_values[0] if singular_values.size else 0.0
    numerical_rank = int(np.count_nonzero(singular_values > rank_tol * sigma_max))
    if numerical_rank == 0:
        raise DmdInputError("Y: expected data of numerical rank >= 1, got all-zero snapshots")
    if rank is None:
        return numerical_rank
    if rank > numerical_rank:
        raise DmdInputError(
            f"rank: rank above the data rank: expected at most the numerical rank "
            f"{numerical_rank} of X (singular values > rank_tol={rank_tol:g} * sigma_max), "
            f"got {rank}"
        )
    return rank


def _default_delays(channels: int, snapshots: int, rank: int | None) -> int:
    """The documented default number of delay blocks of ``"hankel"``."""
    delays = max(2, snapshots // (channels + 1))  # stacked X about square
    if rank is not None:
        delays = max(delays, -(-2 * rank // channels))  # channels * delays >= 2 * rank
    return max(1, min(delays, snapshots - 2))


def _delay_embed(data: DataArray, delays: int) -> DataArray:
    """Stack ``delays`` time-shifted copies: block ``j`` holds snapshots ``j .. j + m - delays``."""
    channels, snapshots = data.shape
    if delays > snapshots - 2:
        raise DmdInputError(
            f"delays: expected at most snapshots - 2 = {snapshots - 2} (the stacked data needs "
            f"3 snapshots), got {delays}"
        )
    if delays == 1:
        return data
    width = snapshots - delays + 1
    windows = np.lib.stride_tricks.sliding_window_view(data, width, axis=1)  # (c, d, width)
    stacked: DataArray = windows.transpose(1, 0, 2).reshape(channels * delays, width)
    return stacked


# --------------------------------------------------------------------------------------------------
# The reduced operators
# --------------------------------------------------------------------------------------------------


def _thin_svd(A: DataArray) -> tuple[DataArray, FloatArray, DataArray]:
    """Thin SVD ``A = U diag(s) Vh`` (eq. (19)); a wide ``A`` is decomposed as ``A^T``.

    LAPACK is faster on the tall layout (``A^T = P s Q^H`` gives ``U = (Q^H)^T``,
    ``Vh = P^T``, valid for complex ``A`` too).
    """
    if A.shape[0] < A.shape[1]:
        P, s, Qh = np.linalg.svd(A.T, full_matrices=False)
        return Qh.T, s.astype(np.float64, copy=False), P.T
    U, s, Vh = np.linalg.svd(A, full_matrices=False)
    return U, s.astype(np.float64, copy=False), Vh


class _Reduced(NamedTuple):
    """Eigen-decomposition of a reduced operator and what the modes are built from."""

    mu: ComplexArray  # eigenvalues, shape (r,)
    w: ComplexArray  # eigenvectors, shape (r, r)
    basis: DataArray  # U_r: projected modes are basis @ w
    lift: DataArray  # Y' V S^-1: exact modes are lift @ w


def _exact_reduced(
    Yp: DataArray, U: DataArray, s: FloatArray, Vh: DataArray, r: int
) -> tuple[DataArray, DataArray, DataArray]:
    """``U_r``, ``Y' V_r S_r^-1`` and ``F = U_r^H Y' V_r S_r^-1`` (eq. (20))."""
    Ur = U[:, :r]
    lift = (Yp @ Vh[:r].conj().T) / s[:r]
    F = Ur.conj().T @ lift
    return Ur, lift, F


def _exact(Yp: DataArray, r: int, svd: tuple[DataArray, FloatArray, DataArray]) -> _Reduced:
    """Exact DMD, eqs. (19)–(21)."""
    U, s, Vh = svd
    Ur, lift, F = _exact_reduced(Yp, U, s, Vh, r)
    mu, w = np.linalg.eig(F)
    return _Reduced(_complex(mu), _complex(w), Ur, lift)


#: Smallest eigenvalue of a Gram matrix, relative to its largest, down to which its square roots
#: stand for the singular values (``sigma_min >= 1e-3 sigma_max``: error below ``1e-12
#: sigma_max``); below it the Gram matrix has lost the digits and the SVD is used.
GRAM_FLOOR = 1e-6


def _gram(X: DataArray, Yp: DataArray) -> DataArray | None:
    """``Z Z^H`` of ``Z = [X; Y']`` for a wide ``Z`` (rows < columns), else None."""
    Z = np.vstack((X, Yp))
    if Z.shape[0] >= Z.shape[1]:
        return None
    gram: DataArray = Z @ Z.conj().T
    return gram


def _singular_values(X: DataArray, gram: DataArray | None) -> FloatArray:
    """Singular values of ``X``, descending: from its Gram block ``X X^H`` (the top-left block
    of ``gram``) when that is well conditioned (``GRAM_FLOOR``), else from the SVD."""
    if gram is not None:
        evals = np.linalg.eigvalsh(gram[: X.shape[0], : X.shape[0]])[::-1]
        if evals[0] > 0.0 and evals[-1] > GRAM_FLOOR * evals[0]:
            return np.asarray(np.sqrt(evals), dtype=np.float64)
    return np.linalg.svd(X.T, compute_uv=False).astype(np.float64, copy=False)


def _leading_subspace(
    X: DataArray, Yp: DataArray, r: int, gram: DataArray | None
) -> tuple[DataArray, DataArray]:
    """``X V_r`` and ``Y' V_r``, ``V_r`` the ``r`` leading right singular vectors of
    ``Z = [X; Y']`` (orthonormal columns).

    For a wide ``Z`` from the Hermitian eigen-decomposition of its Gram matrix
    ``Z Z^H = U S^2 U^H``: ``V_r = Z^H U_r S_r^-1``, so ``Z V_r = (Z Z^H) U_r S_r^-1`` needs
    neither ``V_r`` nor a product with the long snapshot dimension; faster than the SVD of ``Z``
    at the sizes of a DMD window. Only the subspace of ``V_r`` enters TLS DMD
    (``P = V_r V_r^H``). Should the ``r``-th squared singular value fall below ``1e-12`` of the
    largest (where the Gram matrix loses the digits) the SVD is used.
    """
    if gram is not None:
        evals, U = np.linalg.eigh(gram)
        top = evals[::-1][:r]
        if top[-1] > 1e-12 * top[0] and top[-1] > 0.0:
            ZV = (gram @ U[:, ::-1][:, :r]) / np.sqrt(top)
            return ZV[: X.shape[0]], ZV[X.shape[0] :]
    _, _, Zh = _thin_svd(np.vstack((X, Yp)))
    Vr = Zh[:r].conj().T
    return X @ Vr, Yp @ Vr


def _tls(X: DataArray, Yp: DataArray, r: int, gram: DataArray | None) -> _Reduced:
    """TLS DMD: exact DMD of ``X P``, ``Y' P``; ``P = V_r V_r^H`` from the SVD of ``[X; Y']``."""
    XV, YV = _leading_subspace(X, Yp, r, gram)  # X P = XV Vr^H, Y' P = YV Vr^H
    Ua, sa, Qh = _thin_svd(XV)  # X P = Ua Sa (Vr Qa)^H
    # Y' P (Vr Qa) Sa^-1 = YV Qa Sa^-1
    lift = (YV @ Qh.conj().T) / sa
    F = Ua.conj().T @ lift
    mu, w = np.linalg.eig(F)
    return _Reduced(_complex(mu), _complex(w), Ua, lift)


def _fb(
    Yp: DataArray,
    r: int,
    svd: tuple[DataArray, FloatArray, DataArray],
    rank_tol: float,
) -> _Reduced:
    """Forward–backward DMD: ``F = (F_f F_b^-1)^(1/2)``, the root nearest the forward poles."""
    U, s, Vh = svd
    Ur, lift, F_f = _exact_reduced(Yp, U, s, Vh, r)
    # Backward operator in the same POD basis: F_b = X~ Y~^+ with X~ = S_r V_r^H, Y~ = U_r^H Y'.
    # With Y~ = P T Q^H: F_b = (X~ Q) T^-1 P^H, so F_b^-1 = P T (X~ Q)^-1.
    Y_tilde = Ur.conj().T @ Yp
    P, t, Qh = _thin_svd(Y_tilde)
    if t[-1] <= rank_tol * t[0]:
        raise DmdInputError(
            f"Y: method 'fb' needs the shifted snapshots Y' of rank {r} in the POD basis of X, "
            f"got numerical rank {int(np.count_nonzero(t > rank_tol * t[0]))}"
        )
    G = s[:r, None] * (Vh[:r] @ Qh.conj().T)  # X~ Q
    M = np.linalg.solve(G.T, (F_f @ (P * t)).T).T  # F_f F_b^-1
    mu_sq, w = np.linalg.eig(M)
    mu = np.sqrt(_complex(mu_sq))  # principal root: Re mu >= 0
    # Branch: mu and -mu square to the same value; keep the one nearest a forward-DMD pole.
    mu_f = np.linalg.eigvals(F_f)
    keep = np.min(np.abs(mu[:, None] - mu_f[None, :]), axis=1)
    flip = np.min(np.abs(mu[:, None] + mu_f[None, :]), axis=1)
    mu = np.where(flip < keep, -mu, mu)
    return _Reduced(mu, _complex(w), Ur, lift)


# --------------------------------------------------------------------------------------------------
# Public functions
# --------------------------------------------------------------------------------------------------


def estimate_modes(
    Y: ArrayLike,
    dt_s: float,
    *,
    method: Method = "exact",
    rank: int | None = None,
    delays: int | None = None,
    rank_tol: float = RANK_TOL,
) -> DmdResult:
    r"""Estimate the poles and modes of sampled data by dynamic mode decomposition.

    Parameters
    ----------
    Y : array_like, shape (channels, snapshots)
        Snapshots (e.g. PMU rotor angles and speed deviations), one column per sample, equally
        spaced by ``dt_s``; real or complex, all finite, at least 3 columns.
    dt_s : float
        Sampling interval (s), positive.
    method : {"exact", "tls", "fb", "hankel"}
        Estimator; see Notes.
    rank : int or None
        Number of poles, i.e. the truncation rank ``r`` of the SVD (19). ``None``: the numerical
        rank of ``X``, the number of singular values ``> rank_tol * sigma_max``. An explicit
        rank must satisfy ``1 <= rank <= min(rows, columns)`` of ``X`` and must not exceed that
        numerical rank.
    delays : int or None
        Number of delay blocks ``d`` stacked by ``"hankel"`` (only that method accepts it).
        ``None``: ``d = max(2, snapshots // (channels + 1))``, which makes the stacked ``X``
        (``channels * d`` rows, ``snapshots - d`` columns) about square, raised if needed to
        ``channels * d >= 2 * rank`` when ``rank`` is given, and at most ``snapshots - 2``.
        Fewer delays are faster but noisier: in one example (2 channels x 100 snapshots, 30 dB SNR)
        the mean error of the real parts of 3 pole pairs fell from 0.27 1/s at ``d = 6`` (the
        least with ``2 d >= 2 * 6``) to 0.07 1/s at the default ``d = 33``.
    rank_tol : float
        Relative tolerance of the numerical rank (see ``rank``), positive.

    Returns
    -------
    DmdResult
        Continuous and discrete poles (sorted by descending real part), exact and projected
        modes, amplitudes, and the singular values of ``X``.

    Raises
    ------
    DmdInputError
        For an invalid input; the message names the argument and gives expected vs got.

    Notes
    -----
    ``"exact"``: with ``X = Y[:, :-1]`` and ``Y' = Y[:, 1:]`` (eq. (18)), the thin SVD
    ``X = U S V^H`` (eq. (19)) truncated to ``r``, the reduced operator

    .. math:: F = U^H Y' V S^{-1}  \qquad (20)

    and its eigen-decomposition ``F w_i = mu_i w_i`` (eq. (21a)) give the discrete poles; the
    exact modes are ``Phi = Y' V S^-1 W`` (Tu et al.) and the projected modes ``U W``
    (eq. (21b)). The continuous poles are ``lambda = log(mu) / dt_s`` on the principal branch,
    so only ``|Im lambda| < pi / dt_s`` (below the Nyquist frequency ``1 / (2 dt_s)`` Hz) can
    be resolved. The amplitudes solve ``min_b ||Phi b - Y[:, 0]||``.

    Exact DMD regresses ``Y'`` on a noisy ``X``: its poles are biased towards the origin of the
    ``mu`` plane, i.e. more damped. Two estimators remove this bias:

    ``"tls"`` (Hemati et al. 2017): with ``V_r`` the ``r`` leading right singular vectors of
    ``[X; Y']``, exact DMD of ``X V_r V_r^H`` and ``Y' V_r V_r^H`` at rank ``r``.

    ``"fb"`` (Dawson et al. 2016): in the POD basis ``U_r`` of ``X``, the forward operator
    ``F_f`` (eq. (20)) and the backward operator ``F_b = X~ Y~^+`` (``X~ = U_r^H X``,
    ``Y~ = U_r^H Y'``), and ``F = (F_f F_b^{-1})^{1/2}``. The root is taken on the eigenvalues
    of ``F_f F_b^{-1}`` (same eigenvectors): the principal root, i.e. ``scipy.linalg.sqrtm``,
    has ``Re mu >= 0`` and would fold every pole with ``|Im lambda| > pi / (2 dt_s)`` onto
    ``-mu``; each root's sign is therefore chosen to lie nearest the forward-DMD poles, which
    extends ``"fb"`` to the full Nyquist band. The modes are those of the forward operator's
    basis, ``Y' V S^-1 W`` and ``U_r W``.

    ``"hankel"``: exact DMD (not TLS) of the delay-embedded snapshots, block ``j`` of the
    stacked column ``k`` being ``Y[:, k + j]``, ``j = 0 .. delays - 1``; the modes are the rows
    of the first block. This resolves ``2 * (number of oscillatory modes)`` poles from fewer
    channels. ``singular_values`` and the rank limits refer to the stacked ``X``.

    References
    ----------
    See the module docstring: Tu et al. 2014 (exact DMD), Hemati et al. 2017 (TLS),
    Dawson et al. 2016 (forward–backward).

    Examples
    --------
    A 0.5 Hz mode with damping ratio 0.05 seen in two channels:

    >>> import numpy as np
    >>> lam = complex(-0.05 * np.pi / np.sqrt(1 - 0.05**2), np.pi)
    >>> t = 0.02 * np.arange(100)
    >>> z = np.exp(lam * t)
    >>> res = estimate_modes(np.vstack((z.real, z.imag)), 0.02, rank=2)
    >>> np.round(res.zeta, 6), np.round(res.damped_freq_hz, 6)
    (array([0.05, 0.05]), array([ 0.5, -0.5]))
    """
    data = _snapshot_matrix(Y, name="Y")
    dt = _positive_finite(dt_s, name="dt_s")
    chosen = _method(method)
    r_in = _optional_count(rank, name="rank")
    d_in = _optional_count(delays, name="delays")
    tol = _positive_finite(rank_tol, name="rank_tol")
    channels, snapshots = data.shape

    if chosen == "hankel":
        d = _default_delays(channels, snapshots, r_in) if d_in is None else d_in
        data = _delay_embed(data, d)
    elif d_in is not None:
        raise DmdInputError(f"delays: applies to method 'hankel' only, got {d_in} with {chosen!r}")
    else:
        d = 1

    X, Yp = data[:, :-1], data[:, 1:]
    gram = None
    if chosen == "tls":
        svd = None
        # The values only: TLS decomposes [X; Y'] itself, whose Gram matrix holds X X^H.
        gram = _gram(X, Yp)
        singular_values: FloatArray = _singular_values(X, gram)
    else:
        svd = _thin_svd(X)
        singular_values = svd[1]
    r = _truncation_rank(r_in, singular_values, rows=X.shape[0], columns=X.shape[1], rank_tol=tol)

    if svd is None:
        reduced = _tls(X, Yp, r, gram)
    elif chosen == "fb":
        reduced = _fb(Yp, r, svd, tol)
    else:
        reduced = _exact(Yp, r, svd)

    eigenvalues = _continuous(reduced.mu, dt)
    order = np.lexsort((-eigenvalues.imag, -eigenvalues.real))
    eigenvalues = eigenvalues[order]
    mu = reduced.mu[order]
    w = reduced.w[:, order]
    modes_full = reduced.lift @ w
    amplitudes = _complex(np.linalg.lstsq(modes_full, data[:, 0], rcond=None)[0])
    return DmdResult(
        eigenvalues=_frozen(eigenvalues),
        discrete_eigenvalues=_frozen(mu),
        modes=_frozen(modes_full[:channels]),
        projected_modes=_frozen((reduced.basis @ w)[:channels]),
        amplitudes=_frozen(amplitudes),
        rank=r,
        method=chosen,
        dt_s=dt,
        delays=d,
        singular_values=_frozen(singular_values),
    )


def pair_eigenvalues(estimated: ArrayLike, reference: ArrayLike) -> EigenvaluePairing:
    """Match estimated to reference eigenvalues at minimum total distance.

    Parameters
    ----------
    estimated : array_like of complex, shape (n_est,)
        Estimated eigenvalues (e.g. ``DmdResult.eigenvalues``).
    reference : array_like of complex, shape (n_ref,)
        Exact eigenvalues, ``n_ref <= n_est``; surplus estimates stay unmatched.

    Returns
    -------
    EigenvaluePairing
        ``(indices, abs_errors)``: ``estimated[indices[j]]`` is matched to ``reference[j]``, at
        distance ``abs_errors[j]``.

    Raises
    ------
    DmdInputError
        For non-1-D, non-numeric or non-finite input, or fewer estimates than references.

    Notes
    -----
    The assignment minimises ``sum_j |estimated[indices[j]] - reference[j]|`` over one-to-one
    matchings (``scipy.optimize.linear_sum_assignment``), so that one estimate cannot serve
    two references. The paper reports such absolute errors of the real and imaginary parts
    (Fig. 4: average below 0.10 and 0.13).

    Examples
    --------
    >>> pair = pair_eigenvalues([-1 + 2j, -0.5 - 3j], [-0.5 - 3j, -1 + 2j])
    >>> pair.indices.tolist(), pair.abs_errors.tolist()
    ([1, 0], [0.0, 0.0])
    """
    est = _eigenvalue_vector(estimated, name="estimated")
    ref = _eigenvalue_vector(reference, name="reference")
    if est.size < ref.size:
        raise DmdInputError(
            f"estimated: expected at least as many eigenvalues as reference ({ref.size}), "
            f"got {est.size}"
        )
    cost = np.abs(ref[:, None] - est[None, :])
    rows, cols = linear_sum_assignment(cost)
    indices = np.empty(ref.size, dtype=np.int64)
    indices[rows] = cols
    return EigenvaluePairing(indices=indices, abs_errors=cost[np.arange(ref.size), indices])


def _continuous(mu: ComplexArray, dt_s: float) -> ComplexArray:
    """``log(mu) / dt_s`` on the principal branch; ``mu = 0`` gives ``-inf + 0j``."""
    lam = np.empty(mu.shape, dtype=np.complex128)
    with np.errstate(divide="ignore"):
        lam.real = np.log(np.abs(mu)) / dt_s
    lam.imag = np.angle(mu) / dt_s
    return lam


def _complex(array: NDArray[Any]) -> ComplexArray:
    """``array`` as complex128, without a copy when it already is.

    ``eig`` of a real matrix with only real eigenvalues returns real arrays, and the log of a
    negative real ``mu`` must come out complex.
    """
    return np.asarray(array, dtype=np.complex128)


def _frozen(array: _ArrayT) -> _ArrayT:
    """Mark ``array`` read-only (no copy) and return it."""
    array.flags.writeable = False
    return array
