"""The domain's fitness measurements and the checks of the paper's result shapes.

Used by ``stratagem.experiments.paper.reproduce``: ``paired`` differences over the
same episodes (common random numbers) with their 95% intervals, the one-sided tests
of the paper's Tables 2 and 3 (``shape_checks``), the Theorem 1 check, the learning
curve shape of Figures 3 and 4, and ``fitness`` (DESIGN.md §7): the blind twin, switch
timing, the informed reference team (and its learned answers: what answering a switch
is worth), the no-switching control and detection delays.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from scipy.special import stdtrit  # Student t quantiles (scipy.stats.t.ppf calls it)

from stratagem.domains.ctf import with_switching
from stratagem.engine.rng import Draw, Stream
from stratagem.evaluation import EVAL_ITERATION, Matrix

if TYPE_CHECKING:
    from stratagem.experiments.config import ReproduceConfig

TACTIC_NAMES = ("E1", "E2", "E3", "E4")

Z95 = 1.959964  # two-sided 95% normal quantile


def paired(a: np.ndarray, b: np.ndarray) -> dict:
    """Mean of a - b episode by episode (common random numbers), its s.e. and 95% interval."""
    d = np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64)
    se = float(d.std(ddof=1) / np.sqrt(d.size)) if d.size > 1 else 0.0
    m = float(d.mean())
    return {"estimate": m, "se": se, "interval": [m - Z95 * se, m + Z95 * se], "n": int(d.size)}


def check_stat(held: bool, est: dict | float, **extra) -> dict:
    """One check's record: whether it held, its estimate (and s.e., interval) and extras."""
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
        out[f"Table 2: C{j + 1} beats every other stratagem against {e}"] = check_stat(
            st["interval"][0] > 0, st, versus=f"C{runner + 1}")
    for i in range(4):
        best = None
        for j in range(4):
            for i2 in range(4):
                if i2 != i:
                    st = paired(t2.returns[i2, j], t2.returns[i, j])
                    if best is None or st["interval"][0] > best[0]["interval"][0]:
                        best = (st, f"C{i2 + 1} on {TACTIC_NAMES[j]}")
        out[f"Table 2: C{i + 1} loses significantly against some tactic"] = check_stat(
            best[0]["interval"][0] > 0, best[0], versus=best[1])
    top = max(range(4), key=lambda i: t2.mean[i, col_u])
    st = paired(t2.returns[4, col_u], t2.returns[top, col_u])
    out["Table 2: C(w) beats the best stratagem against E(u)"] = check_stat(
        st["interval"][0] > 0, st, versus=f"C{top + 1}")
    diffs = np.array([paired(t3.returns[hat_row, c], t3.returns[w_row, c])["estimate"]
                      for c in range(len(t3.cols))])
    n_u = diffs.size
    se = float(diffs.std(ddof=1) / np.sqrt(n_u)) if n_u > 1 else 0.0
    m = float(diffs.mean())
    # over a few unseen u (6 quick, 20 full) the t quantile, not the normal one (1.96
    # covered ~89% at 6)
    q = float(stdtrit(n_u - 1, 0.975)) if n_u > 1 else Z95  # (one u: s.e. 0)
    out[f"Table 3: C(w-hat) beats C(w) on the mean over {n_u} unseen u"] = check_stat(
        m - q * se > 0, {"estimate": m, "se": se, "interval": [m - q * se, m + q * se],
                         "n": n_u})
    wins = int((diffs > 0).sum())
    p = float(sum(math.comb(n_u, k) for k in range(wins, n_u + 1)) / 2**n_u)
    out["Table 3: C(w-hat) beats C(w) on more unseen u than not (sign test)"] = check_stat(
        p < 0.05, float(wins), p_value=p, n=n_u)
    return out


def rises_and_levels(curves: list[list[float]]) -> bool:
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


def _diagonal(table2: Matrix) -> dict:
    """Each C_j against its own E_j, and whether each loses to another stratagem somewhere.

    ``diagonal_min``: the smallest mean of C_j against E_j (its s.e. beside it);
    ``diagonal_positive``: every C_j's mean there is above 0 by 5 s.e.; ``all_lose``:
    for every C_j some other stratagem beats it against some tactic by 5 s.e. (paired):
    the stratagems are specialised, as the paper's Table 2."""
    n_c = len(TACTIC_NAMES)
    means = [float(table2.returns[j, j].mean()) for j in range(n_c)]
    ses = [float(table2.returns[j, j].std(ddof=1) / np.sqrt(table2.returns[j, j].size))
           for j in range(n_c)]
    low = int(np.argmin(means))
    loses = []
    for i in range(n_c):
        best = max((paired(table2.returns[i2, j], table2.returns[i, j])
                    for j in range(n_c) for i2 in range(n_c) if i2 != i),
                   key=lambda st: st["estimate"] - 5 * st["se"])
        loses.append(bool(best["estimate"] > 5 * best["se"]))
    return {"diagonal": means, "diagonal_se": ses, "diagonal_min": means[low],
            "diagonal_min_se": ses[low], "diagonal_min_stratagem": f"C{low + 1}",
            "diagonal_positive": bool(all(m > 5 * e for m, e in zip(means, ses, strict=True))),
            "stratagems_losing_somewhere": loses, "all_lose": bool(all(loses))}


def fitness(config: ReproduceConfig, stationary, known_domain, stratagems, fused, blind,
            table2: Matrix, backend=None) -> tuple[dict, dict]:
    """The domain's fitness measurements (DESIGN.md §7) and the raw data of the figures.

    Every number is over ``eval_episodes`` episodes of the evaluation stream, paired
    with Table 2's (the same episodes: common random numbers)."""
    from stratagem.domains.ctf.answers import learn_answers
    from stratagem.domains.ctf.detection import detection, no_switch_control, pair_delays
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
    # the game's length and its switches against E(u), played by C(w); a switch is an
    # opponent's change of team tactic that changes its own tactic
    m_w = measure(known_domain, fused["C(w)"], n, seed, it, trace=True)
    if not np.allclose(m_w.returns, table2.returns[4, col_u]):
        raise RuntimeError("measure() and the engine disagree on C(w)'s E(u) episodes")
    switched = (m_w.first_switch >= 0) & (m_w.first_switch < m_w.lengths)  # game still open
    out.update(
        median_game_steps=float(np.median(m_w.lengths)),
        p90_game_steps=float(np.quantile(m_w.lengths, 0.9)),
        fastest_capture_steps=int(known_domain.info.config.min_capture_steps()),
        own_tactic_switch_before_end_fraction=float(switched.mean()),
        switch_before_end_fraction=float(switched.mean()),
        median_first_switch_step=float(np.median(m_w.first_switch[switched]))
        if switched.any() else None,
        median_episode_steps=float(np.median(m_w.lengths)),
        mean_switches_per_episode=float(m_w.n_switches.mean()))
    out.update(_diagonal(table2))
    # the informed reference team against the best single stratagem
    ordered = [stratagems[f"C{j + 1}"] for j in range(4)]
    m_inf = measure_informed(known_domain, ordered, n, seed, it, trace=True)
    best = max(range(4), key=lambda i: table2.mean[i, col_u])
    best_r = table2.returns[best, col_u]
    st = paired(m_inf.returns, best_r)
    out.update(informed_mean=float(m_inf.returns.mean()), best_stratagem=f"C{best + 1}",
               best_stratagem_mean=float(best_r.mean()),
               informed_minus_best_stratagem=st["estimate"],
               informed_minus_best_stratagem_se=st["se"],
               informed_minus_best_stratagem_interval=st["interval"])
    # where the informed lead comes from: the same team told only the starting tactic
    # (C_s for the opponents' E_s at the start, kept to the end: its return in episode e is
    # C_s's own, common random numbers) against the best stratagem and the informed team
    start_only = table2.returns[m_w.start_tactic, col_u, np.arange(n)]
    st_start = paired(start_only, best_r)
    st_follow = paired(m_inf.returns, start_only)
    out.update(informed_start_only_mean=float(start_only.mean()),
               start_only_minus_best_stratagem=st_start["estimate"],
               start_only_minus_best_stratagem_se=st_start["se"],
               informed_minus_start_only=st_follow["estimate"],
               informed_minus_start_only_se=st_follow["se"],
               informed_minus_start_only_interval=st_follow["interval"])
    # what answering switches is worth at best found: the informed team with answers
    # learned on a stream of their own (stratagem.domains.ctf.answers), against the same
    # team told only the start, on the evaluation episodes
    learned = learn_answers(known_domain, ordered, config.answer_episodes, seed,
                            int(Stream.ANSWERS))
    m_ans = measure_informed(known_domain, ordered, n, seed, it, answers=learned.answers,
                             trace=True)
    st_ans = paired(m_ans.returns, start_only)
    st_ans_best = paired(m_ans.returns, best_r)
    out.update(learned_answers_mean=float(m_ans.returns.mean()),
               learned_answers_minus_start_only=st_ans["estimate"],
               learned_answers_minus_start_only_se=st_ans["se"],
               learned_answers_minus_start_only_interval=st_ans["interval"],
               learned_answers_minus_best_stratagem=st_ans_best["estimate"],
               learned_answers_minus_best_stratagem_se=st_ans_best["se"],
               learned_answers_entries=learned.n_answering,
               learned_answers_training={"episodes": config.answer_episodes,
                                         "learned": learned.value, "stay": learned.stay_value,
                                         "start": learned.start_value,
                                         "moves": len(learned.history) - 1,
                                         "evaluations": learned.evaluations})
    # fusion: the share of that gap C(w) recovers
    # (and of the lead of the informed team with learned answers)
    cw = table2.returns[4, col_u]
    for key, ref in (("fusion_gap_recovered", m_inf.returns),
                     ("fusion_learned_gap_recovered", m_ans.returns)):
        gap = float(ref.mean() - best_r.mean())
        out[key] = float((cw.mean() - best_r.mean()) / gap) if gap else None
        out[f"{key}_interval"] = _bootstrap_ratio(cw - best_r, ref - best_r, seed)
    # fusion's lead from switching, or from a fixed mix of roles? C(w) against the same
    # controller with its inter-controller transitions disabled after the start
    for key, name in (("cw", "C(w)"), ("cw_hat", "C(w-hat)")):
        frozen = no_switch_control(fused[name], ordered)
        r_frozen = simulate(known_domain, frozen, n, seed=seed, iteration=it, crn=True,
                            backend=backend).returns[0]
        r_own = (table2.returns[4, col_u] if name == "C(w)" else
                 simulate(known_domain, fused[name], n, seed=seed, iteration=it, crn=True,
                          backend=backend).returns[0])
        st = paired(r_own, r_frozen)
        out.update({f"{key}_minus_no_switch": st["estimate"],
                    f"{key}_minus_no_switch_se": st["se"],
                    f"{key}_minus_no_switch_interval": st["interval"],
                    f"{key}_no_switch_mean": float(r_frozen.mean())})
    # no switching opponents: the same starts, identity u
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
    out["no_switching_opponent"] = control
    # detection against a placebo (stratagem.domains.ctf.detection): of the robots not in
    # the matching stratagem when a switch comes, the share that enters it within the
    # window, minus the same share for another episode's switch times and tactics
    m_hat = measure(known_domain, fused["C(w-hat)"], n, seed, it, trace=True)
    placebo = {"C(w)": detection(m_w), "C(w-hat)": detection(m_hat),
               "informed, start-node answers": detection(m_inf),
               "informed, learned answers": detection(m_ans)}
    d_w = placebo["C(w)"]
    out.update(detection_minus_placebo=d_w.difference, detection_minus_placebo_se=d_w.se,
               detection_minus_placebo_interval=list(d_w.interval),
               detection_share=d_w.share, detection_placebo_share=d_w.placebo_share,
               detection_window=d_w.window, detection_median_delay=d_w.median_delay,
               detection_never_fraction=d_w.never_fraction,
               detection_placebo={k: v.as_dict() for k, v in placebo.items()})
    # the delays of every (switch, robot) pair, robots already in C_s' counted as 0
    delays = {"C(w)": _delay_summary(m_w), "C(w-hat)": _delay_summary(m_hat),
              "informed": _delay_summary(m_inf)}
    out["detection"] = delays
    out["detection_median_steps"] = {k: v["median"] for k, v in delays.items()}
    out["fit"] = fitness_holds(out)
    raw = {}
    for name, m in (("C(w)", m_w), ("C(w-hat)", m_hat), ("informed, learned answers", m_ans)):
        d = pair_delays(m)
        raw[name] = d[d >= 1]
    return out, raw


FIT_Z = 5.0  # a threshold holds when its one-sided paired test passes at 5 s.e.


def _clears(f: dict, key: str, threshold: float = 0.0) -> bool:
    """``f[key]`` above ``threshold`` by ``FIT_Z`` standard errors (its ``_se``)."""
    est, se = f.get(key), f.get(f"{key}_se")
    if est is None or se is None or not math.isfinite(est) or not math.isfinite(se):
        return False
    return bool(est - FIT_Z * se > threshold)


def fitness_holds(f: dict) -> dict[str, bool]:
    """What makes the game fit for the paper's claim (DESIGN.md §7, version 3).

    Each difference holds when it clears its threshold at 5 s.e. (one-sided, paired);
    fusion's share holds when the low end of its 95% bootstrap interval is a half."""
    held = {
        "median game >= 20 steps and fastest capture-and-return >= 12": bool(
            f["median_game_steps"] >= 20 and f["fastest_capture_steps"] >= 12),
        "an opponent's own tactic changes while the game is open in >= 60% of E(u) episodes":
            bool(f["own_tactic_switch_before_end_fraction"] >= 0.6),
        "answering is worth points: learned answers minus told-only-the-start >= +25":
            _clears(f, "learned_answers_minus_start_only", 25.0),
    }
    if "blind_gap" in f:
        held["looking is worth points: blind_gap > 5 s.e."] = _clears(f, "blind_gap")
    held["every C_j beats 0 against its own E_j and loses to another stratagem somewhere"] = (
        bool(f["diagonal_positive"] and f["all_lose"]))
    held["fusion detects: detection minus placebo >= 0.10 and > 5 s.e."] = bool(
        _clears(f, "detection_minus_placebo") and f["detection_minus_placebo"] >= 0.10)
    held["fusion's lead comes from switching: C(w) minus its no-switch control > 5 s.e."] = (
        _clears(f, "cw_minus_no_switch"))
    low = (f.get("fusion_learned_gap_recovered_interval") or [None])[0]
    held["fusion recovers >= half of the learned-answers lead (95% interval)"] = bool(
        low is not None and math.isfinite(low) and low >= 0.5)
    return held
