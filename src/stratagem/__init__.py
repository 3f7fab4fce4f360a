"""stratagem: adversarial policy switching for decentralised asynchronous teams.

Hoang, Xiao, Sivakumar, Amato & How, *Near-Optimal Adversarial Policy Switching
for Decentralized Asynchronous Multi-Agent Systems*, ICRA 2018. The entry points
below are loaded on first use, so ``import stratagem.executor`` on a robot stays
free of numba, scipy and matplotlib.

Domains
    load_problem     a tabular Dec-POMDP from a ``.dpomdp`` file or a shipped problem's name
    ctf_domain       capture the flag against an opponent tactic (``ctf.make_domain``)
    CTFConfig        every number of the capture-the-flag game (field, rules, rewards)
Planning
    GDiceConfig      the settings of a G-DICE run
    train            G-DICE on a domain, then polished: the best joint controller (a stratagem)
    PolishConfig     the settings of the polish step (``stratagem.polish.polish``)
    mdp_upper_bound  the fully observable MDP's value: no controller of a tabular model beats it
    fuse             stratagem fusion: one controller that switches between stratagems
Evaluation
    evaluate         one controller's mean return and standard error on fresh episodes
    evaluate_matrix  every controller against every opponent (paper Tables 2-3)
    simulate         raw batch simulation of controllers (the engine)
    trace            one episode recorded step by step
    render           a replay picture of one episode (``.gif`` or ``.png``)
Runs (what the commands do, into a run directory; the same numbers as the CLI)
    SolveSpec        the settings of ``stratagem solve`` (``stratagem.runs.specs``)
    TrainSpec        the settings of ``stratagem train``
    FuseSpec         the settings of ``stratagem fuse``
    MatrixSpec       the settings of ``stratagem evaluate-matrix``
    run_solve        run a ``SolveSpec``; returns a frozen result (``stratagem.runs.results``)
    run_train        run a ``TrainSpec`` (a stratagem, compared with baselines)
    run_fuse         run a ``FuseSpec`` (a fused controller)
    run_matrix       run a ``MatrixSpec`` (matrix.md, matrix.csv, heatmap.png)
Your own simulator (docs/domains.md, Python domains)
    python_domain    a domain from a plain Python object (reset(seed), step(actions))
    macro_domain     macro-actions over a PettingZoo ParallelEnv, as a Python domain
    PythonPool       worker processes for a Python domain's episodes (a backend)
    load_domain_spec the domain of ``"MODULE:FACTORY"`` / ``"file.py:FACTORY"`` (kwargs)
    make_domain      any domain by name and its recipe (``stratagem.domains.make``)
    register_domain  add your factory to the registry by name (``stratagem.domains.register``)
Controllers and robots
    Controller       a deterministic joint finite-state controller
    load_controller  read and validate a controller file (``stratagem.controller/1`` JSON)
    save_controller  write a controller file atomically
    AgentExecutor    one robot's controller: ``reset()``, ``act(observation)``
    TeamExecutor     every agent's executor, for simulations and tests

Example::

    import stratagem

    domain = stratagem.ctf_domain(opponent="E1")
    result = stratagem.train(domain, stratagem.GDiceConfig(n_nodes=3, iterations=10))
    stratagem.save_controller("vs-E1.json", result.controller)
    print(stratagem.evaluate(domain, "vs-E1.json", episodes=500).mean[0])
"""

from __future__ import annotations

from stratagem import _startup

_startup.hold()  # first: a Ctrl-C while the command starts is exit 130, not a traceback

import importlib  # noqa: E402 - after the hold
from typing import TYPE_CHECKING, Any  # noqa: E402

from stratagem._version import __version__  # noqa: E402

# public name -> (module, attribute); imported on first access (PEP 562)
_EXPORTS: dict[str, tuple[str, str]] = {
    "load_problem": ("stratagem.api", "load_problem"),
    "ctf_domain": ("stratagem.domains.ctf", "make_domain"),
    "CTFConfig": ("stratagem.domains.ctf", "CTFConfig"),
    "GDiceConfig": ("stratagem.gdice", "GDiceConfig"),
    "train": ("stratagem.training", "train"),
    "fuse": ("stratagem.fusion", "fuse"),
    "PolishConfig": ("stratagem.polish", "PolishConfig"),
    "mdp_upper_bound": ("stratagem.upper_bound", "mdp_upper_bound"),
    "evaluate": ("stratagem.api", "evaluate"),
    "evaluate_matrix": ("stratagem.evaluation", "evaluate_matrix"),
    "simulate": ("stratagem.engine", "simulate"),
    "trace": ("stratagem.engine", "trace"),
    "render": ("stratagem.api", "render"),
    "SolveSpec": ("stratagem.runs.specs", "SolveSpec"),
    "TrainSpec": ("stratagem.runs.specs", "TrainSpec"),
    "FuseSpec": ("stratagem.runs.specs", "FuseSpec"),
    "MatrixSpec": ("stratagem.runs.specs", "MatrixSpec"),
    "run_solve": ("stratagem.runs.tabular", "solve"),
    "run_train": ("stratagem.runs.train", "train"),
    "run_fuse": ("stratagem.runs.fuse", "fuse"),
    "run_matrix": ("stratagem.runs.matrix", "evaluate_matrix"),
    "python_domain": ("stratagem.domains.python", "python_domain"),
    "load_domain_spec": ("stratagem.domains.registry", "load_domain_spec"),
    "make_domain": ("stratagem.domains.registry", "make"),
    "register_domain": ("stratagem.domains.registry", "register"),
    "PythonPool": ("stratagem.domains.python_pool", "PythonPool"),
    "macro_domain": ("stratagem.integrations.macro_pettingzoo", "macro_domain"),
    "Controller": ("stratagem.controller", "Controller"),
    "load_controller": ("stratagem.controller_io", "load_controller"),
    "save_controller": ("stratagem.controller_io", "save_controller"),
    "AgentExecutor": ("stratagem.executor", "AgentExecutor"),
    "TeamExecutor": ("stratagem.executor", "TeamExecutor"),
}

__all__ = [  # a literal list, so linters and IDEs read it (tests check it matches _EXPORTS)
    "__version__",
    "load_problem", "ctf_domain", "CTFConfig",
    "GDiceConfig", "train", "fuse", "PolishConfig", "mdp_upper_bound",
    "evaluate", "evaluate_matrix", "simulate", "trace", "render",
    "SolveSpec", "TrainSpec", "FuseSpec", "MatrixSpec",
    "run_solve", "run_train", "run_fuse", "run_matrix",
    "python_domain", "load_domain_spec", "make_domain", "register_domain", "PythonPool",
    "macro_domain",
    "Controller", "load_controller", "save_controller", "AgentExecutor", "TeamExecutor",
]


def __getattr__(name: str) -> Any:
    try:
        module, attr = _EXPORTS[name]
    except KeyError:
        raise AttributeError(f"module 'stratagem' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(module), attr)
    globals()[name] = value  # later lookups skip this hook
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))


if TYPE_CHECKING:  # for type checkers and IDEs; never executed
    from stratagem.api import evaluate, load_problem, render
    from stratagem.controller import Controller
    from stratagem.controller_io import load_controller, save_controller
    from stratagem.domains.ctf import CTFConfig
    from stratagem.domains.ctf import make_domain as ctf_domain
    from stratagem.domains.python import python_domain
    from stratagem.domains.python_pool import PythonPool
    from stratagem.domains.registry import load_domain_spec
    from stratagem.engine import simulate, trace
    from stratagem.evaluation import evaluate_matrix
    from stratagem.executor import AgentExecutor, TeamExecutor
    from stratagem.fusion import fuse
    from stratagem.gdice import GDiceConfig
    from stratagem.integrations.macro_pettingzoo import macro_domain
    from stratagem.polish import PolishConfig
    from stratagem.runs.fuse import fuse as run_fuse
    from stratagem.runs.matrix import evaluate_matrix as run_matrix
    from stratagem.runs.specs import FuseSpec, MatrixSpec, SolveSpec, TrainSpec
    from stratagem.runs.tabular import solve as run_solve
    from stratagem.runs.train import train as run_train
    from stratagem.training import train
    from stratagem.upper_bound import mdp_upper_bound
