"""The paper's experiments on our capture-the-flag domain (Section VI-B/C).

``reproduce`` runs, in one run directory:

1. four stratagems C1..C4, each trained by G-DICE against team tactic E1..E4
   (Table 1), over ``seeds`` seeds (Figure 3: learning curves with a band);
   the best seed of each (by its fresh re-evaluation) is the stratagem; each seed
   through the ``train`` flow of ``stratagem train`` (a train run directory);
2. fusion into C(w) against one known E(u) (good-for-one, m = 1) and into
   C(w-hat) against u(1..m) drawn from pi(u) (good-for-all), over ``seeds``
   seeds (Figure 4), each seed through the ``fuse`` flow of ``stratagem fuse``
   (``stratagem.runs.fuse``: a fuse run directory per seed, fed the chosen
   stratagems' files, ``game.toml`` and ``switching_weights.npz``);
3. Table 2: C1..C4 and C(w) against E1..E4 and E(u); Table 3: C(w) and C(w-hat)
   (and the stratagems) against ``n_unseen_weights`` unseen u drawn from pi(u);
   ``eval_episodes`` episodes per cell, the same episodes for every controller of a
   column (common random numbers), so every claim is a paired difference;
4. the domain's fitness (DESIGN.md §7): a blind stratagem (trained against E1 with
   its observations removed, same budget) against C1; switch timing against E(u);
   the informed reference team (``stratagem.domains.ctf.measure``) against the best
   stratagem; every controller against E(u) without switching; detection delays;
   the share of the informed-minus-best gap that fusion recovers;
5. Theorem 1 / Lemma 3 terms for the m and delta used, on returns rescaled to
   [0, 1], and a Theorem 1 check that can fail;
6. a replay of C(w-hat) against E(u): which stratagem each of our robots is in
   over time, next to the tactic each opponent plays;
7. ``report.md`` with all of it beside the paper's Tables 2 and 3, and which of the
   paper's result shapes held, each as a test in the paper's direction with its
   estimate and 95% interval (``result.json``: ``checks``, ``check_stats``, ``fitness``).

Selection never sees the reported numbers: each training seed's controller is
re-scored on G-DICE's selection and final streams (``stratagem.training``), the
best seed by that value is kept, and every reported number uses the evaluation
stream (``stratagem.evaluation.EVAL_ITERATION``) of the master seed.

``reproduce_seeds`` runs several master seeds and writes a summary across them.

The settings (``ReproduceConfig``) live in ``stratagem.experiments.config``, the
measurements and checks in ``stratagem.experiments.fitness``, the report in
``stratagem.experiments.report``; their public names are importable from here too.

Every step writes into its own sub-directory and is skipped when already done,
so ``--resume`` continues an interrupted reproduction.
"""


from __future__ import annotations

import json
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from stratagem import bounds
from stratagem.adversary import SwitchingPrior
from stratagem.atomic import atomic_write_text
from stratagem.controller import Controller
from stratagem.controller_io import load_controller, save_controller
from stratagem.domains.ctf import make_domain
from stratagem.engine import simulate
from stratagem.engine.rng import Draw, Stream
from stratagem.evaluation import Matrix, evaluate_matrix
from stratagem.experiments.config import ReproduceConfig
from stratagem.experiments.fitness import (
    TACTIC_NAMES,
    Z95,
    check_stat,
    fitness,
    fitness_holds,
    paired,
    rises_and_levels,
    shape_checks,
    theorem1_check,
)
from stratagem.experiments.report import (
    PAPER_TABLE2,
    PAPER_TABLE3,
    detection_figure,
    to_plain,
    write_report,
)
from stratagem.fusion import fuse, stratagem_of
from stratagem.training import TrainResult, train

__all__ = [
    "PAPER_TABLE2", "PAPER_TABLE3", "TACTIC_NAMES", "Z95", "ReproduceConfig", "ReproduceResult",
    "curves", "figures", "fitness", "fitness_holds", "paired", "reproduce", "reproduce_seeds",
    "shape_checks", "theorem1_check",
]



# the fitness numbers the --seeds summary lists per master seed (each difference with its s.e.)
SUMMARY_KEYS = (
    "median_game_steps", "fastest_capture_steps", "own_tactic_switch_before_end_fraction",
    "learned_answers_minus_start_only", "learned_answers_minus_start_only_se",
    "blind_gap", "blind_gap_se", "diagonal_min", "diagonal_min_se",
    "detection_minus_placebo", "detection_minus_placebo_se",
    "cw_minus_no_switch", "cw_minus_no_switch_se",
    "fusion_learned_gap_recovered", "fusion_learned_gap_recovered_interval",
    "informed_minus_best_stratagem", "informed_minus_best_stratagem_se",
    "informed_minus_start_only", "informed_minus_start_only_se", "fusion_gap_recovered",
    "median_first_switch_step", "switch_before_end_fraction", "median_episode_steps",
)


@dataclass
class ReproduceResult:
    """Where the report is, and the checks of the paper's result shapes."""

    run_dir: Path
    report: Path
    checks: dict[str, bool]
    seconds: float
    check_stats: dict[str, dict] = field(default_factory=dict)  # estimate, interval per check
    fitness: dict = field(default_factory=dict)  # the domain's fitness measurements


def _u_weights(config: ReproduceConfig) -> tuple[np.ndarray, list[np.ndarray], list[np.ndarray]]:
    prior = SwitchingPrior(config.team_size, len(TACTIC_NAMES), config.concentration, config.stay)
    rng = np.random.default_rng([config.seed, Draw.SWITCHING_WEIGHTS])
    known = prior.draw(rng)
    training = prior.draw_many(config.n_training_weights, rng)
    unseen = prior.draw_many(config.n_unseen_weights,
                             np.random.default_rng([config.seed, Draw.UNSEEN_WEIGHTS]))
    return known, training, unseen


def _domains(config: ReproduceConfig):
    ctf = config.ctf()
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


def _train_seeds(label: str, root: Path, config: ReproduceConfig, fn, progress: bool,
                 domains: list, backend=None):
    """Run ``fn(seed, run_dir, resume)`` for every seed; returns the best controller and curves.

    The best is chosen on common episodes of the validation stream (``Stream.VALIDATE``,
    ``select_episodes`` split over ``domains``): every seed's controller meets the same
    episodes, which neither training nor the reported numbers use. (Each run's own
    ``value`` is a mean over its own fresh episodes, unpaired across seeds: fusion seeds
    that differ by 15 points were picked by noise.) ``selection.json`` keeps the values.
    """
    controllers, curves = [], []
    for s in range(config.seeds):
        d = root / f"seed{s}"
        if not _done(d):
            resume = (d / "state.json").exists()
            d.mkdir(parents=True, exist_ok=True)
            result = fn(config.seed * 1000 + s, d, resume, f"{label} seed {s}")
            if result is not None:  # a flow writes its own controller and result
                _finish(d, result)
        curves.append(_history(d))
        controllers.append(load_controller(d / "controller.json"))
    per = max(2, config.select_episodes // len(domains))
    values = [float(np.mean([
        simulate(dom, c, per, seed=config.seed, iteration=int(Stream.VALIDATE), crn=True,
                 backend=backend).returns[0].mean() for dom in domains]))
        for c in controllers]
    best = int(np.argmax(values))
    atomic_write_text(root / "selection.json", json.dumps(
        {"episodes_per_domain": per, "domains": len(domains), "values": values,
         "chosen": f"seed{best}"}))
    return controllers[best], curves


def _chosen(root: Path) -> str:
    """The controller file of the training seed ``_train_seeds`` chose under ``root``."""
    chosen = json.loads((root / "selection.json").read_text())["chosen"]
    return str((root / chosen / "controller.json").resolve())


def _game_file(config: ReproduceConfig, run_dir: Path) -> str:
    """``game.toml``: the game played (``[ctf]``, with the horizon), for the fuse flow."""
    import tomli_w

    from stratagem.domains.ctf.configfile import DomainSpec

    path = run_dir / "game.toml"
    spec = DomainSpec(replace(config.ctf(), horizon=config.horizon))
    atomic_write_text(path, tomli_w.dumps(spec.to_doc()))
    return str(path.resolve())


def _fresh(d: Path, resume: bool) -> None:
    """A seed directory with nothing to resume from starts again (reproduce's own)."""
    import shutil

    if not resume and d.exists():
        shutil.rmtree(d)


def _train_flow(config: ReproduceConfig, d: Path, opponent: str, seed: int, game: str,
                resume: bool, progress: bool, backend, blind: bool = False) -> None:
    """One stratagem seed through the ``train`` flow (``stratagem.runs.train``) into ``d``:
    G-DICE with ``seed`` and the polish of ``config``, no comparison with baselines."""
    import numba

    from stratagem.runs.specs import TrainSpec
    from stratagem.runs.train import train as train_flow

    _fresh(d, resume)
    spec = TrainSpec(opponent=None if resume else opponent, config=None if resume else game,
                     compare=False, blind=blind, gdice=replace(config.stratagem, seed=seed),
                     polish_config=config.polish, threads=numba.get_num_threads(),
                     backend=getattr(backend, "name", None),
                     out=None if resume else str(d), resume=str(d) if resume else None)
    train_flow(spec, progress=progress, backend=backend)


def _fuse_flow(config: ReproduceConfig, d: Path, key: str, label: str, seed: int,
               files: list[str], game: str, run_dir: Path, resume: bool, progress: bool,
               backend) -> None:
    """One fusion seed through the ``fuse`` flow (``stratagem.runs.fuse``) into ``d``: the
    stratagems' files, the game file and the switching weights of switching_weights.npz
    (``known`` or ``training``), fusion's G-DICE with ``seed``, no comparison; a seed
    directory interrupted before its first checkpoint starts again."""
    import numba

    from stratagem.runs.fuse import fuse as fuse_flow
    from stratagem.runs.specs import FuseSpec

    _fresh(d, resume)
    weights = f"{(run_dir / 'switching_weights.npz').resolve()}:" + (
        "known" if key == "known" else "training")
    spec = FuseSpec(stratagems=None if resume else files, opponent_switching=key,
                    weights=None if resume else weights, config=None if resume else game,
                    names=None if resume else [f"C{j + 1}" for j in range(len(files))],
                    name=label, compare=False, switch_prior=config.switch_prior,
                    gdice=replace(config.fusion, seed=seed), threads=numba.get_num_threads(),
                    backend=getattr(backend, "name", None),
                    out=None if resume else str(d), resume=str(d) if resume else None)
    fuse_flow(spec, progress=progress, backend=backend)


def _figure_groups(run_dir: Path) -> tuple[dict[str, list[Path]], dict[str, list[Path]]]:
    """Figure 3's and Figure 4's curve labels and the seed directories drawn for each."""
    def seeds(folder: Path) -> list[Path]:
        return [d for d in sorted(folder.glob("seed*")) if (d / "metrics.jsonl").exists()]

    fig3 = {f"C{j + 1} vs {e}": seeds(run_dir / "stratagems" / f"C{j + 1}")
            for j, e in enumerate(TACTIC_NAMES)}
    fig4 = {f"{label} ({key} u)": seeds(run_dir / "fusion" / key)
            for key, label in (("known", "C(w)"), ("sampled", "C(w-hat)"))}
    return ({k: v for k, v in fig3.items() if v}, {k: v for k, v in fig4.items() if v})


def curves(run_dir: Path) -> tuple[dict[str, list[list[float]]], dict[str, list[list[float]]]]:
    """Figure 3's and Figure 4's curves (label -> seeds -> elite mean per iteration), from files."""
    fig3, fig4 = _figure_groups(Path(run_dir))
    return ({k: [_history(d) for d in ds] for k, ds in fig3.items()},
            {k: [_history(d) for d in ds] for k, ds in fig4.items()})


def curve_events(run_dir: Path) -> tuple[dict[str, list[tuple[int, str]]],
                                         dict[str, list[tuple[int, str]]]]:
    """Figure 3's and Figure 4's events (label -> (iteration, kind) over its seeds)."""
    from stratagem.plots import metric_events, read_metrics

    fig3, fig4 = _figure_groups(Path(run_dir))
    return tuple({k: [e for d in ds for e in metric_events(read_metrics(d / "metrics.jsonl"))]
                  for k, ds in group.items()} for group in (fig3, fig4))


def figures(run_dir: Path, out: Path | None = None) -> list[Path]:
    """Draw Figures 3 and 4 of a reproduction from its sub-runs' metrics into ``out``."""
    from stratagem import plots

    out = Path(run_dir) if out is None else Path(out)
    fig3, fig4 = curves(run_dir)
    events3, events4 = curve_events(run_dir)
    written = []
    if fig3:
        written.append(plots.learning_curves(
            fig3, out / "fig3_stratagems.png", panels=True,
            title="Figure 3: stratagems, elite mean per G-DICE iteration",
            ylabel="elite mean return", events=events3))
    if fig4:
        written.append(plots.learning_curves(
            fig4, out / "fig4_fusion.png",
            title="Figure 4: fusion, elite mean per G-DICE iteration", ylabel="elite mean return",
            events=events4))
    return written


def _train_blind(config: ReproduceConfig, run_dir: Path, progress: bool, backend):
    """C1's blind twin: trained against E1 with every observation 0, the same budget; its
    next-node table then ignores the observation (column 0 copied to all)."""
    ctf = config.ctf()
    blind_e1 = make_domain(ctf, "E1", horizon=config.horizon, blind=True)
    game = _game_file(config, run_dir)

    def fn(seed, d, resume, label):
        if resume and not (d / "config.toml").exists():  # a seed begun before it ran as a flow
            cfg = replace(config.stratagem, seed=seed)
            return train(blind_e1, cfg, run_dir=d, resume=resume, progress=progress,
                         label=label, backend=backend, polish=config.polish)
        return _train_flow(config, d, "E1", seed, game, resume, progress, backend, blind=True)

    c, curves = _train_seeds("C1 blind vs E1", run_dir / "stratagems" / "C1-blind", config, fn,
                             progress, [blind_e1], backend)
    from stratagem.runs.train import tied

    return tied(c), curves  # (a seed trained before the flow saved its tables untied)


def reproduce(config: ReproduceConfig, run_dir: Path, progress: bool = True,
              quick: bool = False, backend=None) -> ReproduceResult:
    """Run the experiments into ``run_dir`` (resumes whatever is already there).

    ``backend`` (e.g. ``stratagem.engine.backends.RayBackend()``) runs every
    simulation there; the numbers are those of local threads.
    """
    from stratagem import plots

    t0 = time.perf_counter()
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    stationary, known_domain, training_domains, unseen_domains, weights = _domains(config)
    known, training, unseen = weights
    np.savez(run_dir / "switching_weights.npz", known=known, training=np.array(training),
             unseen=np.array(unseen))

    # 1. stratagems (and C1's blind twin, the fitness control): what `stratagem train`
    # does, one run directory per seed
    stratagems, fig3 = {}, {}
    game = _game_file(config, run_dir)
    for j, e in enumerate(TACTIC_NAMES):
        name = f"C{j + 1}"

        def fn(seed, d, resume, label, e=e):
            if resume and not (d / "config.toml").exists():  # begun before it ran as a flow
                cfg = replace(config.stratagem, seed=seed)
                return train(stationary[e], cfg, run_dir=d, resume=resume, progress=progress,
                             label=label, backend=backend, polish=config.polish)
            return _train_flow(config, d, e, seed, game, resume, progress, backend)

        stratagems[name], fig3[f"{name} vs {e}"] = _train_seeds(
            f"{name} vs {e}", run_dir / "stratagems" / name, config, fn, progress,
            [stationary[e]], backend)
    ordered = [stratagems[f"C{j + 1}"] for j in range(4)]
    blind = _train_blind(config, run_dir, progress, backend)[0] if config.blind_control else None

    # 2. fusion: what `stratagem fuse` does, one run directory per seed
    fused, fig4 = {}, {}
    files = [_chosen(run_dir / "stratagems" / f"C{j + 1}") for j in range(4)]
    for key, label, domains in (("known", "C(w)", [known_domain]),
                                ("sampled", "C(w-hat)", training_domains)):
        def fn(seed, d, resume, lab, key=key, label=label, domains=domains):
            if not (d / "config.toml").exists() and resume:  # a seed begun before fusion ran
                cfg = replace(config.fusion, seed=seed)  # as a flow: it resumes as it began
                return fuse(ordered, domains, cfg, names=list(stratagems), run_dir=d,
                            resume=resume, progress=progress, label=lab,
                            switch_prior=config.switch_prior, backend=backend)
            return _fuse_flow(config, d, key, label, seed, files, game, run_dir, resume,
                              progress, backend)

        fused[label], fig4[f"{label} ({key} u)"] = _train_seeds(
            label, run_dir / "fusion" / key, config, fn, progress, domains, backend)

    # 3. tables (paired: every cell of a column sees the same episodes)
    opponents = {**{f"{e}": stationary[e] for e in TACTIC_NAMES}, "E(u)": known_domain}
    table2 = evaluate_matrix({**stratagems, "C(w)": fused["C(w)"]}, opponents,
                             config.eval_episodes, seed=config.seed, backend=backend)
    table3 = evaluate_matrix({"C(w)": fused["C(w)"], "C(w-hat)": fused["C(w-hat)"],
                              **stratagems},
                             {f"E(u{i + 1})": d for i, d in enumerate(unseen_domains)},
                             config.eval_episodes, seed=config.seed, backend=backend)
    train3 = evaluate_matrix({"C(w-hat)": fused["C(w-hat)"]},
                             {f"E(u{i + 1})": d for i, d in enumerate(training_domains)},
                             max(1, config.eval_episodes // 5), seed=config.seed,
                             backend=backend)
    table3_paper = Matrix(table3.rows[:2], table3.cols, table3.mean[:2], table3.stderr[:2],
                          table3.episodes, table3.returns[:2])  # the paper's two rows
    for stem, m in (("table2", table2), ("table3", table3_paper), ("table3_all", table3),
                    ("table3_training", train3)):
        atomic_write_text(run_dir / f"{stem}.md", m.to_markdown())
        atomic_write_text(run_dir / f"{stem}.csv", m.to_csv())

    # 4. fitness of the domain, the informed reference, detection
    fit, delays = fitness(config, stationary, known_domain, stratagems, fused, blind, table2,
                          backend)

    # 5. figures
    figures(run_dir)
    plots.heatmap(table2.rows, table2.cols, table2.mean, table2.stderr,
                  run_dir / "table2_heatmap.png", title="Table 2")
    plots.heatmap(table3_paper.rows, table3_paper.cols, table3_paper.mean, table3_paper.stderr,
                  run_dir / "table3_heatmap.png", title="Table 3")
    detection_figure(delays, run_dir / "detection.png")
    replay = _replay(fused["C(w-hat)"], known_domain, run_dir, config)

    # 6. Theorem 1 terms on rescaled returns, and a check that can fail
    lo, hi = known_domain.reward_range
    m = config.n_training_weights
    train_mean = float(train3.mean[0].mean())
    hat_row, w_row = 1, 0
    unseen_mean = float(table3.mean[hat_row].mean())
    gap = bounds.rescale(train_mean, lo, hi) - bounds.rescale(unseen_mean, lo, hi)
    per_u_hat = table3.returns[hat_row].mean(axis=0)  # (episodes,) mean over the unseen u
    hat_stat = paired(per_u_hat, np.zeros_like(per_u_hat))
    hat_rescaled = {k: v for k, v in hat_stat.items()}
    hat_rescaled["interval"] = [bounds.rescale(v, lo, hi) for v in hat_stat["interval"]]
    others = {name: float(table3.mean[i].mean()) for i, name in enumerate(table3.rows)
              if i != hat_row}
    best_other = max(others, key=others.get)
    t1_gap = bounds.theorem1_gap(0.0, m, config.delta)
    theory = {
        "m": m, "delta": config.delta, "return_range": [lo, hi],
        "lemma3_gap": bounds.lemma3_gap(m, config.delta),
        "theorem1_gap_eps0": t1_gap,
        "theorem1_gap_eps1": bounds.theorem1_gap(1.0, m, config.delta),
        "h_inter_controller_weights": bounds.inter_controller_weights(
            config.team_size, 4, config.stratagem.n_nodes),
        "m_for_gap_0.1_eps0": bounds.min_weights_for_gap(0.1, 0.0, config.delta),
        "measured_training_mean": train_mean, "measured_unseen_mean": unseen_mean,
        "measured_gap_rescaled": gap,
        "unseen_best_other": best_other, "unseen_best_other_mean": others[best_other],
        "unseen_hat_low_rescaled": hat_rescaled["interval"][0],
    }

    check_stats = shape_checks(table2, table3, hat_row, w_row)
    check_stats["Figure 3: every stratagem's curve rises and levels off"] = check_stat(
        all(rises_and_levels(c) for c in fig3.values()), float("nan"))
    check_stats["Figure 4: both fusion curves rise and level off"] = check_stat(
        all(rises_and_levels(c) for c in fig4.values()), float("nan"))
    best_rescaled = bounds.rescale(others[best_other], lo, hi)
    check_stats["Theorem 1: C(w-hat) on unseen u is within the eps = 0 bound of every "
                "controller we have"] = check_stat(
        theorem1_check(hat_rescaled, best_rescaled, t1_gap),
        {"estimate": bounds.rescale(unseen_mean, lo, hi) - best_rescaled, "se": None,
         "interval": [hat_rescaled["interval"][0] - best_rescaled, None]},
        bound=-t1_gap, versus=best_other)
    checks = {name: bool(v["held"]) for name, v in check_stats.items()}
    seconds = time.perf_counter() - t0
    report = write_report(run_dir, config, table2, table3, theory, check_stats, replay, seconds,
                          quick, fit)
    atomic_write_text(run_dir / "result.json", json.dumps(
        to_plain({"checks": checks, "check_stats": check_stats, "fitness": fit, "theory": theory,
                  "seconds": seconds, "seed": config.seed, "report": str(report)}), indent=1))
    return ReproduceResult(run_dir, report, checks, seconds, check_stats, fit)


def reproduce_seeds(config: ReproduceConfig, run_dir: Path, n_seeds: int, progress: bool = True,
                    quick: bool = False, backend=None) -> dict:
    """``reproduce`` for master seeds config.seed .. config.seed + n_seeds - 1 (one
    sub-directory each, ``seed{S}``) and a summary across them (``summary.json``, ``.md``):
    per check how many seeds held it, per fitness number its value in every seed."""
    if n_seeds < 1:
        raise ValueError(f"n_seeds must be at least 1, got {n_seeds}")
    run_dir = Path(run_dir)
    results = []
    for i in range(n_seeds):
        s = config.seed + i
        results.append(reproduce(replace(config, seed=s), run_dir / f"seed{s}", progress, quick,
                                 backend))
    names = list(results[0].checks)
    summary = {
        "seeds": [config.seed + i for i in range(n_seeds)],
        "checks_held": {n: int(sum(r.checks.get(n, False) for r in results)) for n in names},
        "check_estimates": {n: [r.check_stats[n].get("estimate") for r in results]
                            for n in names},
        "fitness": {k: [r.fitness.get(k) for r in results]
                    for k in SUMMARY_KEYS},
        "fit": [r.fitness.get("fit") for r in results],
        "fit_held": {n: int(sum(bool((r.fitness.get("fit") or {}).get(n)) for r in results))
                     for n in (results[0].fitness.get("fit") or {})},
        "seconds": [r.seconds for r in results],
    }
    atomic_write_text(run_dir / "summary.json", json.dumps(to_plain(summary), indent=1))
    lines = [f"# Reproduction over {n_seeds} master seeds", "",
             "| check | seeds where it held |", "|---|---|"]
    lines += [f"| {n} | {k} of {n_seeds} |" for n, k in summary["checks_held"].items()]
    lines += [f"| fitness: {n} | {k} of {n_seeds} |" for n, k in summary["fit_held"].items()]
    lines += ["", "| fitness | " + " | ".join(f"seed {s}" for s in summary["seeds"]) + " |",
              "|---|" + "---|" * n_seeds]
    for k, vals in summary["fitness"].items():
        lines.append(f"| {k} | " + " | ".join(_cell(v) for v in vals) + " |")
    atomic_write_text(run_dir / "summary.md", "\n".join(lines) + "\n")
    return summary


def _cell(v) -> str:
    """One summary cell: a number, an interval ``[lo, hi]`` or '-'."""
    if v is None:
        return "-"
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_cell(x) for x in v) + "]"
    return f"{v:.3g}"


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
