"""Figures people expect: learning curves with bands, payoff heatmaps, controller graphs.

All functions draw on their own ``matplotlib.figure.Figure`` (no pyplot, so the
user's backend and open figures are left alone; no display needed), write a PNG
and return the path. Learning curves read G-DICE's per-iteration metrics
(``metrics.jsonl`` rows); the band is mean ± 1.96 standard errors over seeds.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Rectangle

from stratagem.atomic import save_figure
from stratagem.controller import Controller
from stratagem.errors import StratagemError

PALETTE = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2",
           "#17becf"]


def _save(fig: Figure, path: Path) -> None:
    fig.tight_layout()
    save_figure(fig, path, dpi=120)


def read_metrics(path: Path) -> list[dict]:
    """The rows of a ``metrics.jsonl`` file (torn last lines are skipped)."""
    rows = []
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise StratagemError(f"{path}: cannot read metrics ({exc.strerror})") from None
    for line in text.splitlines():
        try:
            rows.append(json.loads(line))
        except ValueError:
            continue
    return rows


def curve_band(runs: Sequence[Sequence[float]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean and the 95% band (± 1.96 standard errors) over runs, cut to the shortest run."""
    n = min(len(r) for r in runs)
    arr = np.array([list(r)[:n] for r in runs], dtype=float)
    mean = arr.mean(axis=0)
    if arr.shape[0] > 1:
        half = 1.96 * arr.std(axis=0, ddof=1) / np.sqrt(arr.shape[0])
    else:
        half = np.zeros(n)
    return mean, mean - half, mean + half


def learning_curves(curves: Mapping[str, Sequence[Sequence[float]]], path: Path,
                    title: str = "", ylabel: str = "value (mean return)",
                    panels: bool = False) -> Path:
    """One line with a confidence band per entry of ``curves`` (name -> runs -> values).

    With ``panels`` each entry gets its own subplot (the paper's Fig. 3 layout).
    """
    names = list(curves)
    if panels:
        cols = min(2, len(names))
        rows = int(np.ceil(len(names) / cols))
        fig = Figure(figsize=(5.2 * cols, 3.4 * rows))
        axes = fig.subplots(rows, cols, squeeze=False)
        axes_list = list(axes.flat)
    else:
        fig = Figure(figsize=(6.4, 4.0))
        ax = fig.subplots()
        axes_list = [ax] * len(names)
    for i, name in enumerate(names):
        ax = axes_list[i]
        mean, lo, hi = curve_band(curves[name])
        x = np.arange(1, len(mean) + 1)
        color = PALETTE[i % len(PALETTE)]
        ax.plot(x, mean, color=color, label=f"{name} (n={len(curves[name])} seeds)")
        ax.fill_between(x, lo, hi, color=color, alpha=0.25, linewidth=0)
        ax.set_xlabel("G-DICE iteration")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        ax.legend(loc="lower right", fontsize=8)
        if panels:
            ax.set_title(name, fontsize=10)
    for ax in axes_list[len(names):] if panels else []:
        ax.axis("off")
    if title:
        fig.suptitle(title)
    _save(fig, path)
    return Path(path)


def heatmap(rows: Sequence[str], cols: Sequence[str], mean: np.ndarray, stderr: np.ndarray,
            path: Path, title: str = "mean return (± s.e.)") -> Path:
    """Controller x opponent heatmap, each cell annotated with mean ± standard error."""
    mean = np.asarray(mean)
    fig = Figure(figsize=(1.6 + 1.5 * len(cols), 1.2 + 0.6 * len(rows)))
    ax = fig.subplots()
    im = ax.imshow(mean, cmap="viridis", aspect="auto")
    ax.set_xticks(range(len(cols)), cols, rotation=30, ha="right")
    ax.set_yticks(range(len(rows)), rows)
    lo, hi = np.nanmin(mean), np.nanmax(mean)
    for i in range(len(rows)):
        for j in range(len(cols)):
            light = (mean[i, j] - lo) / max(hi - lo, 1e-12) < 0.6
            is_best = mean[i, j] == mean[:, j].max()  # ties are all bold
            ax.text(j, i, f"{mean[i, j]:.1f}\n±{stderr[i, j]:.1f}", ha="center", va="center",
                    fontsize=7, color="white" if light else "black",
                    fontweight="bold" if is_best else "normal")
    ax.set_xlabel("opponent")
    ax.set_ylabel("controller")
    ax.set_title(title + "  (bold: best in column)", fontsize=9)
    fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04)
    _save(fig, path)
    return Path(path)


def controller_graph(controller: Controller, agent: int, path: Path,
                     max_obs_labels: int = 3, style: str = "auto") -> Path:
    """Draw one agent's FSC: nodes labelled with macro-actions, edges with observations.

    Edges between the same pair of nodes are merged; the label lists up to
    ``max_obs_labels`` observation names and then a count. A fused controller's
    nodes are coloured by the stratagem they belong to. A controller too big to
    read as a graph (``style="auto"``: more than 8 nodes) is drawn as its
    transition matrix instead (``controller_matrix``).
    """
    if not 0 <= agent < controller.n_agents:
        raise StratagemError(f"agent {agent} is not in [0, {controller.n_agents})")
    if style not in ("auto", "graph", "matrix"):
        raise StratagemError(f"style must be auto, graph or matrix, got {style!r}")
    if style == "matrix" or (style == "auto" and controller.n_nodes > 8):
        return controller_matrix(controller, agent, path)
    q = controller.n_nodes
    acts = controller.action_names[agent] if controller.action_names else ()
    obs = controller.obs_names[agent] if controller.obs_names else ()
    n_obs = len(obs) if obs else controller.n_obs
    angle = 2 * np.pi * np.arange(q) / max(q, 1)
    pos = np.stack([np.cos(angle), np.sin(angle)], axis=1) * (1.0 if q > 1 else 0.0)
    fig = Figure(figsize=(7, 7))
    ax = fig.subplots()
    edges: dict[tuple[int, int], list[str]] = {}
    for u in range(q):
        for o in range(n_obs):
            v = int(controller.next[agent, u, o])
            edges.setdefault((u, v), []).append(obs[o] if obs else str(o))
    if n_obs > 8:  # 64 CTF observations: names would pile up, counts stay readable
        max_obs_labels = 0
    for (u, v), labels in edges.items():
        text = ", ".join(labels[:max_obs_labels])
        if len(labels) > max_obs_labels:
            text = (text + f" +{len(labels) - max_obs_labels}") if text else f"{len(labels)} obs"
        if u == v:
            center = pos[u] * 1.25 if q > 1 else np.array([0, 0.25])
            ax.add_patch(Circle(center, 0.12, fill=False, color="0.5"))
            ax.text(*(pos[u] * 1.45 if q > 1 else [0, 0.45]), text, fontsize=6, ha="center")
            continue
        ax.annotate("", xy=pos[v], xytext=pos[u],
                    arrowprops=dict(arrowstyle="->", color="0.45", shrinkA=18, shrinkB=18,
                                    connectionstyle="arc3,rad=0.15"))
        mid = 0.5 * (pos[u] + pos[v]) + 0.12 * np.array([-(pos[v] - pos[u])[1],
                                                          (pos[v] - pos[u])[0]])
        ax.text(*mid, text, fontsize=6, ha="center", color="0.25")
    owner = controller.node_owner
    names = controller.stratagem_names
    for u in range(q):
        s = int(owner[agent, u]) if owner is not None else 0
        color = PALETTE[s % len(PALETTE)]
        ring = 3 if u == int(controller.start[agent]) else 1
        ax.add_patch(Circle(pos[u], 0.11, color=color, alpha=0.85, ec="black", lw=ring))
        label = acts[int(controller.action[agent, u])] if acts else str(
            int(controller.action[agent, u]))
        ax.text(pos[u][0], pos[u][1] - 0.19, f"q{u}: {label}", ha="center", fontsize=8)
    if owner is not None and names:
        for s, name in enumerate(names):
            ax.plot([], [], "o", color=PALETTE[s % len(PALETTE)], label=name)
        ax.legend(title="stratagem", loc="upper right", fontsize=8)
    agent_name = controller.agent_names[agent] if controller.agent_names else f"agent {agent}"
    ax.set_title(f"controller of {agent_name} (thick ring: start node)")
    ax.set_xlim(-1.7, 1.7)
    ax.set_ylim(-1.7, 1.7)
    ax.set_aspect("equal")
    ax.axis("off")
    _save(fig, path)
    return Path(path)


def _segments(values: np.ndarray) -> list[tuple[int, int, int]]:
    """Runs of equal values: (start, length, value)."""
    out, start = [], 0
    for t in range(1, len(values) + 1):
        if t == len(values) or values[t] != values[start]:
            out.append((start, t - start, int(values[start])))
            start = t
    return out


def controller_matrix(controller: Controller, agent: int, path: Path) -> Path:
    """One agent's FSC as a matrix: cell (q, q') counts the observations that lead q -> q'.

    Rows are labelled with the node's macro-action; a fused controller's
    stratagem blocks are outlined and named, so the off-diagonal blocks are its
    learnt inter-controller transitions.
    """
    q = controller.n_nodes
    obs = controller.obs_names[agent] if controller.obs_names else ()
    n_obs = len(obs) if obs else controller.n_obs
    counts = np.zeros((q, q))
    for u in range(q):
        for o in range(n_obs):
            counts[u, int(controller.next[agent, u, o])] += 1
    acts = controller.action_names[agent] if controller.action_names else ()
    labels = [f"q{u}: {acts[int(controller.action[agent, u])] if acts else int(controller.action[agent, u])}"
              for u in range(q)]
    size = min(14, 3 + 0.32 * q)
    fig = Figure(figsize=(size + 1.5, size))
    ax = fig.subplots()
    im = ax.imshow(np.where(counts > 0, counts, np.nan), cmap="magma_r", vmin=0,
                   vmax=max(1.0, counts.max()))
    ax.set_xticks(range(q), [f"q{u}" for u in range(q)], rotation=90, fontsize=6)
    ax.set_yticks(range(q), labels, fontsize=6)
    ax.set_xlabel("next node")
    ax.set_ylabel("node (its macro-action)")
    start = int(controller.start[agent])
    ax.get_yticklabels()[start].set_fontweight("bold")
    owner, names = controller.node_owner, controller.stratagem_names
    if owner is not None:
        row = owner[agent]
        edges = [0] + [u for u in range(1, q) if row[u] != row[u - 1]] + [q]
        for lo, hi in zip(edges[:-1], edges[1:], strict=True):
            color = PALETTE[int(row[lo]) % len(PALETTE)]
            ax.add_patch(Rectangle((lo - 0.5, lo - 0.5), hi - lo, hi - lo, fill=False,
                                       ec=color, lw=2))
            name = names[int(row[lo])] if names else str(int(row[lo]))
            ax.text(lo - 0.35, lo - 0.35, name, color=color, fontsize=9, ha="left", va="top",
                    fontweight="bold")
    fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04, label="observations leading there")
    agent_name = controller.agent_names[agent] if controller.agent_names else f"agent {agent}"
    ax.set_title(f"controller of {agent_name}: transitions (bold row: start node; "
                 f"boxes: stratagems)", fontsize=9)
    _save(fig, path)
    return Path(path)


def stratagem_timeline(stratagem: np.ndarray, tactic: np.ndarray, path: Path,
                       stratagem_names: Sequence[str], tactic_names: Sequence[str],
                       agent_names: Sequence[str], opponent_names: Sequence[str],
                       title: str = "") -> Path:
    """Which stratagem each of our agents is in, and which tactic each opponent plays, over time.

    stratagem: (T, agents) stratagem index per step; tactic: (T, opponents) tactic index.
    Stratagem s and tactic s share a colour (C_s is the response to E_s).
    """
    n_a, n_o = stratagem.shape[1], tactic.shape[1]
    fig = Figure(figsize=(9, 0.45 * (n_a + n_o) + 1.6))
    ax = fig.subplots()
    rows = [(agent_names[k], stratagem[:, k], False) for k in range(n_a)]
    rows += [(opponent_names[k], tactic[:, k], True) for k in range(n_o)]
    for r, (_, values, hatched) in enumerate(rows):
        y = len(rows) - 1 - r
        for start, length, v in _segments(values):
            ax.broken_barh([(start, length)], (y - 0.38, 0.76),
                           facecolors=PALETTE[v % len(PALETTE)], alpha=0.5 if hatched else 0.9,
                           hatch="//" if hatched else None, edgecolor="white")
    ax.set_yticks(range(len(rows)), [name for name, _, _ in reversed(rows)])
    ax.axhline(n_o - 0.5, color="black", lw=0.8)
    ax.set_xlim(0, stratagem.shape[0])
    ax.set_xlabel("primitive step")
    for s, name in enumerate(stratagem_names):
        other = tactic_names[s] if s < len(tactic_names) else ""
        ax.plot([], [], "s", color=PALETTE[s % len(PALETTE)], label=f"{name} / {other}")
    ax.legend(ncol=len(stratagem_names), fontsize=7, loc="lower left", bbox_to_anchor=(0, 1.01),
              title="our robots: stratagem (solid)   opponents: team tactic (hatched)",
              title_fontsize=7)
    if title:
        fig.suptitle(title, fontsize=9, y=0.99)
    _save(fig, path)
    return Path(path)
