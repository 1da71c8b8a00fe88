"""Dynamic mode decomposition: exact recovery, reconstruction, noise bias, conventions, errors."""

from __future__ import annotations

import dataclasses
import doctest

import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st

import toolbox.analysis.dmd
from toolbox.analysis.dmd import (
    METHODS,
    DmdInputError,
    DmdResult,
    Method,
    estimate_modes,
    pair_eigenvalues,
)

DT_S = 0.02
SNAPSHOTS = 100
# Three damped oscillatory pairs within the inter-area/local range.
F_HZ = np.array([0.25, 0.8, 1.6])
ZETA = np.array([0.05, 0.15, 0.03])
# Output scale: with it the 20-channel signal has an RMS of about 0.27, so white noise of
# sigma = 0.01 is at about 29 dB SNR.
OUTPUT_SCALE = 0.1


def poles_from(f_hz: np.ndarray, zeta: np.ndarray) -> np.ndarray:
    """Upper-half-plane poles ``-zeta wn + j wn sqrt(1 - zeta^2)``, ``wn = 2 pi f``."""
    wn = 2 * np.pi * f_hz
    return -zeta * wn + 1j * wn * np.sqrt(1 - zeta**2)


UPPER = poles_from(F_HZ, ZETA)
TRUE_POLES = np.concatenate([UPPER, UPPER.conj()])


def simulate(
    upper: np.ndarray = UPPER,
    *,
    channels: int = 20,
    snapshots: int = SNAPSHOTS,
    dt_s: float = DT_S,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Noise-free outputs ``Y = C x_k``, ``x_{k+1} = expm(A dt) x_k``; also ``A`` and ``C``.

    ``A`` is a random similarity transform of the real block-diagonal matrix with the poles
    ``upper`` and their conjugates, so that it has no special structure.
    """
    rng = np.random.default_rng(seed)
    blocks = [np.array([[p.real, p.imag], [-p.imag, p.real]]) for p in upper]
    n = 2 * len(upper)
    T = rng.standard_normal((n, n))
    A = T @ scipy.linalg.block_diag(*blocks) @ np.linalg.inv(T)
    Ad = scipy.linalg.expm(A * dt_s)
    C = OUTPUT_SCALE * rng.standard_normal((channels, n))
    x = np.empty((n, snapshots))
    x[:, 0] = rng.standard_normal(n)
    for k in range(1, snapshots):
        x[:, k] = Ad @ x[:, k - 1]
    return C @ x, A, C


Y20, A6, C20 = simulate()
Y2, _, _ = simulate(channels=2)


def reconstruct(res: DmdResult, snapshots: int) -> np.ndarray:
    powers = res.discrete_eigenvalues[:, None] ** np.arange(snapshots)[None, :]
    return res.modes @ (res.amplitudes[:, None] * powers)


def data_for(method: str) -> np.ndarray:
    """20 channels, except for "hankel", which is for few channels: 2."""
    return Y2 if method == "hankel" else Y20


# --------------------------------------------------------------------------------------------------
# Noise-free data from a known linear system
# --------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("method", METHODS)
def test_noise_free_eigenvalues_are_recovered(method: Method) -> None:
    # Measured: <= 1e-13 for exact/tls/fb on 20 channels, ~1.5e-13 for hankel on 2 channels.
    res = estimate_modes(data_for(method), DT_S, method=method, rank=6)
    pairing = pair_eigenvalues(res.eigenvalues, TRUE_POLES)
    assert res.rank == 6
    assert res.method == method
    assert np.max(pairing.abs_errors) <= 1e-8
    np.testing.assert_allclose(np.exp(res.eigenvalues * DT_S), res.discrete_eigenvalues, atol=1e-14)


@pytest.mark.parametrize("method", METHODS)
def test_reconstruction_reproduces_noise_free_data(method: Method) -> None:
    Y = data_for(method)
    res = estimate_modes(Y, DT_S, method=method, rank=6)
    np.testing.assert_allclose(reconstruct(res, SNAPSHOTS), Y, rtol=0, atol=1e-8)


@pytest.mark.parametrize("method", ["exact", "tls", "fb"])
def test_modes_are_the_observed_eigenvectors(method: Method) -> None:
    res = estimate_modes(Y20, DT_S, method=method, rank=6)
    lam, V = np.linalg.eig(A6)
    observed = C20 @ V
    indices = pair_eigenvalues(lam, res.eigenvalues).indices
    for j in range(6):
        for modes in (res.modes, res.projected_modes):
            a, b = modes[:, j], observed[:, indices[j]]
            cosine = abs(np.vdot(a, b)) / (np.linalg.norm(a) * np.linalg.norm(b))
            assert cosine == pytest.approx(1.0, abs=1e-10)
    np.testing.assert_allclose(np.linalg.norm(res.projected_modes, axis=0), 1.0, atol=1e-12)


def test_rank_none_is_the_numerical_rank() -> None:
    res = estimate_modes(Y20, DT_S)
    assert res.rank == 6
    assert res.singular_values.shape == (20,)
    assert np.all(np.diff(res.singular_values) <= 0)
    assert res.singular_values[6] < 1e-10 * res.singular_values[0] < res.singular_values[5]
    assert estimate_modes(Y20, DT_S, rank_tol=0.1).rank < 6


def test_poles_are_sorted_by_descending_real_part() -> None:
    res = estimate_modes(Y20, DT_S, rank=6)
    lam = res.eigenvalues
    assert np.all(np.diff(lam.real) <= 0)
    # Conjugate pairs are adjacent, positive imaginary part first.
    np.testing.assert_array_equal(lam[0::2], lam[1::2].conj())
    assert np.all(lam[0::2].imag > 0)
    np.testing.assert_allclose(lam[0::2], UPPER[np.argsort(UPPER.real)[::-1]], atol=1e-10)


def test_result_is_frozen_and_read_only() -> None:
    res = estimate_modes(Y20, DT_S, rank=6)
    with pytest.raises(dataclasses.FrozenInstanceError):
        res.rank = 5  # type: ignore[misc]
    for name in ("eigenvalues", "discrete_eigenvalues", "modes", "amplitudes", "singular_values"):
        with pytest.raises(ValueError, match="read-only"):
            getattr(res, name)[0] = 0


# --------------------------------------------------------------------------------------------------
# Each variant against an independent, direct implementation (noisy data, so that they differ)
# --------------------------------------------------------------------------------------------------


def noisy(Y: np.ndarray, seed: int, sigma: float = 0.01) -> np.ndarray:
    return Y + sigma * np.random.default_rng(seed).standard_normal(Y.shape)


def leading_eigvals(M: np.ndarray, r: int) -> np.ndarray:
    ev = np.linalg.eigvals(M)
    return ev[np.argsort(-np.abs(ev))[:r]]


def same_set(a: np.ndarray, b: np.ndarray, atol: float) -> None:
    assert len(a) == len(b)
    assert np.max(pair_eigenvalues(a, b).abs_errors) <= atol


def test_exact_matches_the_pseudo_inverse_definition() -> None:
    Y = noisy(Y20, 1)
    X, Yp = Y[:, :-1], Y[:, 1:]
    U, s, Vh = np.linalg.svd(X, full_matrices=False)
    Xr = (U[:, :6] * s[:6]) @ Vh[:6]
    mu_ref = leading_eigvals(Yp @ np.linalg.pinv(Xr), 6)
    res = estimate_modes(Y, DT_S, method="exact", rank=6)
    same_set(res.discrete_eigenvalues, mu_ref, 1e-10)


def test_tls_matches_the_projector_definition() -> None:
    Y = noisy(Y20, 2)
    X, Yp = Y[:, :-1], Y[:, 1:]
    Vr = np.linalg.svd(np.vstack((X, Yp)))[2][:6].T
    P = Vr @ Vr.T
    mu_ref = leading_eigvals((Yp @ P) @ np.linalg.pinv(X @ P), 6)
    res = estimate_modes(Y, DT_S, method="tls", rank=6)
    same_set(res.discrete_eigenvalues, mu_ref, 1e-10)
    exact = estimate_modes(Y, DT_S, method="exact", rank=6)
    assert np.max(np.abs(exact.discrete_eigenvalues - res.discrete_eigenvalues)) > 1e-4


def test_tls_singular_values_from_the_gram_matrix_or_the_svd() -> None:
    # a noisy window: X is well conditioned and its singular values come from the Gram block
    Y = noisy(Y20, 4)
    res = estimate_modes(Y, DT_S, method="tls", rank=6)
    sv = np.linalg.svd(Y[:, :-1], compute_uv=False)
    assert sv[-1] > 1e-3 * sv[0]
    np.testing.assert_allclose(res.singular_values, sv, rtol=1e-12)
    # noise-free rank-6 data in 20 channels: the Gram block has lost the small values; the SVD
    # gives them, and with them the numerical rank
    clean = estimate_modes(Y20, DT_S, method="tls")
    sv_clean = np.linalg.svd(Y20[:, :-1], compute_uv=False)
    np.testing.assert_allclose(clean.singular_values, sv_clean, rtol=1e-12, atol=1e-14 * sv[0])
    assert clean.rank == int(np.count_nonzero(sv_clean > 1e-10 * sv_clean[0]))


def test_fb_matches_the_principal_square_root() -> None:
    Y = noisy(Y20, 3)
    X, Yp = Y[:, :-1], Y[:, 1:]
    Ur = np.linalg.svd(X, full_matrices=False)[0][:, :6]
    Xt, Yt = Ur.T @ X, Ur.T @ Yp
    F_f = Yt @ np.linalg.pinv(Xt)
    F_b = Xt @ np.linalg.pinv(Yt)
    mu_ref = np.linalg.eigvals(scipy.linalg.sqrtm(F_f @ np.linalg.inv(F_b)))
    res = estimate_modes(Y, DT_S, method="fb", rank=6)
    same_set(res.discrete_eigenvalues, mu_ref, 1e-10)
    exact = estimate_modes(Y, DT_S, method="exact", rank=6)
    assert np.max(np.abs(exact.discrete_eigenvalues - res.discrete_eigenvalues)) > 1e-4


def test_hankel_is_exact_dmd_of_the_stacked_snapshots() -> None:
    Y = noisy(Y2, 4)
    d = 6
    width = SNAPSHOTS - d + 1
    H = np.vstack([Y[:, j : j + width] for j in range(d)])
    stacked = estimate_modes(H, DT_S, method="exact", rank=6)
    res = estimate_modes(Y, DT_S, method="hankel", rank=6, delays=d)
    assert res.delays == d
    np.testing.assert_allclose(res.eigenvalues, stacked.eigenvalues, atol=1e-10)
    np.testing.assert_allclose(res.modes, stacked.modes[:2], atol=1e-10)
    np.testing.assert_allclose(res.amplitudes, stacked.amplitudes, atol=1e-10)
    np.testing.assert_allclose(res.singular_values, stacked.singular_values, atol=1e-12)


@pytest.mark.parametrize(
    ("channels", "snapshots", "rank", "expected"),
    [
        (2, 100, 6, 33),  # 100 // 3: stacked X 66 x 67
        (2, 100, None, 33),
        (20, 100, 6, 4),
        (5, 100, 6, 16),
        (2, 20, 8, 8),  # 20 // 3 = 6 delays give 12 rows < 2 * rank
        (1, 4, None, 2),  # capped at snapshots - 2
    ],
)
def test_hankel_default_delays(
    channels: int, snapshots: int, rank: int | None, expected: int
) -> None:
    Y = noisy(Y20, 11)[:channels, :snapshots]
    res = estimate_modes(Y, DT_S, method="hankel", rank=rank)
    assert res.delays == expected
    assert estimate_modes(Y20, DT_S, method="exact", rank=6).delays == 1


def test_hankel_rank_none_finds_the_system_order_from_two_channels() -> None:
    res = estimate_modes(Y2, DT_S, method="hankel")
    assert res.rank == 6
    assert np.max(pair_eigenvalues(res.eigenvalues, TRUE_POLES).abs_errors) <= 1e-8


# --------------------------------------------------------------------------------------------------
# Branches of the logarithm and of the square root
# --------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("method", METHODS)
def test_pole_above_a_quarter_of_the_sampling_rate(method: Method) -> None:
    # 15 Hz at dt = 0.02 s: arg(mu) = 0.6 pi > pi/2, where the principal square root of fb folds.
    upper = poles_from(np.array([0.5, 15.0]), np.array([0.1, 0.02]))
    Y, _, _ = simulate(upper, channels=2 if method == "hankel" else 8)
    res = estimate_modes(Y, DT_S, method=method, rank=4)
    reference = np.concatenate([upper, upper.conj()])
    assert np.max(pair_eigenvalues(res.eigenvalues, reference).abs_errors) <= 1e-8


def test_principal_root_alone_would_fold_the_fast_pole() -> None:
    # The check above is meaningful: without the branch choice fb would miss 15 Hz.
    upper = poles_from(np.array([0.5, 15.0]), np.array([0.1, 0.02]))
    Y, _, _ = simulate(upper, channels=8)
    X, Yp = Y[:, :-1], Y[:, 1:]
    U, s, Vh = np.linalg.svd(X, full_matrices=False)
    F_f = U[:, :4].T @ Yp @ Vh[:4].T / s[:4]
    mu_principal = np.linalg.eigvals(scipy.linalg.sqrtm(F_f @ F_f))
    lam_principal = np.log(mu_principal.astype(complex)) / DT_S
    assert np.max(np.abs(lam_principal.imag)) / (2 * np.pi) < 12.5
    fb = estimate_modes(Y, DT_S, method="fb", rank=4)
    assert fb.damped_freq_hz.max() == pytest.approx(upper[1].imag / (2 * np.pi), abs=1e-9)


def test_nyquist_limit() -> None:
    # Below the Nyquist frequency 1/(2 dt) = 25 Hz a pole is resolved, above it it aliases.
    below = poles_from(np.array([20.0]), np.array([0.01]))[0]
    res = estimate_modes(simulate(np.array([below]))[0], DT_S)
    fd_hz = below.imag / (2 * np.pi)
    assert np.sort(res.damped_freq_hz) == pytest.approx([-fd_hz, fd_hz], abs=1e-9)
    above = poles_from(np.array([30.0]), np.array([0.01]))[0]
    res = estimate_modes(simulate(np.array([above]))[0], DT_S)
    alias_hz = above.imag / (2 * np.pi) - 1 / DT_S  # folded by the sampling rate 50 Hz
    assert np.sort(res.damped_freq_hz) == pytest.approx([alias_hz, -alias_hz], abs=1e-9)
    assert res.eigenvalues.real == pytest.approx([above.real, above.real], abs=1e-9)
    assert np.all(np.abs(res.eigenvalues.imag) < np.pi / DT_S)


def test_zero_discrete_eigenvalue_gives_minus_infinity() -> None:
    # x(1) = x(2) = x(3): the first snapshot's component along channel 0 dies in one step.
    res = estimate_modes(np.array([[1.0, 0, 0, 0], [0, 1, 1, 1]]), 0.1, rank=2)
    assert res.discrete_eigenvalues[1] == 0
    assert res.eigenvalues[1] == complex(-np.inf, 0.0)
    assert res.eigenvalues[0] == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_array_equal(res.zeta[1], 1.0)


# --------------------------------------------------------------------------------------------------
# Noisy data: the damping bias of exact DMD and its removal by TLS and FB
# --------------------------------------------------------------------------------------------------


def pole_errors(method: Method, seeds: range, *, sigma: float = 0.01) -> np.ndarray:
    """``lambda_hat - lambda`` for the three upper poles, one row per noise seed."""
    rows = []
    for seed in seeds:
        res = estimate_modes(noisy(Y20, 1000 + seed, sigma), DT_S, method=method, rank=6)
        pairing = pair_eigenvalues(res.eigenvalues, UPPER)
        rows.append(res.eigenvalues[pairing.indices] - UPPER)
    return np.array(rows)


def test_noise_biases_exact_dmd_towards_damping_and_tls_fb_remove_it() -> None:
    # sigma = 0.01 (about 29 dB SNR), 50 seeds. Measured mean Re errors (1/s) per mode
    # (0.25, 0.8, 1.6 Hz): exact -0.21, -0.42, -0.31; tls -0.008, -0.001, -0.006;
    # fb -0.011, +0.014, +0.001. Over 20 disjoint batches of 50 seeds the exact bias stayed
    # below -0.189, |bias_tls| / |bias_exact| <= 0.083, |bias_fb| / |bias_exact| <= 0.060 and
    # the mean |Re error| ratios <= 0.26; the bounds below leave a margin of 2-3.
    seeds = range(50)
    errors = {m: pole_errors(m, seeds) for m in ("exact", "tls", "fb")}
    bias_exact = errors["exact"].real.mean(axis=0)
    assert np.all(bias_exact < -0.1)  # more damped
    for method in ("tls", "fb"):
        bias = errors[method].real.mean(axis=0)
        assert np.all(np.abs(bias) < 0.25 * np.abs(bias_exact))
        mean_abs = np.abs(errors[method].real).mean(axis=0)
        assert np.all(mean_abs < 0.5 * np.abs(errors["exact"].real).mean(axis=0))


# --------------------------------------------------------------------------------------------------
# Damping ratio and frequency conventions
# --------------------------------------------------------------------------------------------------


def test_second_order_system_gives_back_zeta_and_wn() -> None:
    zeta, wn = 0.12, 2 * np.pi * 0.6
    A = np.array([[0.0, 1.0], [-(wn**2), -2 * zeta * wn]])  # x'' + 2 zeta wn x' + wn^2 x = 0
    Ad = scipy.linalg.expm(A * DT_S)
    x = np.empty((2, 200))
    x[:, 0] = [1.0, 0.0]
    for k in range(1, 200):
        x[:, k] = Ad @ x[:, k - 1]
    res = estimate_modes(x, DT_S)
    assert res.rank == 2
    np.testing.assert_allclose(res.zeta, [zeta, zeta], rtol=1e-9)
    np.testing.assert_allclose(res.natural_freq_hz, [0.6, 0.6], rtol=1e-9)
    wd_hz = 0.6 * np.sqrt(1 - zeta**2)
    np.testing.assert_allclose(res.damped_freq_hz, [wd_hz, -wd_hz], rtol=1e-9)


def test_real_pole_has_zeta_one() -> None:
    t = DT_S * np.arange(50)
    res = estimate_modes(np.exp(-3.0 * t)[None, :], DT_S)
    assert res.eigenvalues[0] == pytest.approx(-3.0, abs=1e-10)
    np.testing.assert_allclose(res.zeta, [1.0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(res.damped_freq_hz, [0.0], atol=1e-12)
    np.testing.assert_allclose(res.natural_freq_hz, [3.0 / (2 * np.pi)], rtol=1e-10)


def test_zeta_conventions_on_given_poles() -> None:
    lam = np.array([-2.0, 2.0, 0.0, -3 + 4j, 1j, -np.inf], dtype=complex)
    res = DmdResult(
        eigenvalues=lam,
        discrete_eigenvalues=np.ones(6, dtype=complex),  # not used by the properties
        modes=np.eye(6, dtype=complex),
        projected_modes=np.eye(6, dtype=complex),
        amplitudes=np.ones(6, dtype=complex),
        rank=6,
        method="exact",
        dt_s=0.1,
        delays=1,
        singular_values=np.ones(6),
    )
    np.testing.assert_array_equal(res.zeta, [1.0, -1.0, np.nan, 0.6, 0.0, 1.0])
    np.testing.assert_allclose(res.natural_freq_hz[:5], np.array([2, 2, 0, 5, 1]) / (2 * np.pi))
    assert res.natural_freq_hz[5] == np.inf
    np.testing.assert_allclose(res.damped_freq_hz, np.array([0, 0, 0, 4, 1, 0]) / (2 * np.pi))


# --------------------------------------------------------------------------------------------------
# pair_eigenvalues
# --------------------------------------------------------------------------------------------------


def test_pairing_a_permutation_returns_it_with_zero_errors() -> None:
    perm = np.random.default_rng(5).permutation(6)
    estimated = TRUE_POLES[perm]
    pairing = pair_eigenvalues(estimated, TRUE_POLES)
    indices, abs_errors = pairing  # unpacks as a tuple
    np.testing.assert_array_equal(estimated[indices], TRUE_POLES)
    np.testing.assert_array_equal(perm[indices], np.arange(6))
    np.testing.assert_array_equal(abs_errors, np.zeros(6))


def test_pairing_is_a_global_minimum_not_greedy() -> None:
    # Greedy nearest-first would match 0 -> 0.9 and 1 -> -1 (total 2.9); the optimum is 1.1.
    indices, abs_errors = pair_eigenvalues([0.9, -1.0], [0.0, 1.0])
    np.testing.assert_array_equal(indices, [1, 0])
    np.testing.assert_allclose(abs_errors, [1.0, 0.1])


def test_pairing_leaves_surplus_estimates_unmatched() -> None:
    estimated = np.array([5.0, -1 + 2j, 7j, -1 - 2j])
    indices, abs_errors = pair_eigenvalues(estimated, [-1 - 2.1j, -1 + 2j])
    np.testing.assert_array_equal(indices, [3, 1])
    np.testing.assert_allclose(abs_errors, [0.1, 0.0], atol=1e-15)


# --------------------------------------------------------------------------------------------------
# Properties
# --------------------------------------------------------------------------------------------------

NOISY20 = noisy(Y20, 7)
NOISY2 = noisy(Y2, 7)


@settings(max_examples=40, deadline=None)
@given(
    method=st.sampled_from(METHODS),
    magnitude=st.floats(1e-3, 1e3),
    negative=st.booleans(),
)
def test_scaling_the_data_keeps_poles_and_scales_amplitudes(
    method: Method, magnitude: float, negative: bool
) -> None:
    c = -magnitude if negative else magnitude
    Y = NOISY2 if method == "hankel" else NOISY20
    base = estimate_modes(Y, DT_S, method=method, rank=6)
    scaled = estimate_modes(c * Y, DT_S, method=method, rank=6)
    np.testing.assert_allclose(scaled.eigenvalues, base.eigenvalues, rtol=1e-8, atol=1e-9)
    # Modes carry an arbitrary factor each; mode times amplitude is the data's own scale.
    np.testing.assert_allclose(
        scaled.modes * scaled.amplitudes, c * base.modes * base.amplitudes, rtol=1e-7, atol=1e-9
    )
    np.testing.assert_allclose(scaled.singular_values, abs(c) * base.singular_values, rtol=1e-9)


@settings(max_examples=20, deadline=None)
@given(method=st.sampled_from(["exact", "tls", "fb"]), seed=st.integers(0, 2**31))
def test_permuting_channels_keeps_poles(method: Method, seed: int) -> None:
    perm = np.random.default_rng(seed).permutation(20)
    base = estimate_modes(NOISY20, DT_S, method=method, rank=6)
    permuted = estimate_modes(NOISY20[perm], DT_S, method=method, rank=6)
    np.testing.assert_allclose(permuted.eigenvalues, base.eigenvalues, rtol=1e-8, atol=1e-9)
    np.testing.assert_allclose(
        permuted.modes * permuted.amplitudes,
        (base.modes * base.amplitudes)[perm],
        rtol=1e-7,
        atol=1e-9,
    )


def test_docstring_examples() -> None:
    assert doctest.testmod(toolbox.analysis.dmd, raise_on_error=False).failed == 0


# --------------------------------------------------------------------------------------------------
# Error paths
# --------------------------------------------------------------------------------------------------

GOOD = Y20


@pytest.mark.parametrize(
    ("Y", "match"),
    [
        (np.ones(10), r"Y: expected a 2-D array \(channels, snapshots\), got 1 dimension"),
        (np.ones((2, 10, 3)), r"Y: expected a 2-D array .*got 3 dimension"),
        (np.array([["a", "b", "c"]]), "Y: expected numbers, got dtype <U1"),
        (np.ones((4, 2)), "Y: expected at least 3 snapshots .*got 2"),
        (np.ones((0, 10)), "Y: expected at least 1 channel"),
    ],
)
def test_bad_data_shape_or_type(Y: np.ndarray, match: str) -> None:
    with pytest.raises(DmdInputError, match=match):
        estimate_modes(Y, DT_S)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_data_names_channel_and_snapshot(bad: float) -> None:
    Y = GOOD.copy()
    Y[3, 7] = bad
    Y[5, 2] = bad  # the first one in row-major order is reported
    with pytest.raises(DmdInputError, match=r"Y: expected finite values, got .* at channel 3, sn"):
        estimate_modes(Y, DT_S)
    Y[3, 7] = 0.0
    with pytest.raises(DmdInputError, match="channel 5, snapshot 2"):
        estimate_modes(Y, DT_S)


@pytest.mark.parametrize("dt_s", [0.0, -0.02, np.nan, np.inf, "0.02", True, None])
def test_bad_dt(dt_s: object) -> None:
    with pytest.raises(DmdInputError, match="dt_s: expected a positive finite number, got"):
        estimate_modes(GOOD, dt_s)  # type: ignore[arg-type]


@pytest.mark.parametrize("method", ["dmd", "EXACT", None, 1])
def test_unknown_method_lists_the_valid_ones(method: object) -> None:
    with pytest.raises(
        DmdInputError, match="method: expected one of 'exact', 'tls', 'fb', 'hankel', got"
    ):
        estimate_modes(GOOD, DT_S, method=method)  # type: ignore[arg-type]


@pytest.mark.parametrize("rank", [2.0, "6", True, np.float64(3.0)])
def test_rank_not_an_integer(rank: object) -> None:
    with pytest.raises(DmdInputError, match="rank: expected an integer >= 1 or None, got"):
        estimate_modes(GOOD, DT_S, rank=rank)  # type: ignore[arg-type]


@pytest.mark.parametrize("rank", [0, -1, np.int64(0)])
def test_rank_below_one(rank: int) -> None:
    with pytest.raises(DmdInputError, match=r"rank: expected an integer >= 1 or None, got -?\d"):
        estimate_modes(GOOD, DT_S, rank=rank)


def test_rank_above_channels() -> None:
    with pytest.raises(DmdInputError, match=r"rank: expected at most .* = 20, got 21"):
        estimate_modes(noisy(GOOD, 0), DT_S, rank=21)
    # hankel: 2 channels x 6 delays = 12 rows
    with pytest.raises(DmdInputError, match=r"rank: expected at most .* = 12, got 13"):
        estimate_modes(noisy(Y2, 0), DT_S, method="hankel", rank=13, delays=6)


def test_fewer_snapshots_than_the_rank_needs() -> None:
    with pytest.raises(DmdInputError, match="fewer snapshots than needed for the rank"):
        estimate_modes(noisy(GOOD, 0)[:, :6], DT_S, rank=6)  # X has 5 columns
    with pytest.raises(DmdInputError, match="fewer snapshots than needed for the rank"):
        # 11 snapshots, 6 delays: the stacked X has 12 rows but 5 columns
        estimate_modes(noisy(Y2, 0)[:, :11], DT_S, method="hankel", rank=6, delays=6)


@pytest.mark.parametrize("method", METHODS)
def test_rank_above_the_data_rank(method: Method) -> None:
    Y = data_for(method)
    with pytest.raises(DmdInputError, match="rank: rank above the data rank: .* numerical rank 6"):
        estimate_modes(Y, DT_S, method=method, rank=7)


def test_all_zero_data() -> None:
    with pytest.raises(DmdInputError, match="Y: expected data of numerical rank >= 1"):
        estimate_modes(np.zeros((3, 10)), DT_S)


@pytest.mark.parametrize("rank_tol", [0.0, -1e-10, np.nan, "1e-10"])
def test_bad_rank_tol(rank_tol: object) -> None:
    with pytest.raises(DmdInputError, match="rank_tol: expected a positive finite number"):
        estimate_modes(GOOD, DT_S, rank_tol=rank_tol)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("delays", "match"),
    [
        (0, "delays: expected an integer >= 1 or None, got 0"),
        (2.5, "delays: expected an integer >= 1 or None, got 2.5"),
        (99, "delays: expected at most snapshots - 2 = 98 .*got 99"),
    ],
)
def test_bad_delays(delays: object, match: str) -> None:
    with pytest.raises(DmdInputError, match=match):
        estimate_modes(Y2, DT_S, method="hankel", delays=delays)  # type: ignore[arg-type]


@pytest.mark.parametrize("method", ["exact", "tls", "fb"])
def test_delays_only_for_hankel(method: Method) -> None:
    with pytest.raises(DmdInputError, match="delays: applies to method 'hankel' only, got 3"):
        estimate_modes(GOOD, DT_S, method=method, delays=3)


def test_fb_needs_shifted_snapshots_of_full_rank() -> None:
    with pytest.raises(DmdInputError, match="method 'fb' needs the shifted snapshots"):
        estimate_modes(np.array([[1.0, 0, 0, 0], [0, 1, 1, 1]]), 0.1, method="fb", rank=2)


@pytest.mark.parametrize(
    ("estimated", "reference", "match"),
    [
        ([1.0], [1.0, 2.0], r"estimated: expected at least as many eigenvalues as reference \(2\)"),
        ([[1.0, 2.0]], [1.0], "estimated: expected a 1-D array, got shape"),
        ([1.0, 2.0], 1.0, r"reference: expected a 1-D array, got shape \(\)"),
        ([1.0, np.nan], [1.0], "estimated: expected finite values, got .* at index 1"),
        (["a"], [1.0], "estimated: expected numbers"),
    ],
)
def test_bad_pairing_input(estimated: object, reference: object, match: str) -> None:
    with pytest.raises(DmdInputError, match=match):
        pair_eigenvalues(estimated, reference)  # type: ignore[arg-type]


def test_dmd_input_error_is_a_value_error() -> None:
    assert issubclass(DmdInputError, ValueError)
