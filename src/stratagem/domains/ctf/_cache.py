"""Imported first by the package: numba's cache of these files is dropped when any of
them changed (``sim.py`` calls ``sim_layout.py`` and ``sim_tactics.py``, ``measure.py``
calls ``sim.py``; numba alone keys a cached function on its own file only)."""

from pathlib import Path

from stratagem.numba_cache import drop_stale

drop_stale(Path(__file__).parent)
