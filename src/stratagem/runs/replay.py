"""The ``render`` run: one episode of a controller against a capture-the-flag opponent,
traced on the evaluation stream and drawn (GIF or PNG)."""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from stratagem.errors import StratagemError
from stratagem.runs import ctf, session
from stratagem.runs.results import RunResult
from stratagem.runs.specs import RenderSpec, defaults
from stratagem.runs.tabular import as_given


def check_out_file(path: Path, suffixes: Sequence[str]) -> None:
    """Fail now unless ``path`` has one of ``suffixes`` and can be written."""
    if path.suffix.lower() not in suffixes:
        raise session.UsageError(f"--out {path}: expected a file name ending in "
                                 f"{' or '.join(suffixes)}")
    if path.is_dir():
        raise StratagemError(f"--out {path} is a directory; give a file name")
    from stratagem.atomic import check_target

    check_target(path)  # a symbolic link is refused now, not after the episode is drawn
    parent = path.parent
    while not parent.exists() and parent.parent != parent:
        parent = parent.parent
    if not parent.is_dir():
        raise StratagemError(f"--out {path}: {parent} is a file, not a directory")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise StratagemError(f"--out {path}: {parent} is not writable")


def render(given: Mapping[str, Any] | RenderSpec) -> RunResult:
    """Trace episode ``episode`` (the one ``evaluate`` counts as that number) and draw it."""
    from stratagem.domains import ctf as ctf_domain
    from stratagem.engine import trace
    from stratagem.engine.rng import Stream

    s = defaults(RenderSpec) | session.given_only(as_given(given))
    from stratagem import limits

    limits.check_stream_index(s["episode"], "--episode")  # before anything is loaded
    limits.check_stream_index(s["seed"], "--seed")
    out_path = Path(s["out"])
    check_out_file(out_path, (".gif", ".png"))
    threads = session.set_threads(s.get("threads"))
    ((path, controller),) = ctf.load_controllers([s["controller"]])
    spec = ctf.game(s, [(path, controller)])
    domain = spec.opponent(s["opponent"], s["seed"])
    ctf.check_fits_domain(domain, controller, path)
    try:
        from stratagem.domains.ctf import render as ctf_render
    except ImportError as exc:
        raise StratagemError(f"rendering needs stratagem.domains.ctf.render, which this "
                             f"installation cannot import ({exc})") from None
    fn_name = "render_gif" if out_path.suffix.lower() == ".gif" else "render_still"
    draw = getattr(ctf_render, fn_name, None)
    if not callable(draw):
        raise StratagemError(f"stratagem.domains.ctf.render has no {fn_name}(); this "
                             f"installation cannot draw {out_path.suffix} files")
    tr = trace(domain, controller, seed=s["seed"], episode=s["episode"],
               iteration=Stream.EVALUATE)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    written = Path(draw(domain, tr, out_path) or out_path)
    outcome = ctf_domain.episode_outcome(domain, tr.snapshots)
    out = {"command": "render", "path": str(written), "controller_path": path,
           "name": ctf.controller_label(path, controller), "opponent": s["opponent"],
           "domain": domain.name, "seed": s["seed"], "episode": s["episode"],
           "return": tr.total, "outcome": outcome, "threads": threads}
    if controller.node_owner is not None:
        import numpy as np

        from stratagem.fusion import stratagem_of

        owner = stratagem_of(controller, tr.nodes)  # (T, agents)
        names = list(controller.stratagem_names)
        out["stratagem_share"] = {n: float(np.mean(owner == i)) for i, n in enumerate(names)}
    return RunResult.of(out)
