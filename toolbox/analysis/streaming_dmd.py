"""Recursive sliding-window DMD: the per-step update of the operator by rank-1 corrections.

The reward of the DRL agent needs the DMD poles of the last ``window`` samples at every control
step. Recomputing an SVD per step costs ``O(n^2 W)``; the full-rank DMD operator
``A = Y' X^+ = (Y' X^T)(X X^T)^-1`` of the window can instead be updated as the window slides,
by adding the newest snapshot pair and removing the oldest: two rank-1 changes of the Gram
matrix ``G = X X^T``, whose inverse follows by the Sherman–Morrison formula in ``O(n^2)``
(Zhang, Rowley, Deem and Cattafesta 2019, "windowed DMD"). The poles are then the eigenvalues
of the ``n x n`` operator. ``n`` is the number of channels times the number of delays.

References
----------
H. Zhang, C. W. Rowley, E. A. Deem and L. N. Cattafesta, "Online dynamic mode decomposition for
time-varying systems", SIAM J. Appl. Dyn. Syst. 18(3), 2019.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from toolbox.analysis.dmd import DmdInputError, _continuous, _optional_count, _positive_finite

__all__ = ["SlidingDmd"]

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]


class SlidingDmd:
    """Full-rank DMD of the last ``window`` snapshots, updated one snapshot at a time.

    Parameters
    ----------
    channels : int
        Measured channels per snapshot.
    window : int
        Snapshots in the window (``window - 1`` pairs), at least ``channels * delays + 2``
        so that ``X X^T`` of the delay-embedded pairs is invertible.
    dt_s : float
        Sampling interval (s).
    delays : int
        Delay blocks stacked per embedded snapshot (``1``: the channels themselves).
    refresh : int or None
        Recompute ``(X X^T)^-1`` from the stored window every ``refresh`` updates, which bounds
        the drift of the rank-1 down-dates; default ``window``.
    ridge : float
        Tikhonov term ``ridge * I`` added to ``X X^T`` (0 for the plain least squares).

    Notes
    -----
    With the embedded pairs ``(x_k, y_k)`` of the window, ``Q = sum y_k x_k^T`` and
    ``P = (sum x_k x_k^T)^-1``; the operator is ``A = Q P`` (exact DMD at full rank). Adding a
    pair is ``Q += y x^T``, ``P -= P x x^T P / (1 + x^T P x)``; removing one the same with the
    opposite sign (``1 - x^T P x``). Until the window is full, :meth:`update` returns ``None``.

    Examples
    --------
    >>> lam = -0.3 + 4.0j
    >>> z = np.exp(lam * 0.02 * np.arange(60))
    >>> dmd = SlidingDmd(channels=2, window=40, dt_s=0.02)
    >>> for k in range(60):
    ...     poles = dmd.update([z[k].real, z[k].imag])
    >>> np.round(np.sort_complex(poles), 8)
    array([-0.3-4.j, -0.3+4.j])
    """

    def __init__(
        self,
        *,
        channels: int,
        window: int,
        dt_s: float,
        delays: int = 1,
        refresh: int | None = None,
        ridge: float = 0.0,
    ) -> None:
        m = _optional_count(channels, name="channels")
        d = _optional_count(delays, name="delays")
        w = _optional_count(window, name="window")
        assert m is not None and d is not None and w is not None  # not None: ints given
        n = m * d
        if w < n + d + 1:
            raise DmdInputError(
                f"window: expected at least channels * delays + delays + 1 = {n + d + 1} "
                f"snapshots (an invertible X X^T), got {w}"
            )
        self.channels, self.delays, self.window, self.n = m, d, w, n
        self.dt_s = _positive_finite(dt_s, name="dt_s")
        self.refresh = _optional_count(refresh, name="refresh") or w
        if not (isinstance(ridge, int | float) and np.isfinite(ridge) and ridge >= 0):
            raise DmdInputError(f"ridge: expected a finite number >= 0, got {ridge!r}")
        self.ridge = float(ridge)
        self._buffer = np.zeros((w, m))  # ring buffer of the raw snapshots
        self._count = 0
        self._since = 0
        self._Q = np.zeros((n, n))
        self._P: FloatArray | None = None
        self.operator: FloatArray | None = None

    def _embedded(self, newest: int) -> FloatArray:
        """Embedded snapshot ending at raw index ``newest`` (newest block last)."""
        idx = [(newest - self.delays + 1 + j) % self.window for j in range(self.delays)]
        return self._buffer[idx].ravel()

    def _pairs(self) -> tuple[FloatArray, FloatArray]:
        """All embedded pairs (x, y) of the full window, as columns."""
        order = [(self._count - self.window + j) % self.window for j in range(self.window)]
        raw = self._buffer[order].T  # (m, W), oldest first
        cols = self.window - self.delays + 1
        H = np.vstack([raw[:, j : j + cols] for j in range(self.delays)])
        return H[:, :-1], H[:, 1:]

    def _rebuild(self) -> None:
        X, Yp = self._pairs()
        self._Q = Yp @ X.T
        self._P = np.asarray(np.linalg.inv(X @ X.T + self.ridge * np.eye(self.n)), dtype=np.float64)
        self._since = 0

    def update(self, snapshot: ArrayLike) -> ComplexArray | None:
        """Add the newest snapshot; the continuous poles of the window, or ``None`` until full.

        Parameters
        ----------
        snapshot : array_like, shape (channels,)
            The newest measurement.

        Returns
        -------
        ndarray of complex, shape (channels * delays,) or None
            ``log(eig(A)) / dt_s``, unsorted.
        """
        self.step(snapshot)
        return None if self.operator is None else self.poles()

    def step(self, snapshot: ArrayLike) -> None:
        """Add the newest snapshot and update the operator (no eigenvalues): the O(n^2) part."""
        value = np.asarray(snapshot, dtype=np.float64)
        if value.shape != (self.channels,) or not np.isfinite(value).all():
            raise DmdInputError(
                f"snapshot: expected {self.channels} finite values, got shape {value.shape}"
            )
        W, d = self.window, self.delays
        k = self._count
        x_old = y_old = np.zeros(0)
        if k >= W:
            # the oldest pair of the window: embedded snapshots ending at raw k - W + d - 1, + d
            x_old = self._embedded(k - W + d - 1)
            y_old = self._embedded(k - W + d)
        self._buffer[k % W] = value
        self._count = k + 1
        if self._count < W:
            return
        if self._P is None or self._since >= self.refresh:
            self._rebuild()
        else:
            x_new = self._embedded(k - 1)
            y_new = self._embedded(k)
            P = self._P
            self._Q += np.outer(y_new, x_new) - np.outer(y_old, x_old)
            Px = P @ x_new
            P = P - np.outer(Px, Px) / (1.0 + x_new @ Px)
            Px = P @ x_old
            self._P = P + np.outer(Px, Px) / (1.0 - x_old @ Px)
            self._since += 1
        assert self._P is not None
        self.operator = self._Q @ self._P

    def poles(self) -> ComplexArray:
        """Continuous poles ``log(eig(A)) / dt_s`` of the current operator (1/s)."""
        if self.operator is None:
            raise DmdInputError("update: expected a full window before poles(), got fewer")
        mu = np.linalg.eigvals(self.operator).astype(np.complex128)
        return _continuous(mu, self.dt_s)

    def eig(self) -> tuple[ComplexArray, ComplexArray]:
        """Continuous poles and the mode shapes (the newest delay block of the eigenvectors)."""
        if self.operator is None:
            raise DmdInputError("update: expected a full window before eig(), got fewer")
        mu, v = np.linalg.eig(self.operator)
        return _continuous(mu.astype(np.complex128), self.dt_s), v[-self.channels :].astype(
            np.complex128
        )
