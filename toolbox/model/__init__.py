"""The grid model: case data (and the PST reader), load flow, network, the nonlinear
machine/exciter/governor dynamics, linearization, derived operating points and
post-disturbance equilibria."""
