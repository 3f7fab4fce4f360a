"""``stratagem evaluate-matrix CONTROLLERS... --opponents ...`` (``runs.matrix``)."""

from __future__ import annotations

import argparse

from stratagem.cli import options, output
from stratagem.runs.specs import MatrixSpec


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The controllers, the columns, episodes and seed, the game, --out, backend, output."""
    options.add_spec(p, MatrixSpec, exclude=("resume",))
    options.add_output_options(p)


def run(args: argparse.Namespace) -> int:
    """Score the matrix, then print it as Markdown (or the JSON object)."""
    from stratagem.runs.matrix import evaluate_matrix

    out, matrix = evaluate_matrix(options.given(args, MatrixSpec))
    if args.json:
        output.emit_json(out)
        return 0
    print(f"mean return ± standard error, {out['episodes']} episodes per cell (bold: best in "
          f"the column):\n")
    print(matrix.to_markdown())
    print(f"run directory: {out['run_dir']} (matrix.md, matrix.csv, heatmap.png, "
          f"{'weights.json, ' if out['weights_path'] else ''}config.toml, result.json)")
    return 0
