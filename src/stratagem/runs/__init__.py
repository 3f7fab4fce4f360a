"""The run layer: what each command does, for the CLI and the Python API alike.

One spec dataclass per command (``stratagem.runs.specs``: the only place its
settings and defaults are declared, ``GDiceConfig`` reused), the new-or-resume
step and everything around a run's work written once (``session``), the run
directory (``rundir``, its lock in ``runlock``), and one module per flow:

- ``tabular``: ``solve`` (G-DICE on a ``.dpomdp`` model) and ``evaluate``;
- ``train``: a capture-the-flag stratagem; ``fuse``: stratagem fusion;
- ``matrix``: ``evaluate_matrix``; ``replay``: ``render``; ``reproduce``; ``plot``;
- ``ctf``: the game of a run, controllers that fit it, baselines.

Every flow takes its spec (or its settings by field name, None meaning "not
given", plus ``out`` / ``resume``) and returns a frozen result dataclass
(``results``: typed fields such as ``value_mc`` and ``controller_path``, and every key
``result.json`` holds readable as a read-only mapping); ``stratagem.cli`` only parses,
calls it and prints.
"""

from __future__ import annotations

from stratagem.runs.specs import (
                                  EvaluateSpec,
                                  FuseSpec,
                                  MatrixSpec,
                                  PlotSpec,
                                  RenderSpec,
                                  ReproduceSpec,
                                  Session,
                                  Simulation,
                                  SolveSpec,
                                  TrainSpec,
)

__all__ = ["EvaluateSpec", "FuseSpec", "MatrixSpec", "PlotSpec", "RenderSpec", "ReproduceSpec",
           "Session", "Simulation", "SolveSpec", "TrainSpec"]
