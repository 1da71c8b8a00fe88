"""toolbox.analysis.mode_tracking: MAC and picking a pole by its shape."""

from __future__ import annotations

import doctest

import numpy as np
import pytest

import toolbox.analysis.mode_tracking
from toolbox.analysis.dmd import DmdInputError
from toolbox.analysis.mode_tracking import modal_assurance, track_mode


def test_doctests() -> None:
    assert doctest.testmod(toolbox.analysis.mode_tracking).failed == 0


def test_mac_is_scale_and_phase_free() -> None:
    rng = np.random.default_rng(0)
    v = rng.standard_normal(5) + 1j * rng.standard_normal(5)
    w = rng.standard_normal(5) + 1j * rng.standard_normal(5)
    mac = modal_assurance(np.column_stack([3j * v, w, np.zeros(5)]), v)
    assert mac[0] == pytest.approx(1.0)
    assert 0.0 < mac[1] < 1.0 and mac[2] == 0.0


def test_shape_beats_frequency() -> None:
    # the pole nearest 3.7 rad/s in frequency has the wrong shape; the tracked one is chosen
    ref = np.array([1.0, 1.0, -1.0, -1.0])
    shapes = np.column_stack([[1.0, -1.0, 1.0, -1.0], ref * 2j, ref])
    lam = np.array([-0.3 + 3.7j, -0.4 + 3.2j, -0.4 - 3.2j])
    got = track_mode(lam, shapes, ref)
    assert got.pole == 1 and got.eigenvalue == lam[1] and got.mac == pytest.approx(1.0)
    none = track_mode(lam, shapes, ref, freq_band_hz=(1.0, 2.0))
    assert none.pole == -1 and np.isnan(none.mac)


def test_errors() -> None:
    with pytest.raises(DmdInputError, match="shapes, reference"):
        modal_assurance(np.ones((3, 2)), np.ones(4))
    with pytest.raises(DmdInputError, match="reference"):
        modal_assurance(np.ones((3, 2)), np.zeros(3))
    with pytest.raises(DmdInputError, match="eigenvalues, shapes"):
        track_mode([1j], np.ones((3, 2)), np.ones(3))
    with pytest.raises(DmdInputError, match="freq_band_hz"):
        track_mode([1j], np.ones((3, 1)), np.ones(3), freq_band_hz=(2.0, 1.0))
