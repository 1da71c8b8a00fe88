"""Hand-built small cases with known answers (two-bus load flow, single machine vs infinite bus)."""

from __future__ import annotations

import numpy as np

from toolbox.model.case import BusData, Case, ExciterData, LineData, MachineData, validate_case


def _bus(**cols: list[float]) -> BusData:
    n = len(cols["number"])
    defaults: dict[str, list[float]] = {
        name: [0.0] * n
        for name in (
            "angle_deg", "p_gen_pu", "q_gen_pu", "p_load_pu", "q_load_pu", "g_shunt_pu",
            "b_shunt_pu", "v_max_pu", "v_min_pu",
        )
    }  # fmt: skip
    defaults.update(v_pu=[1.0] * n, q_max_pu=[99.0] * n, q_min_pu=[-99.0] * n, base_kv=[1.0] * n)
    defaults.update(cols)
    return BusData(**defaults)  # type: ignore[arg-type]


def _lines(pairs: list[tuple[int, int]], x: list[float], **cols: list[float]) -> LineData:
    n = len(pairs)
    data: dict[str, list[float]] = {
        "from_bus": [p[0] for p in pairs],
        "to_bus": [p[1] for p in pairs],
        "r_pu": [0.0] * n,
        "x_pu": x,
        "b_pu": [0.0] * n,
        "tap_ratio": [0.0] * n,
        "phase_shift_deg": [0.0] * n,
        "tap_max": [0.0] * n,
        "tap_min": [0.0] * n,
        "tap_step": [0.0] * n,
    }
    data.update(cols)
    return LineData(**data)  # type: ignore[arg-type]


def _machines(numbers: list[int], buses: list[int], **cols: list[float]) -> MachineData:
    n = len(numbers)
    data: dict[str, list[float]] = {
        "number": numbers, "bus": buses, "mva_base": [100.0] * n, "xl_pu": [0.1] * n,
        "ra_pu": [0.0] * n, "xd_pu": [1.8] * n, "xd_prime_pu": [0.3] * n,
        "xd_dprime_pu": [0.0] * n, "td0_prime_s": [8.0] * n, "td0_dprime_s": [0.0] * n,
        "xq_pu": [1.7] * n, "xq_prime_pu": [0.3] * n, "xq_dprime_pu": [0.0] * n,
        "tq0_prime_s": [0.4] * n, "tq0_dprime_s": [0.0] * n, "h_s": [3.5] * n,
        "d0_pu": [0.0] * n, "d1_pu": [0.0] * n, "sat_1p0": [0.0] * n, "sat_1p2": [0.0] * n,
        "p_fraction": [1.0] * n, "q_fraction": [1.0] * n,
    }  # fmt: skip
    data.update(cols)
    return MachineData(**data)  # type: ignore[arg-type]


def _no_exciters() -> ExciterData:
    names = (
        "exc_type", "gen", "tr_s", "ka", "ta_s", "tb_s", "tc_s", "vr_max_pu", "vr_min_pu", "ke",
        "te_s", "e1_pu", "se_e1", "e2_pu", "se_e2", "kf", "tf_s",
    )  # fmt: skip
    return ExciterData(**{k: [] for k in names})  # type: ignore[arg-type]


def two_bus_case(
    p_load_pu: float, x_pu: float = 0.1, *, pv_bus_q_max_pu: float | None = None
) -> Case:
    """Swing bus 1 (1.0 pu, 0 deg) feeding a purely active load at PQ bus 2 over a lossless line.

    With ``pv_bus_q_max_pu``, a PV bus 3 held at 1.0 pu and generating no active power is
    connected to bus 2 by a second line (x = 0.2 pu), with var limits +-``pv_bus_q_max_pu``.
    """
    if pv_bus_q_max_pu is None:
        bus = _bus(number=[1, 2], bus_type=[1, 3], p_load_pu=[0.0, p_load_pu])
        line = _lines([(1, 2)], [x_pu])
        machine = _machines([1], [1])
    else:
        q = pv_bus_q_max_pu
        bus = _bus(
            number=[1, 2, 3],
            bus_type=[1, 3, 2],
            p_load_pu=[0.0, p_load_pu, 0.0],
            q_max_pu=[99.0, 99.0, q],
            q_min_pu=[-99.0, -99.0, -q],
        )
        line = _lines([(1, 2), (3, 2)], [x_pu, 0.2])
        machine = _machines([1, 2], [1, 3])
    case = Case(
        "two-bus", "two-bus test", "hand-built", 100.0, 60.0, bus, line, machine, _no_exciters()
    )
    validate_case(case)
    return case


def smib_case(p_gen_pu: float = 0.8, x_line_pu: float = 0.4) -> Case:
    """One machine (bus 1, PV) against a quasi-infinite bus (bus 2: a huge machine, the swing).

    The small machine's transient time constants are made very long so that its internal
    voltage is constant: the classical model, whose electromechanical mode is known in closed
    form (see ``tests/test_dynamics.py``).
    """
    bus = _bus(number=[1, 2], bus_type=[2, 1], p_gen_pu=[p_gen_pu, 0.0], v_pu=[1.05, 1.0])
    line = _lines([(1, 2)], [x_line_pu])
    machine = _machines(
        [1, 2],
        [1, 2],
        mva_base=[100.0, 1e6],
        h_s=[3.5, 1e6],
        xd_prime_pu=[0.3, 1e-3],
        xq_prime_pu=[0.3, 1e-3],
        td0_prime_s=[1e9, 1e9],
        tq0_prime_s=[1e9, 1e9],
    )
    case = Case(
        "smib",
        "single machine, infinite bus",
        "hand-built",
        100.0,
        60.0,
        bus,
        line,
        machine,
        _no_exciters(),
    )
    validate_case(case)
    return case


def classical_smib_mode(case: Case, v_pu: np.ndarray, angle_rad: np.ndarray) -> complex:
    """Closed-form electromechanical mode of machine 1 of :func:`smib_case`.

    With constant ``E'`` behind ``x'_d`` and the infinite bus at ``V_inf``:
    ``P = E' V_inf sin(delta) / X`` with ``X = x'_d + x_line + x'_d,inf``, so the synchronizing
    coefficient is ``K_s = E' V_inf cos(delta) / X`` and ``lambda = +- j sqrt(omega_b K_s / (2H))``
    (machine base; D = 0).
    """
    m = case.machine
    x_total = m.xd_prime_pu[0] + case.line.x_pu[0] + m.xd_prime_pu[1] * 100.0 / m.mva_base[1]
    v1 = v_pu[0] * np.exp(1j * angle_rad[0])
    v2 = v_pu[1] * np.exp(1j * angle_rad[1])
    i1 = (v1 - v2) / (1j * case.line.x_pu[0])
    e1 = v1 + 1j * m.xd_prime_pu[0] * i1
    e2 = v2 - 1j * m.xd_prime_pu[1] * 100.0 / m.mva_base[1] * i1
    delta = np.angle(e1) - np.angle(e2)
    k_s = abs(e1) * abs(e2) * np.cos(delta) / x_total  # system base = machine base (100 MVA)
    omega_b = 2 * np.pi * case.base_freq_hz
    return complex(0.0, np.sqrt(omega_b * k_s / (2 * m.h_s[0])))
