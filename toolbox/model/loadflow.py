"""AC load flow by Newton–Raphson, with PST's generator var limits and on-load tap changers.

The algorithm follows PST's ``loadflow``/``calc``/``chq_lim``/``lftap`` semantics, so that the
New England case reproduces PST's own solution (the reference the dynamic model is initialised
from):

1. Newton–Raphson in polar coordinates: unknowns are the angles of the PV and PQ buses and the
   magnitudes of the PQ buses; converged when ``max|dP| + max|dQ| <= tol_pu`` (the swing bus
   excluded from both, the PV buses from ``dQ``).
2. After every update the bus voltage magnitudes are clamped to ``[v_min, v_max]`` (``0`` in the
   case data means the PST defaults 0.5 and 1.5 pu).
3. After every update a PV bus whose ``Q_g`` leaves ``[Q_min, Q_max]`` becomes a PQ bus held at
   the violated limit.
4. After the inner iterations, a bus whose voltage sits at or beyond a limit has the tap of a
   transformer *ending* at that bus (to-bus) and having a tap range moved (one tap step when the
   error is smaller than a step, otherwise by the relative voltage error rounded to the tap
   grid), and the whole solution is repeated; up to ``tap_iter_max`` outer iterations.

For the New England case the line 31–6 transformer keeps bus 6 within [0.98, 1.17] pu: its tap
moves from 1.00 to 0.90 in two outer iterations, after which generator 2 (bus 31) supplies
``Q_g`` = 7.71 pu.

References
----------
J. Chow and G. Rogers, *Power System Toolbox 3.0*, files ``loadflow.m``, ``calc.m``,
``chq_lim.m``, ``lftap.m``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from toolbox.model.case import Case
from toolbox.model.network import Branches, admittance_matrix

__all__ = ["LoadFlowError", "LoadFlowOptions", "LoadFlowResult", "solve_load_flow"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

SWING, PV, PQ = 1, 2, 3
_PST_DEFAULT_V_MIN = 0.5
_PST_DEFAULT_V_MAX = 1.5
#: Newton has reached a fixed point when no angle moves more than this (rad) nor any |V| (pu).
_STATIONARY_STEP = 1e-8


class LoadFlowError(RuntimeError):
    """The load flow did not converge (the message names the iterations and the worst bus)."""


@dataclass(frozen=True)
class LoadFlowOptions:
    """Settings of :func:`solve_load_flow`.

    Attributes
    ----------
    tol_pu : float
        Convergence tolerance on ``max|dP| + max|dQ|`` (pu on the system base). PST's own runs use
        1e-5 to 1e-9; the default is tighter so the dynamic model starts at an exact equilibrium.
    iter_max : int
        Newton iterations per outer (tap) iteration (PST: 30).
    tap_iter_max : int
        Outer iterations for the on-load tap changers (PST: 10).
    adjust_taps : bool
        Apply the tap-changer logic (PST does when the line table has 10 columns, as here).
    enforce_q_limits : bool
        Convert PV buses whose ``Q_g`` leaves its limits to PQ buses (PST always does).
    """

    tol_pu: float = 1e-11
    iter_max: int = 30
    tap_iter_max: int = 10
    adjust_taps: bool = True
    enforce_q_limits: bool = True

    def __post_init__(self) -> None:
        if not (np.isfinite(self.tol_pu) and self.tol_pu > 0.0):
            raise ValueError(f"tol_pu: expected a positive finite number, got {self.tol_pu!r}")
        if self.iter_max < 1:
            raise ValueError(f"iter_max: expected >= 1, got {self.iter_max!r}")
        if self.tap_iter_max < 1:
            raise ValueError(f"tap_iter_max: expected >= 1, got {self.tap_iter_max!r}")


@dataclass(frozen=True)
class LoadFlowResult:
    """A converged load-flow solution.

    Attributes
    ----------
    case : Case
        The case that was solved (its line taps are the initial ones).
    v_pu : ndarray
        Bus voltage magnitudes (pu).
    angle_rad : ndarray
        Bus voltage angles (radians, the swing bus keeps its given angle).
    p_gen_pu, q_gen_pu : ndarray
        Generation at every bus (pu, system base); PV and swing buses carry the solved values.
    p_load_pu, q_load_pu : ndarray
        The loads (as specified).
    bus_type : ndarray of int
        Final bus types (a PV bus at a var limit has become PQ = 3).
    tap_ratio : ndarray
        Final tap ratio of every line (0 for plain lines, as in the case data).
    iterations : int
        Newton iterations over all outer iterations.
    tap_iterations : int
        Outer (tap-changer) iterations.
    max_mismatch_pu : float
        Final ``max|dP| + max|dQ|``.
    buses_at_var_limit : tuple of int
        Numbers of the PV buses held at a var limit.
    """

    case: Case
    v_pu: FloatArray
    angle_rad: FloatArray
    p_gen_pu: FloatArray
    q_gen_pu: FloatArray
    p_load_pu: FloatArray
    q_load_pu: FloatArray
    bus_type: IntArray
    tap_ratio: FloatArray
    iterations: int
    tap_iterations: int
    max_mismatch_pu: float
    buses_at_var_limit: tuple[int, ...] = field(default=())

    @property
    def angle_deg(self) -> FloatArray:
        """Bus voltage angles in degrees."""
        return np.rad2deg(self.angle_rad)

    @property
    def voltage(self) -> NDArray[np.complex128]:
        """Complex bus voltages ``V exp(j theta)`` (pu)."""
        return self.v_pu * np.exp(1j * self.angle_rad)

    def branches(self) -> Branches:
        """The network with the final tap ratios."""
        return Branches.from_case(self.case, tap_ratio=self.tap_ratio)

    def to_frame(self) -> pd.DataFrame:
        """One row per bus: ``bus, v_pu, angle_deg, p_gen_pu, q_gen_pu, p_load_pu, q_load_pu,
        bus_type``."""
        return pd.DataFrame(
            {
                "bus": self.case.bus.number,
                "v_pu": self.v_pu,
                "angle_deg": self.angle_deg,
                "p_gen_pu": self.p_gen_pu,
                "q_gen_pu": self.q_gen_pu,
                "p_load_pu": self.p_load_pu,
                "q_load_pu": self.q_load_pu,
                "bus_type": self.bus_type,
            }
        )


@dataclass
class _Inner:
    """State of one Newton solve (mutable scratch, never returned)."""

    v: FloatArray
    ang: FloatArray
    q_gen: FloatArray
    q_load: FloatArray
    bus_type: IntArray
    iterations: int = 0
    converged: bool = False
    mismatch: float = np.inf
    worst_bus_pos: int = 0
    worst_kind: str = "P"


def _injections(
    ybus: NDArray[np.complex128], v: FloatArray, ang: FloatArray
) -> NDArray[np.complex128]:
    vc = v * np.exp(1j * ang)
    return vc * np.conj(ybus @ vc)


def _mismatch(
    ybus: NDArray[np.complex128],
    st: _Inner,
    p_gen: FloatArray,
    p_load: FloatArray,
) -> tuple[FloatArray, FloatArray, NDArray[np.complex128]]:
    s = _injections(ybus, st.v, st.ang)
    d_p = p_gen - p_load - s.real
    d_q = st.q_gen - st.q_load - s.imag
    d_p[st.bus_type == SWING] = 0.0
    d_q[st.bus_type != PQ] = 0.0
    i_p = int(np.argmax(np.abs(d_p)))
    i_q = int(np.argmax(np.abs(d_q)))
    st.mismatch = float(abs(d_p[i_p]) + abs(d_q[i_q]))
    st.worst_bus_pos, st.worst_kind = (i_p, "P") if abs(d_p[i_p]) >= abs(d_q[i_q]) else (i_q, "Q")
    return d_p, d_q, s


def _jacobian(
    ybus: NDArray[np.complex128], v: FloatArray, ang: FloatArray, pvq: IntArray, pq: IntArray
) -> FloatArray:
    """Polar Newton Jacobian d[P(pvq); Q(pq)] / d[theta(pvq); |V|(pq)]."""
    vc = v * np.exp(1j * ang)
    cur = ybus @ vc
    # dS/dtheta = j diag(V) conj(diag(I) - Y diag(V)); dS/d|V| = diag(V) conj(Y diag(V/|V|))
    # + conj(diag(I)) diag(V/|V|), written with broadcasting instead of diagonal matrices
    y_v = ybus * vc[None, :]
    ds_dang = -1j * vc[:, None] * np.conj(y_v)
    ds_dang[np.diag_indices_from(ds_dang)] += 1j * vc * np.conj(cur)
    unit = vc / v
    ds_dv = vc[:, None] * np.conj(ybus * unit[None, :])
    ds_dv[np.diag_indices_from(ds_dv)] += np.conj(cur) * unit
    return np.block(
        [
            [ds_dang[np.ix_(pvq, pvq)].real, ds_dv[np.ix_(pvq, pq)].real],
            [ds_dang[np.ix_(pq, pvq)].imag, ds_dv[np.ix_(pq, pq)].imag],
        ]
    )


def _check_var_limits(
    st: _Inner, s: NDArray[np.complex128], q_max: FloatArray, q_min: FloatArray
) -> bool:
    """PST ``chq_lim``: PV buses outside their var limits become PQ buses at the limit."""
    gen = np.flatnonzero(st.bus_type == PV)
    st.q_gen[gen] = s.imag[gen] + st.q_load[gen]
    changed = False
    for limit, beyond in ((q_max, st.q_gen > q_max), (q_min, st.q_gen < q_min)):
        hit = gen[beyond[gen]]
        if hit.size:
            st.q_gen[hit] = 0.0
            st.q_load[hit] = st.q_load[hit] - limit[hit]
            st.bus_type[hit] = PQ
            changed = True
    return changed


def _newton(
    ybus: NDArray[np.complex128],
    st: _Inner,
    p_gen: FloatArray,
    p_load: FloatArray,
    limits: tuple[FloatArray, FloatArray, FloatArray, FloatArray],
    options: LoadFlowOptions,
) -> None:
    v_min, v_max, q_max, q_min = limits
    d_p, d_q, _ = _mismatch(ybus, st, p_gen, p_load)
    while st.mismatch > options.tol_pu and st.iterations < options.iter_max:
        st.iterations += 1
        pvq = np.flatnonzero(st.bus_type != SWING)
        pq = np.flatnonzero(st.bus_type == PQ)
        jac = _jacobian(ybus, st.v, st.ang, pvq, pq)
        step = np.linalg.solve(jac, np.concatenate([d_p[pvq], d_q[pq]]))
        if not np.all(np.isfinite(step)):
            raise LoadFlowError(
                f"load flow diverged: non-finite Newton step at iteration {st.iterations}"
            )
        v_before = st.v.copy()
        st.ang[pvq] += step[: pvq.size]
        st.v[pq] += step[pvq.size :]
        np.clip(st.v, v_min, v_max, out=st.v)
        d_p, d_q, s = _mismatch(ybus, st, p_gen, p_load)
        if options.enforce_q_limits and _check_var_limits(st, s, q_max, q_min):
            d_p, d_q, _ = _mismatch(ybus, st, p_gen, p_load)  # new Q set-points: re-check
            continue
        clamped = (st.v <= v_min) | (st.v >= v_max)
        moved = np.abs(step[: pvq.size]).max(initial=0.0) + np.abs(st.v - v_before).max()
        if clamped.any() and moved < _STATIONARY_STEP:
            # A clamped voltage stops Newton at a fixed point short of convergence; PST keeps
            # iterating to iter_max from the same point, so stopping here changes nothing.
            break
    st.converged = st.mismatch <= options.tol_pu


def _adjust_taps(
    case: Case, taps: FloatArray, v: FloatArray, v_min: FloatArray, v_max: FloatArray
) -> bool:
    """PST ``lftap``: move on-load taps of transformers ending at buses at a voltage limit.

    Returns whether any bus was at a limit (PST's ``mm_chk``: another outer iteration is due).
    """
    line = case.line
    at_max = np.flatnonzero(v >= v_max)
    at_min = np.flatnonzero(v <= v_min)
    for positions, sign in ((at_max, +1.0), (at_min, -1.0)):
        for pos in positions:
            bus_no = case.bus.number[pos]
            adjustable = np.flatnonzero((line.to_bus == bus_no) & (line.tap_max != 0.0))
            limit = v_max[pos] if sign > 0 else v_min[pos]
            rel_error = sign * (v[pos] - limit) / limit
            for k in adjustable:
                step = line.tap_step[k]
                if rel_error < step:
                    tap = taps[k] + sign * step
                else:
                    tap = taps[k] + sign * rel_error
                    grid = (tap - line.tap_min[k]) / step
                    tap = (np.ceil(grid) if sign > 0 else np.fix(grid)) * step + line.tap_min[k]
                taps[k] = min(line.tap_max[k], max(tap, line.tap_min[k]))
    return bool(at_max.size or at_min.size)


def solve_load_flow(case: Case, options: LoadFlowOptions | None = None) -> LoadFlowResult:
    """Solve the AC load flow of ``case`` with PST's semantics.

    Parameters
    ----------
    case : Case
        The case; its bus voltages and angles are the starting point, its PV voltages the
        set-points.
    options : LoadFlowOptions, optional
        Tolerance, iteration limits and switches.

    Returns
    -------
    LoadFlowResult

    Raises
    ------
    LoadFlowError
        If the Newton iterations do not converge (the message gives the iteration count and the
        bus with the worst mismatch), or the tap changers do not settle within ``tap_iter_max``
        outer iterations.

    Examples
    --------
    >>> from toolbox.model.case import load_case
    >>> lf = solve_load_flow(load_case("new-england"))
    >>> round(float(lf.tap_ratio[-1]), 2)   # line 31-6
    0.9
    """
    options = options or LoadFlowOptions()
    bus = case.bus
    v_min = np.where(bus.v_min_pu == 0.0, _PST_DEFAULT_V_MIN, bus.v_min_pu)
    v_max = np.where(bus.v_max_pu == 0.0, _PST_DEFAULT_V_MAX, bus.v_max_pu)
    q_max = np.where(bus.q_max_pu == 0.0, 9999.0, bus.q_max_pu)
    q_min = np.where(bus.q_min_pu == 0.0, -9999.0, bus.q_min_pu)
    limits = (v_min, v_max, q_max, q_min)
    bus_taps = case.line.tap_ratio.copy()
    total_iterations = 0
    st: _Inner | None = None
    tap_iteration = 0
    for _ in range(options.tap_iter_max):
        tap_iteration += 1
        ybus = admittance_matrix(Branches.from_case(case, tap_ratio=bus_taps))
        st = _Inner(
            v=bus.v_pu.copy(),
            ang=np.deg2rad(bus.angle_deg),
            q_gen=bus.q_gen_pu.copy(),
            q_load=bus.q_load_pu.copy(),
            bus_type=bus.bus_type.copy(),
        )
        _newton(ybus, st, bus.p_gen_pu, bus.p_load_pu, limits, options)
        total_iterations += st.iterations
        taps = bus_taps.copy()
        if not options.adjust_taps or not _adjust_taps(case, taps, st.v, v_min, v_max):
            break
        if np.array_equal(taps, bus_taps):
            break  # a bus is at a limit but no tap can move: the Newton result decides
        bus_taps = taps
    else:
        raise LoadFlowError(
            f"tap changers did not settle in {options.tap_iter_max} outer iterations "
            f"(taps {bus_taps[case.line.tap_max != 0].round(4).tolist()})"
        )
    assert st is not None
    if not st.converged:
        worst = int(case.bus.number[st.worst_bus_pos])
        raise LoadFlowError(
            f"load flow did not converge in {st.iterations} Newton iterations "
            f"(tap iteration {tap_iteration}): worst mismatch {st.mismatch:.3e} pu "
            f"({st.worst_kind}) at bus {worst}"
        )
    return _finish(case, st, ybus, bus_taps, total_iterations, tap_iteration)


def _finish(
    case: Case,
    st: _Inner,
    ybus: NDArray[np.complex128],
    taps: FloatArray,
    iterations: int,
    tap_iterations: int,
) -> LoadFlowResult:
    bus = case.bus
    s = _injections(ybus, st.v, st.ang)
    p_gen = bus.p_gen_pu.copy()
    q_gen = st.q_gen.copy()
    solved = (st.bus_type == PV) | (st.bus_type == SWING)
    p_gen[solved] = s.real[solved] + bus.p_load_pu[solved]
    q_gen[solved] = s.imag[solved] + bus.q_load_pu[solved]
    at_limit = np.flatnonzero((bus.bus_type == PV) & (st.bus_type != PV))
    # restore the generator vars that chq_lim moved into the load
    q_gen[at_limit] = bus.q_load_pu[at_limit] - st.q_load[at_limit]
    frozen = [p_gen, q_gen, st.v, st.ang, taps, st.bus_type]
    for arr in frozen:
        arr.flags.writeable = False
    return LoadFlowResult(
        case=case,
        v_pu=st.v,
        angle_rad=st.ang,
        p_gen_pu=p_gen,
        q_gen_pu=q_gen,
        p_load_pu=bus.p_load_pu,
        q_load_pu=bus.q_load_pu,
        bus_type=st.bus_type,
        tap_ratio=taps,
        iterations=iterations,
        tap_iterations=tap_iterations,
        max_mismatch_pu=st.mismatch,
        buses_at_var_limit=tuple(int(b) for b in bus.number[at_limit]),
    )
