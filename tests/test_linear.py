"""Linear plant: exact ZOH stepping, delays (exact buffer, scalar analytic case), noise, errors."""

from __future__ import annotations

import control
import numpy as np
import pytest
import scipy.integrate
import scipy.linalg

from toolbox.control.controllers import ControlAction, ControllerError, StaticGain
from toolbox.model.dynamics import PowerSystemModel
from toolbox.model.linearize import LinearModel, linearize
from toolbox.simulation.delay import split_delay
from toolbox.simulation.linear import (
    DelayError,
    LinearPlant,
    MechanicalNoise,
    simulate_linear,
)


@pytest.fixture(scope="module")
def rel(ne_model_pss: PowerSystemModel) -> LinearModel:
    return linearize(ne_model_pss, relative_angles=True)


@pytest.fixture(scope="module")
def plant(rel: LinearModel) -> LinearPlant:
    return LinearPlant.from_model(rel, 0.02)


def _scalar_model(a: float, b: float) -> LinearModel:
    """A one-state 'system' dressed as a LinearModel: x = theta_1 - theta_2, y = [x, 0, 0]."""
    ss = control.ss([[a]], [[b, 0.0]], [[1.0], [0.0], [0.0]], np.zeros((3, 2)))
    return LinearModel(
        ss=ss, state_names=("x_g1",), input_names_vref=("vref_g1",), input_names_pm=("pm_g1",),
        output_names=("theta_g1_rel_g2", "omega_g1", "omega_g2"), x0=np.zeros(1),
        angle_idx=np.array([0, -1]), speed_idx=np.array([0, 0]), machine_numbers=(1, 2),
        exciter_gens=(1,), pss_gens=(), state_order="paper", reference_gen=2,
        machine_inertia=np.ones(2),
    )  # fmt: skip


def test_zoh_matches_expm_and_python_control(rel: LinearModel, plant: LinearPlant) -> None:
    dt = 0.02
    assert np.allclose(plant.a_d, scipy.linalg.expm(rel.A * dt), rtol=1e-10, atol=1e-12)
    sysd = control.c2d(rel.ss, dt, method="zoh")
    assert np.allclose(plant.b_vref_d, np.asarray(sysd.B)[:, :9], rtol=1e-9, atol=1e-13)
    rng = np.random.default_rng(0)
    x0 = 1e-3 * rng.normal(size=rel.n_states)
    tr = simulate_linear(plant, x0, t_end_s=1.0)
    for k in (1, 10, 50):
        assert np.allclose(tr.x[k], scipy.linalg.expm(rel.A * k * dt) @ x0, atol=1e-12)


def test_batch_equals_single(plant: LinearPlant) -> None:
    rng = np.random.default_rng(1)
    xs = 1e-3 * rng.normal(size=(3, plant.n_states))
    k = StaticGain(0.1 * rng.normal(size=(4, 19)))
    batch = simulate_linear(plant, xs, controller=k, t_end_s=1.0)
    for i in range(3):
        one = simulate_linear(plant, xs[i], controller=k, t_end_s=1.0)
        assert np.allclose(batch.x[:, i], one.x, atol=1e-15)


class _Recorder:
    """A controller that does nothing but hand back what it saw, as its 'gain'."""

    actuated = (4,)

    def __call__(self, t_s: float, y: np.ndarray) -> ControlAction:
        batch = np.shape(y)[:-1]
        return ControlAction(
            u_pu=np.zeros(batch + (1,)), wac_on=np.ones(batch, dtype=bool), gain=y[..., None, :]
        )


def test_zero_delay_is_identity_and_delay_shifts(plant: LinearPlant) -> None:
    rng = np.random.default_rng(2)
    x0 = 1e-3 * rng.normal(size=plant.n_states)
    k = StaticGain(0.2 * rng.normal(size=(4, 19)))
    a = simulate_linear(plant, x0, controller=k, t_end_s=2.0)
    b = simulate_linear(plant, x0, controller=k, t_end_s=2.0, delay_s=0.0)
    assert np.array_equal(a.x, b.x)
    rec = simulate_linear(plant, x0, controller=_Recorder(), t_end_s=1.0, delay_s=0.1)
    assert rec.gain is not None
    seen = rec.gain[:, 0, :]
    assert np.all(seen[:5] == 0.0)  # nothing has arrived yet
    assert np.allclose(seen[5:], rec.y[:-5])


def test_fractional_delay_is_the_state_inside_the_interval(plant: LinearPlant) -> None:
    """tau = 0.35 s = 17.5 intervals: the controller sees the state 10 ms into an interval."""
    rng = np.random.default_rng(4)
    x0 = 1e-3 * rng.normal(size=plant.n_states)
    rec = simulate_linear(plant, x0, controller=_Recorder(), t_end_s=1.0, delay_s=0.35,
                          noise=MechanicalNoise(0.01, seed=2))  # fmt: skip
    assert rec.gain is not None
    seen = rec.gain[:, 0, :]
    assert np.all(seen[:18] == 0.0)  # t_k - tau < 0 for k <= 17
    # rebuild y(t_20 - 0.35) = y(0.05): state at t = 0.04 propagated 10 ms with the same noise
    fine = LinearPlant.from_model(plant.model, 0.01)
    again = simulate_linear(fine, x0, t_end_s=0.06)
    no_noise = simulate_linear(plant, x0, controller=_Recorder(), t_end_s=1.0, delay_s=0.35)
    assert no_noise.gain is not None
    assert np.allclose(no_noise.gain[20, 0, :], again.y[5], atol=1e-14)
    assert np.abs(seen[20] - no_noise.gain[20, 0, :]).max() > 0  # the held noise is included


def test_scalar_delayed_system_matches_method_of_steps() -> None:
    a, b, kgain, dt, d = -0.5, 2.0, 0.8, 0.02, 10  # tau = 0.2 s
    plant = LinearPlant.from_model(_scalar_model(a, b), dt)
    ctl = StaticGain(np.array([[kgain, 0.0, 0.0]]), actuated=(1,))
    tr = simulate_linear(plant, np.array([1.0]), controller=ctl, t_end_s=0.6, delay_s=d * dt)
    # exact sampled solution: x_{k+1} = e^{a dt} x_k - (e^{a dt} - 1)/a b K x_{k-d}, x_j = 0 input
    # before the first sample arrives (k < d)
    ead = np.exp(a * dt)
    x = [1.0]
    for k in range(30):
        u = -kgain * x[k - d] if k >= d else 0.0
        x.append(ead * x[k] + (ead - 1) / a * b * u)
    assert np.allclose(tr.x[:, 0], x, rtol=1e-13, atol=1e-15)
    # before the delay has elapsed the state decays freely: x(t) = e^{a t}
    assert np.allclose(tr.x[: d + 1, 0], np.exp(a * tr.t_s[: d + 1]), rtol=1e-13)


def test_white_noise_covariance_is_exact(rel: LinearModel) -> None:
    small = _scalar_model(-0.7, 1.0)
    plant = LinearPlant.from_model(small, 0.1)
    # Q_d = int_0^dt e^{2 a s} g^2 ds with g = B_pm = 0
    assert np.allclose(plant.white_chol, 0.0)
    p2 = LinearPlant.from_model(rel, 0.02)
    q = p2.white_chol @ p2.white_chol.T
    a, g = rel.A, rel.B_pm
    direct = scipy.integrate.quad_vec(
        lambda s: scipy.linalg.expm(a * s) @ g @ g.T @ scipy.linalg.expm(a.T * s), 0, 0.02,
        epsabs=1e-14,
    )[0]  # fmt: skip
    assert np.allclose(q, direct, rtol=1e-6, atol=1e-12)


def test_noise_is_seeded(plant: LinearPlant) -> None:
    x0 = np.zeros(plant.n_states)
    n1 = simulate_linear(plant, x0, t_end_s=1.0, noise=MechanicalNoise(0.01, seed=5))
    n2 = simulate_linear(plant, x0, t_end_s=1.0, noise=MechanicalNoise(0.01, seed=5))
    n3 = simulate_linear(plant, x0, t_end_s=1.0, noise=MechanicalNoise(0.01, seed=6))
    w = simulate_linear(plant, x0, t_end_s=1.0, noise=MechanicalNoise(0.01, seed=5, kind="white"))
    assert np.array_equal(n1.x, n2.x) and not np.array_equal(n1.x, n3.x)
    assert np.abs(n1.x).max() > 0 and np.abs(w.x).max() > 0
    with pytest.raises(ValueError, match="kind: expected 'zoh' or 'white'"):
        MechanicalNoise(kind="pink")
    with pytest.raises(ValueError, match="sigma: expected a finite value >= 0"):
        MechanicalNoise(sigma=-1.0)


def test_divergence_stops_and_keeps_the_run(plant: LinearPlant, rel: LinearModel) -> None:
    # positive speed feedback on generators 4-7 destabilises the inter-area mode
    k = np.zeros((4, 19))
    k[:, 9 + 9] = -2000.0  # u = +2000 * omega_10 on every actuator
    x0 = 1e-3 * np.ones(plant.n_states)
    tr = simulate_linear(plant, x0, controller=StaticGain(k), t_end_s=30.0)
    assert tr.diverged and tr.diverged_at_s is not None and tr.diverged_at_s < 30.0
    assert "loss of synchronism" in tr.cause or "non-finite" in tr.cause
    assert len(tr.t_s) == round(tr.diverged_at_s / 0.02) + 1


def test_errors(rel: LinearModel, plant: LinearPlant, ne_model: PowerSystemModel) -> None:
    with pytest.raises(DelayError, match="delay_s: expected a finite value >= 0"):
        split_delay(-0.1, 0.02)
    assert split_delay(0.8, 0.02) == (40, 0.0)
    d, r = split_delay(0.35, 0.02)
    assert d == 17 and r == pytest.approx(0.01)
    with pytest.raises(DelayError, match="with white noise it is not resolved there"):
        simulate_linear(plant, np.zeros(93), controller=StaticGain(np.zeros((4, 19))),
                        delay_s=0.35, noise=MechanicalNoise(kind="white"))  # fmt: skip
    with pytest.raises(ValueError, match="model: expected a LinearModel with relative_angles"):
        LinearPlant.from_model(linearize(ne_model))
    with pytest.raises(ValueError, match="dt_s: expected a finite value > 0"):
        LinearPlant.from_model(rel, 0.0)
    with pytest.raises(ValueError, match=r"x_init: expected shape \(93,\)"):
        simulate_linear(plant, np.zeros(5))
    with pytest.raises(ValueError, match="x_init: expected finite values"):
        simulate_linear(plant, np.full(93, np.nan))
    with pytest.raises(ControllerError, match=r"actuated: generators \[10\] have no exciter"):
        simulate_linear(
            plant, np.zeros(93), controller=StaticGain(np.zeros((1, 19)), actuated=(10,))
        )


def test_delay_steps_needs_a_multiple() -> None:
    from toolbox.simulation.linear import delay_steps

    assert delay_steps(0.8, 0.02) == 40
    with pytest.raises(DelayError, match="delay_s: expected a multiple of the control interval"):
        delay_steps(0.35, 0.02)
