"""The power-system model and the analysis around it.

This package holds everything that describes and analyses the grid itself, and imports nothing
from the other packages of the project. It is grouped by concept, in the order of the data flow:

- ``toolbox.model``: the case data (``case``; packaged cases in ``toolbox/cases/``, PST data
  files read by ``pst_import``), the load flow (``loadflow``), the network (``network``), the
  nonlinear machine/exciter/PSS/governor dynamics (``dynamics``), their linearization
  (``linearize``), derived operating points (``operating_point``) and post-disturbance
  equilibria (``equilibrium``);
- ``toolbox.analysis``: modal analysis (``modal``), participation factors
  (``participation``), mode tracking (``mode_tracking``), DMD (``dmd``, ``streaming_dmd``,
  ``svd_rank``), system identification (``sysid``) and the paper's objective J(K)
  (``objective``);
- ``toolbox.simulation``: the linear and nonlinear plants (``linear``, ``nonlinear``),
  communication delays (``delay``), scenarios and fault families (``scenario``,
  ``fault_family``; packaged scenarios in ``toolbox/scenarios/``), trajectory metrics
  (``metrics``) and the one closed-loop evaluator (``closedloop``);
- ``toolbox.control``: the controller interface (``controllers``: static gains, policies,
  the SCS, output limits), dynamic LTI controllers (``dynamic``), the WADC channel
  (``channel``) and the local PSS (``pss``);
- ``toolbox.atomic``: atomic file writes.

The command line (``iao``) lives in :mod:`studies.cli`.
"""

__all__ = ["analysis", "control", "model", "simulation"]
