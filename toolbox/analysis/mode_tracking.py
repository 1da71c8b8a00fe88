"""Tracking a mode across estimates by its shape: the modal assurance criterion (MAC).

Picking the inter-area pole of a DMD window by frequency alone confuses it with a local mode or
a noise pole of similar frequency; its mode shape (generators of one area swinging against the
other) identifies it. The MAC of two shapes is ``|a^H b|^2 / (|a|^2 |b|^2)`` (Allemang and
Brown 1982): 1 for parallel shapes, 0 for orthogonal ones, independent of scale and phase.

References
----------
R. J. Allemang and D. L. Brown, "A correlation coefficient for modal vector analysis",
Proc. 1st Int. Modal Analysis Conf., 1982.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from toolbox.analysis.dmd import DmdInputError

__all__ = ["TrackedMode", "modal_assurance", "track_mode"]

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]


class TrackedMode(NamedTuple):
    """Result of :func:`track_mode`."""

    pole: int
    """Index of the chosen pole (``-1``: none qualifies)."""
    eigenvalue: complex
    """The chosen pole (NaN when none qualifies), 1/s."""
    mac: float
    """Its MAC with the reference shape (NaN when none qualifies)."""


def modal_assurance(shapes: ArrayLike, reference: ArrayLike) -> FloatArray:
    """MAC of each column of ``shapes`` with the vector ``reference``.

    Parameters
    ----------
    shapes : array_like, shape (channels, k)
        Mode shapes, one per column (complex).
    reference : array_like, shape (channels,)
        Reference shape.

    Returns
    -------
    ndarray, shape (k,)
        ``|reference^H shapes_i|^2 / (|reference|^2 |shapes_i|^2)`` in ``[0, 1]``; 0 for a zero
        column.

    Examples
    --------
    >>> modal_assurance([[1.0, 1.0], [1.0j, -1.0j]], [2.0, 2.0j]).round(12).tolist()
    [1.0, 0.0]
    """
    S = np.asarray(shapes, dtype=np.complex128)
    ref = np.asarray(reference, dtype=np.complex128)
    if S.ndim != 2 or ref.ndim != 1 or S.shape[0] != ref.size:
        raise DmdInputError(
            f"shapes, reference: expected shapes (channels, k) and (channels,), got {S.shape} "
            f"and {ref.shape}"
        )
    ref_norm = float(np.vdot(ref, ref).real)
    if ref_norm == 0.0 or not np.isfinite(ref_norm):
        raise DmdInputError("reference: expected a finite non-zero shape")
    col = np.einsum("ij,ij->j", S.conj(), S).real
    num = np.abs(ref.conj() @ S) ** 2
    out = np.zeros(S.shape[1])
    np.divide(num, col * ref_norm, out=out, where=col > 0)
    return out


def track_mode(
    eigenvalues: ArrayLike,
    shapes: ArrayLike,
    reference: ArrayLike,
    *,
    freq_band_hz: tuple[float, float] = (0.1, 2.0),
    min_mac: float = 0.0,
) -> TrackedMode:
    """The pole whose shape matches ``reference`` best, among the oscillatory poles in a band.

    Parameters
    ----------
    eigenvalues : array_like of complex, shape (k,)
        Estimated poles (1/s).
    shapes : array_like, shape (channels, k)
        Their mode shapes.
    reference : array_like, shape (channels,)
        Shape of the mode to track (e.g. the model's inter-area shape in the measured channels,
        or the shape tracked in the previous window).
    freq_band_hz : (float, float)
        Only poles with ``lo <= Im lambda / (2 pi) <= hi`` (upper half-plane) and a finite
        value qualify.
    min_mac : float
        Only poles with MAC ``>= min_mac`` qualify.

    Returns
    -------
    TrackedMode
        ``(pole, eigenvalue, mac)``; ``pole = -1`` when no pole qualifies.

    Examples
    --------
    >>> lam = [-0.3 + 4.0j, -0.5 + 4.2j]
    >>> track_mode(lam, [[1.0, 1.0], [1.0, -1.0]], [1.0, 1.0]).pole
    0
    """
    lam = np.asarray(eigenvalues, dtype=np.complex128)
    S = np.asarray(shapes, dtype=np.complex128)
    if lam.ndim != 1 or S.ndim != 2 or S.shape[1] != lam.size:
        raise DmdInputError(
            f"eigenvalues, shapes: expected shapes (k,) and (channels, k), got {lam.shape} and "
            f"{S.shape}"
        )
    lo, hi = freq_band_hz
    if not (0.0 <= lo < hi):
        raise DmdInputError(f"freq_band_hz: expected 0 <= lo < hi, got {freq_band_hz!r}")
    mac = modal_assurance(S, reference)
    f_hz = lam.imag / (2 * np.pi)
    ok = np.isfinite(lam) & (f_hz >= lo) & (f_hz <= hi) & (mac >= min_mac)
    if not ok.any():
        return TrackedMode(-1, complex(np.nan, np.nan), float("nan"))
    i = int(np.flatnonzero(ok)[np.argmax(mac[ok])])
    return TrackedMode(i, complex(lam[i]), float(mac[i]))
