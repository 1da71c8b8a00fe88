"""Classical wide-area damping controllers, the references the DDPG agent is compared against.

Built on ``toolbox`` only; every design ends in a gain the one closed-loop evaluator uses
unchanged (a :class:`~toolbox.control.controllers.StaticGain` for the PMU designs ``u = -K y``),
with a frozen result object recording how it was designed.

- ``baselines.lqr``: the shared H2 problem (``Q = C^T Q_P C`` from ``P(t)`` of eq. (23), ``R = rho
  I``, noise through the mechanical powers, the swing model without the neutral mode, gains blind
  to it), the centralized full-state LQR (python-control) and its time response.
- ``baselines.sparse_lqr``: sparsity-promoting H2 design (Lin, Fardad & Jovanović; Dörfler et al.):
  ADMM with reweighting along a ``gamma`` path, the convex architecture step in cvxpy/Clarabel,
  polishing by Newton's method on exact Lyapunov evaluations, the trade-off table and the
  single-link search; full-state and PMU output feedback.
- ``baselines.oracle``: the static PMU gain minimizing the paper's ``J(K)`` (eq. (10a),
  :mod:`toolbox.analysis.objective`) under a Hurwitz margin, by a prox-linear method with analytic
  eigenvalue sensitivities (each step a Clarabel QP).
"""

from baselines.lqr import (
    ClosedLoopSpectrum,
    DesignConfig,
    DesignPlant,
    H2Problem,
    LqrDesign,
    as_static_gain,
    design_plant,
    h2_problem,
    lqr_design,
    p_index_matrix,
    simulate_state_feedback,
)
from baselines.oracle import OracleConfig, OracleDesign, oracle_design, oracle_gradient
from baselines.sparse_lqr import (
    LinkSearch,
    SparseConfig,
    SparseDesign,
    SparsePath,
    single_link_search,
    sparse_lqr,
    sparse_lqr_path,
    structured_h2,
)

__all__ = [
    "ClosedLoopSpectrum",
    "DesignConfig",
    "DesignPlant",
    "H2Problem",
    "LinkSearch",
    "LqrDesign",
    "OracleConfig",
    "OracleDesign",
    "SparseConfig",
    "SparseDesign",
    "SparsePath",
    "as_static_gain",
    "design_plant",
    "h2_problem",
    "lqr_design",
    "oracle_design",
    "oracle_gradient",
    "p_index_matrix",
    "simulate_state_feedback",
    "single_link_search",
    "sparse_lqr",
    "sparse_lqr_path",
    "structured_h2",
]
