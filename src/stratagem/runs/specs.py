"""One spec dataclass per command: the only place its settings and their defaults are declared.

A spec's fields are the settings a run stores in ``config.toml`` and checks on
``--resume`` (``stored``), and the options that only steer where and how it runs
(``Session``, ``Simulation``: not stored, free to differ on resume). The
G-DICE settings are ``GDiceConfig``'s own fields, reused as they are (a spec
names the ones it takes in ``GDICE``). Every field's metadata (``opt``) says
its help text, how its value is checked (``parse``, a name of
``stratagem.cli.options.PARSERS``) and where ``config.toml`` keeps it;
``stratagem.cli.options`` builds the command line from it, and the run layer
(``stratagem.runs.session``) the stored sections.

Option names follow one rule (``option_label``): ``--`` and the field name with
``_`` as ``-``, a leading ``n_`` dropped (``n_samples`` is ``--samples``), and a
boolean that defaults to true spelt ``--no-NAME``.
"""

from __future__ import annotations

import inspect
import io
import tokenize
from dataclasses import MISSING, Field, dataclass, field, fields
from functools import cache
from typing import Any

from stratagem.adversary import DEFAULT_STAY
from stratagem.checkpoint import CHECKPOINT_SECONDS
from stratagem.fusion import DEFAULT_SWITCH_PRIOR
from stratagem.gdice import GDiceConfig
from stratagem.polish import PolishConfig

DEFAULT_HORIZON = 100  # primitive steps per episode for tabular problems
DEFAULT_EVAL_EPISODES = 1000  # episodes of `evaluate` (DESIGN.md §9: 1000 per cell)
DEFAULT_WEIGHTS_SAMPLES = 8  # m: training weights of good-for-all fusion (reproduce draws 32
# for Theorem 1's check; each one is a game per sample, so the command's default is smaller)

def options(cls: type, **by_parser: str) -> dict[str, tuple[str | None, str | None]]:
    """How the command line checks and shows each field of ``cls``: field -> (parser name,
    metavar), written grouped by parser (a name of ``stratagem.cli.options.PARSERS``, or
    ``flag`` for a true/false switch) as ``"field[:METAVAR] ..."``; the metavar defaults
    to ``N``. Every field of ``cls`` must be named exactly once (else ``TypeError`` at
    import), so no setting given through the API can go unused by the command line."""
    given: dict[str, tuple[str | None, str | None]] = {}
    for parser, names in by_parser.items():
        for word in names.split():
            name, _, metavar = word.partition(":")
            if name in given:
                raise TypeError(f"{cls.__name__}.{name} is given two parsers")
            given[name] = (None, None) if parser == "flag" else (parser, metavar or "N")
    names = [f.name for f in fields(cls)]
    if set(given) != set(names):
        raise TypeError(f"{cls.__name__} options: missing {sorted(set(names) - set(given))}, "
                        f"unknown {sorted(set(given) - set(names))}")
    return {name: given[name] for name in names}


# The G-DICE fields (names, defaults and help are GDiceConfig's own): a command takes each
# one (its spec's ``GDICE``) or says that its flow sets it itself (``GDICE_FIXED``).
GDICE_OPTIONS = options(
    GDiceConfig,
    positive_int="n_nodes:K iterations n_samples n_elites n_episodes final_episodes "
                 "stall_iterations",
    nonneg_int="tied_iterations", nonneg_float="share_rows:K", alpha="alpha:A", seed="seed:S",
    floor="entropy_floor:E", share="collapse_entropy:C restart_width:W",
    update="update:{all,read}", flag="crn learn_start restart")

# The same for the polish after G-DICE (``PolishConfig``), whose options are spelt
# ``--polish-NAME`` and whose settings sit in config.toml's ``[polish]`` table.
POLISH_OPTIONS = options(
    PolishConfig,
    nonneg_int="restarts kick max_evaluations sideways pair_limit insert_limit",
    positive_int="confirm_ratio:R candidates", count2="episodes confirm_episodes race_first",
    nonneg_float="max_work:W rel_tol:T mc_share:F z:Z", open_share="race_keep:F", seed="seed:S",
    flag="node_moves race")


@dataclass(frozen=True)
class Nested:
    """A settings object that a spec takes whole through the Python API (its field ``attr``)
    and field by field on the command line and in config.toml (table ``section``); each
    field's setting is ``prefix + name`` (the G-DICE fields keep their bare names)."""

    attr: str
    section: str
    cls: type
    prefix: str
    options: dict
    group: str

    def key(self, name: str) -> str:
        """The setting (and option) name of one of its fields."""
        return self.prefix + name


GDICE = Nested("gdice", "gdice", GDiceConfig, "", GDICE_OPTIONS, "G-DICE")
POLISH = Nested("polish_config", "polish", PolishConfig, "polish_", POLISH_OPTIONS,
                "polish (after G-DICE)")


def nested(cls: type) -> list[tuple[Nested, tuple[str, ...]]]:
    """The nested settings objects a spec takes, each with the fields it takes of it."""
    out = []
    if getattr(cls, "GDICE", ()):
        out.append((GDICE, tuple(cls.GDICE)))
    if isinstance(cls, type) and issubclass(cls, Polished):
        out.append((POLISH, tuple(k for k in POLISH_OPTIONS if k not in Polished.POLISH_FIXED)))
    return out


def fixed(cls: type, nest: Nested) -> dict[str, str]:
    """The fields of ``nest`` that ``cls``'s flow sets itself: field -> why."""
    return getattr(cls, "GDICE_FIXED" if nest is GDICE else "POLISH_FIXED", {})


@cache
def nested_fields(cls: type) -> tuple[Field, ...]:
    """The fields of ``cls``'s nested objects as spec fields of their own: named by their
    setting (``polish_seed``), with their default, check, metavar and config.toml place,
    so that the command line, the stored config and its checks treat them as any field."""
    out = []
    for nest, taken in nested(cls):
        base = nest.cls()
        for f in fields(nest.cls):
            if f.name not in taken:
                continue
            parse, metavar = nest.options[f.name]
            g = field(default=getattr(base, f.name),
                           metadata=dict(parse=parse, metavar=metavar, section=nest.section,
                                         key=f.name, group=nest.group, nested=nest.attr,
                                         field=f.name))
            g.name, g.type = nest.key(f.name), f.type
            out.append(g)
    return tuple(out)


def opt(default: Any = None, doc: str = "", *, parse: str | None = None,
        metavar: str | None = None, choices: tuple | None = None, nargs: str | None = None,
        positional: bool = False, group: str | None = None, section: str | None = None,
        key: str | None = None, cli: bool = True, stored: bool = True,
        label: str | None = None, required: bool = False, repeat: bool = False) -> Any:
    """A spec field: its default, help (``doc``) and how the CLI and config.toml spell it.

    ``cli=False``: derived by the run, not an option. ``stored=False``: not kept in
    config.toml (where and how the run goes, not what it computes). ``section`` /
    ``key``: its place in config.toml (default: the command's table, the field name).
    ``repeat``: the option may be given several times (a list, in order).
    """
    meta = dict(doc=doc, parse=parse, metavar=metavar, choices=choices, nargs=nargs,
                positional=positional, group=group, section=section, key=key, cli=cli,
                stored=stored, label=label, required=required, repeat=repeat)
    if isinstance(default, list):
        return field(default_factory=lambda: list(default), metadata=meta)
    return field(default=default, metadata=meta)


def option_label(f: Field) -> str:
    """How messages and ``--help`` name a field: ``--samples``, ``--no-validate``, ``FILE``."""
    meta = f.metadata
    if meta.get("label"):
        return meta["label"]
    name = f.name[2:] if f.name.startswith("n_") else f.name
    if f.type in ("bool", bool) and f.default is True:
        name = "no_" + name
    return "--" + name.replace("_", "-")


@cache
def field_docs(cls: type) -> dict[str, str]:
    """Each field's help: its ``opt(doc=...)``, else the comment that ends its line."""
    docs = {f.name: f.metadata.get("doc", "") for f in fields(cls)}
    try:
        source = inspect.getsource(cls)
    except (OSError, TypeError):
        return docs
    last, last_row = None, -1  # the field whose comment the previous line was
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type != tokenize.COMMENT:
            continue
        line = tok.line.strip()
        text = tok.string.lstrip("#").strip()
        name = line.split(":", 1)[0].strip()
        if name in docs and not docs[name]:
            docs[name] = text
            last, last_row = name, tok.start[0]
        elif (line.startswith("#") and last is not None and tok.start[0] == last_row + 1
              and text and not text[0].isupper()):
            docs[last] += " " + text  # the comment goes on, on the next line
            last_row = tok.start[0]
        else:
            last = None
    return docs


def defaults(cls: type) -> dict[str, Any]:
    """``field -> default`` of a spec, the fields of its nested objects included."""
    out = {f.name: (f.default if f.default is not MISSING else f.default_factory())
           for f in fields(cls) if f.default is not MISSING or f.default_factory is not MISSING}
    out.update({f.name: f.default for f in nested_fields(cls)})
    return out


def stored_fields(cls: type) -> dict[str, tuple[str, str, str]]:
    """``setting -> (config.toml section, key, option label)`` of what a run stores."""
    out = {}
    for f in fields(cls):
        if f.metadata.get("stored", True):
            out[f.name] = (f.metadata.get("section") or cls.SECTION,
                           f.metadata.get("key") or f.name, option_label(f))
    for f in nested_fields(cls):
        out[f.name] = (f.metadata["section"], f.metadata["key"], option_label(f))
    return out


def nested_object(cls: type, nest: Nested, settings: Any) -> Any:
    """``nest``'s object from a run's settings (its fields by setting name; a field the spec
    does not take keeps the object's default)."""
    base = nest.cls()
    return nest.cls(**{f.name: settings.get(nest.key(f.name), getattr(base, f.name))
                       for f in fields(nest.cls)})


# --- where and how a run goes (not stored) ----------------------------------------------


@dataclass(frozen=True)
class Threads:
    """How many numba threads simulate; results do not depend on it."""

    threads: int | None = opt(
        None, "numba threads for simulation (default: all cores; results are the same for any "
        "count)", parse="positive_int", metavar="T", stored=False)


@dataclass(frozen=True)
class Simulation(Threads):
    """Where simulations run; results do not depend on any of it."""

    backend: str | None = opt(
        None, "where simulations run: local = numba threads in this process (default), ray = "
        "Ray tasks (pip install 'stratagem[ray]'), pool = worker processes for a Python domain "
        "(--workers); the same seed gives the same numbers on all of them",
        choices=("local", "ray", "pool"), group="simulation backend", stored=False)
    workers: int | None = opt(
        None, "with --backend pool: worker processes (default: $STRATAGEM_WORKERS, else 1)",
        parse="positive_int", metavar="N", group="simulation backend", stored=False)
    address: str | None = opt(
        None, "with --backend ray: the cluster to join ('auto' on a cluster node, or "
        "'ray://HOST:10001'); default: start a local Ray runtime for this command and stop it "
        "at the end", metavar="ADDR", group="simulation backend", stored=False)


@dataclass(frozen=True)
class Session(Simulation):
    """The run directory: a new one (``out``) or one to continue (``resume``)."""

    out: str | None = opt(None, "run directory to create (default: runs/<command>-<timestamp>); "
                          "must not exist or be empty", metavar="DIR", group="run directory",
                          stored=False)
    resume: str | None = opt(None, "continue the run in DIR from its checkpoint, with its "
                             "stored settings", metavar="DIR", group="run directory",
                             stored=False)


_CHECKPOINT_DOC = ("also checkpoint every K iterations (default: by time only, see "
                   "--checkpoint-seconds; always at the end and on Ctrl-C)")
_CHECKPOINT_SECONDS_DOC = ("checkpoint (and write the buffered metrics lines) when S seconds have "
                           "passed since the last checkpoint; 0: every iteration")
_CTF = "capture the flag"
_CONFIG_DOC = ("domain config file ([ctf] fields, own tactics and team tactics, [switching]; see "
               "docs/cli.md), or a shipped one by name: ctf-default, ctf-custom-tactic, ctf-v2, "
               "ctf-all-around "
               "(default: the game stored in the (first) controller file, else the default game)")


@dataclass(frozen=True)
class Game:
    """The capture-the-flag game: a config file, then the team size and horizon on top."""

    config: str | None = opt(None, _CONFIG_DOC, metavar="FILE.toml", group=_CTF,
                             key="config_file")
    team_size: int | None = opt(None, "robots per team, ours and theirs (default: the config's, "
                                "3)", parse="positive_int", metavar="N", group=_CTF)
    horizon: int | None = opt(None, "primitive steps per episode (default: the config's, 100)",
                              parse="positive_int", metavar="H", group=_CTF)


_OWN = "your own simulator (docs/domains.md, Python domains)"
_DOMAIN_ARG_DOC = ("a keyword argument of the domain factory, repeatable, each KEY once; VALUE "
                   "is read as an int, a finite float or a bool (true/false) when it looks like "
                   "one, else a string")


@dataclass(frozen=True)
class Simulator:
    """A domain of the registry (``stratagem.domains.make``): a name or ``MODULE:FACTORY`` /
    ``file.py:FACTORY``, and its kwargs."""

    domain: str | None = opt(
        None, "the game: ctf (capture the flag, the default), a registered domain (a shipped "
        "tabular problem such as dectiger, or a name given to stratagem.domains.register), or "
        "MODULE:FACTORY / FILE.py:FACTORY, a function returning a Python or numba domain "
        "(default for fuse, evaluate and evaluate-matrix: the one stored in the (first) "
        "controller file)", metavar="NAME", group=_OWN, stored=False)
    domain_arg: list | None = opt(None, _DOMAIN_ARG_DOC, metavar="KEY=VALUE", parse="domain_arg",
                                  group=_OWN, stored=False, repeat=True)


@dataclass(frozen=True)
class Checkpointed(Session):
    """A run that checkpoints its G-DICE state (and so can be resumed after Ctrl-C)."""

    checkpoint_every: int | None = opt(None, _CHECKPOINT_DOC, parse="positive_int", metavar="K",
                                       group="run directory")
    checkpoint_seconds: float = opt(CHECKPOINT_SECONDS, _CHECKPOINT_SECONDS_DOC,
                                    parse="nonneg_float", metavar="S", group="run directory")
    gdice: GDiceConfig | None = opt(None, "the G-DICE settings as one GDiceConfig (Python API; "
                                    "the command line sets its fields one by one)", cli=False,
                                    stored=False)


@dataclass(frozen=True)
class Prior:
    """pi(u), the prior the switching weights are drawn from (paper Section IV)."""

    concentration: float | None = opt(None, "pi(u): Dirichlet concentration on every tactic "
                                      "(default: the config's [switching.prior], else 1)",
                                      parse="positive_float", metavar="C")
    stay: float | None = opt(None, "pi(u): extra concentration on keeping the current tactic "
                             f"(default: the config's, else {DEFAULT_STAY:g})", parse="nonneg_float",
                             metavar="S")


@dataclass(frozen=True)
class Polished:
    """G-DICE followed by polish (``stratagem.polish``), unless told not to."""

    POLISH_FIXED = {"seed": "the polish draws its restarts from the G-DICE seed"}

    polish_config: PolishConfig | None = opt(
        None, "the polish settings as one PolishConfig (Python API; the command line sets its "
        "fields one by one, --polish-NAME)", cli=False, stored=False)
    polish: bool = opt(True, "skip polish, the local search over single table entries of the "
                       "best controller that runs after G-DICE by default (exact scores on "
                       "tabular models, a paired test on black boxes): G-DICE alone, as the "
                       "paper ran it")


# --- the commands -----------------------------------------------------------------------

_GDICE_ALL = tuple(GDICE_OPTIONS)
_FUSE_FIXED = {"n_nodes": "the stratagems' nodes", "tied_iterations": "no tied sample could "
               "leave out a switch", "learn_start": "fusion always learns the start node"}


@dataclass(frozen=True)
class SolveSpec(Polished, Checkpointed):
    """``solve``: G-DICE on a tabular Dec-POMDP."""

    SECTION = "solve"
    GDICE = _GDICE_ALL
    FREE = ("iterations", "checkpoint_every", "checkpoint_seconds")  # may differ on resume: same trajectory

    problem: str | None = opt(None, "a .dpomdp file, or the name of a built-in problem (see "
                              "'stratagem problems')", metavar="FILE", positional=True,
                              nargs="?", section="problem", key="file", label="FILE")
    problem_path: str | None = opt(None, cli=False, section="problem", key="path")
    problem_sha256: str | None = opt(None, cli=False, section="problem", key="sha256")
    validate: bool = opt(True, "load a model whose rows do not sum to one (results are then "
                         "undefined)", section="problem")
    horizon: int = opt(DEFAULT_HORIZON, "primitive steps per episode", parse="positive_int",
                       metavar="H", section="problem")
    discount: float | None = opt(None, "discount factor in [0, 1] (default: the file's)",
                                 parse="discount", metavar="G", section="problem")
    score: str = opt("mc", "how G-DICE scores samples: mc = Monte Carlo mean over --episodes, "
                     "exact = the exact finite-horizon value (tabular models)",
                     choices=("mc", "exact"))


@dataclass(frozen=True)
class EvaluateSpec(Simulator, Simulation):
    """``evaluate``: score a saved controller on a tabular model (or a factory domain)."""

    problem: str = opt(None, "a .dpomdp file, or the name of a built-in problem (see "
                       "'stratagem problems'); alone, a controller of a --domain "
                       "MODULE:FACTORY run, scored on its stored domain", metavar="FILE",
                       positional=True, label="FILE")
    controller: str = opt(None, "a controller file", metavar="CONTROLLER.json", positional=True,
                          nargs="?")
    validate: bool = opt(True, "load a model whose rows do not sum to one (results are then "
                         "undefined)")
    horizon: int | None = opt(None, f"primitive steps per episode (default: the controller "
                              f"file's, else {DEFAULT_HORIZON})", parse="positive_int",
                              metavar="H")
    discount: float | None = opt(None, "discount factor in [0, 1] (default: the controller "
                                 "file's, else the model's)", parse="discount", metavar="G")
    by_index: bool = opt(False, "evaluate a controller made for another problem (other names "
                                "or meta.problem) index by index, with a note per difference")
    episodes: int = opt(DEFAULT_EVAL_EPISODES, "simulated episodes", parse="positive_int",
                        metavar="N")
    seed: int = opt(0, "random seed (the stream of a solve run's final re-scoring, so the same "
                    "seed and episode count reproduce its value_mc)", parse="seed", metavar="S")


@dataclass(frozen=True)
class TrainSpec(Polished, Simulator, Game, Checkpointed):
    """``train``: G-DICE against one opponent tactic of capture the flag, a stratagem."""

    SECTION = "train"
    GDICE = _GDICE_ALL
    FREE = ("iterations", "checkpoint_every", "checkpoint_seconds", "compare", "name")

    opponent: str | None = opt(
        None, "the tactic to train against: a team tactic E1..E4 (paper Table 1) or one of the "
        "config file's, an individual tactic (DL, DR, DC, AS, AA: every opponent plays it) or "
        "E(u), the config's switching opponent", metavar="NAME")
    name: str | None = opt(None, "the stratagem's name in its file (default: C1 for E1 ... "
                           "C[NAME] for other opponents)", metavar="NAME")
    compare: bool = opt(True, "skip the comparison with scripted teams and random controllers")
    blind: bool = opt(False, "train with every macro-observation of ours read as 0 (capture "
                      "the flag): the blind twin that says whether looking is worth points; "
                      "the saved controller ignores what it sees")


@dataclass(frozen=True)
class FuseSpec(Simulator, Prior, Game, Checkpointed):
    """``fuse``: stratagem fusion, one controller that switches between stratagems."""

    SECTION = "fuse"
    # the stratagems set the nodes; a fused controller's free entries are its switches,
    # which no tied sample could leave out (tied_iterations has no meaning there); fusion
    # learns which stratagem each robot starts in (learn_start)
    GDICE_FIXED = _FUSE_FIXED
    GDICE = tuple(k for k in _GDICE_ALL if k not in _FUSE_FIXED)
    FREE = ("iterations", "checkpoint_every", "checkpoint_seconds", "compare", "name")

    name: str | None = opt(None, "the fused controller's name (default C(w) for known, "
                           "C(w-hat) for sampled)", metavar="NAME")
    compare: bool = opt(True, "skip scoring each stratagem alone on the training weights")
    stratagems: list = opt([], "two or more stratagems of one team (controller files of train)",
                           metavar="STRATAGEM.json", positional=True, nargs="*")
    stratagem_sha256: list | None = opt(None, cli=False)
    opponent_switching: str | None = opt(
        None, "known: good-for-one C(w) against one u (from --weights, the config's [switching] "
        "weights, or one draw from pi(u)); sampled: good-for-all C(w-hat) against u(1..m) drawn "
        "from pi(u) (or all sets of --weights)", choices=("known", "sampled"))
    weights_samples: int | None = opt(None, f"m, the training weights drawn for sampled "
                                      f"(default {DEFAULT_WEIGHTS_SAMPLES})",
                                      parse="positive_int", metavar="M")
    weights: str | None = opt(None, "switching weights u to train against: .json or .npz (one "
                              "u for known, a stack for sampled; FILE.npz:NAME picks an array)",
                              metavar="FILE", key="weights_file")
    switch_prior: float = opt(DEFAULT_SWITCH_PRIOR, "prior mass on the inter-controller "
                              "transitions, in [0, 1)", parse="switch_prior", metavar="P")
    names: list | None = opt(None, "the stratagems' names, comma-separated (default: from the "
                             "files: C1..C4 for stratagems against E1..E4)",
                             metavar="N1,N2,...", parse="names")
    variant: list | None = opt(None, "with --domain MODULE:FACTORY: a training opponent, the "
                               "domain with these factory arguments on top of --domain-arg; "
                               "repeatable (one: known, several: sampled; default: the "
                               "--domain-arg domain alone)", metavar="KEY=VALUE[,KEY=VALUE]",
                               parse="variant", group=_OWN, stored=False, repeat=True)


@dataclass(frozen=True)
class MatrixSpec(Simulator, Prior, Game, Session):
    """``evaluate-matrix``: every controller against every opponent."""

    SECTION = "evaluate_matrix"

    controllers: list = opt([], "controller files (of train or fuse), one row each",
                            metavar="CONTROLLER.json", positional=True, nargs="+")
    opponents: list = opt([], "stationary opponents, one column each: E1..E4, tactics, the "
                          "config's team tactics; E(u) is the config's (or a fused C(w)'s) "
                          "switching opponent", metavar="NAME", nargs="+")
    switching_weights: list = opt([], "columns E(u) with these weights (.json / .npz, one u or "
                                  "a stack; e.g. a fuse run's weights.json)", metavar="FILE",
                                  nargs="+")
    column: list | None = opt(None, "with --domain MODULE:FACTORY: a column, the domain with "
                              "these factory arguments on top of --domain-arg, named as "
                              "written; repeatable (default: the --domain-arg domain alone)",
                              metavar="KEY=VALUE[,KEY=VALUE]", parse="variant", group=_OWN,
                              repeat=True)
    unseen: int | None = opt(None, "N columns E(u'1..N) against weights drawn from pi(u) on a "
                             "stream training never uses", parse="positive_int", metavar="N")
    names: list | None = opt(None, "row names, comma-separated (default: each file's stored "
                             "name, else its run directory)", metavar="N1,N2,...",
                             parse="names")
    episodes: int = opt(DEFAULT_EVAL_EPISODES, "episodes per cell", parse="positive_int",
                        metavar="N")
    seed: int = opt(0, "random seed of the evaluation episodes and of --unseen", parse="seed",
                    metavar="S")


@dataclass(frozen=True)
class RenderSpec(Game, Threads):
    """``render``: one episode of a controller against an opponent, drawn."""

    controller: str = opt(None, "a deterministic controller file (of train or fuse)",
                          metavar="CONTROLLER.json", positional=True)
    opponent: str = opt(None, "the opponent: E1..E4, a tactic (DL, DR, DC, AS, AA), a team "
                        "tactic of the config, or E(u)", metavar="NAME", required=True)
    seed: int = opt(0, "random seed", parse="seed", metavar="S")
    episode: int = opt(0, "which episode of that seed's stream: the episode 'evaluate' counts "
                       "as number E", parse="nonneg_int", metavar="E")
    out: str = opt(None, "the picture: FILE.gif (an animated replay) or FILE.png (a still of "
                   "the field with every robot's path)", metavar="FILE", required=True)


@dataclass(frozen=True)
class ReproduceSpec(Session):
    """``reproduce``: the paper's experiments (``stratagem.experiments.paper``)."""

    SECTION = "reproduce"

    quick: bool = opt(False, "small budgets that show the whole pipeline in 30-40 s on 2 cores "
                      "(the paper's result shapes are then not expected to hold)")
    seed: int = opt(0, "master seed: the switching weights, the G-DICE training seeds and the "
                    "evaluation streams all derive from it", parse="seed", metavar="S")
    config: str | None = opt(None, "the capture-the-flag game: a domain config file with a [ctf] "
                             "table only (default: today's game; ctf-v2.toml is the old touch "
                             "rule, to compare)", metavar="FILE.toml", key="config_file")
    seeds: int = opt(1, "run master seeds S .. S+N-1, each in its own seedS/ sub-directory, and "
                     "summarise them (summary.md, summary.json: per check the seeds where it "
                     "held, per fitness number its value in each seed)", parse="positive_int",
                     metavar="N")


@dataclass(frozen=True)
class PlotSpec:
    """``plot``: remake a run's figures from its files."""

    run_dir: str = opt(None, "a run directory of any command", metavar="RUN_DIR",
                       positional=True)
    out: str | None = opt(None, "where to write the figures (default: RUN_DIR itself, "
                          "replacing them)", metavar="DIR")
