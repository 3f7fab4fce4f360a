"""The ``evaluate-matrix`` run: every controller against every opponent (Tables 2-3), as
Markdown, CSV and a heatmap."""

from __future__ import annotations

import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from stratagem.runs import ctf, pydomain, session
from stratagem.runs.results import RunResult
from stratagem.runs.specs import MatrixSpec, defaults
from stratagem.runs.tabular import as_given


def columns(s: Mapping[str, Any], spec) -> tuple[dict[str, Any], dict[str, Any]]:
    """Column name -> Domain, and column name -> switching weights of the E(u) columns."""
    import numpy as np

    from stratagem.domains.ctf.configfile import SWITCHING, load_weights

    cols: dict[str, Any] = {}
    weights: dict[str, np.ndarray] = {}
    for name in s["opponents"]:
        if name in cols:
            raise session.UsageError(f"--opponents lists {name} twice")
        cols[name] = spec.opponent(name, s["seed"])
        if name == SWITCHING:
            weights[name] = spec.known_weights(s["seed"])
    files = [load_weights(f, spec.ctf.n_red, spec.team_tactic_names)
             for f in s["switching_weights"]]
    stack = [u for ws in files for u in ws]
    for i, u in enumerate(stack):
        name = SWITCHING if len(stack) == 1 and SWITCHING not in cols else f"E(u{i + 1})"
        cols[name], weights[name] = spec.switching(u), u
    if s["unseen"]:
        for i, u in enumerate(spec.unseen_weights(s["unseen"], s["seed"], s["concentration"],
                                                  s["stay"])):
            cols[f"E(u'{i + 1})"], weights[f"E(u'{i + 1})"] = spec.switching(u), u
    if not cols:
        raise session.UsageError("evaluate-matrix needs columns: --opponents NAME..., "
                                 "--switching-weights FILE... and/or --unseen N")
    return cols, weights


def factory_columns(s: Mapping[str, Any], recipe):
    """Column name -> Domain of a domain of the registry: each ``--column`` on top of the
    base args (named as written), else the base domain alone (named by the domain); and
    the recipe of the base domain."""
    pydomain.refuse_ctf_options(s, ("config", "team_size", "horizon", "opponents",
                                    "switching_weights", "unseen", "concentration", "stay"))
    cols: dict[str, Any] = {}
    args: dict[str, dict] = {}
    for text in s.get("column") or ():
        if text in cols:
            raise session.UsageError(f"--column lists {text} twice")
        args[text] = dict(recipe.args) | pydomain.parse_variant(text)
        cols[text], made = pydomain.build(recipe.with_args(**args[text]))
    if not cols:
        domain, made = pydomain.build(recipe)
        cols[domain.name], args[domain.name] = domain, dict(recipe.args)
    return cols, args, pydomain.Recipe(made.name, recipe.args, made.sha256)


def evaluate_matrix(given: Mapping[str, Any] | MatrixSpec) -> RunResult:
    """The matrix into a run directory; returns its result (``runs.results``)."""
    import numpy as np

    from stratagem import plots
    from stratagem.atomic import atomic_write_text
    from stratagem.domains.ctf.configfile import weights_doc
    from stratagem.evaluation import evaluate_matrix as score

    t_start = time.perf_counter()
    given = as_given(given)
    sim = session.sim_options(given)
    s = defaults(MatrixSpec) | session.given_only(given)
    from stratagem import limits
    from stratagem.runs import rundir

    if s.get("unseen"):  # before any file is read
        limits.check("MAX_WEIGHTS", s["unseen"], "--unseen",
                     "switching weights to draw, each a column of opponents")

    run = rundir.prepare(s.get("out"), "evaluate-matrix")
    controllers = ctf.load_controllers(s["controllers"])
    ctf.check_team(controllers, "evaluate-matrix")
    names = ctf.names_for(s.get("names"), controllers, "controller")
    found = pydomain.game_of(s, controllers)
    if found is None:
        if s.get("column"):
            raise session.UsageError("--column needs --domain MODULE:FACTORY (or controller files "
                                     "that store their domain factory)")
        spec = ctf.game(s, controllers)
        cols, weights = columns(s, spec)
        domain_doc = spec.to_doc()
    else:
        cols, col_args, recipe = factory_columns(s, found)
        weights = {}
        domain_doc = pydomain.domain_doc(recipe, columns=col_args)
    first = next(iter(cols.values()))
    for path, c in controllers:
        ctf.check_fits_domain(first, c, path)
    threads = session.set_threads(sim.threads)
    settings = {"controllers": [str(Path(p).resolve()) for p, _ in controllers], "names": names,
                "opponents": list(cols), "episodes": s["episodes"], "seed": s["seed"],
                "unseen": s["unseen"], "concentration": s["concentration"], "stay": s["stay"],
                "switching_weights": [str(Path(f).resolve()) for f in s["switching_weights"]],
                "threads": threads, "backend": sim.backend or "local"}
    with session.open_backend(sim) as backend:
        run.ensure()
        with run.kept_if_resumable():  # a matrix not written whole leaves nothing
            run.write_config({"evaluate_matrix": settings, "domain": domain_doc})
            if weights:
                atomic_write_text(run.file(ctf.WEIGHTS_FILE), weights_doc(
                    np.array(list(weights.values())), spec.team_tactic_names,
                    columns=list(weights), opponents=spec.ctf.n_red))
            matrix = score(dict(zip(names, (c for _, c in controllers), strict=True)),
                           cols, s["episodes"], seed=s["seed"], backend=backend)
            md, csv_path = run.file("matrix.md"), run.file("matrix.csv")
            atomic_write_text(md, matrix.to_markdown())
            atomic_write_text(csv_path, matrix.to_csv())
            heat = plots.heatmap(matrix.rows, matrix.cols, matrix.mean, matrix.stderr,
                                 run.file("heatmap.png"),
                                 title=f"mean return (± s.e.), {s['episodes']} episodes per cell")
            out = {
                "command": "evaluate-matrix",
                "rows": matrix.rows,
                "cols": matrix.cols,
                "mean": matrix.mean.tolist(),
                "stderr": matrix.stderr.tolist(),
                "episodes": s["episodes"],
                "seed": s["seed"],
                "domain": first.name,
                "threads": threads,
                "backend": sim.backend or "local",
                "seconds": time.perf_counter() - t_start,
                "run_dir": str(run.path),
                "markdown_path": str(md),
                "csv_path": str(csv_path),
                "heatmap_path": str(heat),
                "weights_path": str(run.file(ctf.WEIGHTS_FILE)) if weights else None,
                "result_path": str(run.result_path),
            }
            run.write_result(out)
    return RunResult.of(out)
