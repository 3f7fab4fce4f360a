"""The paper's experiments on our capture-the-flag domain (Section VI-B/C).

``reproduce`` runs, in one run directory:

1. four stratagems C1..C4, each trained by G-DICE against team tactic E1..E4
   (Table 1), over ``seeds`` seeds (Figure 3: learning curves with a band);
   the best seed of each (by its fresh re-evaluation) is the stratagem;
2. fusion into C(w) against one known E(u) (good-for-one, m = 1) and into
   C(w-hat) against u(1..m) drawn from pi(u) (good-for-all), over ``seeds``
   seeds (Figure 4);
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

Every step writes into its own sub-directory and is skipped when already done,
so ``--resume`` continues an interrupted reproduction.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from stratagem import bounds
from stratagem.adversary import SwitchingPrior
from stratagem.atomic import atomic_write_text
from stratagem.controller import Controller
from stratagem.controller_io import load_controller, save_controller
from stratagem.domains.ctf import CTFConfig, make_domain, with_switching
from stratagem.engine.rng import Draw
from stratagem.evaluation import EVAL_ITERATION, Matrix, evaluate_matrix
from stratagem.fusion import fuse, stratagem_of
from stratagem.gdice import GDiceConfig
from stratagem.training import TrainResult, train

TACTIC_NAMES = ("E1", "E2", "E3", "E4")


@dataclass(frozen=True)
class ReproduceConfig:
    """Settings of the paper's experiments (defaults: the full run, < 10 min on 2 free cores)."""

    team_size: int = 3  # robots per team (3v3 as in the paper)
    horizon: int = 100  # primitive steps per episode
    seeds: int = 3  # G-DICE training seeds per learning curve (Figures 3-4), best one kept
    stratagem: GDiceConfig = field(default_factory=lambda: GDiceConfig(
        n_nodes=4, iterations=60, n_samples=60, n_elites=6, alpha=0.2, n_episodes=60,
        final_episodes=500))  # G-DICE for each stratagem
    fusion: GDiceConfig = field(default_factory=lambda: GDiceConfig(
        iterations=70, n_samples=100, n_elites=10, alpha=0.2, n_episodes=160,
        final_episodes=500))  # G-DICE for fusion (n_nodes is set by the stratagems)
    switch_prior: float = 0.1  # prior mass on inter-controller transitions
    n_training_weights: int = 32  # m: u(1..m) drawn from pi(u) for C(w-hat) (Theorem 1's
    # eps = 0 gap is below 1 from m = 23 on, so its check can fail)
    n_unseen_weights: int = 20  # unseen u for Table 3 (the report shows the first six as
    # the paper's table, the claim uses them all)
    concentration: float = 1.0  # pi(u): Dirichlet concentration on every tactic
    stay: float = 8.0  # pi(u): extra concentration on keeping the current tactic
    eval_episodes: int = 5000  # episodes per table cell and per fitness measurement
    delta: float = 0.1  # failure probability of Theorem 1
    seed: int = 0  # master seed: switching weights, G-DICE seeds, evaluation
    blind_control: bool = True  # train the blind stratagem of the fitness check

    @classmethod
    def quick(cls) -> ReproduceConfig:
        """A small version that shows the pipeline end to end in under 2 minutes."""
        return cls(
            seeds=2,
            stratagem=GDiceConfig(n_nodes=3, iterations=12, n_samples=30, n_elites=4, alpha=0.3,
                                  n_episodes=30, final_episodes=200),
            fusion=GDiceConfig(iterations=10, n_samples=30, n_elites=4, alpha=0.3,
                               n_episodes=40, final_episodes=200),
            n_training_weights=4, n_unseen_weights=6, eval_episodes=1000,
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


Z95 = 1.959964  # two-sided 95% normal quantile

# the paper's Tables 2 and 3 (its game, not ours: side by side for shape)
PAPER_TABLE2 = {
    "C1": [(481.235, 0.119), (405.737, 0.933), (184.081, 1.453), (126.665, 1.277),
           (329.598, 1.137)],
    "C2": [(450.004, 1.217), (439.339, 0.699), (191.609, 1.279), (97.129, 1.392),
           (295.037, 1.302)],
    "C3": [(296.436, 2.616), (139.034, 1.573), (374.477, 1.049), (190.408, 1.285),
           (263.993, 1.343)],
    "C4": [(323.481, 2.463), (218.717, 1.432), (352.924, 0.924), (375.485, 0.893),
           (309.696, 1.229)],
    "C(w)": [(469.007, 0.774), (399.731, 0.949), (332.819, 1.006), (301.353, 1.095),
             (386.831, 0.992)],
}
PAPER_TABLE3 = {
    "C(w)": [(383.836, 1.006), (385.482, 0.892), (388.875, 0.875), (388.361, 0.876),
             (389.545, 0.871), (389.824, 0.869)],
    "C(w-hat)": [(385.811, 1.013), (390.403, 0.882), (393.296, 0.865), (391.793, 0.870),
                 (394.021, 0.861), (391.698, 0.873)],
}


def paired(a: np.ndarray, b: np.ndarray) -> dict:
    """Mean of a - b episode by episode (common random numbers), its s.e. and 95% interval."""
    d = np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64)
    se = float(d.std(ddof=1) / np.sqrt(d.size)) if d.size > 1 else 0.0
    m = float(d.mean())
    return {"estimate": m, "se": se, "interval": [m - Z95 * se, m + Z95 * se], "n": int(d.size)}


def _stat(held: bool, est: dict | float, **extra) -> dict:
    if isinstance(est, dict):
        return {"held": bool(held), **est, **extra}
    return {"held": bool(held), "estimate": float(est), "se": None, "interval": None, **extra}


def theorem1_check(unseen_hat: dict, unseen_best: float, gap: float) -> bool:
    """Theorem 1 in returns: V(C(w-hat)) >= V(w*) - gap >= V(X) - gap for every fused
    controller X we have (C(w), and each stratagem: a fused controller that never leaves
    it); all values rescaled to [0, 1], V(C(w-hat)) at the low end of its 95% interval.
    It fails when C(w-hat) falls short of a controller we have by more than the bound."""
    return bool(unseen_hat["interval"][0] >= unseen_best - gap)


def shape_checks(t2: Matrix, t3: Matrix, hat_row: int, w_row: int) -> dict[str, dict]:
    """The paper's result shapes as one-sided tests in the paper's direction (95%).

    Table 2: each C_j beats every other stratagem against E_j (lower end of the
    paired interval of C_j minus the runner-up above 0); each stratagem loses
    significantly against some tactic; C(w) beats the best stratagem against E(u).
    Table 3: C(w-hat) minus C(w), averaged over the unseen u (interval over u), above
    0; and more unseen u where it is positive than not (one-sided sign test, 5%).
    """
    out = {}
    col_u = len(TACTIC_NAMES)
    for j, e in enumerate(TACTIC_NAMES):
        others = [i for i in range(4) if i != j]
        runner = max(others, key=lambda i: t2.mean[i, j])
        st = paired(t2.returns[j, j], t2.returns[runner, j])
        out[f"Table 2: C{j + 1} beats every other stratagem against {e}"] = _stat(
            st["interval"][0] > 0, st, versus=f"C{runner + 1}")
    for i in range(4):
        best = None
        for j in range(4):
            for i2 in range(4):
                if i2 != i:
                    st = paired(t2.returns[i2, j], t2.returns[i, j])
                    if best is None or st["interval"][0] > best[0]["interval"][0]:
                        best = (st, f"C{i2 + 1} on {TACTIC_NAMES[j]}")
        out[f"Table 2: C{i + 1} loses significantly against some tactic"] = _stat(
            best[0]["interval"][0] > 0, best[0], versus=best[1])
    top = max(range(4), key=lambda i: t2.mean[i, col_u])
    st = paired(t2.returns[4, col_u], t2.returns[top, col_u])
    out["Table 2: C(w) beats the best stratagem against E(u)"] = _stat(
        st["interval"][0] > 0, st, versus=f"C{top + 1}")
    diffs = np.array([paired(t3.returns[hat_row, c], t3.returns[w_row, c])["estimate"]
                      for c in range(len(t3.cols))])
    n_u = diffs.size
    se = float(diffs.std(ddof=1) / np.sqrt(n_u)) if n_u > 1 else 0.0
    m = float(diffs.mean())
    out[f"Table 3: C(w-hat) beats C(w) on the mean over {n_u} unseen u"] = _stat(
        m - Z95 * se > 0, {"estimate": m, "se": se, "interval": [m - Z95 * se, m + Z95 * se],
                           "n": n_u})
    wins = int((diffs > 0).sum())
    p = float(sum(math.comb(n_u, k) for k in range(wins, n_u + 1)) / 2**n_u)
    out["Table 3: C(w-hat) beats C(w) on more unseen u than not (sign test)"] = _stat(
        p < 0.05, float(wins), p_value=p, n=n_u)
    return out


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


def _bootstrap_ratio(num: np.ndarray, den: np.ndarray, seed: int, n_boot: int = 2000):
    """95% percentile interval of mean(num) / mean(den), episodes resampled in pairs."""
    rng = np.random.default_rng([seed, Draw.BOOTSTRAP])
    n = num.size
    idx = rng.integers(0, n, size=(n_boot, n))
    ratio = num[idx].mean(axis=1) / np.where(np.abs(den[idx].mean(axis=1)) < 1e-12, np.nan,
                                             den[idx].mean(axis=1))
    ratio = ratio[np.isfinite(ratio)]
    if ratio.size == 0:
        return [float("nan"), float("nan")]
    return [float(np.quantile(ratio, 0.025)), float(np.quantile(ratio, 0.975))]


def _delay_summary(measured) -> dict:
    d = measured.detected_delays()
    later = d[d > 0]  # the robot was not in C_s' already when the opponent switched
    return {"median": float(np.median(d)) if d.size else None,
            "mean": float(d.mean()) if d.size else None,
            "median_when_not_already": float(np.median(later)) if later.size else None,
            "already_fraction": float((d == 0).mean()) if d.size else None,
            "detected": int(d.size), "censored_fraction": measured.censored_fraction()}


def fitness(config: ReproduceConfig, stationary, known_domain, stratagems, fused, blind,
            table2: Matrix, backend=None) -> tuple[dict, dict]:
    """The domain's fitness measurements (DESIGN.md §7) and the raw data of the figures.

    Every number is over ``eval_episodes`` episodes of the evaluation stream, paired
    with Table 2's (the same episodes: common random numbers)."""
    from stratagem.domains.ctf.measure import measure, measure_informed
    from stratagem.engine import simulate

    n, seed, it = config.eval_episodes, config.seed, EVAL_ITERATION
    col_u = len(TACTIC_NAMES)
    out: dict = {"episodes": n}
    # observation must matter: C1 against its blind twin, on E1
    if blind is not None:
        c1 = table2.returns[0, 0]
        b = simulate(stationary["E1"], blind, n, seed=seed, iteration=it, crn=True,
                     backend=backend).returns[0]
        st = paired(c1, b)
        out.update(blind_gap=st["estimate"], blind_gap_se=st["se"],
                   blind_gap_interval=st["interval"], blind_mean=float(b.mean()))
    # switches against E(u), played by C(w)
    m_w = measure(known_domain, fused["C(w)"], n, seed, it)
    if not np.allclose(m_w.returns, table2.returns[4, col_u]):
        raise RuntimeError("measure() and the engine disagree on C(w)'s E(u) episodes")
    switched = m_w.first_switch >= 0
    out.update(
        switch_before_end_fraction=float(switched.mean()),
        median_first_switch_step=float(np.median(m_w.first_switch[switched]))
        if switched.any() else None,
        median_episode_steps=float(np.median(m_w.lengths)),
        mean_switches_per_episode=float(m_w.n_switches.mean()))
    # the informed reference team against the best single stratagem
    ordered = [stratagems[f"C{j + 1}"] for j in range(4)]
    m_inf = measure_informed(known_domain, ordered, n, seed, it)
    best = max(range(4), key=lambda i: table2.mean[i, col_u])
    best_r = table2.returns[best, col_u]
    st = paired(m_inf.returns, best_r)
    out.update(informed_mean=float(m_inf.returns.mean()), best_stratagem=f"C{best + 1}",
               best_stratagem_mean=float(best_r.mean()),
               informed_minus_best_stratagem=st["estimate"],
               informed_minus_best_stratagem_se=st["se"],
               informed_minus_best_stratagem_interval=st["interval"])
    # fusion: the share of that gap C(w) recovers
    cw = table2.returns[4, col_u]
    gap = float(m_inf.returns.mean() - best_r.mean())
    out["fusion_gap_recovered"] = float((cw.mean() - best_r.mean()) / gap) if gap else None
    out["fusion_gap_recovered_interval"] = _bootstrap_ratio(cw - best_r, m_inf.returns - best_r,
                                                            seed)
    # no switching: the same starts, identity u
    no_switch = with_switching(known_domain, None, -1)
    control = {}
    teams = {**stratagems, **fused}
    for name, c in teams.items():
        r = simulate(no_switch, c, n, seed=seed, iteration=it, crn=True,
                     backend=backend).returns[0]
        e_u = simulate(known_domain, c, n, seed=seed, iteration=it, crn=True,
                       backend=backend).returns[0]
        control[name] = {"E(u)": float(e_u.mean()), "no switch": float(r.mean()),
                         "E(u) se": float(e_u.std(ddof=1) / np.sqrt(n)),
                         "no switch se": float(r.std(ddof=1) / np.sqrt(n))}
    r = measure_informed(no_switch, ordered, n, seed, it).returns
    control["informed"] = {"E(u)": float(m_inf.returns.mean()), "no switch": float(r.mean()),
                           "E(u) se": float(m_inf.returns.std(ddof=1) / np.sqrt(n)),
                           "no switch se": float(r.std(ddof=1) / np.sqrt(n))}
    out["no_switch_control"] = control
    # detection: steps from an opponent's switch to E_s' until each robot is in C_s'
    m_hat = measure(known_domain, fused["C(w-hat)"], n, seed, it)
    detection = {"C(w)": _delay_summary(m_w), "C(w-hat)": _delay_summary(m_hat),
                 "informed": _delay_summary(m_inf)}
    out["detection"] = detection
    out["detection_median_steps"] = {k: v["median"] for k, v in detection.items()}
    out["fit"] = fitness_holds(out)
    raw = {"C(w)": m_w.detected_delays(), "C(w-hat)": m_hat.detected_delays(),
           "informed": m_inf.detected_delays()}
    return out, raw


def fitness_holds(f: dict) -> dict[str, bool]:
    """The three conditions of DESIGN.md §7 (the thresholds of issue 9)."""
    held = {}
    if "blind_gap" in f:
        held["blind_gap > 5 s.e."] = bool(f["blind_gap"] > 5 * f["blind_gap_se"])
    held["switch_before_end_fraction >= 0.6"] = bool(f["switch_before_end_fraction"] >= 0.6)
    held["informed_minus_best_stratagem > 5 s.e."] = bool(
        f["informed_minus_best_stratagem"] > 5 * f["informed_minus_best_stratagem_se"])
    return held


def _train_blind(config: ReproduceConfig, run_dir: Path, progress: bool, backend):
    """C1's blind twin: trained against E1 with every observation 0, the same budget; its
    next-node table then ignores the observation (column 0 copied to all)."""
    ctf = CTFConfig(n_blue=config.team_size, n_red=config.team_size)
    blind_e1 = make_domain(ctf, "E1", horizon=config.horizon, blind=True)

    def fn(seed, d, resume, label):
        cfg = replace(config.stratagem, seed=seed)
        return train(blind_e1, cfg, run_dir=d, resume=resume, progress=progress, label=label,
                     backend=backend)

    c, curves = _train_seeds("C1 blind vs E1", run_dir / "stratagems" / "C1-blind", config, fn,
                             progress)
    nxt = np.repeat(c.next[:, :, :1], c.next.shape[2], axis=2)
    return Controller(action=c.action, next=np.ascontiguousarray(nxt), start=c.start,
                      agent_names=c.agent_names, action_names=c.action_names,
                      obs_names=c.obs_names, meta={**c.meta, "blind": True}), curves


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

    # 1. stratagems (and C1's blind twin, the fitness control)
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
    blind = _train_blind(config, run_dir, progress, backend)[0] if config.blind_control else None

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
    _detection_figure(delays, run_dir / "detection.png")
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
    check_stats["Figure 3: every stratagem's curve rises and levels off"] = _stat(
        all(_rises_and_levels(c) for c in fig3.values()), float("nan"))
    check_stats["Figure 4: both fusion curves rise and level off"] = _stat(
        all(_rises_and_levels(c) for c in fig4.values()), float("nan"))
    best_rescaled = bounds.rescale(others[best_other], lo, hi)
    check_stats["Theorem 1: C(w-hat) on unseen u is within the eps = 0 bound of every "
                "controller we have"] = _stat(
        theorem1_check(hat_rescaled, best_rescaled, t1_gap),
        {"estimate": bounds.rescale(unseen_mean, lo, hi) - best_rescaled, "se": None,
         "interval": [hat_rescaled["interval"][0] - best_rescaled, None]},
        bound=-t1_gap, versus=best_other)
    checks = {name: bool(v["held"]) for name, v in check_stats.items()}
    seconds = time.perf_counter() - t0
    report = _write_report(run_dir, config, table2, table3, theory, check_stats, replay, seconds,
                           quick, fit)
    atomic_write_text(run_dir / "result.json", json.dumps(
        _plain({"checks": checks, "check_stats": check_stats, "fitness": fit, "theory": theory,
                "seconds": seconds, "seed": config.seed, "report": str(report)}), indent=1))
    return ReproduceResult(run_dir, report, checks, seconds, check_stats, fit)


def _plain(x):
    """JSON-able: numpy scalars to Python, NaN to None."""
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_plain(v) for v in x]
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def _detection_figure(delays: dict[str, np.ndarray], path: Path) -> Path:
    """Histogram of the detection delays of each team (steps to a C_s' node)."""
    from matplotlib.figure import Figure

    from stratagem.atomic import save_figure

    fig = Figure(figsize=(7, 4))
    ax = fig.add_subplot()
    top = max([int(d.max()) for d in delays.values() if d.size] + [1])
    bins = np.arange(0, min(top, 60) + 2) - 0.5
    for name, d in delays.items():
        if d.size:
            ax.hist(np.minimum(d, bins[-1] - 0.5), bins=bins, density=True, histtype="step",
                    linewidth=1.8, label=f"{name} (median {np.median(d):.0f}, n = {d.size})")
    ax.set_xlabel("primitive steps from an opponent's switch to E_s' until our robot is in C_s'")
    ax.set_ylabel("share of (switch, robot) pairs")
    ax.set_title("Detection delay against E(u) (switches the robot never answered: not shown)")
    ax.legend()
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    return path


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
                    for k in ("blind_gap", "blind_gap_se", "switch_before_end_fraction",
                              "median_first_switch_step", "median_episode_steps",
                              "informed_minus_best_stratagem",
                              "informed_minus_best_stratagem_se", "fusion_gap_recovered")},
        "fit": [r.fitness.get("fit") for r in results],
        "seconds": [r.seconds for r in results],
    }
    atomic_write_text(run_dir / "summary.json", json.dumps(_plain(summary), indent=1))
    lines = [f"# Reproduction over {n_seeds} master seeds", "",
             "| check | seeds where it held |", "|---|---|"]
    lines += [f"| {n} | {k} of {n_seeds} |" for n, k in summary["checks_held"].items()]
    lines += ["", "| fitness | " + " | ".join(f"seed {s}" for s in summary["seeds"]) + " |",
              "|---|" + "---|" * n_seeds]
    for k, vals in summary["fitness"].items():
        lines.append(f"| {k} | " + " | ".join("-" if v is None else f"{v:.3g}" for v in vals)
                     + " |")
    atomic_write_text(run_dir / "summary.md", "\n".join(lines) + "\n")
    return summary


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


def _fmt_interval(st: dict) -> str:
    est, iv = st.get("estimate"), st.get("interval")
    if est is None or (isinstance(est, float) and not math.isfinite(est)):
        return ""
    if not iv or iv[0] is None:
        return f"{est:+.4g}"
    if iv[1] is None:
        return f"{est:+.4g} (low end {iv[0]:+.4g})"
    return f"{est:+.4g} [{iv[0]:+.4g}, {iv[1]:+.4g}]"


def _side_by_side(ours: Matrix, paper: dict, rows: list[str], cols: list[int]) -> list[str]:
    head = "| | " + " | ".join(f"{ours.cols[c]} ours | paper" for c in cols) + " |"
    lines = [head, "|---|" + "---|---|" * len(cols)]
    for r in rows:
        i = ours.rows.index(r)
        cells = []
        for n, c in enumerate(cols):
            pm, pe = paper[r][n]
            cells.append(f"{ours.mean[i, c]:.1f} ± {ours.stderr[i, c]:.1f} | {pm:.1f} ± {pe:.1f}")
        lines.append(f"| {r} | " + " | ".join(cells) + " |")
    return lines


def _num(x) -> str:
    return "-" if x is None else f"{x:.1f}"


def _num2(x) -> str:
    return "-" if x is None else f"{x:.2f}"


def _write_report(run_dir, config, table2, table3, theory, check_stats, replay, seconds, quick,
                  fit):
    held = sum(bool(v["held"]) for v in check_stats.values())
    kind = ("Quick run (--quick): small budgets, the shapes are not expected to hold."
            if quick else "Full run.")
    fitness_lines = []
    for name, ok in fit["fit"].items():
        fitness_lines.append(f"- [{'x' if ok else ' '}] {name}")
    f = fit
    rows = [
        ("blind_gap (C1 - its blind twin, on E1)",
         f"{f['blind_gap']:+.1f} ± {f['blind_gap_se']:.1f}" if "blind_gap" in f else "not run"),
        ("switch_before_end_fraction (E(u), played by C(w))",
         f"{f['switch_before_end_fraction']:.3f}"),
        ("median_first_switch_step", f"{f['median_first_switch_step']}"),
        ("median_episode_steps", f"{f['median_episode_steps']}"),
        ("mean opponent switches per episode", f"{f['mean_switches_per_episode']:.2f}"),
        (f"informed_minus_best_stratagem (best: {f['best_stratagem']})",
         f"{f['informed_minus_best_stratagem']:+.1f} ± "
         f"{f['informed_minus_best_stratagem_se']:.1f}"),
        ("informed reference team on E(u)", f"{f['informed_mean']:.1f}"),
        ("fusion_gap_recovered: (C(w) - best) / (informed - best)",
         "n/a" if f["fusion_gap_recovered"] is None else
         f"{f['fusion_gap_recovered']:+.3f} [{f['fusion_gap_recovered_interval'][0]:+.3f}, "
         f"{f['fusion_gap_recovered_interval'][1]:+.3f}]"),
    ]
    control = f["no_switch_control"]
    det = f["detection"]
    lines = [
        "# Reproduction of Hoang et al., ICRA 2018, on stratagem's capture the flag",
        "",
        f"{kind} Master seed {config.seed}; {config.team_size}v{config.team_size}, horizon "
        f"{config.horizon}, {config.seeds} training seeds per controller (the best by its "
        f"selection-stream value kept), {config.eval_episodes} episodes per cell, "
        f"{config.n_unseen_weights} unseen u; {seconds:.0f} s.",
        "",
        "## Is the domain fit for the paper's experiments? (DESIGN.md §7)",
        "",
        *fitness_lines,
        "",
        "| measurement | value |",
        "|---|---|",
        *[f"| {a} | {b} |" for a, b in rows],
        "",
        "The blind twin is a stratagem trained against E1 with every observation replaced "
        "by 0 (same budget), its next node then the same for every observation. The "
        "informed reference team holds all four stratagems and always knows the "
        "opponents' current team tactics: it plays C_s for the tactic most opponents play "
        "(a tie: the one entered last), following C_s's own edges, and on a change enters "
        "C_s's start node at its next decision point (`stratagem.domains.ctf.measure`). "
        "All differences are paired over the same episodes (common random numbers); ± is "
        "one standard error.",
        "",
        "### Every controller against E(u) and against the same opponents without switching",
        "",
        "Identity u, the same start tactic per episode: what switching itself costs.",
        "",
        "| controller | E(u) | no switching |",
        "|---|---|---|",
        *[f"| {k} | {v['E(u)']:.1f} ± {v['E(u) se']:.1f} | {v['no switch']:.1f} ± "
          f"{v['no switch se']:.1f} |" for k, v in control.items()],
        "",
        "### Detection: steps from an opponent's switch to E_s' until our robot is in C_s'",
        "",
        "| team | median | mean | median when not already in C_s' | (switch, robot) pairs "
        "answered | of them already in C_s' | never answered |",
        "|---|---|---|---|---|---|---|",
        *[f"| {k} | {v['median']} | {_num(v['mean'])} | {_num(v['median_when_not_already'])}"
          f" | {v['detected']} | {_num2(v['already_fraction'])} | "
          f"{v['censored_fraction']:.2f} |" for k, v in det.items()],
        "",
        "![detection](detection.png)",
        "",
        "## Which of the paper's result shapes held in this run",
        "",
        "Each a one-sided test in the paper's direction at 95%; estimate and 95% interval of "
        "the paired difference.",
        "",
        "| | shape | estimate [95% interval] |",
        "|---|---|---|",
        *[f"| {'x' if v['held'] else ' '} | {name}"
          f"{' (vs ' + v['versus'] + ')' if v.get('versus') else ''} | {_fmt_interval(v)} |"
          for name, v in check_stats.items()],
        "",
        f"{held} of {len(check_stats)} held.",
        "",
        "## Table 2: stratagems and C(w) against the basic tactics and E(u)",
        "",
        "Mean return ± standard error; bold: best in the column.",
        "",
        table2.to_markdown(),
        "Beside the paper's Table 2 (the paper's game is not ours: compare the shape, not "
        "the numbers):",
        "",
        *_side_by_side(table2, PAPER_TABLE2, list(PAPER_TABLE2), list(range(5))),
        "",
        "![Table 2 heatmap](table2_heatmap.png)",
        "",
        "## Table 3: good-for-one C(w) against good-for-all C(w-hat) on unseen switching weights",
        "",
        f"The first six of the {len(table3.cols)} unseen u, beside the paper's Table 3:",
        "",
        *_side_by_side(table3, PAPER_TABLE3, ["C(w)", "C(w-hat)"],
                       list(range(min(6, len(table3.cols))))),
        "",
        "Paired difference C(w-hat) - C(w), episode by episode, on every unseen u:",
        "",
        "| | " + " | ".join(table3.cols) + " |",
        "|---|" + "---|" * len(table3.cols),
        "| difference | " + " | ".join(
            f"{m:+.1f} ± {e:.1f}" for m, e in zip(*table3.paired_difference(1, 0), strict=True))
        + " |",
        "",
        "All controllers on the unseen u (used by the Theorem 1 check):",
        "",
        table3.to_markdown(),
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
        f"| best other controller on the unseen u | {theory['unseen_best_other']} "
        f"({theory['unseen_best_other_mean']:.2f}) |",
        f"| m needed for a Theorem 1 gap of 0.1 (eps = 0) | {theory['m_for_gap_0.1_eps0']} |",
        "",
        "Theorem 1 bounds L(q) - L(w*): C(w-hat)'s value under pi(u) is at least that of the "
        "best fusion weights w* less the gap, so at least that of every fused controller we "
        "have (C(w), and each stratagem, a fused controller that never leaves it) less the "
        "gap. The check takes C(w-hat)'s value on the unseen u at the low end of its 95% "
        "interval; with eps = 0 (Assumption 1's KL term, which cannot be measured) and m "
        "above 22 the gap is below 1, so the check can fail.",
        "",
        "## Replay: which stratagem each robot is in, and the opponents' tactics",
        "",
        f"C(w-hat) against E(u), episode {replay['episode']} (return {replay['return']:.0f}). "
        "Solid: the stratagem whose node each of our robots is in; hatched: the team tactic "
        "each opponent plays (C_s is the response to E_s); a change of hatching is a switch.",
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
