"""Plots draw on their own Figure: drawing never imports pyplot or switches the backend."""

from __future__ import annotations

import subprocess
import sys

SCRIPT = """
import sys
from pathlib import Path
import numpy as np
from stratagem import plots
out = Path(sys.argv[1])
plots.heatmap(["a", "b"], ["x"], np.array([[1.0], [2.0]]), np.array([[0.1], [0.2]]),
              out / "h.png")
plots.learning_curves({"elite mean": [[1.0, 2.0, 3.0]]}, out / "c.png", title="t")
assert (out / "h.png").stat().st_size > 0 and (out / "c.png").stat().st_size > 0
assert "matplotlib.pyplot" not in sys.modules, "drawing imported pyplot"
import matplotlib
assert matplotlib.rcParams["backend"] == sys.argv[2], matplotlib.rcParams["backend"]
"""


def test_drawing_leaves_pyplot_and_the_backend_alone(tmp_path):
    env_backend = "svg"  # a backend plots must not replace with Agg
    proc = subprocess.run([sys.executable, "-c", SCRIPT, str(tmp_path), env_backend],
                          env={**__import__("os").environ, "MPLBACKEND": env_backend},
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
