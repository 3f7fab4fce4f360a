"""Pictures of capture-the-flag episodes: a still of the whole episode and a GIF replay.

Both draw from a ``stratagem.engine.Trace`` (``trace(domain, controller, seed)``)
of a CTF domain, decoding its snapshot rows with ``decode_snapshot``. They use
matplotlib's Agg canvas directly (no pyplot, no global backend change) and
Pillow for the GIF. ``still_figure`` and ``replay_frames`` give the Figures
themselves (the replay's one Figure, redrawn for each step).

The replay puts the field on the left, each robot marked by its name (placed
off the other names and inside the field, ``stratagem.plots.declutter``), and
on the right the step, score and events, one line per robot (macro-action,
team tactic and role, out of action, carrying the flag) and the key.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.transforms import Bbox
from PIL import Image

from stratagem.atomic import atomic_path, save_figure
from stratagem.domains.ctf.domain import CTFSnapshot, decode_snapshot
from stratagem.engine.domain import Domain
from stratagem.engine.simulate import Trace
from stratagem.plots import declutter

TEAM_COLOURS = (("#1f4e9c", "#3a7bd5", "#79a9ec", "#0b2a5e"),  # blue robots
                ("#b2182b", "#e6550d", "#f4a582", "#67001f"))  # red robots
TERRITORY = ("#dce9fb", "#fbe0dc")  # blue (y < 0), red (y > 0)
BOUNDARY = "#00b8c8"


def _colour(team: int, i: int) -> str:
    shades = TEAM_COLOURS[team]
    return shades[i % len(shades)]


def _decode_all(domain: Domain, trace: Trace) -> list[CTFSnapshot]:
    return [decode_snapshot(domain, row) for row in trace.snapshots]


def _draw_field(ax, domain: Domain, first: CTFSnapshot, labels: bool = True,
                margin: float = 0.3) -> None:
    """Territories, boundary, vantage points (labelled) and both flags; ``margin`` (field
    units) of room around the field."""
    cfg = domain.info.config
    w, h = cfg.width, cfg.half_depth
    ax.add_patch(_rect((0, -h), w, h, TERRITORY[0]))
    ax.add_patch(_rect((0, 0), w, h, TERRITORY[1]))
    ax.axhline(0.0, color=BOUNDARY, lw=2.5, zorder=1)
    for x in (cfg.left_flank_x, cfg.right_flank_x):
        ax.plot([x, x], [-h, h], color="#999999", lw=0.6, ls=":", zorder=1)
    pts = domain.info.points
    ax.scatter(pts[:, 0], pts[:, 1], s=22, c="#555555", marker="s", zorder=2)
    if labels:
        for (x, y), name in zip(pts, domain.info.point_names, strict=True):
            ax.annotate(name, (x, y), xytext=(4, -9), textcoords="offset points", fontsize=6.5,
                        color="#444444", zorder=2)
    for team, marker_colour in ((0, TEAM_COLOURS[0][0]), (1, TEAM_COLOURS[1][0])):
        fx, fy = first.flag_pos[team]
        ax.plot([fx, fx], [fy, fy + 0.7], color="#222222", lw=1.2, zorder=3)
        ax.scatter([fx + 0.22], [fy + 0.55], marker=">", s=140, c=marker_colour,
                   edgecolors="#222222", zorder=3)
    ax.set_xlim(-margin, w + margin)
    ax.set_ylim(-h - margin, h + margin)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])


def _rect(xy, w, h, colour):
    from matplotlib.patches import Rectangle

    return Rectangle(xy, w, h, facecolor=colour, edgecolor="none", zorder=0)


def _outcome(snaps: list[CTFSnapshot]) -> str:
    if any(s.captured[0] and s.captured[1] for s in snaps):
        return "draw: both flags captured in the same step"
    if any(s.captured[0] for s in snaps):
        return "blue captured the red flag"
    if any(s.captured[1] for s in snaps):
        return "red captured the blue flag"
    return "no capture"


def _robot_labels(domain: Domain) -> tuple[str, ...]:
    return domain.info.robots


def render_still(domain: Domain, trace: Trace, path: str | Path, title: str | None = None,
                 dpi: int = 120) -> Path:
    """A PNG of the episode: field, flags, every robot's path, tags (x) and the capture (*)."""
    path = Path(path)
    save_figure(still_figure(domain, trace, title), path, dpi=dpi)
    return path


def still_figure(domain: Domain, trace: Trace, title: str | None = None) -> Figure:
    """The Figure of ``render_still``."""
    snaps = _decode_all(domain, trace)
    fig = Figure(figsize=(7.2, 7.0))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    _draw_field(ax, domain, snaps[0])
    names = list(_robot_labels(domain))
    n_blue = int((snaps[0].team == 0).sum())
    for j, tactic in enumerate(snaps[0].tactic):
        names[n_blue + j] += f" ({tactic})"
    pos = np.stack([s.pos for s in snaps])  # (T + 1, R, 2)
    tagged = np.stack([s.tagged for s in snaps])  # (T + 1, R): tagged in the step before
    teams = snaps[0].team
    count = [0, 0]
    for r, name in enumerate(names):
        team = int(teams[r])
        colour = _colour(team, count[team])
        count[team] += 1
        breaks = np.flatnonzero(tagged[:, r])  # a respawn: do not draw the jump
        start = 0
        for b in list(breaks) + [len(snaps)]:
            seg = pos[start:b, r]
            if b < len(snaps):
                seg = np.vstack([seg, snaps[b].tag_pos[r][None]])
            if len(seg):
                ax.plot(seg[:, 0], seg[:, 1], color=colour, lw=1.8, alpha=0.85, zorder=4,
                        label=name if start == 0 else None)
            start = b
        ax.scatter([pos[0, r, 0]], [pos[0, r, 1]], s=45, facecolors="white", edgecolors=colour,
                   lw=1.5, zorder=5)
        ax.scatter([pos[-1, r, 0]], [pos[-1, r, 1]], s=60, c=colour, edgecolors="black",
                   lw=0.6, zorder=6)
        for b in breaks:
            tx, ty = snaps[b].tag_pos[r]
            ax.scatter([tx], [ty], marker="x", s=90, c=colour, lw=2.2, zorder=7)
    for prev, s in zip(snaps, snaps[1:], strict=False):  # pick-ups (the carry rule)
        for team in (0, 1):
            r = s.carrier[1 - team]
            if r >= 0 and prev.carrier[1 - team] != r:
                ax.scatter([s.pos[r, 0]], [s.pos[r, 1]], marker="^", s=110, c="gold",
                           edgecolors="black", lw=0.8, zorder=8)
    for s in snaps:
        for team in (0, 1):
            if s.captured[team]:
                fx, fy = s.flag_pos[1 - team]
                ax.scatter([fx], [fy], marker="*", s=420, c="gold", edgecolors="black",
                           lw=0.8, zorder=8)
    n_tags = [int(sum(s.tags[t] for s in snaps)) for t in (0, 1)]
    head = title or f"{domain.name}: {_outcome(snaps)}"
    ax.set_title(f"{head}\nreturn {trace.total:.0f} in {len(trace.rewards)} steps; tags by "
                 f"blue {n_tags[0]}, by red {n_tags[1]}  (o start, x tagged, ^ flag picked "
                 f"up, * capture)",
                 fontsize=9)
    ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), frameon=False)
    fig.tight_layout()
    return fig


def render_gif(domain: Domain, trace: Trace, path: str | Path, fps: float = 4.0,
               trail: int = 6, dpi: int = 100) -> Path:
    """An animated replay: robots by team with their macro-actions, tags, capture, score.

    The field, the key and the headings are drawn once; each frame restores them and
    draws only what moves (matplotlib's blitting), and the robots' lines on the right
    only when one of them changed (their text was most of a frame's time). Each frame
    gets its own 256 colours by Pillow's fast octree quantizer (the median cut it uses
    by default took 4/5 of the time).
    """
    frames = []
    background, last = None, None
    for fig, moving, lines in _frames(domain, trace, trail, dpi):
        canvas = fig.canvas
        if background is None:
            for artist in moving:
                artist.set_animated(True)  # left out of the full draw: the background
            canvas.draw()
            background = canvas.copy_from_bbox(fig.bbox)
            # the lines' panel: right of the field, below the header (the buffer's pixel
            # rows count from the top, as restore_region's boxes do)
            w, h = int(fig.bbox.width), int(fig.bbox.height)
            x0 = int(_PANEL_X * w)
            top = int((1.0 - _PANEL_TOP) * h)
            bottom = int((1.0 - min(t.get_position()[1] for t in lines) + 0.05) * h)
            around = [(0, 0, x0, h), (x0, 0, w, top), (x0, bottom, w, h)]
        texts = [t.get_text() for t in lines]
        if texts == last:  # the lines stay as drawn: restore and redraw around them
            for box in around:
                canvas.restore_region(background, bbox=box, xy=(0, 0))  # xy: the copy's
                # origin (where the whole copy would go), so the box goes back in place
            for artist in moving:
                if artist not in lines:
                    fig.draw_artist(artist)
        else:
            canvas.restore_region(background)
            for artist in moving:
                fig.draw_artist(artist)
        last = texts
        rgb = Image.fromarray(np.asarray(canvas.buffer_rgba())[..., :3].copy())
        frames.append(rgb.quantize(method=Image.Quantize.FASTOCTREE))
    path = Path(path)
    with atomic_path(path) as tmp:  # the old GIF survives a full disk
        frames[0].save(tmp, format="GIF", save_all=True, append_images=frames[1:],
                       duration=int(round(1000.0 / fps)), loop=0, optimize=False)
    return path


def _robot_lines(domain: Domain, s: CTFSnapshot, names, n_blue: int) -> list[str]:
    """One line per robot: name, macro-action, (red) team tactic:role, out, carrying."""
    team_names = domain.info["team_tactics"]
    width = max(len(n) for n in names)
    lines = []
    for r, name in enumerate(names):
        line = f"{name:<{width}}  {s.action_name[r] or '-'}"
        if r >= n_blue:
            j = r - n_blue
            line += f"  {team_names[s.team_tactic[j]]}:{s.tactic[j]}"
        if s.out[r] > 0:
            line += f"  out {s.out[r]}"
        if r in s.carrier:
            line += "  FLAG"
        lines.append(line)
    return lines


def _event(s: CTFSnapshot) -> str:
    if s.captured[0] and s.captured[1]:
        return "DRAW (both capture)"
    if s.captured[0]:
        return "BLUE CAPTURES THE FLAG"
    if s.captured[1]:
        return "RED CAPTURES THE FLAG"
    if s.tags.any():
        return f"tag! (blue {s.tags[0]}, red {s.tags[1]})"
    return ""


_PANEL_X = 0.5  # the replay's robot lines lie right of this share of the width (the field
_PANEL_TOP = 0.87  # ends at 0.48) and below this share of the height (the header's lines
# begin at 0.9); no other artist that changes is drawn in that panel


def replay_frames(domain: Domain, trace: Trace, trail: int = 6, dpi: int = 100):
    """The replay's Figure, yielded once per step, drawn up to that step (one Figure, updated)."""
    for fig, _, _ in _frames(domain, trace, trail, dpi):
        yield fig


def _frames(domain: Domain, trace: Trace, trail: int, dpi: int):
    """``replay_frames``'s Figure with, each step, the artists that change (in z-order) and
    of them the robots' lines in the panel on the right."""
    snaps = _decode_all(domain, trace)
    names = _robot_labels(domain)
    teams = snaps[0].team
    n_blue = int((teams == 0).sum())
    score = np.concatenate([[0.0], np.cumsum(trace.rewards)])
    fig = Figure(figsize=(10.0, 6.6), dpi=dpi)
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_axes((0.01, 0.01, 0.47, 0.86))
    _draw_field(ax, domain, snaps[0], labels=False, margin=0.9)
    ax.apply_aspect()  # the field's final place: names are placed in its pixels
    colours, count = [], [0, 0]
    for r in range(len(names)):
        team = int(teams[r])
        colours.append(_colour(team, count[team]))
        count[team] += 1
    trails = [ax.plot([], [], color=c, lw=1.5, alpha=0.6, zorder=4)[0] for c in colours]
    dots = ax.scatter(snaps[0].pos[:, 0], snaps[0].pos[:, 1], s=110, c=colours,
                      edgecolors="black", lw=0.8, zorder=6)
    ink = [TEAM_COLOURS[int(team)][3] for team in teams]  # dark: readable on either side
    tags_on_field = [ax.text(0, 0, name, fontsize=10, zorder=7, color=c, ha="center",
                             va="center", fontweight="bold")
                     for name, c in zip(names, ink, strict=True)]
    tag_marks = ax.scatter([], [], marker="x", s=140, c="black", lw=2.5, zorder=8)
    cap_mark = ax.scatter([], [], marker="*", s=600, c="gold", edgecolors="black", zorder=5)
    carried = ax.scatter([], [], marker="^", s=150, c="gold", edgecolors="black", zorder=7)
    header = fig.text(0.01, 0.975, "", fontsize=12, va="top", family="monospace")
    switch_line = fig.text(0.01, 0.925, "", fontsize=10, va="top", family="monospace")
    fig.text(0.51, 0.86, "robot   macro-action   (red: team tactic:role)", fontsize=10,
             va="top", color="0.3")
    rows = []
    for r, c in enumerate(colours):
        y = 0.81 - 0.045 * r
        fig.add_artist(Line2D([0.52], [y - 0.012], ls="", marker="o", ms=9, mfc=c,
                              mec="black", transform=fig.transFigure))
        rows.append(fig.text(0.54, y, "", fontsize=10, va="top", family="monospace",
                             color=ink[r]))
    keys = [Line2D([], [], ls="", marker="o", ms=9, mfc=colours[0], mec="black",
                   label="robot, named beside it"),
            Line2D([], [], ls="", marker="o", ms=9, mfc="#cccccc", mec="black",
                   label="robot out of action (tagged)"),
            Line2D([], [], color="0.4", lw=1.5, label=f"its last {trail} steps"),
            Line2D([], [], ls="", marker="^", ms=10, mfc="gold", mec="black",
                   label="carries the enemy flag (FLAG)"),
            Line2D([], [], ls="", marker="x", ms=10, mew=2.5, color="black", label="tag"),
            Line2D([], [], ls="", marker="*", ms=16, mfc="gold", mec="black", label="capture"),
            Line2D([], [], ls="", marker=">", ms=10, mfc=TEAM_COLOURS[0][0], mec="#222222",
                   label="flag (blue's, red's)"),
            Line2D([], [], ls="", marker="s", ms=6, color="#555555", label="vantage point")]
    fig.legend(handles=keys, loc="lower left", bbox_to_anchor=(0.5, 0.02), frameon=False,
               title="key", alignment="left", ncol=2)
    horizon = domain.horizon
    team_names = domain.info["team_tactics"]
    renderer = canvas.get_renderer()
    radius = 0.5 * np.sqrt(110.0) * dpi / 72.0  # the dots' radius in pixels
    flags = ax.transData.transform(snaps[0].flag_pos + (0.22, 0.55))  # (2, 2) flag markers
    moving = sorted([*trails, dots, *tags_on_field, tag_marks, cap_mark, carried, header,
                     switch_line, *rows], key=lambda a: a.get_zorder())
    for t, s in enumerate(snaps):
        lo = max(0, t - trail)
        for r in range(len(names)):
            seg = np.array([snaps[u].pos[r] for u in range(lo, t + 1)
                            if not any(snaps[v].tagged[r] for v in range(u + 1, t + 1))])
            trails[r].set_data(seg[:, 0] if len(seg) else [], seg[:, 1] if len(seg) else [])
        dots.set_offsets(s.pos)
        dots.set_facecolor([("#cccccc" if s.out[r] > 0 else colours[r])
                            for r in range(len(names))])
        tags = s.tag_pos[s.tagged]
        tag_marks.set_offsets(tags if len(tags) else np.empty((0, 2)))
        caps = [s.flag_pos[1 - team] for team in (0, 1) if s.captured[team]]
        cap_mark.set_offsets(np.array(caps) if caps else np.empty((0, 2)))
        held = [s.pos[r] for r in s.carrier if r >= 0]
        carried.set_offsets(np.array(held) if held else np.empty((0, 2)))
        switched = [f"red{j + 1} {team_names[snaps[t - 1].team_tactic[j]]}->"
                    f"{team_names[s.team_tactic[j]]}" for j in range(len(s.team_tactic))
                    if t and s.team_tactic[j] != snaps[t - 1].team_tactic[j]]
        switch_line.set_text("opponent switch: " + ", ".join(switched) if switched else "")
        event = _event(s)
        header.set_text(f"{domain.name}   step {t:3d}/{horizon}   score {score[t]:7.1f}"
                        + (f"   {event}" if event else ""))
        for row, line in zip(rows, _robot_lines(domain, s, names, n_blue), strict=True):
            row.set_text(line)
        centres = ax.transData.transform(s.pos)  # (R, 2) pixels
        for r, text in enumerate(tags_on_field):  # first try: above the robot
            text.set_position(ax.transData.inverted().transform(centres[r] + (0, radius + 9)))
        marks = np.vstack([centres, flags])  # names keep off robots and flags
        dot_boxes = [Bbox.from_extents(x - radius, y - radius, x + radius, y + radius)
                     for x, y in marks]
        declutter(tags_on_field, renderer, inside=ax.bbox, avoid=dot_boxes, step=5, rings=16)
        yield fig, moving, rows
