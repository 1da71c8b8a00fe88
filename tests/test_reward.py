"""The J adapter and the batched exact DMD of the reward."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from drl.reward import dmd_eigenvalues, j_value
from toolbox.analysis.dmd import estimate_modes
from toolbox.analysis.objective import JForm, ObjectiveConfig, j_objective


def test_j_value_is_toolbox_objective() -> None:
    closed = np.array([-2 + 1j, -2 - 1j, -0.5 + 3j, -0.5 - 3j, -7.0])
    ref = np.array([-1 + 2j, -0.3 + 3.2j])
    forms: tuple[JForm, ...] = ("intended", "as_printed")
    for form in forms:
        cfg = ObjectiveConfig(alpha=0.5, beta=2.0, form=form)
        got = j_value(closed, ref, form=form, alpha=0.5, beta=2.0)
        assert got == j_objective(closed, ref, config=cfg).value
    # hand value, intended: pairs (-2+1j, -1+2j), (-0.5+3j, -0.3+3.2j)
    expected = abs(4 - 1) + abs(0.25 - 0.09) + (1 + 9)
    assert j_value(closed, ref) == pytest.approx(expected)
    with pytest.raises(ValueError, match="form"):
        j_value(closed, ref, form="other")  # type: ignore[arg-type]


def _damped_system_data(seed: int, snapshots: int = 100) -> np.ndarray:
    """19 channels of a stable 8th-order system driven by noise (time along axis 0)."""
    rng = np.random.default_rng(seed)
    poles = np.array([-0.3 + 3.7j, -0.5 + 6.0j, -0.2 + 8.0j, -1.0 + 2.0j])
    blocks = [np.array([[p.real, p.imag], [-p.imag, p.real]]) for p in poles]
    ad = scipy.linalg.expm(scipy.linalg.block_diag(*blocks) * 0.02)
    c = rng.normal(size=(19, 8))
    x = rng.normal(size=8)
    rows = []
    for _ in range(snapshots):
        rows.append(c @ x)
        x = ad @ x + 0.05 * rng.normal(size=8)
    return np.array(rows)


@pytest.mark.parametrize("rank", [2, 4, 8])
def test_dmd_eigenvalues_equal_toolbox_exact_dmd(rank: int) -> None:
    windows = np.stack([_damped_system_data(s) for s in range(4)])
    lam = dmd_eigenvalues(windows, 0.02, rank=rank)
    assert lam.shape == (4, rank)
    for b in range(4):
        ref = estimate_modes(windows[b].T, 0.02, method="exact", rank=rank).eigenvalues
        np.testing.assert_allclose(np.sort_complex(lam[b]), np.sort_complex(ref), atol=1e-9)


def test_dmd_eigenvalues_noise_free_mode() -> None:
    t = 0.02 * np.arange(80)
    z = np.exp((-0.267 + 3.739j) * t)
    lam = dmd_eigenvalues(np.stack([z.real, z.imag, z.real + z.imag], axis=1)[None], 0.02, rank=2)
    np.testing.assert_allclose(np.sort_complex(lam[0]), [-0.267 - 3.739j, -0.267 + 3.739j],
                               atol=1e-9)  # fmt: skip


def test_dmd_eigenvalues_rank_deficient_window_is_nan() -> None:
    windows = np.zeros((2, 10, 3))
    windows[1, :, 0] = 0.9 ** np.arange(10)  # one direction only
    lam = dmd_eigenvalues(windows, 0.02, rank=2)
    assert np.isnan(lam).all()
    one = dmd_eigenvalues(windows[1:], 0.02, rank=1)
    assert one[0, 0] == pytest.approx(np.log(0.9) / 0.02)


def test_dmd_eigenvalues_errors() -> None:
    with pytest.raises(ValueError, match="windows: expected shape"):
        dmd_eigenvalues(np.zeros((10, 3)), 0.02, rank=1)
    with pytest.raises(ValueError, match="rank: expected an integer in \\[1, 3\\]"):
        dmd_eigenvalues(np.zeros((1, 10, 3)), 0.02, rank=4)
    with pytest.raises(ValueError, match="dt_s"):
        dmd_eigenvalues(np.zeros((1, 10, 3)), 0.0, rank=1)
    bad = np.zeros((1, 10, 3))
    bad[0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="finite"):
        dmd_eigenvalues(bad, 0.02, rank=1)
