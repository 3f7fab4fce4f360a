"""The ``plot`` run: remake a run directory's figures from its files."""

from __future__ import annotations

import os
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from stratagem.errors import StratagemError
from stratagem.runs import rundir, session
from stratagem.runs.results import RunResult
from stratagem.runs.specs import PlotSpec
from stratagem.runs.tabular import as_given

TITLES = {"matrix": "mean return (± s.e.)", "table2": "Table 2", "table3": "Table 3",
          "table3_training": "Table 3, training weights"}


def read_matrix_csv(path: Path):
    """Rows, columns, mean and s.e. of a long-form matrix CSV (``Matrix.to_csv``)."""
    import csv

    import numpy as np

    try:
        with open(path, newline="") as f:
            records = list(csv.DictReader(f))
        rows = list(dict.fromkeys(r["controller"] for r in records))
        cols = list(dict.fromkeys(r["opponent"] for r in records))
        mean = np.full((len(rows), len(cols)), np.nan)
        se = np.full_like(mean, np.nan)
        for r in records:
            i, j = rows.index(r["controller"]), cols.index(r["opponent"])
            mean[i, j], se[i, j] = float(r["mean"]), float(r["stderr"])
    except (OSError, KeyError, ValueError, TypeError) as exc:
        raise StratagemError(f"{path}: not a matrix CSV of stratagem (controller, opponent, "
                             f"mean, stderr columns): {exc}") from None
    if not rows:
        raise StratagemError(f"{path}: the matrix CSV holds no rows")
    return rows, cols, mean, se


def _controller_graphs(run: Path, out: Path) -> list[Path]:
    from stratagem import plots
    from stratagem.controller import Controller
    from stratagem.controller_io import load_controller

    controller = load_controller(run / rundir.CONTROLLER)
    if not isinstance(controller, Controller):
        session.note(f"{run / rundir.CONTROLLER} is stochastic; its graph is not drawn")
        return []
    written = []
    for k in range(controller.n_agents):
        agent = controller.agent_names[k] if controller.agent_names else f"agent{k}"
        safe = re.sub(r"[^A-Za-z0-9_.-]", "_", agent)
        written.append(plots.controller_graph(controller, k, out / f"controller_{safe}.png"))
    return written


def plot(given: Mapping[str, Any] | PlotSpec) -> RunResult:
    """Learning curves, controller graphs, heatmaps (and Figures 3-4 for reproduce runs)."""
    from stratagem import plots

    s = as_given(given)
    run = Path(s["run_dir"])
    if not run.exists():
        raise StratagemError(f"{run}: no such run directory")
    if not run.is_dir():
        raise StratagemError(f"{run}: not a directory; give a run directory")
    if (run / rundir.METRICS).is_file():  # a bad value is refused before --out is made
        plots.read_metrics(run / rundir.METRICS)
    out = Path(s["out"]) if s.get("out") else run
    if s.get("out") and not out.is_dir():
        rundir.check_new(out)  # a path we can create
        out.mkdir(parents=True)
    if not os.access(out, os.W_OK | os.X_OK):
        raise StratagemError(f"{out}: not writable")
    written: list[Path] = []
    if (run / "stratagems").is_dir() or (run / "fusion").is_dir():
        from stratagem.experiments.paper import figures

        written += figures(run, out)
    curve = session.learning_curve(run / rundir.METRICS, out, f"{run.name}: G-DICE")
    if curve is not None:
        written.append(curve)
    if (run / rundir.CONTROLLER).is_file():
        written += _controller_graphs(run, out)
    for csv_path in sorted([*run.glob("matrix.csv"), *run.glob("table*.csv")]):
        rows, cols, mean, se = read_matrix_csv(csv_path)
        name = "heatmap.png" if csv_path.stem == "matrix" else f"{csv_path.stem}_heatmap.png"
        written.append(plots.heatmap(rows, cols, mean, se, out / name,
                                     title=TITLES.get(csv_path.stem, csv_path.stem)))
    if not written:
        found = ", ".join(sorted(p.name for p in run.iterdir())[:6]) or "nothing"
        raise StratagemError(f"{run} is not a run directory with anything to plot: it holds no "
                             f"metrics.jsonl, controller.json, matrix.csv or table*.csv, and no "
                             f"stratagems/ or fusion/ sub-runs (found: {found})")
    return RunResult.of({"command": "plot", "run_dir": str(run), "out": str(out),
                         "figures": [str(p) for p in written]})
