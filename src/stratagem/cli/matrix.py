"""``stratagem evaluate-matrix CONTROLLERS... --opponents ...`` (``runs.matrix``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from stratagem.cli import output
from stratagem.runs.specs import MatrixSpec

SPEC = MatrixSpec
FLOW = "stratagem.runs.matrix:evaluate_matrix"
EXCLUDE = ("resume",)  # a matrix is computed in one go
QUIET = True  # takes --quiet (nothing to silence: kept for the same options everywhere)


def show(out: dict[str, Any]) -> None:
    """The result as text."""
    print(f"mean return ± standard error, {output.count(out['episodes'], 'episode')} per cell (bold: best in "
          f"the column):\n")
    print(Path(out["markdown_path"]).read_text(), end="")
    print(f"run directory: {out['run_dir']} (matrix.md, matrix.csv, heatmap.png, "
          f"{'weights.json, ' if out['weights_path'] else ''}config.toml, result.json)")
