"""Domain config files (TOML) for capture the flag, and switching-weight files.

A domain config file describes the game and the opponents the CLI plays
against (``--config FILE``; DESIGN.md §7 for the game, paper Section IV for
E(u) and pi(u)). Every table is optional; an empty file is the default game::

    [ctf]              # any field of stratagem.domains.ctf.CTFConfig, e.g.
    speed = 1.0        #   robots cover 1 unit per primitive step
    n_blue = 3         #   our team's size (the agents our controllers drive)

    [tactics.GB]       # your own individual tactic (a finite-state table)
    description = "guard the back row"
    zone = "all"       # "left" | "centre" | "right" | "all" | [x_lo, x_hi]
    [[tactics.GB.states]]
    name = "patrol"
    action = "Sentry(back)"              # or { "Sentry(left)" = 0.7, Tag = 0.3 }
    interrupts = [["intruder", "tag"]]   # (condition, next state) every step
    [[tactics.GB.states]]
    name = "tag"
    action = "Tag"
    on_end = [["always", "patrol"]]      # (condition, next state) when it ends

    [team_tactics]     # your own team tactics: one individual tactic per opponent
    E5 = ["GB", "AS", "GB"]

    [switching]        # the switching opponent E(u) (opponent name "E(u)")
    initial_tactic = -1                  # team tactic index or name per opponent; -1 uniform
    weights = [[[0.8, 0.2], [0.1, 0.9]], ...]   # u[k][s][s'], opponents x S x S
    [switching.prior]  # pi(u): every row u[k, s, :] ~ Dirichlet(concentration + stay * [s' = s])
    concentration = 1.0
    stay = 14.0
    seed = 0

S counts the team tactics in order: the built-in E1..E4 (Table 1), then the
file's own. Unknown tables or keys, wrong types and values out of range are
``ConfigError``s that name the file, the line where it can be found, and the
key. ``stratagem/data/configs/`` ships examples (``ctf-default.toml`` lists
every field with its default).

Switching-weight files (``--weights``, ``--switching-weights``) are ``.json``
(``{"weights": [...]}`` or a bare nested list) or ``.npz`` (an array named
``weights``, ``u``, ``known`` or ``training``, the only array, or the one named
after a colon: ``switching_weights.npz:unseen``), holding one u
``(opponents, S, S)`` or a stack ``(m, opponents, S, S)``. They are read
without pickle.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from stratagem.domains.ctf.weights import load_weights, weights_doc  # noqa: F401 - re-exported
from stratagem.engine.rng import Draw
from stratagem.errors import ConfigError, StratagemError
from stratagem.tomlfile import Locator as _Locator
from stratagem.tomlfile import parse_toml, toml_error  # noqa: F401 - re-exported

SWITCHING = "E(u)"  # the opponent name of the config's switching opponent
CONFIG_DIR = Path(__file__).resolve().parents[2] / "data" / "configs"  # shipped config files
_TOP = ("ctf", "tactics", "team_tactics", "switching")
_TACTIC_KEYS = ("description", "zone", "states")
_STATE_KEYS = ("name", "action", "on_end", "interrupts")
_SWITCHING_KEYS = ("weights", "initial_tactic", "prior")
_PRIOR_KEYS = ("concentration", "stay", "seed")


@dataclass(frozen=True)
class PriorSpec:
    """pi(u) settings of a config file's ``[switching.prior]`` (None: not given)."""

    concentration: float | None = None  # Dirichlet concentration on every tactic
    stay: float | None = None  # extra concentration on the current tactic
    seed: int | None = None  # seeds the draws (default: the command's --seed)


@dataclass(frozen=True)
class DomainSpec:
    """A capture-the-flag game and its opponents, as a config file describes them."""

    ctf: Any  # stratagem.domains.ctf.CTFConfig
    tactics: Mapping[str, Any] = field(default_factory=dict)  # the file's own Tactic objects
    team_tactics: Mapping[str, tuple[str, ...]] = field(default_factory=dict)  # the file's own
    weights: np.ndarray | None = None  # [switching] weights: (opponents, S, S)
    initial_tactic: int | tuple[int, ...] = -1  # E(u)'s start tactic; -1 uniform per episode
    prior: PriorSpec = field(default_factory=PriorSpec)  # [switching.prior]
    source: str = "the default game"  # where it came from, for messages

    # --- the tactic library ---------------------------------------------------------

    def library(self) -> dict[str, Any]:
        """Every individual tactic: the built-in ones, then the file's."""
        from stratagem.domains import ctf

        return {**ctf.TACTICS, **self.tactics}

    def teams(self) -> dict[str, tuple[str, ...]]:
        """Every team tactic in index order s: E1..E4 (Table 1), then the file's."""
        from stratagem.domains import ctf

        return {**{k: tuple(v) for k, v in ctf.TEAM_TACTICS.items()}, **self.team_tactics}

    @property
    def team_tactic_names(self) -> tuple[str, ...]:
        """The S team tactics switching weights range over, in order."""
        return tuple(self.teams())

    def opponent_names(self) -> list[str]:
        """Every name ``opponent`` accepts."""
        return [*self.teams(), *self.library(), SWITCHING]

    # --- domains ----------------------------------------------------------------------

    def opponent(self, name: str, seed: int = 0, blind: bool = False):
        """The Domain against ``name``: a team tactic, an individual tactic, or ``E(u)``
        (``blind``: every macro-observation of ours reads 0, ``make_domain``'s control)."""
        if name == SWITCHING:
            return self.switching(self.known_weights(seed), blind=blind)
        if name not in self.teams() and name not in self.library():
            raise ConfigError(f"unknown opponent {name!r}: expected a team tactic "
                              f"({', '.join(self.teams())}), an individual tactic "
                              f"({', '.join(self.library())}) or {SWITCHING} (the switching "
                              f"opponent: a --config file's [switching] weights, else u drawn "
                              f"from pi(u) with the seed)")
        from stratagem.domains import ctf

        return ctf.make_domain(self.ctf, name, tactics=self.library(),
                               team_tactics=self.teams(), blind=blind)

    def switching(self, u: np.ndarray, initial_tactic: int | Sequence[int] | None = None,
                  blind: bool = False):
        """The Domain against E(u): opponents switch between the team tactics with weights u."""
        from stratagem.domains import ctf

        init = self.initial_tactic if initial_tactic is None else initial_tactic
        return ctf.make_domain(self.ctf, self.team_tactic_names[0], switching=u,
                               initial_tactic=init, tactics=self.library(),
                               team_tactics=self.teams(), blind=blind)

    def switching_prior(self, concentration: float | None = None, stay: float | None = None):
        """pi(u): arguments first, then ``[switching.prior]``, then the defaults."""
        from stratagem.adversary import DEFAULT_STAY, SwitchingPrior

        c = concentration if concentration is not None else self.prior.concentration
        s = stay if stay is not None else self.prior.stay
        return SwitchingPrior(
            self.ctf.n_red, len(self.team_tactic_names),
            float(c if c is not None else self.ctf.dirichlet_concentration),
            float(s if s is not None else DEFAULT_STAY)).validate()

    def draw_seed(self, seed: int) -> int:
        """The seed of draws from pi(u): ``[switching.prior] seed``, else ``seed``."""
        return int(self.prior.seed if self.prior.seed is not None else seed)

    def known_weights(self, seed: int = 0, concentration: float | None = None,
                      stay: float | None = None) -> np.ndarray:
        """E(u)'s u: ``[switching] weights``, else the first draw of pi(u) from ``(seed, 1)``.

        ``training_weights`` continues the same stream, so a known u is never
        among the training draws (as in ``stratagem.experiments.paper``).
        """
        if self.weights is not None:
            return self.weights
        rng = np.random.default_rng([self.draw_seed(seed), Draw.SWITCHING_WEIGHTS])
        return self.switching_prior(concentration, stay).draw(rng)

    def training_weights(self, m: int, seed: int = 0, concentration: float | None = None,
                         stay: float | None = None) -> np.ndarray:
        """u(1..m) drawn from pi(u) (the draws after the known u): ``(m, opponents, S, S)``."""
        prior = self.switching_prior(concentration, stay)
        rng = np.random.default_rng([self.draw_seed(seed), Draw.SWITCHING_WEIGHTS])
        prior.draw(rng)  # the known u
        return np.array(prior.draw_many(m, rng))

    def unseen_weights(self, n: int, seed: int = 0, concentration: float | None = None,
                       stay: float | None = None) -> np.ndarray:
        """n weights from pi(u) on a stream training never uses, ``(seed, 2)``."""
        prior = self.switching_prior(concentration, stay)
        rng = np.random.default_rng([self.draw_seed(seed), Draw.UNSEEN_WEIGHTS])
        return np.array(prior.draw_many(n, rng))

    # --- changes ----------------------------------------------------------------------

    def resize(self, team_size: int | None = None, horizon: int | None = None) -> DomainSpec:
        """The same spec with ``team_size`` robots per team and/or another horizon."""
        changes: dict[str, Any] = {}
        if team_size is not None:
            changes.update(n_blue=int(team_size), n_red=int(team_size))
        if horizon is not None:
            changes["horizon"] = int(horizon)
        if not changes:
            return self
        ctf_cfg = replace(self.ctf, **changes)
        weights = self.weights
        if weights is not None and weights.shape[0] != ctf_cfg.n_red:
            raise ConfigError(
                f"{self.source}: [switching] weights are for {weights.shape[0]} opponents, but "
                f"the team size is {ctf_cfg.n_red}; give weights for {ctf_cfg.n_red} opponents "
                f"or leave --team-size out")
        init = self.initial_tactic
        if isinstance(init, tuple) and len(init) != ctf_cfg.n_red:
            raise ConfigError(
                f"{self.source}: [switching] initial_tactic lists {len(init)} opponents, but the "
                f"team size is {ctf_cfg.n_red}")
        return replace(self, ctf=ctf_cfg)

    def with_weights(self, u: np.ndarray | None) -> DomainSpec:
        """The same spec with ``[switching] weights = u``."""
        return replace(self, weights=None if u is None else np.asarray(u, dtype=np.float64))

    # --- writing back -----------------------------------------------------------------

    def to_doc(self) -> dict[str, Any]:
        """The spec as a config-file document (TOML- and JSON-able); parses back to itself."""
        doc: dict[str, Any] = {"ctf": _plain(self.ctf.as_dict())}
        if self.tactics:
            doc["tactics"] = {name: _tactic_doc(t) for name, t in self.tactics.items()}
        if self.team_tactics:
            doc["team_tactics"] = {k: list(v) for k, v in self.team_tactics.items()}
        sw: dict[str, Any] = {}
        if self.initial_tactic != -1:
            init = self.initial_tactic
            sw["initial_tactic"] = list(init) if isinstance(init, tuple) else init
        if self.weights is not None:
            sw["weights"] = self.weights.tolist()
        prior = {k: getattr(self.prior, k) for k in _PRIOR_KEYS
                 if getattr(self.prior, k) is not None}
        if prior:
            sw["prior"] = prior
        if sw:
            doc["switching"] = sw
        return doc


# --- reading config files ---------------------------------------------------------------


def resolve_config_path(name: str | os.PathLike) -> Path:
    """A path, or the name of a shipped config (``ctf-default`` or ``ctf-default.toml`` ->
    data/configs/ctf-default.toml; a file of that name in the current folder comes first)."""
    path = Path(name)
    if path.exists() or os.sep in str(name):
        return path
    if path.suffix:  # a file name: here, else a shipped config of that file name
        shipped = CONFIG_DIR / path.name
        return shipped if path.suffix == ".toml" and shipped.is_file() else path
    shipped = CONFIG_DIR / f"{name}.toml"
    if shipped.is_file():
        return shipped
    names = ", ".join(shipped_configs()) or "none"
    raise ConfigError(f"--config {name}: no such file, and no shipped config of that name "
                      f"(shipped: {names})")


def shipped_configs() -> list[str]:
    """Names of the config files shipped in ``stratagem/data/configs``."""
    return sorted(p.stem for p in CONFIG_DIR.glob("*.toml")) if CONFIG_DIR.is_dir() else []


def load_domain_config(path: str | os.PathLike) -> DomainSpec:
    """Read and validate a domain config file; every error names the file, line and key."""
    path = resolve_config_path(path)
    where = str(path)
    try:
        text = path.read_bytes().decode("utf-8")
    except OSError as exc:
        raise ConfigError(f"{where}: cannot read the config file: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{where}: byte {exc.start} is not UTF-8 text; a config file is "
                          f"TOML") from None
    return parse_domain_config(parse_toml(text, where), where, text)


def parse_domain_config(doc: Mapping[str, Any], where: str, text: str | None = None, *,
                        stored: bool = False) -> DomainSpec:
    """A ``DomainSpec`` from a parsed config document (``text``: the file, for line numbers).

    ``stored``: the document is a game a run or controller file stored whole; a field
    added since it was written takes the value it was played with
    (``ctf.config.STORED_BEFORE``), not today's default."""
    from stratagem.domains import ctf

    at = _Locator(where, text)
    if not isinstance(doc, Mapping):
        raise ConfigError(f"{where}: expected a table of tables, got {_type(doc)}")
    for key in doc:
        if key not in _TOP:
            line = at.line_of((), key)
            raise ConfigError(f"{where}{f':{line}' if line else ''}: unknown table [{key}]; "
                              f"expected [ctf], [tactics.NAME], [team_tactics] or [switching]")
    table = _table(doc, "ctf", at, ())
    if stored:
        from stratagem.domains.ctf.config import stored_game

        table = stored_game(table)
    ctf_cfg = _parse_ctf(table, at)
    tactics = {name: _parse_tactic(name, body, at)
               for name, body in _table(doc, "tactics", at, ()).items()}
    team_tactics = {}
    for name, members in _table(doc, "team_tactics", at, ()).items():
        if not (isinstance(members, list) and members
                and all(isinstance(x, str) for x in members)):
            raise at.error(("team_tactics",), name, "must be a non-empty list of individual "
                           f"tactic names, e.g. [\"DL\", \"AS\", \"DR\"]; got {_show(members)}")
        team_tactics[name] = tuple(members)
    _check_names(tactics, team_tactics, at)
    spec = DomainSpec(ctf_cfg, tactics, team_tactics, source=where)
    try:
        ctf.compile_tactics(ctf_cfg, spec.library(), spec.teams(), ctf_cfg.n_red)
    except StratagemError as exc:
        raise ConfigError(f"{where}: {exc}") from None
    return _parse_switching(_table(doc, "switching", at, ()), spec, at)


def _parse_ctf(table: Mapping[str, Any], at: _Locator):
    from stratagem.domains.ctf import CTFConfig

    defaults = {f.name: f.default for f in fields(CTFConfig)}
    values = {}
    for key, value in table.items():
        if key not in defaults:
            raise at.error(("ctf",), key, f"unknown key; expected one of {', '.join(defaults)}")
        values[key] = _coerce(value, defaults[key], at, key)
    try:
        return CTFConfig(**values)
    except ConfigError as exc:
        m = re.search(r"CTFConfig\.(\w+)", str(exc))
        key = m.group(1) if m and m.group(1) in values else None
        if key is None:
            raise ConfigError(f"{at.where}: [ctf]: {exc}") from None
        raise at.error(("ctf",), key, str(exc).replace(f"CTFConfig.{key} ", "")) from None


def _coerce(value: Any, default: Any, at: _Locator, key: str) -> Any:
    """``value`` as the type of the field's default, or a ``ConfigError`` naming the key."""
    def fail(expected: str):
        return at.error(("ctf",), key, f"must be {expected}, got {_show(value)} ({_type(value)})")

    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise fail("true or false")
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise fail("an integer")
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise fail("a number")
        if not _finite_number(value):
            raise fail("a finite number")
        return float(value)
    if isinstance(default, tuple) and default and isinstance(default[0], tuple):
        if not (isinstance(value, list) and all(
                isinstance(row, list) and all(isinstance(x, str) for x in row) for row in value)):
            raise fail('a list of lists of point labels, e.g. [["F1", "F2", "M1"], ...]')
        return tuple(tuple(row) for row in value)
    if isinstance(default, tuple):
        ok = isinstance(value, list) and all(_finite_number(x) for x in value)
        if not ok:
            raise fail("a list of numbers, e.g. [1.0, 5.0, 9.0]")
        return tuple(float(x) for x in value)
    if isinstance(default, str):
        if not isinstance(value, str):
            raise fail("a string")
        return value
    raise fail(f"a {type(default).__name__}")  # pragma: no cover - every field is covered above


def _parse_tactic(name: str, body: Any, at: _Locator):
    from stratagem.domains.ctf import Tactic, TacticState

    path = ("tactics", name)
    if not isinstance(body, Mapping):
        raise at.error(("tactics",), name, f"must be a table ([tactics.{name}]), got {_type(body)}")
    for key in body:
        if key not in _TACTIC_KEYS:
            raise at.error(path, key, f"unknown key; expected one of {', '.join(_TACTIC_KEYS)}")
    description = body.get("description", "")
    if not isinstance(description, str):
        raise at.error(path, "description", f"must be a string, got {_type(description)}")
    zone = body.get("zone", "all")
    if isinstance(zone, list):
        if not (len(zone) == 2 and all(_finite_number(x) for x in zone)):
            raise at.error(path, "zone", f"must be a name or [x_lo, x_hi], got {_show(zone)}")
        zone = (float(zone[0]), float(zone[1]))
    elif not isinstance(zone, str):
        raise at.error(path, "zone", f"must be \"left\", \"centre\", \"right\", \"all\" or "
                       f"[x_lo, x_hi], got {_type(zone)}")
    states = body.get("states")
    if not isinstance(states, list) or not states:
        raise at.error(path, "states", f"tactic {name!r} needs at least one "
                       f"[[tactics.{name}.states]] table (name, action, on_end, interrupts)")
    rows = []
    for i, st in enumerate(states):
        where = f"[[tactics.{name}.states]] #{i + 1}"
        if not isinstance(st, Mapping):
            raise ConfigError(f"{at.where}: {where} must be a table, got {_type(st)}")
        for key in st:
            if key not in _STATE_KEYS:
                raise at.error(path + ("states",), key, f"unknown key in {where}; expected one "
                               f"of {', '.join(_STATE_KEYS)}")
        if not isinstance(st.get("name"), str):
            raise ConfigError(f"{at.where}: {where} needs name = \"...\" (a string)")
        action = st.get("action")
        if isinstance(action, Mapping):
            if not all(_finite_number(w) for w in action.values()):
                raise ConfigError(f"{at.where}: {where} action weights must be finite numbers")
            action = {str(k): float(w) for k, w in action.items()}
        elif not isinstance(action, str):
            raise ConfigError(f"{at.where}: {where} needs action = a macro-action or selector "
                              f"name, or a table of weights over names")
        rules = {}
        for key in ("on_end", "interrupts"):
            value = st.get(key, [])
            if not (isinstance(value, list) and all(
                    isinstance(r, list) and len(r) == 2 and all(isinstance(x, str) for x in r)
                    for r in value)):
                raise ConfigError(f"{at.where}: {where} {key} must be a list of "
                                  f"[condition, next state] pairs, got {_show(value)}")
            rules[key] = tuple(tuple(r) for r in value)
        rows.append(TacticState(st["name"], action, rules["on_end"], rules["interrupts"]))
    return Tactic(name, tuple(rows), zone=zone, description=description)


def _check_names(tactics: Mapping, team_tactics: Mapping, at: _Locator) -> None:
    from stratagem.domains import ctf

    for name in tactics:
        if name in ctf.TACTICS or name in ctf.TEAM_TACTICS or name == SWITCHING:
            raise at.error(("tactics",), name, "is a built-in name; give your tactic another one")
    for name in team_tactics:
        if name in ctf.TEAM_TACTICS or name in ctf.TACTICS or name in tactics or name == SWITCHING:
            raise at.error(("team_tactics",), name,
                           "is already a tactic or team tactic; choose another name")


def _parse_switching(table: Mapping[str, Any], spec: DomainSpec, at: _Locator) -> DomainSpec:
    from stratagem.domains import ctf

    for key in table:
        if key not in _SWITCHING_KEYS:
            raise at.error(("switching",), key,
                           f"unknown key; expected one of {', '.join(_SWITCHING_KEYS)}")
    names = spec.team_tactic_names
    n_red = spec.ctf.n_red
    init: int | tuple[int, ...] = -1
    if "initial_tactic" in table:
        init = _initial_tactic(table["initial_tactic"], names, n_red, at)
    weights = None
    if "weights" in table:
        try:
            arr = np.asarray(table["weights"], dtype=np.float64)
        except (TypeError, ValueError):
            raise at.error(("switching",), "weights", "must be nested lists of numbers, "
                           f"opponents x team tactics x team tactics ({n_red} x {len(names)} x "
                           f"{len(names)})") from None
        try:
            weights = ctf.validate_switching(arr, n_red, len(names))
        except StratagemError as exc:
            raise at.error(("switching",), "weights",
                           f"{exc} (team tactics in order: {', '.join(names)})") from None
    prior = PriorSpec()
    if "prior" in table:
        body = table["prior"]
        if not isinstance(body, Mapping):
            raise at.error(("switching",), "prior", "must be a table ([switching.prior])")
        values: dict[str, Any] = {}
        for key, value in body.items():
            if key not in _PRIOR_KEYS:
                raise at.error(("switching", "prior"), key,
                               f"unknown key; expected one of {', '.join(_PRIOR_KEYS)}")
            if key == "seed":
                if not (isinstance(value, int) and not isinstance(value, bool) and value >= 0):
                    raise at.error(("switching", "prior"), key,
                                   f"must be a non-negative integer, got {_show(value)}")
            elif not _finite_number(value):
                raise at.error(("switching", "prior"), key, f"must be a number, got {_show(value)}")
            elif key == "concentration" and not value > 0:
                raise at.error(("switching", "prior"), key, f"must be > 0, got {value}")
            elif key == "stay" and not value >= 0:
                raise at.error(("switching", "prior"), key, f"must be >= 0, got {value}")
            values[key] = value
        prior = PriorSpec(**values)
    return replace(spec, weights=weights, initial_tactic=init, prior=prior)


def _initial_tactic(value: Any, names: Sequence[str], n_red: int, at: _Locator):
    def one(v):
        if isinstance(v, str):
            if v not in names:
                raise at.error(("switching",), "initial_tactic",
                               f"{v!r} is not a team tactic ({', '.join(names)})")
            return names.index(v)
        if isinstance(v, bool) or not isinstance(v, int) or not -1 <= v < len(names):
            raise at.error(("switching",), "initial_tactic",
                           f"must be a team tactic name, an index in [0, {len(names)}) or -1 "
                           f"(uniform per episode), got {_show(v)}")
        return v

    if isinstance(value, list):
        if len(value) != n_red:
            raise at.error(("switching",), "initial_tactic",
                           f"lists {len(value)} entries; expected one per opponent ({n_red})")
        return tuple(one(v) for v in value)
    return one(value)


def _table(doc: Mapping[str, Any], key: str, at: _Locator, path: tuple[str, ...]) -> Mapping:
    value = doc.get(key, {})
    if not isinstance(value, Mapping):
        raise at.error(path, key, f"must be a table ([{key}]), got {_type(value)}")
    return value


def _tactic_doc(t) -> dict[str, Any]:
    states = []
    for st in t.states:
        row: dict[str, Any] = {"name": st.name,
                               "action": st.action if isinstance(st.action, str) else dict(st.action)}
        if st.on_end:
            row["on_end"] = [list(r) for r in st.on_end]
        if st.interrupts:
            row["interrupts"] = [list(r) for r in st.interrupts]
        states.append(row)
    zone = list(t.zone) if isinstance(t.zone, tuple) else t.zone
    return {"description": t.description, "zone": zone, "states": states}


def _plain(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


def _finite_number(value: Any) -> bool:
    """A number, not a boolean, that a float holds finitely (TOML integers are unbounded)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return False
    try:
        return math.isfinite(value)
    except OverflowError:  # an integer beyond the range of a float
        return False


def _type(value: Any) -> str:
    return {bool: "a boolean", int: "an integer", float: "a number", str: "a string",
            list: "a list", dict: "a table"}.get(type(value), type(value).__name__)


def _show(value: Any, width: int = 50) -> str:
    text = repr(value)
    return text if len(text) <= width else text[: width - 3] + "..."
