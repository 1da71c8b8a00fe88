"""Packaged disturbance scenarios, one TOML file each (``paper-fault.toml``, ``pst-datane.toml``).

The files are read by :func:`toolbox.simulation.scenario.load_scenario`; this package holds data
only.
"""

__all__: list[str] = []
