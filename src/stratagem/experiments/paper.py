"""The paper's experiments on our capture-the-flag domain (Section VI-B/C).

``reproduce`` runs, in one run directory:

1. four stratagems C1..C4, each trained by G-DICE against team tactic E1..E4
   (Table 1), over ``seeds`` seeds (Figure 3: learning curves with a band);
   the best seed of each (by its fresh re-evaluation) is the stratagem;
2. fusion into C(w) against one known E(u) (good-for-one, m = 1) and into
   C(w-hat) against u(1..m) drawn from pi(u) (good-for-all), over ``seeds``
   seeds (Figure 4);
3. Table 2: C1..C4 and C(w) against E1..E4 and E(u); Table 3: C(w) and C(w-hat)
   against six unseen u drawn from pi(u); ``eval_episodes`` episodes per cell;
4. Theorem 1 / Lemma 3 terms for the m and delta used, on returns rescaled to
   [0, 1], next to the measured gap between training and unseen weights;
5. a replay of C(w-hat) against E(u): which stratagem each of our robots is in
   over time, next to the tactic each opponent plays;
6. ``report.md`` with all of it, and which of the paper's result shapes held.

Every step writes into its own sub-directory and is skipped when already done,
so ``--resume`` continues an interrupted reproduction.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from stratagem import bounds
from stratagem.adversary import SwitchingPrior
from stratagem.atomic import atomic_write_text
from stratagem.controller import Controller
from stratagem.controller_io import load_controller, save_controller
from stratagem.domains.ctf import CTFConfig, make_domain
from stratagem.evaluation import Matrix, evaluate_matrix
from stratagem.fusion import fuse, stratagem_of
from stratagem.gdice import GDiceConfig
from stratagem.training import TrainResult, train

TACTIC_NAMES = ("E1", "E2", "E3", "E4")


@dataclass(frozen=True)
class ReproduceConfig:
    """Settings of the paper's experiments (defaults: the full run, < 10 min on 2 cores)."""

    team_size: int = 3  # robots per team (3v3 as in the paper)
    horizon: int = 100  # primitive steps per episode
    seeds: int = 3  # G-DICE seeds per learning curve (Figures 3-4)
    stratagem: GDiceConfig = field(default_factory=lambda: GDiceConfig(
        n_nodes=4, iterations=60, n_samples=60, n_elites=6, alpha=0.2, n_episodes=60,
        final_episodes=500))  # G-DICE for each stratagem
    fusion: GDiceConfig = field(default_factory=lambda: GDiceConfig(
        iterations=100, n_samples=100, n_elites=10, alpha=0.2, n_episodes=200,
        final_episodes=500))  # G-DICE for fusion (n_nodes is set by the stratagems)
    switch_prior: float = 0.1  # prior mass on inter-controller transitions
    n_training_weights: int = 8  # m: u(1..m) drawn from pi(u) for C(w-hat)
    n_unseen_weights: int = 6  # unseen u for Table 3
    concentration: float = 1.0  # pi(u): Dirichlet concentration on every tactic
    stay: float = 8.0  # pi(u): extra concentration on keeping the current tactic
    eval_episodes: int = 1000  # episodes per table cell
    delta: float = 0.1  # failure probability of Theorem 1
    seed: int = 0  # master seed: switching weights, G-DICE seeds, evaluation

    @classmethod
    def quick(cls) -> ReproduceConfig:
        """A small version that shows the pipeline end to end in under 2 minutes."""
        return cls(
            seeds=2,
            stratagem=GDiceConfig(n_nodes=3, iterations=12, n_samples=30, n_elites=4, alpha=0.3,
                                  n_episodes=30, final_episodes=200),
            fusion=GDiceConfig(iterations=10, n_samples=30, n_elites=4, alpha=0.3,
                               n_episodes=40, final_episodes=200),
            n_training_weights=4, eval_episodes=300,
        )

    def to_dict(self) -> dict:
        """Plain nested dict (TOML-able)."""
        return asdict(self)


@dataclass
class ReproduceResult:
    """Where the report is, and the checks of the paper's result shapes."""

    run_dir: Path
    report: Path
    checks: dict[str, bool]
    seconds: float


def _u_weights(config: ReproduceConfig) -> tuple[np.ndarray, list[np.ndarray], list[np.ndarray]]:
    prior = SwitchingPrior(config.team_size, len(TACTIC_NAMES), config.concentration, config.stay)
    rng = np.random.default_rng([config.seed, 1])
    known = prior.draw(rng)
    training = prior.draw_many(config.n_training_weights, rng)
    unseen = prior.draw_many(config.n_unseen_weights, np.random.default_rng([config.seed, 2]))
    return known, training, unseen


def _domains(config: ReproduceConfig):
    ctf = CTFConfig(n_blue=config.team_size, n_red=config.team_size)
    stationary = {e: make_domain(ctf, e, horizon=config.horizon) for e in TACTIC_NAMES}
    known, training, unseen = _u_weights(config)

    def switching(u):
        return make_domain(ctf, "E1", switching=u, initial_tactic=-1, horizon=config.horizon)

    return stationary, switching(known), [switching(u) for u in training], \
        [switching(u) for u in unseen], (known, training, unseen)


def _done(d: Path) -> bool:
    return (d / "controller.json").exists() and (d / "result.json").exists()


def _finish(d: Path, result: TrainResult) -> None:
    save_controller(d / "controller.json", result.controller)
    atomic_write_text(d / "result.json", json.dumps({"value": result.value, "stderr": result.stderr,
                                               "seconds": result.seconds}))


def _history(d: Path) -> list[float]:
    from stratagem.plots import read_metrics

    return [row["elite_mean"] for row in read_metrics(d / "metrics.jsonl")]


def _train_seeds(label: str, root: Path, config: ReproduceConfig, fn, progress: bool):
    """Run ``fn(seed, run_dir, resume)`` for every seed; returns the best controller and curves."""
    best, best_value, curves = None, -np.inf, []
    for s in range(config.seeds):
        d = root / f"seed{s}"
        if not _done(d):
            resume = (d / "state.json").exists()
            d.mkdir(parents=True, exist_ok=True)
            _finish(d, fn(config.seed * 1000 + s, d, resume, f"{label} seed {s}"))
        value = json.loads((d / "result.json").read_text())["value"]
        curves.append(_history(d))
        if value > best_value:
            best, best_value = load_controller(d / "controller.json"), value
    return best, curves


def curves(run_dir: Path) -> tuple[dict[str, list[list[float]]], dict[str, list[list[float]]]]:
    """Figure 3's and Figure 4's curves (label -> seeds -> elite mean per iteration), from files."""
    run_dir = Path(run_dir)
    fig3 = {}
    for j, e in enumerate(TACTIC_NAMES):
        runs = [_history(d) for d in sorted((run_dir / "stratagems" / f"C{j + 1}").glob("seed*"))
                if (d / "metrics.jsonl").exists()]
        if runs:
            fig3[f"C{j + 1} vs {e}"] = runs
    fig4 = {}
    for key, label in (("known", "C(w)"), ("sampled", "C(w-hat)")):
        runs = [_history(d) for d in sorted((run_dir / "fusion" / key).glob("seed*"))
                if (d / "metrics.jsonl").exists()]
        if runs:
            fig4[f"{label} ({key} u)"] = runs
    return fig3, fig4


def figures(run_dir: Path, out: Path | None = None) -> list[Path]:
    """Draw Figures 3 and 4 of a reproduction from its sub-runs' metrics into ``out``."""
    from stratagem import plots

    out = Path(run_dir) if out is None else Path(out)
    fig3, fig4 = curves(run_dir)
    written = []
    if fig3:
        written.append(plots.learning_curves(
            fig3, out / "fig3_stratagems.png", panels=True,
            title="Figure 3: stratagems, elite mean per G-DICE iteration",
            ylabel="elite mean return"))
    if fig4:
        written.append(plots.learning_curves(
            fig4, out / "fig4_fusion.png",
            title="Figure 4: fusion, elite mean per G-DICE iteration", ylabel="elite mean return"))
    return written


def _shape_checks(t2: Matrix, t3: Matrix) -> dict[str, bool]:
    checks = {}
    for j, e in enumerate(TACTIC_NAMES):
        top = int(np.argmax(t2.mean[:4, j]))
        checks[f"Table 2: C{j + 1} is best of C1-C4 against {e} (within 2 s.e.)"] = (
            top == j or t2.z(top, j, j) <= 2.0)
    for i in range(4):
        loses = any(t2.z(i2, i, j) > 5.0 for j in range(4) for i2 in range(4) if i2 != i)
        checks[f"Table 2: C{i + 1} loses clearly (> 5 s.e.) against some tactic"] = loses
    col = len(TACTIC_NAMES)
    others = [t2.z(4, i, col) for i in range(4)]
    checks["Table 2: C(w) is best against E(u), beyond 2 s.e."] = min(others) > 2.0
    diff = t3.mean[1] - t3.mean[0]
    checks["Table 3: C(w-hat) beats C(w) on the mean over unseen u"] = float(diff.mean()) > 0
    checks["Table 3: C(w-hat) beats C(w) on at least 4 of 6 unseen u"] = int((diff > 0).sum()) >= 4
    return checks


def _rises_and_levels(curves: list[list[float]]) -> bool:
    """The seeds' mean curve ends higher than it starts and its last fifth is nearly flat."""
    from stratagem.plots import curve_band

    mean, _, _ = curve_band(curves)
    n = len(mean)
    if n < 5:
        return False
    k = max(1, n // 5)
    first, last = mean[:k].mean(), mean[-k:].mean()
    rise = last - first
    # levelled off: the last fifth gains less than a quarter of the whole rise over the
    # fifth before it
    late = mean[-k:].mean() - mean[-2 * k:-k].mean()
    return bool(rise > 0 and late < 0.25 * rise)


def reproduce(config: ReproduceConfig, run_dir: Path, progress: bool = True,
              quick: bool = False, backend=None) -> ReproduceResult:
    """Run the experiments into ``run_dir`` (resumes whatever is already there).

    ``backend`` (e.g. ``stratagem.engine.backends.RayBackend()``) runs every
    simulation there; the numbers are those of local threads.
    """
    from stratagem import plots

    t0 = time.perf_counter()
    run_dir = Path(run_dir)
    stationary, known_domain, training_domains, unseen_domains, weights = _domains(config)
    known, training, unseen = weights
    np.savez(run_dir / "switching_weights.npz", known=known, training=np.array(training),
             unseen=np.array(unseen))

    # 1. stratagems
    stratagems, fig3 = {}, {}
    for j, e in enumerate(TACTIC_NAMES):
        name = f"C{j + 1}"

        def fn(seed, d, resume, label, e=e):
            cfg = replace(config.stratagem, seed=seed)
            return train(stationary[e], cfg, run_dir=d, resume=resume, progress=progress,
                         label=label, backend=backend)

        stratagems[name], fig3[f"{name} vs {e}"] = _train_seeds(
            f"{name} vs {e}", run_dir / "stratagems" / name, config, fn, progress)
    ordered = [stratagems[f"C{j + 1}"] for j in range(4)]

    # 2. fusion
    fused, fig4 = {}, {}
    for key, label, domains in (("known", "C(w)", [known_domain]),
                                ("sampled", "C(w-hat)", training_domains)):
        def fn(seed, d, resume, lab, domains=domains):
            cfg = replace(config.fusion, seed=seed)
            return fuse(ordered, domains, cfg, names=list(stratagems), run_dir=d, resume=resume,
                        progress=progress, label=lab, switch_prior=config.switch_prior,
                        backend=backend)

        fused[label], fig4[f"{label} ({key} u)"] = _train_seeds(
            label, run_dir / "fusion" / key, config, fn, progress)

    # 3. tables
    opponents = {**{f"{e}": stationary[e] for e in TACTIC_NAMES}, "E(u)": known_domain}
    table2 = evaluate_matrix({**stratagems, "C(w)": fused["C(w)"]}, opponents,
                             config.eval_episodes, seed=config.seed, backend=backend)
    table3 = evaluate_matrix({"C(w)": fused["C(w)"], "C(w-hat)": fused["C(w-hat)"]},
                             {f"E(u{i + 1})": d for i, d in enumerate(unseen_domains)},
                             config.eval_episodes, seed=config.seed, backend=backend)
    train3 = evaluate_matrix({"C(w-hat)": fused["C(w-hat)"]},
                             {f"E(u{i + 1})": d for i, d in enumerate(training_domains)},
                             config.eval_episodes, seed=config.seed, backend=backend)
    for stem, m in (("table2", table2), ("table3", table3), ("table3_training", train3)):
        atomic_write_text(run_dir / f"{stem}.md", m.to_markdown())
        atomic_write_text(run_dir / f"{stem}.csv", m.to_csv())

    # 4. figures
    figures(run_dir)
    plots.heatmap(table2.rows, table2.cols, table2.mean, table2.stderr,
                  run_dir / "table2_heatmap.png", title="Table 2")
    plots.heatmap(table3.rows, table3.cols, table3.mean, table3.stderr,
                  run_dir / "table3_heatmap.png", title="Table 3")
    replay = _replay(fused["C(w-hat)"], known_domain, run_dir, config)

    # 5. Theorem 1 terms on rescaled returns
    lo, hi = known_domain.reward_range
    m = config.n_training_weights
    train_mean = float(train3.mean[0].mean())
    unseen_mean = float(table3.mean[1].mean())
    gap = bounds.rescale(train_mean, lo, hi) - bounds.rescale(unseen_mean, lo, hi)
    theory = {
        "m": m, "delta": config.delta, "return_range": [lo, hi],
        "lemma3_gap": bounds.lemma3_gap(m, config.delta),
        "theorem1_gap_eps0": bounds.theorem1_gap(0.0, m, config.delta),
        "theorem1_gap_eps1": bounds.theorem1_gap(1.0, m, config.delta),
        "h_inter_controller_weights": bounds.inter_controller_weights(
            config.team_size, 4, config.stratagem.n_nodes),
        "m_for_gap_0.1_eps0": bounds.min_weights_for_gap(0.1, 0.0, config.delta),
        "measured_training_mean": train_mean, "measured_unseen_mean": unseen_mean,
        "measured_gap_rescaled": gap,
    }

    checks = _shape_checks(table2, table3)
    checks["Figure 3: every stratagem's curve rises and levels off"] = all(
        _rises_and_levels(c) for c in fig3.values())
    checks["Figure 4: both fusion curves rise and level off"] = all(
        _rises_and_levels(c) for c in fig4.values())
    checks["Theorem 1: measured gap (rescaled) within the eps = 0 bound"] = (
        gap <= theory["theorem1_gap_eps0"])
    seconds = time.perf_counter() - t0
    report = _write_report(run_dir, config, table2, table3, theory, checks, replay, seconds, quick)
    atomic_write_text(run_dir / "result.json", json.dumps(
        {"checks": checks, "theory": theory, "seconds": seconds, "report": str(report)}, indent=1))
    return ReproduceResult(run_dir, report, checks, seconds)


def _replay(controller: Controller, domain, run_dir: Path, config: ReproduceConfig) -> dict:
    """Trace C(w-hat) against E(u): stratagem per robot and opponent tactic per step."""
    from stratagem.domains.ctf import decode_snapshot
    from stratagem.engine import trace
    from stratagem.plots import stratagem_timeline

    # show, among the first 50 episodes, one where the opponents switch and our
    # robots switch stratagem (else one of the two), the longest such: that is
    # where detecting a switch shows
    chosen, score = None, None
    for episode in range(50):
        tr = trace(domain, controller, seed=config.seed, episode=episode)
        tactic = np.array([decode_snapshot(domain, row).team_tactic for row in tr.snapshots[:-1]])
        ours = stratagem_of(controller, tr.nodes)
        switches = int((tactic[1:] != tactic[:-1]).sum() + (ours[1:] != ours[:-1]).sum())
        theirs = int((tactic[1:] != tactic[:-1]).sum())
        key = (min(theirs, 1) + min(switches - theirs, 1), len(tr.rewards))
        if score is None or key > score:
            chosen, score = (tr, tactic, episode), key
    tr, tactic, episode = chosen
    owner = stratagem_of(controller, tr.nodes)
    path = stratagem_timeline(
        owner, tactic, run_dir / "replay_stratagems.png", list(controller.stratagem_names),
        list(TACTIC_NAMES), list(domain.agent_names),
        [f"red{i + 1}" for i in range(tactic.shape[1])],
        title=f"C(w-hat) against E(u), episode {episode}: return {tr.total:.0f}")
    gif = None
    try:
        from stratagem.domains.ctf.render import render_gif

        gif = render_gif(domain, tr, run_dir / "replay.gif")
    except Exception:  # noqa: BLE001 - the GIF is a bonus; the timeline is the result
        gif = None
    return {"episode": episode, "timeline": Path(path).name,
            "gif": Path(gif).name if gif else None, "return": tr.total}


def _write_report(run_dir, config, table2, table3, theory, checks, replay, seconds, quick):
    held = sum(checks.values())
    kind = ("Quick run (--quick): small budgets, the shapes are not expected to hold."
            if quick else "Full run.")
    lines = [
        "# Reproduction of Hoang et al., ICRA 2018, on stratagem's capture the flag",
        "",
        f"{kind} {config.team_size}v{config.team_size}, horizon {config.horizon}, {config.seeds} seeds, "
        f"{config.eval_episodes} episodes per cell, {seconds:.0f} s.",
        "",
        "## Which of the paper's result shapes held in this run",
        "",
        *[f"- [{'x' if ok else ' '}] {name}" for name, ok in checks.items()],
        "",
        f"{held} of {len(checks)} held.",
        "",
        "## Table 2: stratagems and C(w) against the basic tactics and E(u)",
        "",
        "Mean return ± standard error; bold: best in the column.",
        "",
        table2.to_markdown(),
        "![Table 2 heatmap](table2_heatmap.png)",
        "",
        "## Table 3: good-for-one C(w) against good-for-all C(w-hat) on unseen switching weights",
        "",
        table3.to_markdown(),
        "Paired difference C(w-hat) - C(w), episode by episode (both rows see the same "
        "episodes' random streams):",
        "",
        "| | " + " | ".join(table3.cols) + " |",
        "|---|" + "---|" * len(table3.cols),
        "| difference | " + " | ".join(
            f"{m:+.2f} ± {e:.2f}" for m, e in zip(*table3.paired_difference(1, 0), strict=True))
        + " |",
        "",
        "![Table 3 heatmap](table3_heatmap.png)",
        "",
        "## Figure 3: learning curves of the stratagems",
        "",
        "Elite mean return per G-DICE iteration; band: 95% confidence over seeds.",
        "",
        "![Figure 3](fig3_stratagems.png)",
        "",
        "## Figure 4: learning curves of fusion",
        "",
        "![Figure 4](fig4_fusion.png)",
        "",
        "## Theorem 1 and Lemma 3 (returns rescaled to [0, 1])",
        "",
        f"m = {theory['m']} training switching weights, delta = {theory['delta']}, "
        f"returns rescaled from [{theory['return_range'][0]:.0f}, {theory['return_range'][1]:.0f}].",
        "",
        "| term | value |",
        "|---|---|",
        f"| Lemma 3: sqrt(log(1/delta) / 2m) | {theory['lemma3_gap']:.4f} |",
        f"| Theorem 1 gap, eps = 0 | {theory['theorem1_gap_eps0']:.4f} |",
        f"| Theorem 1 gap, eps = 1 | {theory['theorem1_gap_eps1']:.4f} |",
        f"| h = n r (r - 1) k^2 inter-controller weights | {theory['h_inter_controller_weights']} |",
        f"| C(w-hat) mean on its training u(1..m) | {theory['measured_training_mean']:.2f} |",
        f"| C(w-hat) mean on the unseen u | {theory['measured_unseen_mean']:.2f} |",
        f"| measured gap, rescaled (training - unseen) | {theory['measured_gap_rescaled']:.4f} |",
        f"| m needed for a Theorem 1 gap of 0.1 (eps = 0) | {theory['m_for_gap_0.1_eps0']} |",
        "",
        "eps bounds D_KL(q || p) of Assumption 1, which cannot be measured; the bound is shown "
        "for eps = 0 and 1. On [0, 1]-rescaled returns a gap above 1 says nothing: with the m "
        "used here the guarantee is vacuous, and the row above gives the m at which it starts "
        "to bite. The measured gap is what the bound is about.",
        "",
        "## Replay: which stratagem each robot is in, and the opponents' tactics",
        "",
        f"C(w-hat) against E(u), episode {replay['episode']} (return {replay['return']:.0f}). "
        "Solid: the stratagem whose node each of our robots is in; hatched: the team tactic "
        "each opponent plays (C_s is the response to E_s).",
        "",
        f"![stratagem timeline]({replay['timeline']})",
        "",
    ]
    if replay.get("gif"):
        lines += [f"![replay]({replay['gif']})", ""]
    lines += ["## Settings", "",
              "(`fusion.n_nodes` is unused: a fused controller has the stratagems' nodes.)", "",
              "```json", json.dumps(config.to_dict(), indent=1), "```", ""]
    path = run_dir / "report.md"
    atomic_write_text(path, "\n".join(lines))
    return path
