"""Simulation and the one closed-loop evaluator: the linear and nonlinear
plants, communication delay, scenarios and fault families, trajectory
metrics and :mod:`toolbox.simulation.closedloop`."""
