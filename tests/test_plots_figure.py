"""Plots draw on their own Figure: drawing never imports pyplot or switches the backend; and
every figure kind is legible at 100% (``figure_layout.layout_problems`` finds nothing)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from matplotlib.figure import Figure

from figure_layout import drawn_texts, layout_problems
from stratagem import plots
from stratagem.controller import Controller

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


@pytest.mark.slow  # over a second (docs/testing.md)
def test_drawing_leaves_pyplot_and_the_backend_alone(tmp_path):
    env_backend = "svg"  # a backend plots must not replace with Agg
    proc = subprocess.run([sys.executable, "-c", SCRIPT, str(tmp_path), env_backend],
                          env={**__import__("os").environ, "MPLBACKEND": env_backend},
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]


# --- every figure kind, checked for clipped and overlapping text (figure_layout) ---------


def _curve(n: int, seed: int, restart: int | None = None) -> list[float]:
    rng = np.random.default_rng(seed)
    x = np.arange(n, dtype=float)
    y = -300 + 250 * (1 - np.exp(-x / 15)) + rng.normal(0, 10, n)
    if restart is not None:
        y[restart:] = -300 + 250 * (1 - np.exp(-(x[restart:] - restart) / 15))
    return y.tolist()


def _restart_lines(fig: Figure) -> list[float]:
    return [line.get_xdata()[0] for ax in fig.axes for line in ax.get_lines()
            if len(line.get_xdata()) == 2 and line.get_xdata()[0] == line.get_xdata()[1]]


def test_the_layout_check_finds_clipped_overlapping_and_small_text():
    fig = Figure(figsize=(4, 3))
    ax = fig.subplots()
    ax.plot([0, 1], label="a line")
    ax.legend(fontsize=6)
    ax.text(0.5, 0.5, "one label", transform=ax.transAxes)
    ax.text(0.52, 0.5, "another label", transform=ax.transAxes)
    fig.text(0.9, 0.5, "runs past the right edge")
    im = ax.imshow([[0, 1]])
    fig.colorbar(im, ax=ax)
    ax.fill_between([0, 1], [0, 0], [1, 1])
    problems = "\n".join(layout_problems(fig))
    assert "'one label' overlaps 'another label'" in problems
    assert "'runs past the right edge' runs past the figure" in problems
    assert "legend text 'a line' is 6 pt" in problems
    assert "a colour bar without a label" in problems
    assert "a shaded band no legend explains" in problems
    assert len(drawn_texts(fig)) > 5


def test_learning_curve_of_one_run_marks_its_restart():
    rows = [{"iteration": i + 1, "elite_mean": v, "restarted": i + 1 == 34}
            for i, v in enumerate(_curve(60, 0, restart=34))]
    events = plots.metric_events(rows)
    assert events == [(34, "restart")]
    fig = plots.learning_curves_figure({"elite mean": [[r["elite_mean"] for r in rows]]},
                                       "seed0: G-DICE", "elite mean return",
                                       events={"elite mean": events})
    assert layout_problems(fig) == []
    assert _restart_lines(fig) == [34.5]  # between the restart's iteration and the drop
    legend = [t.get_text() for t in fig.legends[0].get_texts()]
    assert "elite mean (1 seed)" in legend and any("restart" in t for t in legend)


def test_run_learning_curve_reads_the_restarts_from_metrics(tmp_path, monkeypatch):
    import json

    from stratagem.runs import session

    rows = [{"iteration": i + 1, "elite_mean": v, "restarted": i + 1 in (20, 41)}
            for i, v in enumerate(_curve(50, 1))]
    (tmp_path / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    seen = []
    monkeypatch.setattr(plots, "_save", lambda fig, path: seen.append(fig))
    session.learning_curve(tmp_path / "metrics.jsonl", tmp_path, "run")
    assert _restart_lines(seen[0]) == [20.5, 41.5]


def test_figure3_panels_explain_the_band_and_mark_restarts():
    curves = {f"C{j + 1} vs E{j + 1}": [_curve(80, 10 * j + s) for s in range(3)]
              for j in range(4)}
    events = {"C2 vs E2": [(30, "restart"), (55, "restart")], "C4 vs E4": [(12, "restart")]}
    fig = plots.learning_curves_figure(curves, "Figure 3: stratagems", "elite mean return",
                                       panels=True, events=events)
    assert layout_problems(fig) == []
    assert sorted(_restart_lines(fig)) == [12.5, 30.5, 55.5]
    words = [t.get_text() for t in fig.legends[0].get_texts()]
    assert any("95% band" in w for w in words) and any("restart" in w for w in words)


def test_figure4_one_axes_two_curves():
    curves = {"C(w) (known u)": [_curve(70, s) for s in range(3)],
              "C(w-hat) (sampled u)": [_curve(70, 5 + s) for s in range(3)]}
    assert layout_problems(plots.learning_curves_figure(curves, "Figure 4: fusion")) == []


@pytest.mark.parametrize("n_rows, n_cols", [(5, 5), (2, 20), (1, 1)])
def test_heatmap(n_rows, n_cols):
    rng = np.random.default_rng(n_cols)
    rows = [f"C{i + 1}" for i in range(n_rows - 1)] + ["C(w-hat)"]
    cols = [f"E(u{j + 1})" for j in range(n_cols)]
    fig = plots.heatmap_figure(rows, cols, rng.normal(-100, 150, (n_rows, n_cols)),
                               rng.uniform(0, 3, (n_rows, n_cols)), title="Table 3")
    assert layout_problems(fig) == []
    assert fig.get_figwidth() <= 12  # 20 opponents go down the side: a page wide at most
    bars = [ax for ax in fig.axes if getattr(ax, "_colorbar", None) is not None]
    assert bars and bars[0].get_ylabel() == "mean return"


def _controller(q: int, n_obs: int, seed: int, owner: bool = False) -> Controller:
    rng = np.random.default_rng(seed)
    acts = ("listen", "open-left", "open-right", "Move(bF2)", "Sentry(right)", "Tag")
    extra = {}
    if owner:
        extra = {"node_owner": np.repeat(np.arange(4), q // 4)[None].repeat(2, 0),
                 "stratagem_names": ("C1", "C2", "C3", "C4")}
    return Controller(action=rng.integers(0, len(acts), (2, q)),
                      next=rng.integers(0, q, (2, q, n_obs)), start=np.array([0, 1]),
                      agent_names=("blue1", "blue2"), action_names=(acts, acts),
                      obs_names=tuple(tuple(f"hear-{'left' if o % 2 else 'right'}{o // 2}"
                                            for o in range(n_obs)) for _ in range(2)),
                      **extra)


@pytest.mark.parametrize("q, n_obs, seed", [(5, 2, 0), (8, 3, 1), (4, 128, 2), (1, 2, 3)])
def test_controller_graph(q, n_obs, seed):
    assert layout_problems(plots.controller_graph_figure(_controller(q, n_obs, seed), 0)) == []


@pytest.mark.parametrize("q", [16, 48])
def test_fused_controller_matrix(q):
    fig = plots.controller_graph_figure(_controller(q, 64, q, owner=True), 1)
    assert layout_problems(fig) == []


def test_stratagem_timeline():
    rng = np.random.default_rng(0)
    ours = np.repeat(rng.integers(0, 4, (10, 3)), 10, axis=0)  # (T, agents)
    theirs = np.repeat(rng.integers(0, 4, (20, 3)), 5, axis=0)  # (T, opponents)
    fig = plots.stratagem_timeline_figure(ours, theirs, ["C1", "C2", "C3", "C4"],
                                          ["E1", "E2", "E3", "E4"], ["blue1", "blue2", "blue3"],
                                          ["red1", "red2", "red3"], title="C(w-hat) vs E(u)")
    assert layout_problems(fig) == []


def test_detection_figure(tmp_path, monkeypatch):
    import stratagem.atomic
    from stratagem.experiments.report import detection_figure

    seen = []
    monkeypatch.setattr(stratagem.atomic, "save_figure", lambda fig, path, dpi: seen.append(fig))
    rng = np.random.default_rng(0)
    detection_figure({"C(w)": rng.geometric(0.05, 300), "informed": rng.geometric(0.4, 500)},
                     tmp_path / "d.png")
    assert layout_problems(seen[0]) == []


def test_episode_timeline_of_a_tabular_domain():
    import stratagem
    from stratagem.engine import trace

    tiger = stratagem.load_problem("dectiger", discount=0.9).to_domain(horizon=25)
    c = Controller(action=np.array([[0, 1, 2, 0], [0, 0, 2, 1]]),
                   next=np.array([[[1, 2], [0, 0], [0, 0], [1, 0]]] * 2), start=np.array([0, 3]))
    rec = trace(tiger, c, seed=0, episode=0)
    assert layout_problems(plots.episode_timeline_figure(tiger, rec)) == []


@pytest.fixture(scope="module")
def ctf_episodes():
    from stratagem.domains import ctf
    from stratagem.engine import trace

    d = ctf.make_domain(switching=ctf.sample_switching_weights(3, 4, 0.5,
                                                                np.random.default_rng(1)),
                        horizon=60)
    return d, [trace(d, ctf.scripted_controller(d, kind), seed=3, episode=e)
               for kind, e in (("sweep", 0), ("middle-flag", 1))]


def test_ctf_still(ctf_episodes):
    from stratagem.domains.ctf.render import still_figure

    d, traces = ctf_episodes
    for tr in traces:
        assert layout_problems(still_figure(d, tr)) == []


@pytest.mark.slow  # over a second (docs/testing.md)
def test_ctf_replay_every_frame(ctf_episodes):
    from stratagem.domains.ctf.render import replay_frames

    d, traces = ctf_episodes
    for tr in traces:
        frames = 0
        for t, fig in enumerate(replay_frames(d, tr)):
            assert layout_problems(fig) == [], f"frame {t}"
            frames += 1
        assert frames == len(tr.snapshots)
