"""Figures people expect: learning curves with bands, payoff heatmaps, controller graphs.

All functions draw on their own ``matplotlib.figure.Figure`` (no pyplot, so the
user's backend and open figures are left alone; no display needed). Each
``NAME_figure`` returns the laid-out Figure; ``NAME`` writes it as a PNG and
returns the path. Learning curves read G-DICE's per-iteration metrics
(``metrics.jsonl`` rows); the band is the 95% Student t interval of the mean over seeds
(mean ± t(0.975, seeds - 1) standard errors: a handful of seeds is too few for 1.96),
and events of a run (a collapse restart: rows with ``"restarted": true``) are
marked where they happened.

Every figure is drawn to be read at 100%: legend text at the axis-label size,
each colour bar and band named, and text placed so that no two labels overlap
and none runs past the figure (``declutter`` moves labels that would).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Patch, Rectangle

from stratagem.atomic import save_figure
from stratagem.controller import Controller
from stratagem.errors import StratagemError

PALETTE = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2",
           "#17becf"]


BAND_LABEL = "shaded: 95% band of the mean over seeds (Student t)"
EVENTS = {"restart": "G-DICE restart: the distribution collapsed with no gain and was reset"}
EVENT_STYLE = {"ls": (0, (4, 3)), "lw": 1.1, "alpha": 0.8}


def _new_figure(figsize: tuple[float, float], layout: str | None = None) -> Figure:
    """A Figure on an Agg canvas (its renderer measures text for ``declutter``)."""
    fig = Figure(figsize=figsize, layout=layout)
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Figure, path: Path) -> None:
    save_figure(fig, path, dpi=120)


def _overlap(a, b, pad: float = 1.0) -> bool:
    return (min(a.x1, b.x1) - max(a.x0, b.x0) > -pad
            and min(a.y1, b.y1) - max(a.y0, b.y0) > -pad)


def _inside(box, outer, pad: float = 1.0) -> bool:
    return (box.x0 >= outer.x0 + pad and box.x1 <= outer.x1 - pad
            and box.y0 >= outer.y0 + pad and box.y1 <= outer.y1 - pad)


def _offsets(step: float, rings: int):
    """(dx, dy) display offsets: none first, then rings of 8 directions, ``step`` apart."""
    yield 0.0, 0.0
    for k in range(1, rings + 1):
        for ang in np.arange(8) * np.pi / 4 + np.pi / 4:
            yield k * step * np.cos(ang), k * step * np.sin(ang)


def declutter(texts, renderer, inside=None, avoid=(), step: float = 6.0, rings: int = 12) -> None:
    """Move each text (in order) the least that keeps it off the texts placed before it and
    off the ``avoid`` boxes, and inside ``inside`` (a display Bbox, e.g. ``ax.bbox``).

    Positions are tried ring by ring around the text's own (``step`` display pixels
    apart); a text that fits nowhere keeps its first position. Call it after the layout.
    """
    placed = list(avoid)
    for t in texts:
        if not t.get_text():
            continue
        trans = t.get_transform()
        x0, y0 = trans.transform(t.get_position())
        first = t.get_position()
        for dx, dy in _offsets(step, rings):
            t.set_position(trans.inverted().transform((x0 + dx, y0 + dy)))
            box = t.get_window_extent(renderer)
            if (inside is None or _inside(box, inside)) and not any(_overlap(box, b)
                                                                    for b in placed):
                break
        else:
            t.set_position(first)
        placed.append(t.get_window_extent(renderer))


def metric_events(rows: Sequence[Mapping]) -> list[tuple[int, str]]:
    """(iteration, kind) of the events in a run's metrics rows: ``restart`` after each
    iteration whose row says ``"restarted": true``."""
    return [(int(row.get("iteration", i + 1)), "restart") for i, row in enumerate(rows)
            if row.get("restarted") is True]


MAX_PLOT_VALUE = 1e300  # larger values overflow when averaged over runs


def read_metrics(path: Path, numbers: Sequence[str] = ("elite_mean",)) -> list[dict]:
    """The rows of a ``metrics.jsonl`` file (lines that are not JSON, such as the torn last
    line of a killed run, are skipped).

    Every row must be an object whose ``numbers`` fields (the ones drawn) are finite
    numbers no larger than ``MAX_PLOT_VALUE`` in magnitude; anything else (``"high"``,
    NaN, ``1e308``) is a ``StratagemError`` naming the file and line.
    """
    from stratagem.inputfile import read_bytes

    rows = []
    try:
        text = read_bytes(path, "metrics file").decode("utf-8")
    except OSError as exc:
        raise StratagemError(f"{path}: cannot read metrics ({exc.strerror})") from None
    except UnicodeDecodeError as exc:
        raise StratagemError(f"{path}: byte {exc.start} is not UTF-8 text; a metrics.jsonl "
                             f"file holds one JSON object per line") from None
    for lineno, line in enumerate(text.splitlines(), 1):
        try:
            row = json.loads(line)
        except ValueError:
            continue
        where = f"{path}:{lineno}"
        if not isinstance(row, dict):
            raise StratagemError(f"{where}: expected a JSON object (one G-DICE iteration), got "
                                 f"{type(row).__name__}")
        for key in numbers:
            if key not in row:
                raise StratagemError(f"{where}: the row has no {key!r}")
            v = row[key]
            if isinstance(v, bool) or not isinstance(v, int | float):
                raise StratagemError(f"{where}: {key} = {json.dumps(v)[:40]} is not a number")
            if not math.isfinite(v):
                raise StratagemError(f"{where}: {key} = {v} is not a finite number")
            if abs(v) > MAX_PLOT_VALUE:
                raise StratagemError(f"{where}: {key} = {v:g} is too large to plot (at most "
                                     f"{MAX_PLOT_VALUE:g} in magnitude)")
        rows.append(row)
    return rows


def curve_band(runs: Sequence[Sequence[float]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean and the 95% band over runs, cut to the shortest run.

    The band is the Student t interval of the mean, ± t(0.975, runs - 1) standard errors
    (4.30 for 3 runs, 2.78 for 5: a normal 1.96 would cover the mean only ~81% and ~88% of
    the time)."""
    from scipy.special import stdtrit  # the t quantile (scipy.stats imports for a second)

    n = min(len(r) for r in runs)
    arr = np.array([list(r)[:n] for r in runs], dtype=float)
    mean = arr.mean(axis=0)
    if arr.shape[0] > 1:
        k = arr.shape[0]
        half = stdtrit(k - 1, 0.975) * arr.std(axis=0, ddof=1) / np.sqrt(k)
    else:
        half = np.zeros(n)
    return mean, mean - half, mean + half


def learning_curves_figure(curves: Mapping[str, Sequence[Sequence[float]]], title: str = "",
                           ylabel: str = "value (mean return)", panels: bool = False,
                           events: Mapping[str, Sequence[tuple[int, str]]] | None = None
                           ) -> Figure:
    """One line with a confidence band per entry of ``curves`` (name -> runs -> values).

    With ``panels`` each entry gets its own subplot (the paper's Fig. 3 layout). One
    legend below the axes names the curves and explains line, band and marks. ``events`` (name -> (iteration,
    kind) pairs over its runs, e.g. ``metric_events`` of each run's rows) draws a dashed
    line between that iteration and the next, labelled by ``EVENTS[kind]``.
    """
    names = list(curves)
    events = events or {}
    if panels:
        cols = min(2, len(names))
        rows = int(np.ceil(len(names) / cols))
        fig = _new_figure((5.6 * cols, 3.4 * rows + 0.9))  # + the legend
        axes = fig.subplots(rows, cols, squeeze=False)
        axes_list = list(axes.flat)
    else:
        fig = _new_figure((7.0, 4.2 + 0.24 * len(names)))
        ax = fig.subplots()
        axes_list = [ax] * len(names)
    kinds: list[str] = []
    banded = False
    for i, name in enumerate(names):
        ax = axes_list[i]
        runs = curves[name]
        mean, lo, hi = curve_band(runs)
        x = np.arange(1, len(mean) + 1)
        color = PALETTE[i % len(PALETTE)]
        seeds = f"{len(runs)} seed{'s' if len(runs) != 1 else ''}"
        ax.plot(x, mean, color=color, label=None if panels else f"{name} ({seeds})")
        if len(runs) > 1:
            ax.fill_between(x, lo, hi, color=color, alpha=0.25, linewidth=0)
            banded = True
        for it, kind in events.get(name, ()):
            if it < len(mean):
                ax.axvline(it + 0.5, color=color, **EVENT_STYLE)
                kinds += [kind] if kind not in kinds else []
        ax.set_xlabel("G-DICE iteration")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        if panels:
            ax.set_title(f"{name} ({seeds})")
    where = " (in one seed)" if any(len(r) > 1 for r in curves.values()) else ""
    keys = [Patch(color="0.6", alpha=0.5, label=BAND_LABEL)] if banded else []
    keys += [Line2D([], [], color="0.3", label=EVENTS.get(k, k) + where, **EVENT_STYLE)
             for k in kinds]
    if panels:
        for ax in axes_list[len(names):]:
            ax.axis("off")
        keys = [Line2D([], [], color="0.3", label="mean over seeds")] + keys
    elif names:
        keys = axes_list[0].get_legend_handles_labels()[0] + keys
    if title:
        fig.suptitle(title)
    # the legend goes below the axes, where it hides no curve
    fig.tight_layout(rect=(0, (0.12 + 0.22 * len(keys)) / fig.get_figheight(), 1, 1))
    if keys:
        fig.legend(handles=keys, loc="lower center", frameon=False)
    return fig


def learning_curves(curves: Mapping[str, Sequence[Sequence[float]]], path: Path,
                    title: str = "", ylabel: str = "value (mean return)",
                    panels: bool = False,
                    events: Mapping[str, Sequence[tuple[int, str]]] | None = None) -> Path:
    """``learning_curves_figure`` written to ``path`` (PNG)."""
    _save(learning_curves_figure(curves, title, ylabel, panels, events), path)
    return Path(path)


def heatmap_figure(rows: Sequence[str], cols: Sequence[str], mean: np.ndarray,
                   stderr: np.ndarray, title: str = "mean return (± s.e.)",
                   value_label: str = "mean return") -> Figure:
    """Controller x opponent heatmap, each cell annotated with mean ± standard error.

    The best controller against each opponent is bold. Many opponents and few
    controllers (Table 3: 2 x 20) are drawn with the opponents down the side, so the
    cells stay wide enough to read.
    """
    mean, stderr = np.asarray(mean, dtype=float), np.asarray(stderr, dtype=float)
    best = mean == np.nanmax(mean, axis=0, keepdims=True)  # ties are all bold
    flip = len(cols) > 8 and len(cols) > 2 * len(rows)
    ylabels, xlabels, ytitle, xtitle = rows, cols, "controller", "opponent"
    if flip:
        mean, stderr, best = mean.T, stderr.T, best.T
        ylabels, xlabels, ytitle, xtitle = cols, rows, "opponent", "controller"
    n_y, n_x = mean.shape
    fig = _new_figure((2.8 + 1.25 * n_x, 1.9 + 0.5 * n_y), layout="constrained")
    ax = fig.subplots()
    im = ax.imshow(mean, cmap="viridis", aspect="auto")
    ax.set_xticks(range(n_x), xlabels, rotation=30 if n_x > 3 else 0,
                  ha="right" if n_x > 3 else "center")
    ax.set_yticks(range(n_y), ylabels)
    lo, hi = np.nanmin(mean), np.nanmax(mean)
    for i in range(n_y):
        for j in range(n_x):
            light = (mean[i, j] - lo) / max(hi - lo, 1e-12) < 0.6
            ax.text(j, i, f"{mean[i, j]:.1f}\n±{stderr[i, j]:.1f}", ha="center", va="center",
                    fontsize=9, color="white" if light else "black",
                    fontweight="bold" if best[i, j] else "normal")
    ax.set_xlabel(xtitle)
    ax.set_ylabel(ytitle)
    ax.set_title(f"{title}\nbold: the best controller against each opponent", fontsize=10)
    fig.colorbar(im, ax=ax, fraction=0.05, pad=0.03, label=value_label)
    return fig


def heatmap(rows: Sequence[str], cols: Sequence[str], mean: np.ndarray, stderr: np.ndarray,
            path: Path, title: str = "mean return (± s.e.)",
            value_label: str = "mean return") -> Path:
    """``heatmap_figure`` written to ``path`` (PNG)."""
    _save(heatmap_figure(rows, cols, mean, stderr, title, value_label), path)
    return Path(path)


def controller_graph(controller: Controller, agent: int, path: Path,
                     max_obs_labels: int = 3, style: str = "auto") -> Path:
    """``controller_graph_figure`` (or ``controller_matrix_figure``) written to ``path``."""
    _save(controller_graph_figure(controller, agent, max_obs_labels, style), path)
    return Path(path)


def controller_graph_figure(controller: Controller, agent: int, max_obs_labels: int = 3,
                            style: str = "auto") -> Figure:
    """Draw one agent's FSC: nodes labelled with macro-actions, edges with observations.

    Edges between the same pair of nodes are merged; the label lists up to
    ``max_obs_labels`` observation names and then a count. A fused controller's
    nodes are coloured by the stratagem they belong to. A controller too big to
    read as a graph (``style="auto"``: more than 8 nodes) is drawn as its
    transition matrix instead (``controller_matrix_figure``).
    """
    if not 0 <= agent < controller.n_agents:
        raise StratagemError(f"agent {agent} is not in [0, {controller.n_agents})")
    if style not in ("auto", "graph", "matrix"):
        raise StratagemError(f"style must be auto, graph or matrix, got {style!r}")
    if style == "matrix" or (style == "auto" and controller.n_nodes > 8):
        return controller_matrix_figure(controller, agent)
    q = controller.n_nodes
    acts = controller.action_names[agent] if controller.action_names else ()
    obs = controller.obs_names[agent] if controller.obs_names else ()
    n_obs = len(obs) if obs else controller.n_obs
    angle = np.pi / 2 - 2 * np.pi * np.arange(q) / max(q, 1)
    pos = np.stack([np.cos(angle), np.sin(angle)], axis=1) * (1.0 if q > 1 else 0.0)
    fig = _new_figure((7.5, 7.8))
    ax = fig.subplots()
    edges: dict[tuple[int, int], list[str]] = {}
    for u in range(q):
        for o in range(n_obs):
            v = int(controller.next[agent, u, o])
            edges.setdefault((u, v), []).append(obs[o] if obs else str(o))
    if n_obs > 8:  # 64 CTF observations: names would pile up, counts stay readable
        max_obs_labels = 0
    edge_texts = []
    for (u, v), labels in edges.items():
        text = ", ".join(labels[:max_obs_labels])
        if len(labels) > max_obs_labels:
            text = (text + f" +{len(labels) - max_obs_labels}") if text else f"{len(labels)} obs"
        if u == v:  # a small circle beside the node, clockwise of it
            out = pos[u] if q > 1 else np.array([0.0, 1.0])
            side = np.array([out[1], -out[0]])
            ax.add_patch(Circle(pos[u] + 0.24 * side, 0.11, fill=False, color="0.5"))
            edge_texts.append(ax.text(*(pos[u] + 0.24 * side - 0.2 * out), text, fontsize=9,
                                      ha="center", va="center", color="0.25"))
            continue
        ax.annotate("", xy=pos[v], xytext=pos[u],
                    arrowprops=dict(arrowstyle="->", color="0.45", shrinkA=20, shrinkB=20,
                                    connectionstyle="arc3,rad=0.15"))
        mid = 0.5 * (pos[u] + pos[v]) + 0.1 * np.array([(pos[v] - pos[u])[1],
                                                         -(pos[v] - pos[u])[0]])
        edge_texts.append(ax.text(*mid, text, fontsize=9, ha="center", va="center",
                                  color="0.25"))
    owner = controller.node_owner
    names = controller.stratagem_names
    node_texts = []
    for u in range(q):
        s = int(owner[agent, u]) if owner is not None else 0
        color = PALETTE[s % len(PALETTE)]
        ring = 3 if u == int(controller.start[agent]) else 1
        ax.add_patch(Circle(pos[u], 0.11, color=color, alpha=0.85, ec="black", lw=ring))
        label = acts[int(controller.action[agent, u])] if acts else str(
            int(controller.action[agent, u]))
        out = pos[u] if q > 1 else np.array([0.0, -1.0])
        ha = "left" if out[0] > 0.3 else ("right" if out[0] < -0.3 else "center")
        va = "bottom" if out[1] > 0.3 else ("top" if out[1] < -0.3 else "center")
        node_texts.append(ax.text(*(pos[u] + 0.14 * out), f"q{u}: {label}", ha=ha, va=va,
                                  fontsize=10))
    if owner is not None and names:
        for s, name in enumerate(names):
            ax.plot([], [], "o", color=PALETTE[s % len(PALETTE)], label=name)
        ax.legend(title="stratagem", loc="upper right")
    agent_name = controller.agent_names[agent] if controller.agent_names else f"agent {agent}"
    ax.set_title(f"controller of {agent_name}\nnode: its macro-action (thick ring: start); "
                 f"arrow: next node on the observations named\n(a count when many); "
                 f"grey circle beside a node: it stays on those observations", fontsize=10)
    ax.set_xlim(-1.75, 1.75)
    ax.set_ylim(-1.75, 1.75)
    ax.set_aspect("equal")
    ax.axis("off")
    fig.tight_layout()
    renderer = fig.canvas.get_renderer()
    nodes = [t.get_window_extent(renderer) for t in node_texts]
    declutter(edge_texts, renderer, inside=ax.bbox, avoid=nodes)
    return fig


def _segments(values: np.ndarray) -> list[tuple[int, int, int]]:
    """Runs of equal values: (start, length, value)."""
    out, start = [], 0
    for t in range(1, len(values) + 1):
        if t == len(values) or values[t] != values[start]:
            out.append((start, t - start, int(values[start])))
            start = t
    return out


def controller_matrix(controller: Controller, agent: int, path: Path) -> Path:
    """``controller_matrix_figure`` written to ``path`` (PNG)."""
    _save(controller_matrix_figure(controller, agent), path)
    return Path(path)


def controller_matrix_figure(controller: Controller, agent: int) -> Figure:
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
    size = min(14, 3.5 + 0.32 * q)
    fig = _new_figure((size + 2.5, size + 0.6))
    ax = fig.subplots()
    im = ax.imshow(np.where(counts > 0, counts, np.nan), cmap="magma_r", vmin=0,
                   vmax=max(1.0, counts.max()))
    tick = 8 if q <= 40 else 6
    ax.set_xticks(range(q), [f"q{u}" for u in range(q)], rotation=90, fontsize=tick)
    ax.set_yticks(range(q), labels, fontsize=tick)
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
            ax.text(lo - 0.35, lo - 0.35, name, color=color, fontsize=10, ha="left", va="top",
                    fontweight="bold")
    fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04,
                 label="observations that lead from row to column")
    agent_name = controller.agent_names[agent] if controller.agent_names else f"agent {agent}"
    ax.set_title(f"controller of {agent_name}: transitions\n(bold row: start node; "
                 f"boxes: stratagems; blank: no observation leads there)", fontsize=10)
    fig.tight_layout()
    return fig


def stratagem_timeline(stratagem: np.ndarray, tactic: np.ndarray, path: Path,
                       stratagem_names: Sequence[str], tactic_names: Sequence[str],
                       agent_names: Sequence[str], opponent_names: Sequence[str],
                       title: str = "") -> Path:
    """``stratagem_timeline_figure`` written to ``path`` (PNG)."""
    _save(stratagem_timeline_figure(stratagem, tactic, stratagem_names, tactic_names,
                                    agent_names, opponent_names, title), path)
    return Path(path)


def stratagem_timeline_figure(stratagem: np.ndarray, tactic: np.ndarray,
                              stratagem_names: Sequence[str], tactic_names: Sequence[str],
                              agent_names: Sequence[str], opponent_names: Sequence[str],
                              title: str = "") -> Figure:
    """Which stratagem each of our agents is in, and which tactic each opponent plays, over time.

    stratagem: (T, agents) stratagem index per step; tactic: (T, opponents) tactic index.
    Stratagem s and tactic s share a colour (C_s is the response to E_s).
    """
    n_a, n_o = stratagem.shape[1], tactic.shape[1]
    fig = _new_figure((9, 0.45 * (n_a + n_o) + 2.2))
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
    ax.legend(ncol=len(stratagem_names), loc="lower left", bbox_to_anchor=(0, 1.01),
              title="our robots: stratagem (solid)   opponents: team tactic (hatched)")
    if title:
        ax.set_title(title, pad=70)
    fig.tight_layout()
    return fig


def episode_timeline_figure(domain, rec) -> Figure:
    """Per agent, one bar per macro-action (its colour in the legend, its name inside) and the
    macro-observation read at its end (upright above it); below, the discounted return.

    ``rec``: a ``stratagem.engine.Trace`` of ``domain``. A name that does not fit its bar
    across is turned upright; one that fits neither way is left out.
    """
    from matplotlib import colormaps

    n_steps, n_agents = rec.actions.shape
    colours = colormaps["tab20"]
    step_in = min(0.5, 13.0 / max(n_steps, 1))
    fig = _new_figure((n_steps * step_in + 4.5, 2.6 + 1.4 * n_agents))
    top, bottom = fig.subplots(2, 1, sharex=True, height_ratios=(2 * max(n_agents, 1), 1.5))
    inner, ends, used = [], [], {}
    for k in range(n_agents):
        y = 2 * (n_agents - 1 - k)
        starts = np.flatnonzero(rec.started[:, k]).tolist() + [n_steps]
        for lo, hi in zip(starts[:-1], starts[1:], strict=True):
            a = int(rec.actions[lo, k])
            name = domain.action_names[k][a]
            used.setdefault(a % 20, []).append(name)
            top.barh(y, hi - lo, left=lo, height=0.8, color=colours(a % 20), edgecolor="black")
            inner.append((top.text(lo + 0.5 * (hi - lo), y, name, ha="center", va="center",
                                   fontsize=9), lo, hi, y))
            if rec.done[hi - 1, k]:
                o = int(rec.obs[hi - 1, k])
                ends.append(top.text(hi - 0.5 * min(1.0, hi - lo), y + 0.48,
                                     domain.obs_names[k][o], ha="center", va="bottom",
                                     rotation=90, fontsize=8))
    top.set_yticks([2 * k for k in range(n_agents)], list(reversed(domain.agent_names)))
    top.set_ylim(-0.7, 2 * n_agents - 0.1)
    top.set_title(f"{domain.name}: macro-actions per agent (name inside each bar) and the "
                  f"macro-observation read at its end (above)", fontsize=10)
    keys = [Patch(facecolor=colours(c), edgecolor="black", label=" / ".join(dict.fromkeys(n)))
            for c, n in sorted(used.items())]
    top.legend(handles=keys, title="macro-action", loc="upper left", bbox_to_anchor=(1.01, 1.0))
    weights = domain.discount ** np.arange(n_steps)
    returns = np.concatenate([[0.0], np.cumsum(weights * rec.rewards)])
    bottom.step(np.arange(n_steps + 1), returns, where="post")
    bottom.set_xlabel("primitive step")
    bottom.set_ylabel("return")
    bottom.set_xlim(0, n_steps)
    fig.tight_layout()
    renderer = fig.canvas.get_renderer()
    to_px = top.transData
    for text, lo, hi, y in inner:
        (x0, y0), (x1, y1) = to_px.transform([(lo, y - 0.4), (hi, y + 0.4)])
        box = text.get_window_extent(renderer)
        if box.width > x1 - x0 - 3:
            text.set_rotation(90)
            text.set_fontsize(8)
            box = text.get_window_extent(renderer)
            if box.width > x1 - x0 - 1 or box.height > y1 - y0 - 2:
                text.set_visible(False)
    for text in ends:  # upright names taller than the gap to the next row are left out
        if not _inside(text.get_window_extent(renderer), top.bbox):
            text.set_visible(False)
    return fig
