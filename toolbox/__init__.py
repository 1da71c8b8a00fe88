"""The power-system model and the analysis around it.

This package holds everything that describes and analyses the grid itself, and imports nothing
from the other packages of the project:

- ``toolbox.case``: the case data (buses, lines, machines, exciters, PSS) and its loader; the
  packaged cases live in ``toolbox/cases/``; ``toolbox.pst_import`` reads PST data files into
  cases.
- load flow, the nonlinear machine/exciter dynamics and their linearization follow, each in a
  module of its own, and after them modal analysis, PSS design, dynamic mode decomposition,
  simulation and the closed-loop evaluator.
"""

__all__ = ["case"]
