"""Controllers: static gain, policy gain, and the SCS switching on a hand case."""

from __future__ import annotations

import numpy as np
import pytest

from toolbox.control.controllers import (
    PAPER_ACTUATED,
    Controller,
    ControllerError,
    OutputLimit,
    PolicyGain,
    StaticGain,
    SwitchingControl,
    measurement_generators,
)
from toolbox.simulation.metrics import p_index


def test_static_gain() -> None:
    k = np.arange(4 * 19, dtype=float).reshape(4, 19) / 100
    ctl = StaticGain(k)
    assert isinstance(ctl, Controller)
    assert ctl.actuated == PAPER_ACTUATED
    y = np.linspace(-1, 1, 19)
    act = ctl(0.0, y)
    assert np.allclose(act.u_pu, -k @ y)
    assert act.wac_on.shape == () and bool(act.wac_on)
    batch = ctl(0.0, np.stack([y, -y]))
    assert batch.u_pu.shape == (2, 4) and np.allclose(batch.u_pu[1], k @ y)
    with pytest.raises(ControllerError, match=r"K: expected shape \(4, m\)"):
        StaticGain(np.zeros((3, 19)))
    with pytest.raises(ControllerError, match="K: expected finite entries"):
        StaticGain(np.full((4, 19), np.nan))
    with pytest.raises(ControllerError, match="actuated: generators must be distinct"):
        StaticGain(np.zeros((2, 19)), actuated=(4, 4))
    with pytest.raises(ControllerError, match="y: expected 19 measurements"):
        ctl(0.0, np.zeros(20))


def test_policy_gain() -> None:
    def policy(y: np.ndarray) -> np.ndarray:
        return np.broadcast_to(np.eye(4, 19) * (1 + np.abs(y).sum(-1))[..., None, None],
                               y.shape[:-1] + (4, 19))  # fmt: skip

    ctl = PolicyGain(policy)
    y = np.ones(19)
    act = ctl(0.0, y)
    assert np.allclose(act.u_pu, -20.0 * np.ones(4))
    assert act.gain is not None and act.gain.shape == (4, 19)
    bad = PolicyGain(lambda y: np.zeros((3, 19)))
    with pytest.raises(ControllerError, match=r"policy: expected a gain of shape \(4, 19\)"):
        bad(0.0, y)
    nan = PolicyGain(lambda y: np.full((4, 19), np.nan))
    with pytest.raises(ControllerError, match="policy: returned a non-finite gain at t = 0.5"):
        nan(0.5, y)


def test_scs_switches_on_p_threshold() -> None:
    inner = StaticGain(np.ones((4, 19)))
    scs = SwitchingControl(inner, threshold=0.06)
    # a decaying swing: angles 0.3 e^{-t}
    t = np.linspace(0, 5, 251)
    ys = np.zeros((t.size, 19))
    ys[:, :9] = 0.3 * np.exp(-t)[:, None]
    p = p_index(ys, n_mac=10)
    act = scs(0.0, ys)
    expected_on = p > 0.06
    assert np.array_equal(act.wac_on, expected_on)
    # P = 0.09 e^{-2t} crosses 0.06 at t = ln(1.5)/2
    switch_off = t[np.flatnonzero(~act.wac_on)[0]]
    assert switch_off == pytest.approx(np.log(1.5) / 2, abs=0.02)
    assert np.all(act.u_pu[~act.wac_on] == 0.0)
    assert np.allclose(act.u_pu[act.wac_on], inner(0.0, ys[act.wac_on]).u_pu)
    assert scs.actuated == inner.actuated and "SCS" in scs.name
    with pytest.raises(ControllerError, match="threshold: expected a finite value > 0"):
        SwitchingControl(inner, threshold=0.0)


def test_measurement_generators() -> None:
    assert measurement_generators(3, 2).tolist() == [0, 1, 0, 1, 2]


def test_gain_file_round_trip(tmp_path) -> None:  # type: ignore[no-untyped-def]
    import numpy as np

    from toolbox.control.controllers import load_static_gain, save_static_gain

    k = StaticGain(np.arange(4 * 19, dtype=float).reshape(4, 19), name="lqr")
    path = save_static_gain(k, tmp_path / "K.npz", record={"rho": 0.1})
    back = load_static_gain(path)
    assert np.array_equal(back.K, k.K) and back.actuated == k.actuated and back.name == "lqr"
    with pytest.raises(ControllerError, match="controller: no gain file"):
        load_static_gain(tmp_path / "missing.npz")
    np.savez(tmp_path / "bad.npz", K=np.zeros((4, 19)))
    with pytest.raises(ControllerError, match=r"lacks \['actuated'\]"):
        load_static_gain(tmp_path / "bad.npz")


def test_output_limit_clips_every_channel() -> None:
    K = np.zeros((4, 19))
    K[:, 9] = [10.0, -10.0, 0.001, 0.0]
    inner = StaticGain(K, name="k")
    lim = OutputLimit(inner, 0.05)
    y = np.zeros((3, 19))
    y[:, 9] = [0.1, 0.001, -1.0]
    act = lim(0.0, y)
    raw = inner(0.0, y)
    np.testing.assert_array_equal(act.u_pu, np.clip(raw.u_pu, -0.05, 0.05))
    assert np.abs(act.u_pu).max() == 0.05 and act.u_pu[1, 2] == raw.u_pu[1, 2]
    assert lim.actuated == PAPER_ACTUATED and lim.name == "k"
    np.testing.assert_array_equal(act.gain, raw.gain)
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ControllerError, match="u_max_pu: expected a finite value > 0"):
            OutputLimit(inner, bad)
