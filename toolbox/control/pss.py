"""Tuning of the local speed-input PSS (paper eq. (6)) by residue phase compensation.

Each excited generator ``k`` gets ``u_loc,k = K_k W(s) L_k(s)^2 Delta omega_k`` with the
washout ``W(s) = s T_w / (1 + s T_w)`` and two equal lead-lag stages
``L(s) = (1 + s T_n) / (1 + s T_d)``, in PST's ``pss`` semantics (speed in pu, output added to
the exciter error, limited to ``+-v_limit_pu``). The design starts from the model without PSS:

1. **The mode to damp.** Generator ``k`` is tuned for the local electromechanical mode
   ``lambda_i`` in which its speed participates most (the PSS is a *local* controller; the
   inter-area mode is deliberately not a target).
2. **Phase.** The residue of the open-loop channel ``u_vref,k -> omega_k`` at that mode is
   ``R = (c_k phi_i)(psi_i b_k)``; closing the loop with ``H(s)`` moves the eigenvalue by
   ``d lambda ~ R H(lambda_i)`` (first-order eigenvalue sensitivity). The stages are chosen so
   that ``arg(R H(lambda_i)) = 180 deg``: the shift points straight into the left half-plane.
   Where that needs more than ``2 max_stage_deg`` of lead or lag, the gain sign is flipped
   (a negative gain supplies 180 deg), as the exciters of the New England case require: their
   exciter-reference-to-torque lag at the local frequencies is 150–205 deg (PST reads K_F = 0,
   and T_E reaches 1.4 s).
3. **Gain.** The first-order shifts give per-generator gains reaching ``target_zeta``; they are
   scaled by one common factor, chosen on the exact closed-loop eigenvalues as the smallest
   meeting the target (else the best on a grid), each gain capped at ``gain_cap``.
4. **Refinement** (``refine``, off by default): if the target is not met, a derivative-free
   search (Powell) on all gains and stage phases, within the caps, maximises the design score
   from step 3's point. On the New England case it gains little small-signal damping
   (0.0386 -> 0.0400) with gains at the cap, and those designs lose synchronism in the paper's
   fault (generator 5 against 10 at 0.99 s, measured with :mod:`toolbox.simulation.nonlinear`),
   while the step-3 design rides through it: hence the default.

The score of a design is the least damping ratio among the closed loop's oscillatory modes up
to the top of the electromechanical band, the modes classified inter-area excepted (so the local
design is not rewarded for damping the inter-area mode, and cannot trade local damping for new
poorly damped exciter or PSS modes); an unstable design scores -1. The washout default, 3 s,
keeps the slow common-speed mode stable under the negative gains (10 s does not).

References
----------
P. Kundur, *Power System Stability and Control*, McGraw-Hill, 1994, sec. 12.5 and 17.1.
N. Martins and L. T. G. Lima, "Determination of suitable locations for power system
stabilizers and static VAR compensators for damping electromechanical oscillations in large
scale power systems", IEEE Trans. Power Syst. 5(4), 1990 (residue-based design).
"""

from __future__ import annotations

import functools
import os
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pandas as pd
import scipy.optimize
from numpy.typing import NDArray

from toolbox.analysis.modal import (
    EM_BAND_HZ,
    REAL_TOL,
    ZERO_EIGENVALUE,
    ModeTable,
    damping_ratio,
    modal_decomposition,
    mode_table,
)
from toolbox.model.case import Case, PssData, case_folder, load_case, load_pss_table
from toolbox.model.dynamics import build_model
from toolbox.model.linearize import LinearModel, linearize
from toolbox.model.loadflow import LoadFlowResult, solve_load_flow

__all__ = ["TUNED_PSS_FILE", "PssTuningConfig", "PssTuningResult", "tune_pss", "tuned_pss"]

#: File name of a case's tuned PSS table, written by ``iao tune-pss`` into the case folder.
TUNED_PSS_FILE = "pss_tuned.csv"

FloatArray = NDArray[np.float64]

#: A real part above this (1/s) on a non-zero eigenvalue makes a design unstable.
UNSTABLE_REAL = 1e-6
#: Gain steps used to follow each mode from the open loop to the tuned PSS.
TRACKING_STEPS = 40


@dataclass(frozen=True)
class PssTuningConfig:
    """Settings of :func:`tune_pss`.

    Attributes
    ----------
    target_zeta : float
        Damping ratio every local electromechanical mode should reach.
    gain_cap : float
        Largest ``|K|`` (pu output per pu speed).
    tw_s : float
        Washout time constant (s).
    v_limit_pu : float
        Output limits ``+-v_limit_pu`` (pu).
    max_stage_deg : float
        Largest phase lead or lag of one lead-lag stage (deg).
    allow_negative_gain : bool
        Let step 2 flip the gain sign where that needs less compensation.
    max_multiplier : float
        Largest common gain factor tried in step 3.
    refine : bool
        Run step 4 when the target is not met (see the module docstring for why it is off).
    refine_evaluations : int
        Budget of closed-loop evaluations for step 4.
    """

    target_zeta: float = 0.10
    gain_cap: float = 50.0
    tw_s: float = 3.0
    v_limit_pu: float = 0.2
    max_stage_deg: float = 60.0
    allow_negative_gain: bool = True
    max_multiplier: float = 20.0
    refine: bool = False
    refine_evaluations: int = 1500

    def __post_init__(self) -> None:
        checks = {
            "target_zeta": 0.0 < self.target_zeta < 1.0,
            "gain_cap": self.gain_cap > 0.0,
            "tw_s": self.tw_s > 0.0,
            "v_limit_pu": self.v_limit_pu > 0.0,
            "max_stage_deg": 0.0 < self.max_stage_deg < 90.0,
            "max_multiplier": self.max_multiplier > 0.0,
            "refine_evaluations": self.refine_evaluations >= 1,
        }
        for name, ok in checks.items():
            if not ok or not np.isfinite(getattr(self, name)):
                raise ValueError(f"{name}: invalid value {getattr(self, name)!r}")


@dataclass(frozen=True)
class PssTuningResult:
    """A tuned PSS table and what it achieves.

    Attributes
    ----------
    pss : PssData
        The PSS table (one per excited generator).
    config : PssTuningConfig
        The settings used.
    target_mode_hz : dict of int to float
        Frequency of the local mode each generator was tuned for.
    compensation_deg : dict of int to float
        Phase of the two stages together at that mode, per generator.
    score : float
        Least damping ratio of the closed loop's oscillatory modes in the band, inter-area
        excepted (see the module docstring).
    met_target : bool
        Whether ``score >= config.target_zeta``.
    comparison : pandas.DataFrame
        Each electromechanical mode of the open loop followed to the tuned closed loop:
        ``kind, freq_hz_before, zeta_before, freq_hz_after, zeta_after``.
    before, after : ModeTable
        Mode tables without and with the PSS.
    """

    pss: PssData
    config: PssTuningConfig
    target_mode_hz: dict[int, float]
    compensation_deg: dict[int, float]
    score: float
    met_target: bool
    comparison: pd.DataFrame
    before: ModeTable
    after: ModeTable

    @property
    def min_local_zeta(self) -> float:
        """Least damping ratio of the open-loop local modes, followed to the closed loop."""
        local = self.comparison[self.comparison["kind"] == "local"]
        return float(local["zeta_after"].min())

    @property
    def interarea_after(self) -> tuple[float, float]:
        """``(freq_hz, zeta)`` that the open-loop inter-area mode becomes."""
        row = self.comparison[self.comparison["kind"] == "inter-area"].iloc[0]
        return float(row["freq_hz_after"]), float(row["zeta_after"])


def _washout(s: complex, tw: float) -> complex:
    return s * tw / (1 + s * tw)


def _stages(s: complex, phase: float, w_c: float) -> complex:
    """Two equal stages of phase ``phase`` (rad) at ``s = j w_c``, evaluated at ``s``."""
    tn, td = _time_constants(np.array([phase]), np.array([w_c]))
    return complex(((1 + s * tn[0]) / (1 + s * td[0])) ** 2)


def _time_constants(phase: FloatArray, w_c: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Lead-lag ``T_n, T_d`` with maximum phase ``phase`` at ``w_c``: ``T_d = 1/(w_c sqrt(a))``,
    ``T_n = a T_d``, ``a = (1 + sin phase)/(1 - sin phase)``."""
    sin = np.sin(phase)
    ratio = (1 + sin) / (1 - sin)
    td = 1.0 / (w_c * np.sqrt(ratio))
    return ratio * td, td


def _table(
    gens: tuple[int, ...],
    gain: FloatArray,
    phase: FloatArray,
    w_c: FloatArray,
    cfg: PssTuningConfig,
) -> PssData:
    n = len(gens)
    tn, td = _time_constants(phase, w_c)
    return PssData(
        pss_type=np.ones(n, dtype=np.int64),
        gen=np.array(gens, dtype=np.int64),
        gain=np.clip(gain, -cfg.gain_cap, cfg.gain_cap),
        tw_s=np.full(n, cfg.tw_s),
        tn1_s=tn,
        td1_s=td,
        tn2_s=tn,
        td2_s=td,
        v_max_pu=np.full(n, cfg.v_limit_pu),
        v_min_pu=np.full(n, -cfg.v_limit_pu),
    )


def _residue_design(
    lin0: LinearModel, before: ModeTable, cfg: PssTuningConfig
) -> tuple[FloatArray, FloatArray, FloatArray, dict[int, float]]:
    """Steps 1-3's starting point: per generator ``(K, stage phase, centre frequency)``."""
    md = before.decomposition
    modes = before.of_kind("local")["mode"].to_numpy()
    cap = np.deg2rad(cfg.max_stage_deg)
    n = len(lin0.exciter_gens)
    gain, phase, w_c = np.empty(n), np.empty(n), np.empty(n)
    target_hz: dict[int, float] = {}
    for j, gen in enumerate(lin0.exciter_gens):
        k_mac = lin0.machine_numbers.index(gen)
        speed_row = lin0.speed_idx[k_mac]
        mode = int(modes[int(np.argmax(np.abs(md.participation[speed_row, modes])))])
        lam = complex(md.eigenvalues[mode])
        residue = complex(md.right[speed_row, mode] * (md.left[mode] @ lin0.B_vref[:, j]))
        wash = _washout(lam, cfg.tw_s)
        need = float(np.angle(-1.0 / (residue * wash)))  # what the stages add for K > 0
        sign = 1.0
        if cfg.allow_negative_gain and abs(need) > 2 * cap:
            sign = -1.0
            need = need - np.pi if need > 0 else need + np.pi
        phase[j] = float(np.clip(need / 2, -cap, cap))
        w_c[j] = abs(lam.imag)
        shift = sign * residue * wash * _stages(lam, phase[j], w_c[j])
        sigma_goal = cfg.target_zeta * abs(lam.imag) / np.sqrt(1 - cfg.target_zeta**2)
        gain[j] = sign * max(sigma_goal + lam.real, 0.0) / max(-shift.real, 1e-12)
        target_hz[gen] = lam.imag / (2 * np.pi)
    return gain, phase, w_c, target_hz


def _score(lin: LinearModel) -> float:
    """Design score (module docstring)."""
    table = mode_table(lin)
    lam = table.decomposition.eigenvalues
    if np.any((lam.real > UNSTABLE_REAL) & (np.abs(lam) > ZERO_EIGENVALUE)):
        return -1.0
    f = table.frame
    rows = f[(f["imag"] > REAL_TOL) & (f["freq_hz"] <= EM_BAND_HZ[1]) & (f["kind"] != "inter-area")]
    return float(rows["zeta"].min()) if not rows.empty else 1.0


def _refine(
    evaluate: Callable[[FloatArray, FloatArray], float],
    gain: FloatArray,
    phase: FloatArray,
    cfg: PssTuningConfig,
) -> tuple[FloatArray, FloatArray]:
    """Step 4: Powell search on gains and stage phases (mapped through ``tanh`` onto the caps).

    Deterministic: it starts from the residue design and stops at the target or the budget.
    """
    n = gain.size
    cap = np.deg2rad(cfg.max_stage_deg)
    x0 = np.concatenate(
        [np.arctanh(np.clip(gain / cfg.gain_cap, -0.999, 0.999)),
         np.arctanh(np.clip(phase / cap, -0.999, 0.999))]
    )  # fmt: skip

    def unpack(x: FloatArray) -> tuple[FloatArray, FloatArray]:
        return cfg.gain_cap * np.tanh(x[:n]), cap * np.tanh(x[n:])

    def objective(x: FloatArray) -> float:
        return -evaluate(*unpack(x))

    def stop(intermediate_result: scipy.optimize.OptimizeResult) -> None:
        if -float(intermediate_result.fun) >= cfg.target_zeta:
            raise StopIteration

    res = scipy.optimize.minimize(
        objective,
        x0,
        method="Powell",
        callback=stop,
        options={"maxfev": cfg.refine_evaluations, "xtol": 1e-3, "ftol": 1e-6},
    )
    best = res.x if res.fun <= objective(x0) else x0
    return unpack(np.asarray(best, dtype=np.float64))


def _follow_modes(
    lin_at: Callable[[float], LinearModel], before: ModeTable, steps: int = TRACKING_STEPS
) -> pd.DataFrame:
    """Follow the open-loop electromechanical modes as the PSS gains grow from 0 to their value.

    At zero gain the PSS states only add their own real modes, so each open-loop mode is
    continued by nearest eigenvalue over ``steps`` equal gain steps (a root locus).
    """
    em = before.of_kind("inter-area", "local")
    current = before.decomposition.eigenvalues[em["mode"].to_numpy()]
    for t in np.linspace(0.0, 1.0, steps + 1)[1:]:
        lam = modal_decomposition(lin_at(float(t)).A).eigenvalues
        lam = lam[lam.imag > REAL_TOL]
        cost = np.abs(current[:, None] - lam[None, :])
        rows, cols = scipy.optimize.linear_sum_assignment(cost)
        nxt = current.copy()
        nxt[rows] = lam[cols]
        current = nxt
    out = pd.DataFrame(
        {
            "kind": em["kind"].to_numpy(),
            "freq_hz_before": em["freq_hz"].to_numpy(),
            "zeta_before": em["zeta"].to_numpy(),
            "freq_hz_after": current.imag / (2 * np.pi),
            "zeta_after": damping_ratio(current),
        }
    )
    return out.sort_values("freq_hz_before").reset_index(drop=True)


def tune_pss(
    case: Case,
    *,
    config: PssTuningConfig | None = None,
    load_flow: LoadFlowResult | None = None,
) -> PssTuningResult:
    """Tune a speed-input PSS for every excited generator of ``case`` (see module docstring).

    Parameters
    ----------
    case : Case
        The case (any PSS in it is ignored: the design starts from the model without PSS).
    config : PssTuningConfig, optional
        Target, caps and fixed time constants.
    load_flow : LoadFlowResult, optional
        The solved load flow of ``case``.

    Returns
    -------
    PssTuningResult
    """
    cfg = config or PssTuningConfig()
    lf = load_flow if load_flow is not None else solve_load_flow(case)
    lin0 = linearize(build_model(case.with_pss(None), load_flow=lf))
    before = mode_table(lin0)
    gens = lin0.exciter_gens
    gain0, phase0, w_c, target_hz = _residue_design(lin0, before, cfg)

    def closed_loop(gain: FloatArray, phase: FloatArray) -> LinearModel:
        return linearize(build_model(case, pss=_table(gens, gain, phase, w_c, cfg), load_flow=lf))

    def evaluate(gain: FloatArray, phase: FloatArray) -> float:
        return _score(closed_loop(gain, phase))

    grid = np.geomspace(1e-3, cfg.max_multiplier, 30)
    scores = np.array([evaluate(gain0 * m, phase0) for m in grid])
    hit = np.flatnonzero(scores >= cfg.target_zeta)
    mult = float(grid[hit[0]] if hit.size else grid[int(np.argmax(scores))])
    gain, phase = np.clip(gain0 * mult, -cfg.gain_cap, cfg.gain_cap), phase0
    if cfg.refine and scores.max() < cfg.target_zeta:
        gain, phase = _refine(evaluate, gain, phase, cfg)
    final = closed_loop(gain, phase)
    score = _score(final)
    comparison = _follow_modes(lambda t: closed_loop(gain * t, phase), before)
    return PssTuningResult(
        pss=_table(gens, gain, phase, w_c, cfg),
        config=cfg,
        target_mode_hz=target_hz,
        compensation_deg={g: float(np.rad2deg(2 * p)) for g, p in zip(gens, phase, strict=True)},
        score=score,
        met_target=score >= cfg.target_zeta,
        comparison=comparison,
        before=before,
        after=mode_table(final),
    )


def tuned_pss(name_or_path: str | os.PathLike[str]) -> PssData:
    """The tuned PSS table of a case: ``--pss tuned`` in the command line.

    Reads ``pss_tuned.csv`` from the case folder (the packaged New England case ships the table
    that ``iao tune-pss`` writes, so that every study uses the same PSS); a case without one is
    tuned now (about 10 s) and the result kept for the session.

    Parameters
    ----------
    name_or_path : str or path
        A packaged case name or a case folder.
    """
    folder = case_folder(name_or_path)
    path = folder / TUNED_PSS_FILE
    if path.is_file():
        return load_pss_table(path)
    return _tune_cached(str(folder.resolve()), str(name_or_path))


@functools.lru_cache(maxsize=8)
def _tune_cached(folder: str, name_or_path: str) -> PssData:
    return tune_pss(load_case(name_or_path)).pss
