"""The closed-loop evaluator: ringdown states, metrics on the linear plant, static-gain spectra."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from toolbox.analysis.modal import mode_table
from toolbox.control.controllers import StaticGain, SwitchingControl
from toolbox.model.dynamics import PowerSystemModel
from toolbox.model.linearize import LinearModel, linearize
from toolbox.simulation.closedloop import (
    EvaluationConfig,
    evaluate_linear,
    ringdown_states,
    static_gain_spectrum,
)
from toolbox.simulation.linear import MechanicalNoise


@pytest.fixture(scope="module")
def rel(ne_model_tuned: PowerSystemModel) -> LinearModel:
    return linearize(ne_model_tuned, relative_angles=True)


def _speed_feedback(gain: float) -> StaticGain:
    """u_i = -gain (omega_i - omega_10) on generators 4-7: a damping wide-area law."""
    k = np.zeros((4, 19))
    for row, gen in enumerate((4, 5, 6, 7)):
        k[row, 9 + gen - 1] = gain
        k[row, 9 + 9] = -gain
    return StaticGain(k, name=f"speed feedback {gain:g}")


def test_ringdown_states(rel: LinearModel) -> None:
    x = ringdown_states(rel, count=20, seed=3)
    assert x.shape == (20, rel.n_states)
    angles = x @ rel.C[:9].T
    peak = np.abs(angles).max(axis=1)
    assert np.all(peak <= 0.15 + 1e-12)
    # the modal amplitude (phase-free) of the largest swing lies in 0.05..0.15 rad, so the
    # energy does not depend on the phase: the states of one amplitude share one norm
    table = mode_table(rel)
    v = table.decomposition.right[:, int(table.interarea()["mode"])]
    ang_v = rel.C[:9] @ v
    amp = np.abs(ang_v).max()
    c_rel = x @ np.linalg.pinv(np.column_stack([v.real, -v.imag])).T  # x = Re(c v), c = a + jb
    modal = np.hypot(c_rel[:, 0], c_rel[:, 1]) * amp
    assert np.all((modal >= 0.05 - 1e-9) & (modal <= 0.15 + 1e-9))
    assert np.array_equal(x, ringdown_states(rel, count=20, seed=3))
    assert not np.array_equal(x, ringdown_states(rel, count=20, seed=4))
    # the state lies in the inter-area eigenspace: A x stays in span(Re v, Im v)
    basis = np.column_stack([v.real, v.imag])
    coef, res, *_ = np.linalg.lstsq(basis, x[0], rcond=None)
    assert np.linalg.norm(basis @ coef - x[0]) < 1e-10 * np.linalg.norm(x[0])
    with pytest.raises(ValueError, match="count: expected >= 1"):
        ringdown_states(rel, count=0, seed=0)


def test_pss_only_metrics(rel: LinearModel) -> None:
    x0 = ringdown_states(rel, count=1, seed=0)[0]
    res = evaluate_linear(rel, x0)
    m = res.metrics
    assert res.controller == "PSS only" and res.plant == "linear"
    assert m.control_effort == 0.0 and m.wac_on_fraction == 0.0 and m.links == 0
    assert m.cumulative_p == pytest.approx(res.p_index.sum())
    assert m.peak_speed_dev_pu == pytest.approx(np.abs(res.omega_pu).max())
    assert res.delta_rad.shape == (501, 10) and np.all(res.delta_rad[:, 9] == 0.0)
    # P decays with the (poorly damped) inter-area mode
    assert res.p_index[-1] < 0.05 * res.p_index[0]


def test_static_gain_adds_damping_and_reports_spectra(rel: LinearModel) -> None:
    x0 = ringdown_states(rel, count=1, seed=0)[0]
    base = evaluate_linear(rel, x0)
    ctl = _speed_feedback(10.0)
    res = evaluate_linear(rel, x0, ctl)
    m = res.metrics
    assert m.cumulative_p < base.metrics.cumulative_p
    assert m.links == 5 and m.wac_on_fraction == 1.0 and m.control_effort > 0
    assert m.interarea_zeta is not None and m.interarea_zeta > 0.10  # from 0.071 (PSS only)
    lam, least, ia = static_gain_spectrum(rel, ctl)
    assert np.allclose(np.sort_complex(lam), np.sort_complex(np.asarray(m.closed_loop_eigs)))
    assert ia == pytest.approx(m.interarea_zeta)
    # with delay the delayed spectrum is reported, and differs
    delayed = evaluate_linear(rel, x0, ctl, config=EvaluationConfig(delay_s=0.35))
    assert delayed.metrics.interarea_zeta != pytest.approx(m.interarea_zeta, abs=1e-6)


def test_scs_switches_off_and_saves_effort(rel: LinearModel) -> None:
    x0 = ringdown_states(rel, count=1, seed=0)[0]
    ctl = _speed_feedback(10.0)
    full = evaluate_linear(rel, x0, ctl)
    p0 = full.p_index[0]
    scs = evaluate_linear(rel, x0, SwitchingControl(ctl, threshold=0.1 * p0))
    assert 0.0 < scs.metrics.wac_on_fraction < 1.0
    assert scs.metrics.control_effort < full.metrics.control_effort
    on = scs.wac_on
    assert on[0] and not on[-1]


def test_noise_and_save(tmp_path: Path, rel: LinearModel) -> None:
    x0 = np.zeros(rel.n_states)
    cfg = EvaluationConfig(noise=MechanicalNoise(0.01, seed=1), t_end_s=2.0)
    a = evaluate_linear(rel, x0, config=cfg)
    b = evaluate_linear(rel, x0, config=cfg)
    assert np.array_equal(a.omega_pu, b.omega_pu) and a.metrics.cumulative_p > 0
    npz, meta = a.save(tmp_path / "traj.npz")
    data = np.load(npz)
    assert set(data.files) == {"t", "omega_pu", "delta_rad", "u_wac", "p_index", "wac_on"}
    doc = json.loads(meta.read_text())
    assert meta.name == "traj.metrics.json"
    assert {"cumulative_p", "peak_speed_dev_pu", "settling_time_s", "control_effort",
            "wac_on_fraction", "links", "diverged"} <= set(doc)  # fmt: skip


def test_nonlinear_ringdown_agrees_with_linear(
    ne_model_tuned: PowerSystemModel, rel: LinearModel
) -> None:
    from toolbox.simulation.closedloop import evaluate_nonlinear, full_state
    from toolbox.simulation.scenario import Scenario

    x0 = 0.1 * ringdown_states(rel, count=1, seed=0)[0]  # small swing: linear regime
    ctl = _speed_feedback(10.0)
    lin_run = evaluate_linear(rel, x0, ctl)
    non_run = evaluate_nonlinear(
        ne_model_tuned,
        Scenario("ringdown", (), 10.0),
        ctl,
        x_init=full_state(ne_model_tuned, rel, x0),
    )
    assert non_run.plant == "nonlinear" and non_run.metrics.links == 5
    assert non_run.metrics.cumulative_p == pytest.approx(lin_run.metrics.cumulative_p, rel=0.02)
    peak = np.abs(lin_run.omega_pu).max()
    assert np.abs(non_run.omega_pu - lin_run.omega_pu).max() < 0.05 * peak
    assert np.allclose(non_run.u_wac, lin_run.u_wac, atol=0.05 * np.abs(lin_run.u_wac).max())


def test_nonlinear_fault_pss_only(ne_model_tuned: PowerSystemModel) -> None:
    from toolbox.simulation.closedloop import evaluate_nonlinear
    from toolbox.simulation.scenario import load_scenario

    res = evaluate_nonlinear(ne_model_tuned, load_scenario("paper-fault"))
    assert not res.metrics.diverged and res.metrics.links == 0
    assert 0.01 < res.metrics.peak_speed_dev_pu < 0.06
    assert res.p_index[-1] < 0.05 * res.p_index.max()  # the swing decays (new angles remain)


def test_full_state_errors(
    ne_model_tuned: PowerSystemModel, rel: LinearModel, ne_model: PowerSystemModel
) -> None:
    from toolbox.simulation.closedloop import full_state

    with pytest.raises(ValueError, match=r"dx_rel: expected shape \(93,\)"):
        full_state(ne_model_tuned, rel, np.zeros(5))
    with pytest.raises(ValueError, match="lin: expected a LinearModel with relative_angles=True"):
        full_state(ne_model, linearize(ne_model), np.zeros(67))
    with pytest.raises(ValueError, match="lin: expected the linearization of model"):
        full_state(ne_model, rel, np.zeros(93))
