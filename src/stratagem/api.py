"""The Python API's own entry points; ``import stratagem`` re-exports them lazily.

The library's other entry points are re-exported as they are (``train``,
``fuse``, ``GDiceConfig``...); this module holds the few that join pieces:
``load_problem`` (a shipped or local ``.dpomdp`` file), ``evaluate`` (one
controller's score on the evaluation stream of ``stratagem.evaluation``) and
``render`` (a replay picture of one episode). Quick start::

    import stratagem

    domain = stratagem.load_problem("dectiger", discount=0.9).to_domain(horizon=50)
    result = stratagem.train(domain, stratagem.GDiceConfig(n_nodes=3, iterations=20))
    print(stratagem.evaluate(domain, result.controller, episodes=1000).mean[0])
    stratagem.save_controller("dectiger.json", result.controller)
"""

from __future__ import annotations

import os
from pathlib import Path

from stratagem.atomic import save_figure
from stratagem.controller import Controller, ControllerDistribution
from stratagem.controller_io import load_controller
from stratagem.domains.tabular import TabularModel
from stratagem.engine import SimResult, simulate, simulate_stochastic, trace
from stratagem.engine.domain import Domain
from stratagem.engine.rng import Stream
from stratagem.errors import StratagemError, ValidationError

ControllerLike = Controller | ControllerDistribution | str | os.PathLike


def load_problem(name_or_path: str | os.PathLike, discount: float | None = None,
                 validate: bool = True) -> TabularModel:
    """A tabular Dec-POMDP from a ``.dpomdp`` file or a shipped problem's name.

    ``discount`` overrides the file's; ``validate=False`` skips the checks that
    every distribution sums to one. ``model.to_domain(horizon)`` gives the
    simulator the engine runs.
    """
    from stratagem.domains.dpomdp import load_dpomdp, problem_path

    model = load_dpomdp(problem_path(os.fspath(name_or_path)), validate=validate)
    return model if discount is None else model.with_discount(discount)


def _controller(controller: ControllerLike) -> Controller | ControllerDistribution:
    if isinstance(controller, (str, os.PathLike)):
        return load_controller(controller)
    if not isinstance(controller, (Controller, ControllerDistribution)):
        raise ValidationError(f"expected a Controller, a ControllerDistribution or a controller "
                              f"file, got {type(controller).__name__}")
    return controller


def _domain(domain: Domain) -> Domain:
    if not isinstance(domain, Domain):
        hint = " (call .to_domain(horizon) on a TabularModel)" if isinstance(
            domain, TabularModel) else ""
        raise ValidationError(f"expected a Domain, got {type(domain).__name__}{hint}")
    return domain


def evaluate(domain: Domain, controller: ControllerLike, episodes: int = 1000, seed: int = 0,
             backend=None) -> SimResult:
    """Mean return of one controller (object or file) over ``episodes`` fresh episodes.

    It uses the evaluation stream of ``evaluate_matrix`` (never used by training),
    so the number equals that controller's cell there. A deterministic controller
    runs exactly; a ``ControllerDistribution`` runs as a stochastic policy.
    ``.mean[0]`` and ``.stderr[0]`` are the mean and its standard error.
    """
    d, c = _domain(domain), _controller(controller)
    if isinstance(c, ControllerDistribution):
        return simulate_stochastic(d, c, episodes, seed=seed, iteration=Stream.EVALUATE)
    return simulate(d, c, episodes, seed=seed, iteration=Stream.EVALUATE, crn=True,
                    backend=backend)


def render(domain: Domain, controller: ControllerLike, path: str | os.PathLike, seed: int = 0,
           episode: int = 0) -> Path:
    """Draw episode ``episode`` of ``controller`` on ``domain``: a ``.gif`` or ``.png`` by suffix.

    Capture the flag is drawn by ``stratagem.domains.ctf.render``: ``.png`` is
    ``render_still`` (field, flags, every robot's path, tags, the capture) and
    ``.gif`` ``render_gif`` (an animated replay). Any other domain gets a ``.png`` timeline of
    every agent's macro-actions and macro-observations and the team's return.
    The episode is the one ``evaluate(domain, controller, n, seed=seed)`` counts as
    episode ``episode`` (the evaluation stream, ``Stream.EVALUATE``).
    """
    d, c = _domain(domain), _controller(controller)
    if not isinstance(c, Controller):
        raise ValidationError("render needs a deterministic controller (a Controller), "
                              "not a distribution")
    out = Path(path)
    suffix = out.suffix.lower()
    if suffix not in (".gif", ".png"):
        raise ValidationError(f"{out}: render writes .gif or .png files, not {suffix or 'no suffix'!r}")
    rec = trace(d, c, seed=seed, episode=episode, iteration=Stream.EVALUATE)
    out.parent.mkdir(parents=True, exist_ok=True)
    drawer = _ctf_drawer(d, suffix)
    if drawer is not None:
        return Path(drawer(d, rec, out))
    if suffix == ".gif":
        raise StratagemError(f"{out}: animated replays exist for capture the flag; domain "
                             f"{d.name!r} can be rendered as a .png timeline")
    return _timeline_png(d, rec, out)


def _ctf_drawer(domain: Domain, suffix: str):
    """The capture-the-flag renderer for this suffix, or None for another domain."""
    from stratagem.domains.ctf import MODULE as CTF_MODULE

    if domain.module != CTF_MODULE:
        return None
    from stratagem.domains.ctf.render import render_gif, render_still

    return render_gif if suffix == ".gif" else render_still


def _timeline_png(domain: Domain, rec, path: Path) -> Path:
    """``plots.episode_timeline_figure`` of the episode, written to ``path``."""
    from stratagem.plots import episode_timeline_figure

    save_figure(episode_timeline_figure(domain, rec), path, dpi=100)
    return path
