"""Controllers against opponents: the mean ± standard error table (paper Tables 2-3).

Every cell is ``episodes`` fresh simulations of one controller against one
opponent (a Domain: a stationary tactic, E(u) with given weights, or unseen
weights drawn from pi(u)). Cells use the stream of ``(seed, EVAL_ITERATION,
0, e)``, never used by training, and the same episodes for every controller of
a column (common random numbers), so differences within a column are sharper.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from stratagem import limits
from stratagem.controller import Controller
from stratagem.engine import simulate
from stratagem.engine.domain import Domain
from stratagem.engine.rng import Stream
from stratagem.errors import ConfigError

EVAL_ITERATION = int(Stream.EVALUATE)  # evaluation stream, distinct from training and final re-scoring


@dataclass
class Matrix:
    """Mean and standard error of every (controller, opponent) pair."""

    rows: list[str]  # controller names
    cols: list[str]  # opponent names
    mean: np.ndarray  # (rows, cols)
    stderr: np.ndarray  # (rows, cols)
    episodes: int
    returns: np.ndarray | None = None  # (rows, cols, episodes) per-episode returns

    def paired_difference(self, r1: int, r2: int) -> tuple[np.ndarray, np.ndarray]:
        """(cols,) mean and standard error of row r1 minus row r2, episode by episode.

        Cells share their episodes' random streams (common random numbers), so
        the paired difference is far sharper than the two cells' errors suggest.
        """
        if self.returns is None:
            raise ValueError("this matrix holds no per-episode returns")
        d = self.returns[r1] - self.returns[r2]  # (cols, episodes)
        se = d.std(axis=1, ddof=1) / np.sqrt(d.shape[1]) if d.shape[1] > 1 else np.zeros(len(d))
        return d.mean(axis=1), se

    def best_row(self, col: int) -> int:
        """Index of the controller with the highest mean in column ``col``."""
        return int(np.argmax(self.mean[:, col]))

    def z(self, r1: int, r2: int, col: int) -> float:
        """(mean1 - mean2) / combined standard error, in column ``col``."""
        se = np.hypot(self.stderr[r1, col], self.stderr[r2, col])
        return float((self.mean[r1, col] - self.mean[r2, col]) / max(se, 1e-12))

    def to_markdown(self, digits: int = 2, bold_best: bool = True) -> str:
        """A Markdown table, the best mean of each column in bold (all of them, if tied)."""
        head = "| | " + " | ".join(self.cols) + " |"
        sep = "|---|" + "---|" * len(self.cols)
        lines = [head, sep]
        top = self.mean.max(axis=0)  # every row that reaches a column's best is bold (ties)
        for i, name in enumerate(self.rows):
            cells = []
            for j in range(len(self.cols)):
                cell = f"{self.mean[i, j]:.{digits}f} ± {self.stderr[i, j]:.{digits}f}"
                cells.append(f"**{cell}**" if bold_best and self.mean[i, j] == top[j] else cell)
            lines.append(f"| {name} | " + " | ".join(cells) + " |")
        return "\n".join(lines) + "\n"

    def to_csv(self) -> str:
        """Long-form CSV: controller, opponent, mean, stderr, episodes."""
        buf = io.StringIO()
        w = csv.writer(buf)
        w.writerow(["controller", "opponent", "mean", "stderr", "episodes"])
        for i, r in enumerate(self.rows):
            for j, c in enumerate(self.cols):
                w.writerow([r, c, f"{self.mean[i, j]:.6f}", f"{self.stderr[i, j]:.6f}",
                            self.episodes])
        return buf.getvalue()


def check_matrix_size(n_rows: int, n_cols: int, episodes: int) -> None:
    """Refuse a matrix too large to keep (its per-episode returns) or to compute, before any work.

    Columns are limited like switching-weight draws (``MAX_WEIGHTS``), and the
    cells' per-episode returns (8 bytes each) must fit ``MAX_SIMULATIONS``.
    """
    from stratagem.engine.simulate import MAX_SIMULATIONS

    limits.check("MAX_WEIGHTS", n_cols, "opponents (matrix columns):",
                 f"{n_rows} x {n_cols} cells of {episodes} episodes each")
    total = n_rows * n_cols * episodes
    if total > MAX_SIMULATIONS:
        raise ConfigError(
            f"{n_rows} controllers x {n_cols} opponents x {episodes} episodes = {total} "
            f"simulations, more than MAX_SIMULATIONS = {MAX_SIMULATIONS} "
            f"({total * 8 / 2**30:.1f} GiB of per-episode returns); use fewer opponents or "
            f"episodes")


def evaluate_matrix(controllers: Mapping[str, Controller], opponents: Mapping[str, Domain],
                    episodes: int = 1000, seed: int = 0, backend=None) -> Matrix:
    """Simulate every controller against every opponent."""
    rows, cols = list(controllers), list(opponents)
    check_matrix_size(len(rows), len(cols), episodes)
    mean = np.zeros((len(rows), len(cols)))
    stderr = np.zeros_like(mean)
    returns = np.zeros((len(rows), len(cols), episodes))
    for j, c in enumerate(cols):
        domain = opponents[c]
        for i, r in enumerate(rows):
            res = simulate(domain, controllers[r], episodes, seed=seed, iteration=EVAL_ITERATION,
                           crn=True, backend=backend)
            mean[i, j], stderr[i, j] = res.mean[0], res.stderr[0]
            returns[i, j] = res.returns[0]
    return Matrix(rows, cols, mean, stderr, episodes, returns)


def parse_markdown_table(text: str) -> tuple[list[str], list[str], np.ndarray, np.ndarray]:
    """Read back a table written by ``Matrix.to_markdown`` (used by tests and reports)."""
    lines = [ln.strip() for ln in text.strip().splitlines() if ln.strip().startswith("|")]
    cols = [c.strip() for c in lines[0].strip("|").split("|")][1:]
    rows, means, errs = [], [], []
    for ln in lines[2:]:
        cells = [c.strip().strip("*") for c in ln.strip("|").split("|")]
        rows.append(cells[0])
        pairs = [c.split("±") for c in cells[1:]]
        means.append([float(p[0]) for p in pairs])
        errs.append([float(p[1]) for p in pairs])
    return rows, cols, np.array(means), np.array(errs)
