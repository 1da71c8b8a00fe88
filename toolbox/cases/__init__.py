"""Packaged case data, one folder per case (``case.toml`` plus CSV tables).

The folders are read by :func:`toolbox.model.case.load_case`; this package holds data only.
"""

__all__: list[str] = []
