"""The Markdown report of a reproduction (``report.md``) beside the paper's Tables 2 and 3,
the detection-delay figure, and JSON-able values for ``result.json``."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from stratagem.atomic import atomic_write_text
from stratagem.evaluation import Matrix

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


def to_plain(x):
    """JSON-able: numpy scalars to Python, NaN to None."""
    if isinstance(x, dict):
        return {str(k): to_plain(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [to_plain(v) for v in x]
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def detection_figure(delays: dict[str, np.ndarray], path: Path) -> Path:
    """Histogram of the detection delays of each team over the pairs whose robot was not
    in the matching stratagem when the switch came (steps until it plays one of its nodes)."""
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
    ax.set_xlabel(f"primitive steps from an opponent's switch to E_s' until our robot plays "
                  f"C_s'\n(the last bin: {int(bins[-1] - 0.5)} or more)")
    ax.set_ylabel("share of the pairs that enter C_s'")
    ax.set_title("Detection delay against E(u): robots not already in C_s' when the opponent "
                 "switched\n(pairs that never enter before the game ends: not shown; see the "
                 "report's placebo table)", fontsize=9)
    ax.legend()
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    return path


def _sgn(x: float, spec: str) -> str:
    """``x`` with its sign (``+1.5``, ``-0.3``); a value that rounds to zero has none."""
    text = format(x, "+" + spec)
    return text[1:] if float(text) == 0 else text


def _fmt_interval(st: dict) -> str:
    est, iv = st.get("estimate"), st.get("interval")
    if est is None or (isinstance(est, float) and not math.isfinite(est)):
        return ""
    if not iv or iv[0] is None:
        return f"{_sgn(est, '.4g')}"
    if iv[1] is None:
        return f"{_sgn(est, '.4g')} (low end {_sgn(iv[0], '.4g')})"
    return f"{_sgn(est, '.4g')} [{_sgn(iv[0], '.4g')}, {_sgn(iv[1], '.4g')}]"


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


_SHARED_TWIN = (
    "Here G-DICE samples only controllers that ignore what they see (`tied_iterations` >= "
    "`iterations`), so the twin's G-DICE and the polish's first, blind climb are C1's own "
    "(the same samples, elites and moves per training seed); blind_gap is what C1's second "
    "climb, over every observation's row, added (the twin's second climb, where every "
    "observation reads 0, can only make blind moves). ")


def _pm(f: dict, key: str, digits: int = 1) -> str:
    """``f[key] ± f[key_se]`` (or '-' where it was not measured)."""
    est, se = f.get(key), f.get(f"{key}_se")
    if est is None:
        return "-"
    return f"{_sgn(est, f'.{digits}f')} ± {se:.{digits}f}" if se is not None else _sgn(est, f'.{digits}f')


def _share(f: dict, key: str) -> str:
    est, iv = f.get(key), f.get(f"{key}_interval")
    if est is None:
        return "n/a"
    return f"{_sgn(est, '.3f')} [{_sgn(iv[0], '.3f')}, {_sgn(iv[1], '.3f')}]" if iv else f"{_sgn(est, '.3f')}"


def _fitness_rows(f: dict) -> list[tuple[str, str]]:
    """The fitness table: each measurement and its value (± s.e. or [95% interval])."""
    diag = ", ".join(f"C{j + 1} {m:.1f} ± {e:.1f}"
                     for j, (m, e) in enumerate(zip(f["diagonal"], f["diagonal_se"],
                                                    strict=True)))
    return [
        ("median_game_steps (C(w) against E(u); 90th percentile)",
         f"{f['median_game_steps']:.0f} ({f['p90_game_steps']:.0f})"),
        ("fastest_capture_steps (capture and return, from the geometry)",
         f"{f['fastest_capture_steps']}"),
        ("own_tactic_switch_before_end_fraction (E(u), played by C(w))",
         f"{f['own_tactic_switch_before_end_fraction']:.3f}"),
        ("median_first_switch_step", f"{f['median_first_switch_step']}"),
        ("mean opponent switches per episode", f"{f['mean_switches_per_episode']:.2f}"),
        ("learned_answers_minus_start_only (what answering a switch is worth)",
         _pm(f, "learned_answers_minus_start_only") + f" ({f['learned_answers_entries']} "
         "answering entries)"),
        ("informed (start-node answers) minus told-only-the-start",
         _pm(f, "informed_minus_start_only")),
        (f"informed_minus_best_stratagem (best: {f['best_stratagem']})",
         _pm(f, "informed_minus_best_stratagem")),
        ("blind_gap (C1 - its blind twin, on E1)",
         _pm(f, "blind_gap") if "blind_gap" in f else "not run"),
        (f"diagonal_min (C_j against its own E_j; smallest: {f['diagonal_min_stratagem']})",
         f"{_sgn(f['diagonal_min'], '.1f')} ± {f['diagonal_min_se']:.1f} ({diag})"),
        ("every C_j beaten by another stratagem against some tactic (5 s.e.)",
         ", ".join(f"C{j + 1} {'yes' if b else 'no'}"
                   for j, b in enumerate(f["stratagems_losing_somewhere"]))),
        (f"detection_minus_placebo (C(w), within {f['detection_window']} steps)",
         _pm(f, "detection_minus_placebo", 3)
         + f" (share {f['detection_share']:.3f}, placebo {f['detection_placebo_share']:.3f})"),
        ("detection delay of C(w) over those pairs: median; never before the end",
         f"{_num(f['detection_median_delay'])}; {_num2(f['detection_never_fraction'])}"),
        ("cw_minus_no_switch (C(w) minus its no-switch control, E(u))",
         _pm(f, "cw_minus_no_switch")),
        ("the same for C(w-hat)", _pm(f, "cw_hat_minus_no_switch")),
        ("fusion_learned_gap_recovered: (C(w) - best) / (learned answers - best)",
         _share(f, "fusion_learned_gap_recovered")),
        ("fusion_gap_recovered: the same share of the informed (start-node) team's lead",
         _share(f, "fusion_gap_recovered")),
    ]


def write_report(run_dir, config, table2, table3, theory, check_stats, replay, seconds, quick,
                 fit):
    """Write ``report.md`` (fitness, checks, Tables 2-3 beside the paper's, figures, theory)."""
    held = sum(bool(v["held"]) for v in check_stats.values())
    shared = config.stratagem.tied_iterations >= config.stratagem.iterations  # twin shares G-DICE
    kind = ("Quick run (--quick): small budgets, the shapes are not expected to hold."
            if quick else "Full run.")
    f = fit
    fitness_lines = [f"- [{'x' if ok else ' '}] {name}" for name, ok in f["fit"].items()]
    rows = _fitness_rows(f)
    control = f["no_switching_opponent"]
    det = f["detection"]
    placebo = f["detection_placebo"]
    lines = [
        "# Reproduction of Hoang et al., ICRA 2018, on stratagem's capture the flag",
        "",
        f"{kind} Master seed {config.seed}; {config.team_size}v{config.team_size}, horizon "
        f"{config.horizon}, {config.seeds} training seeds per controller (the best on "
        f"{config.select_episodes} common episodes of the validation stream kept), "
        f"{config.eval_episodes} episodes per cell, "
        f"{config.n_unseen_weights} unseen u; {seconds:.0f} s. The game: "
        + ("the flag carried home (version 3)." if config.game.carry_home else
           "the flag captured by touching it (version 2)."),
        "",
        "## Is the game fit for the paper's claim? (DESIGN.md §7)",
        "",
        "Each difference holds when it clears its threshold by 5 standard errors (one-sided, "
        "paired over the same episodes); fusion's share when the low end of its 95% "
        "bootstrap interval is a half.",
        "",
        *fitness_lines,
        "",
        "| measurement | value |",
        "|---|---|",
        *[f"| {a} | {b} |" for a, b in rows],
        "",
        "The blind twin is a stratagem trained against E1 with every observation replaced "
        "by 0 (same budget), its next node then the same for every observation. "
        + (_SHARED_TWIN if shared else "") +
        "The informed reference team holds all four stratagems and always knows the "
        "opponents' current team tactics: it plays C_s for the tactic most opponents play "
        "(a tie: the one entered last), following C_s's own edges; told only the starting "
        "tactic, the same team plays C_s for the opponents' starting E_s to the end. With "
        "*learned answers* the informed team, on a change, enters the node of the new "
        "stratagem (or stays in its own) that a coordinate search over those choices found "
        "best on episodes of a stream of its own (`stratagem.domains.ctf.answers`): what "
        "answering a switch is worth when it is detected at once and answered well, a "
        "reference for fusion, not a bound on it. The no-switch control is C(w) with every "
        "edge into another stratagem replaced by the stratagem's own edge: each robot stays "
        "in the stratagem it starts in. Detection (`stratagem.domains.ctf.detection`): of "
        "the (robot, switch) pairs whose robot is not in the stratagem answering the "
        "opponent's new tactic when it switches, the share that enters it within "
        f"{f['detection_window']} steps, minus the same share for the switch times and "
        "tactics of another episode (a placebo); a switch is a change of the opponents' "
        "team tactic (the one most of them play) at a step where some opponent's own "
        "tactic changed. ± is one standard error.",
        *([] if f.get("blind_gap", 1.0) > 0 else [
            "",
            "The blind twin is at least as good as the observing stratagem here"
            + ((": C1's second climb, over the observation rows, confirmed no move, so C1 "
                "plays as its twin (a blind_gap of 0)") if shared and f["blind_gap"] == 0
               else "") + ". What each observation bit is worth against E1 (a stratagem "
            "trained per bit set) is measured by `benchmarks/probe_ctf_observation.py`."]),
        "",
        "### Detection against a placebo",
        "",
        "| team | share within the window | placebo share | difference | pairs | median "
        "delay (steps) | never before the end |",
        "|---|---|---|---|---|---|---|",
        *[f"| {k} | {v['share']:.3f} | {v['placebo_share']:.3f} | {_sgn(v['difference'], '.3f')} ± "
          f"{v['se']:.3f} | {v['pairs']} | {_num(v['median_delay'])} | "
          f"{_num2(v['never_fraction'])} |" for k, v in placebo.items()],
        "",
        "![detection](detection.png)",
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
        "Delays counted over every (switch, robot) pair, robots already in C_s' as 0:",
        "",
        "| team | median | mean | median when not already in C_s' | pairs answered | of "
        "them already in C_s' | never answered |",
        "|---|---|---|---|---|---|---|",
        *[f"| {k} | {v['median']} | {_num(v['mean'])} | {_num(v['median_when_not_already'])}"
          f" | {v['detected']} | {_num2(v['already_fraction'])} | "
          f"{v['censored_fraction']:.2f} |" for k, v in det.items()],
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
            f"{_sgn(m, '.1f')} ± {e:.1f}" for m, e in zip(*table3.paired_difference(1, 0), strict=True))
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
