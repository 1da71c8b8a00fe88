"""Shared fixtures: the New England case, its load flow and models (built once per session)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from toolbox.model.case import Case, PssData, load_case
from toolbox.model.dynamics import PowerSystemModel, build_model
from toolbox.model.linearize import LinearModel, linearize
from toolbox.model.loadflow import LoadFlowResult, solve_load_flow

DATA = Path(__file__).parent / "data"


def example_pss(gens: tuple[int, ...] = tuple(range(1, 10))) -> PssData:
    """A speed-input PSS on each of ``gens``: gain 20, washout 10 s, two 0.15/0.05 s lead stages."""
    n = len(gens)
    return PssData(
        pss_type=np.ones(n, dtype=np.int64),
        gen=np.array(gens, dtype=np.int64),
        gain=np.full(n, 20.0),
        tw_s=np.full(n, 10.0),
        tn1_s=np.full(n, 0.15),
        td1_s=np.full(n, 0.05),
        tn2_s=np.full(n, 0.15),
        td2_s=np.full(n, 0.05),
        v_max_pu=np.full(n, 0.2),
        v_min_pu=np.full(n, -0.2),
    )


@pytest.fixture(scope="session")
def ne_case() -> Case:
    return load_case("new-england")


@pytest.fixture(scope="session")
def ne_load_flow(ne_case: Case) -> LoadFlowResult:
    return solve_load_flow(ne_case)


@pytest.fixture(scope="session")
def ne_model(ne_case: Case, ne_load_flow: LoadFlowResult) -> PowerSystemModel:
    return build_model(ne_case, load_flow=ne_load_flow)


@pytest.fixture(scope="session")
def ne_model_pss(ne_case: Case, ne_load_flow: LoadFlowResult) -> PowerSystemModel:
    return build_model(ne_case, pss=example_pss(), load_flow=ne_load_flow)


@pytest.fixture(scope="session")
def ne_linear(ne_model: PowerSystemModel) -> LinearModel:
    return linearize(ne_model)


@pytest.fixture(scope="session")
def ne_model_tuned(ne_case: Case, ne_load_flow: LoadFlowResult) -> PowerSystemModel:
    """The New England model with the shipped tuned PSS (the plant of every closed-loop study)."""
    from toolbox.control.pss import tuned_pss

    return build_model(ne_case, pss=tuned_pss("new-england"), load_flow=ne_load_flow)
