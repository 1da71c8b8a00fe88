"""baselines.sparse_lqr: structured H2, the sparsity-promoting path, polishing, single links."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
import scipy.optimize

from baselines.lqr import DesignPlant, H2Problem, design_plant, h2_problem, lqr_design
from baselines.sparse_lqr import (
    NotDesignableError,
    SparseConfig,
    SparsePath,
    _sylvester,
    gamma_max,
    single_link_search,
    sparse_lqr,
    sparse_lqr_path,
    stabilizing_gain,
    structured_h2,
)
from toolbox.control.controllers import ControllerError, StaticGain
from toolbox.control.pss import tuned_pss
from toolbox.model.case import Case
from toolbox.model.dynamics import PowerSystemModel, build_model
from toolbox.model.linearize import linearize
from toolbox.model.operating_point import OperatingPoint, derive_case
from toolbox.simulation.closedloop import static_gain_spectrum

#: The centralized PMU optimum on generators 4-7 (H2 cost).
PMU_CENTRAL = 5450.044


@pytest.fixture(scope="module")
def plant(ne_model_tuned: PowerSystemModel) -> DesignPlant:
    return design_plant(linearize(ne_model_tuned, relative_angles=True))


@pytest.fixture(scope="module")
def pmu(plant: DesignPlant) -> H2Problem:
    return h2_problem(plant)


@pytest.fixture(scope="module")
def path(pmu: H2Problem) -> SparsePath:
    return sparse_lqr_path(pmu, count=3)


def _bfgs_optimum(problem: H2Problem, start: np.ndarray | None = None) -> float:
    """The dense blind optimum by scipy's BFGS on normalized coordinates (an independent check),
    from ``K = 0`` or from the gain ``start``."""
    scale = problem.signal_rms()
    scaled = problem.normalized(scale)
    e = scipy.linalg.null_space(scaled.blind.T)
    p = problem.shape[0]

    def fun(x: np.ndarray) -> tuple[float, np.ndarray]:
        ev = scaled.evaluate(x.reshape(p, -1) @ e.T)
        if ev.gradient is None:
            return 1e12, np.zeros_like(x)
        return ev.cost, (ev.gradient @ e).ravel()

    x0 = np.zeros(p * e.shape[1]) if start is None else ((start * scale) @ e).ravel()
    res = scipy.optimize.minimize(fun, x0, jac=True, method="BFGS",
                                  options={"gtol": 1e-8, "maxiter": 5000})  # fmt: skip
    return float(res.fun)


def test_gamma_zero_equals_the_lqr_for_state_feedback(plant: DesignPlant) -> None:
    problem = h2_problem(plant, feedback="state")
    lqr = lqr_design(plant, actuated=(4, 5, 6, 7))
    design = sparse_lqr(problem, 0.0)
    assert design.cost == pytest.approx(lqr.cost, rel=1e-6)
    assert design.spectrum.hurwitz


def test_gamma_zero_equals_the_structured_optimum_for_pmu(plant: DesignPlant) -> None:
    problem = h2_problem(plant, actuated=(5, 7))
    design = sparse_lqr(problem, 0.0)
    # at least as good as BFGS from K = 0 (which, with scipy 1.17, stops at 5574.7 in a
    # shallower basin), and a stationary point: BFGS started at the design cannot improve it
    assert design.cost <= _bfgs_optimum(problem) * (1 + 1e-6)
    assert _bfgs_optimum(problem, start=design.K) == pytest.approx(design.cost, rel=1e-6)
    assert design.cost == pytest.approx(5539.294, rel=1e-6)


def test_structured_h2_on_a_pattern(pmu: H2Problem) -> None:
    # local measurements only: the blind constraint zeroes each local speed gain
    local = np.array([pmu.column_machine == a for a in pmu.actuated])
    res = structured_h2(pmu, local)
    assert res.cost == pytest.approx(6841.200, rel=1e-6)
    assert res.cost < res.start_cost == pytest.approx(pmu.plant.open_loop_cost)
    assert np.all(res.K[~local] == 0.0)
    assert np.abs(res.K[:, 9:]).max() < 1e-12  # speeds: sum to zero per row, one each -> 0
    with pytest.raises(ControllerError, match="pattern: expected shape"):
        structured_h2(pmu, np.ones((4, 18), dtype=bool))


def test_path_designs_are_hurwitz_blind_and_sparse(path: SparsePath, pmu: H2Problem) -> None:
    assert path.centralized.cost == pytest.approx(PMU_CENTRAL, rel=1e-6)
    assert path.centralized.nonzeros == 76 and path.centralized.links == 36
    for d in (path.centralized, *path.designs):
        assert d.spectrum.max_real < 0.0 and d.spectrum.zoh_spectral_radius < 1.0
        np.testing.assert_allclose(d.K @ pmu.blind, 0.0, atol=1e-9)
        assert np.all(d.K[~d.pattern] == 0.0)
        assert d.cost >= path.centralized.cost * (1 - 1e-9)
    nonzeros = [d.nonzeros for d in path.designs]
    assert nonzeros == sorted(nonzeros, reverse=True) and nonzeros[-1] < 76
    assert path.designs[-1].links == 0  # gamma_max: local feedback only
    assert path.designs[-1].cost == pytest.approx(6841.200, rel=1e-5)


def test_polishing_never_increases_the_cost(path: SparsePath) -> None:
    for d in (path.centralized, *path.designs):
        assert d.cost <= d.polish_start_cost * (1 + 1e-12)
        assert d.cost <= d.cost_unpolished * (1 + 1e-12)
        assert np.isfinite(d.polish_start_cost) and d.polish_iterations >= 1
    assert path.designs[0].cost < path.designs[0].cost_unpolished < np.inf


def test_trade_off_table(path: SparsePath) -> None:
    table = path.table()
    assert list(table.columns) == [
        "gamma", "nonzeros", "links", "measured", "h2_cost", "loss_pct", "least_zeta",
        "interarea_zeta", "max_real",
    ]  # fmt: skip
    assert len(table) == 4 and table["gamma"].iloc[0] == 0.0
    assert table["loss_pct"].iloc[0] == 0.0 and table["loss_pct"].min() >= -1e-7
    assert table["gamma"].is_monotonic_increasing
    assert table["max_real"].max() < 0.0
    assert path.to_record()["table"][0]["nonzeros"] == 76


def test_full_model_agrees_with_the_swing_spectrum(path: SparsePath, pmu: H2Problem) -> None:
    lin = pmu.plant.model
    for d in (path.centralized, path.designs[1]):
        lam, least, ia = static_gain_spectrum(lin, StaticGain(d.K, actuated=pmu.actuated))
        assert np.sum(np.abs(lam) < 1e-8) == 1  # the neutral eigenvalue stays
        assert least == pytest.approx(d.spectrum.least_damped_zeta, abs=1e-8)
        assert ia == pytest.approx(d.spectrum.interarea_zeta, abs=1e-8)


def test_block_path_counts_links(plant: DesignPlant) -> None:
    problem = h2_problem(plant, actuated=(5, 7))
    p = sparse_lqr_path(problem, count=2, config=SparseConfig(block=True, reweighting=0))
    for d in p.designs:
        assert d.spectrum.hurwitz and d.cost <= d.polish_start_cost * (1 + 1e-12)
        used = {(a, int(m)) for r, a in enumerate(problem.actuated)
                for m in problem.column_machine[d.K[r] != 0] if m != a}  # fmt: skip
        assert d.links == len(used)
    assert p.designs[-1].links < p.centralized.links == 18


def test_single_link_search(plant: DesignPlant) -> None:
    problem = h2_problem(plant, actuated=(7,))
    search = single_link_search(problem)
    assert len(search.table) == 9 and search.table["h2_cost"].is_monotonic_increasing
    assert search.best.links == 1 and search.decentralized.links == 0
    assert search.reference_cost == pytest.approx(6338.247, rel=1e-6)
    assert search.decentralized.cost == pytest.approx(7097.466, rel=1e-6)
    best = search.table.iloc[0]
    assert (best["actuator"], best["remote"]) == (7, 1)
    assert best["h2_cost"] == pytest.approx(6554.888, rel=1e-6)
    assert best["loss_pct"] == pytest.approx(3.418, abs=1e-3)
    assert (search.table["h2_cost"] <= search.decentralized.cost + 1e-6).all()


def test_gamma_max_zeroes_the_penalized_gains(pmu: H2Problem) -> None:
    top = gamma_max(pmu)
    assert top == pytest.approx(62.778, rel=1e-4)
    assert gamma_max(pmu, config=SparseConfig(block=True)) > top


def test_errors_name_the_argument(pmu: H2Problem) -> None:
    with pytest.raises(ValueError, match="gamma"):
        sparse_lqr(pmu, -1.0)
    with pytest.raises(ControllerError, match="K0: the initial gain does not stabilize"):
        sparse_lqr(pmu, 1.0, K0=pmu.project(np.full(pmu.shape, 50.0)))
    with pytest.raises(ControllerError, match="K0: expected shape"):
        sparse_lqr(pmu, 1.0, K0=np.zeros((4, 93)))
    with pytest.raises(ControllerError, match="K0: expected finite"):
        structured_h2(pmu, K0=np.full(pmu.shape, np.inf))
    with pytest.raises(ValueError, match="reweighting"):
        SparseConfig(reweighting=-1)
    with pytest.raises(ValueError, match="zero_tol"):
        SparseConfig(zero_tol=0.0)
    with pytest.raises(ValueError, match="gammas"):
        sparse_lqr_path(pmu, gammas=[0.0, 1.0])
    with pytest.raises(ValueError, match="span"):
        sparse_lqr_path(pmu, span=2.0)


def test_stabilizing_gain_is_zero_on_a_stable_open_loop(pmu: H2Problem) -> None:
    np.testing.assert_array_equal(stabilizing_gain(pmu), np.zeros(pmu.shape))
    with pytest.raises(ValueError, match="margin: expected a finite value > 0, got 0.0"):
        stabilizing_gain(pmu, margin=0.0)
    with pytest.raises(ValueError, match="max_rounds: expected an integer >= 1, got 0"):
        stabilizing_gain(pmu, max_rounds=0)


@pytest.fixture(scope="module")
def outage_1_2(ne_case: Case) -> H2Problem:
    """Line 1-2 out: with the tuned PSS the inter-area mode is unstable (0.37 Hz, zeta -0.024)."""
    case = derive_case(ne_case, OperatingPoint(outages=("1-2",)))
    lin = linearize(build_model(case, pss=tuned_pss("new-england")), relative_angles=True)
    return h2_problem(design_plant(lin))


def test_sparse_lqr_designs_an_outage_with_an_unstable_open_loop(outage_1_2: H2Problem) -> None:
    """K0 = 0 does not stabilize with 1-2 out; the shift homotopy finds a start and the H2 PMU
    design is then Hurwitz (cost 5599.8 against 5450.0 on the intact network)."""
    assert np.linalg.eigvals(outage_1_2.plant.a).real.max() == pytest.approx(0.0562, abs=1e-4)
    assert outage_1_2.plant.open_loop_cost == float("inf")
    with pytest.raises(ControllerError, match="K0: the initial gain does not stabilize"):
        sparse_lqr(outage_1_2, 0.0, K0=np.zeros(outage_1_2.shape))
    design = sparse_lqr(outage_1_2, 0.0)
    assert design.spectrum.hurwitz and design.spectrum.max_real < -0.04
    assert design.cost == pytest.approx(5599.8, abs=0.5)
    assert design.spectrum.interarea_zeta == pytest.approx(0.152, abs=2e-3)


def test_not_designable_is_named(outage_1_2: H2Problem) -> None:
    with pytest.raises(NotDesignableError, match=r"no stabilizing gain found .*\(open-loop max Re "
                       r"0\.0562 1/s.* not designable"):  # fmt: skip
        stabilizing_gain(outage_1_2, margin=2.0)


@pytest.mark.parametrize("n", [1, 2, 3, 6, 40])
@pytest.mark.parametrize("transpose", [False, True])
def test_lyapunov_solver_on_the_schur_form(n: int, transpose: bool) -> None:
    # the compiled Bartels-Stewart solver of the H2 steps against scipy's Lyapunov solver, on
    # Hurwitz matrices with 1x1 and 2x2 diagonal blocks in their real Schur form
    rng = np.random.default_rng(n)
    a = rng.standard_normal((n, n)) - 2.5 * np.sqrt(n) * np.eye(n)
    if n >= 2:
        a[:2, :2] = [[-1.0, 3.0], [-3.0, -1.0]]  # a complex pair at least
    t, _ = scipy.linalg.schur(a, output="real")
    c = rng.standard_normal((n, n))
    c = c + c.T
    x = _sylvester(t, c, transpose=transpose)
    ref = scipy.linalg.solve_continuous_lyapunov(t.T if transpose else t, c)
    np.testing.assert_allclose(x, ref, rtol=0, atol=1e-12 * np.abs(ref).max())
    assert np.array_equal(x, x.T)
    if n >= 2:
        assert np.any(np.diag(t, -1) != 0.0)  # the 2x2 blocks were exercised


def test_path_polishes_a_repeated_support_once(pmu: H2Problem) -> None:
    # above gamma_max every point of the path has the local-only support: the first is polished,
    # the others take its optimum (no Newton steps) unless their own start is cheaper
    top = gamma_max(pmu)
    path = sparse_lqr_path(pmu, gammas=[1.5 * top, 2.0 * top, 3.0 * top])
    first, *rest = path.designs
    assert first.links == 0 and first.polish_iterations > 0
    for d in rest:
        assert np.array_equal(d.pattern, first.pattern)
        assert d.polish_iterations == 0 and d.polish_start_cost == d.cost == first.cost
        assert np.array_equal(d.K, first.K)
        assert d.cost <= d.cost_unpolished
