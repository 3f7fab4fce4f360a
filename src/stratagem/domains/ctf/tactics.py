"""Opponent tactics as data: small finite-state tables over the shared macro-actions.

The paper's black-box simulators (Section VI-A, Table 1) are hand-coded
opponent tactics. Here every tactic, built-in or a user's, is a ``Tactic``: a
list of ``TacticState`` rows that the simulator (``sim.py``) interprets, so a new
tactic is a few lines of Python and needs no change to any jitted code:

- a state emits a macro-action (team-relative name such as ``"Sentry(left)"``,
  ``"Move(enemy.F3)"``, ``"Pincer(enemy.B2)"``, ``"Tag"``), a *selector*
  resolved when the state is entered (``"lookout"``, ``"attack"``,
  ``"retreat"``, ``"hold"``), or a weighted mix ``{"Sentry(left)": 0.7, "Tag": 0.3}``;
- ``on_end`` rules ``(condition, next state)`` are tried in order when its
  macro-action ends (a decision point); if none holds the robot stays in the state;
- ``interrupts`` ``(condition, next state)`` are checked at every primitive
  step; the first that holds aborts the macro-action and starts the next state's.

Conditions (prefix ``"not "`` to negate) are the robot's own exact sensing:
``always``, ``flag_known``, ``flag_seen``, ``enemy_close``, ``enemy_near``,
``intruder``, ``intruder_in_zone``, ``in_enemy_territory``, ``in_own_territory``,
``ally_near``, ``ally_pincer``, ``threatened``, ``out_of_action``, ``carrying`` (the
robot holds the enemy flag), ``flag_taken`` (an opponent holds the own flag) and
``carrier_near`` (that opponent within ``chase_range``; all three only ever hold under
the carry rule, ``CTFConfig.carry_home``). A tactic's
``zone`` (an x-interval: ``"left"``, ``"centre"``, ``"right"``, ``"all"`` or
``(x_lo, x_hi)``) bounds ``intruder_in_zone`` and whom its Tags pursue.

A *team tactic* names one individual tactic per opponent robot (R1, R2, R3; a
smaller team takes the first ones, a larger one cycles).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from stratagem.domains.ctf import sim
from stratagem.domains.ctf.config import CTFConfig, macro_action_names
from stratagem.errors import ValidationError

CONDITIONS = {
    "always": sim.C_ALWAYS,
    "flag_known": sim.C_FLAG_KNOWN,
    "flag_seen": sim.C_FLAG_SEEN,
    "enemy_close": sim.C_ENEMY_CLOSE,
    "enemy_near": sim.C_ENEMY_NEAR,
    "intruder": sim.C_INTRUDER,
    "intruder_in_zone": sim.C_INTRUDER_IN_ZONE,
    "in_enemy_territory": sim.C_IN_ENEMY,
    "in_own_territory": sim.C_IN_OWN,
    "ally_near": sim.C_ALLY_NEAR,
    "ally_pincer": sim.C_ALLY_PINCER,
    "threatened": sim.C_THREATENED,
    "out_of_action": sim.C_OUT,
    "carrying": sim.C_CARRYING,
    "flag_taken": sim.C_FLAG_TAKEN,
    "carrier_near": sim.C_CARRIER_NEAR,
}
SELECTORS = {
    "lookout": sim.SEL_LOOKOUT,  # Move to the nearest flag candidate not yet ruled out
    "attack": sim.SEL_ATTACK,  # Move to the known flag (unknown: Pincer on a back-row point)
    "retreat": sim.SEL_RETREAT,  # Move to the nearest own point at least retreat_depth deep
    "hold": sim.SEL_HOLD,  # Move to the nearest own vantage point
}


@dataclass(frozen=True)
class TacticState:
    """One row of a tactic's finite-state table."""

    name: str  # what rules refer to
    action: str | Mapping[str, float]  # macro-action or selector name, or weights over names
    on_end: tuple[tuple[str, str], ...] = ()  # (condition, next state) when the action ends
    interrupts: tuple[tuple[str, str], ...] = ()  # (condition, next state), every step


@dataclass(frozen=True)
class Tactic:
    """An individual opponent tactic: a finite-state table (the first state starts)."""

    name: str  # e.g. "DL"
    states: tuple[TacticState, ...]  # the table's rows
    zone: str | tuple[float, float] = "all"  # x-interval guarded: Tag targets, intruder_in_zone
    description: str = ""  # one line for reports


def _defender(name: str, zone: str, where: str, inside: str) -> Tactic:
    """A defender: Sentry over its zone, Tag an intruder in it or a carrier of the own flag
    in sight, then back to the Sentry."""
    return Tactic(
        name,
        (
            TacticState("patrol", f"Sentry({zone})",
                        interrupts=(("carrier_near", "tag"), ("intruder_in_zone", "tag"))),
            TacticState("tag", "Tag", on_end=(("always", "patrol"),)),
        ),
        zone=zone,
        description=f"defend {where}: Sentry({zone}), Tag any intruder in {inside}, chase a "
                    "carrier of the own flag in sight",
    )


TACTICS: dict[str, Tactic] = {
    "DL": _defender("DL", "left", "the left flank", "the flank"),
    "DR": _defender("DR", "right", "the right flank", "the flank"),
    "DC": _defender("DC", "centre", "the middle front", "the centre"),
    "AS": Tactic(
        "AS",
        (
            TacticState("look", "lookout", on_end=(("flag_known", "attack"),),
                        interrupts=(("carrying", "return"), ("flag_known", "attack"))),
            TacticState("attack", "attack", interrupts=(("carrying", "return"),)),
            TacticState("return", "hold",
                        on_end=(("carrying", "return"), ("flag_known", "attack"),
                                ("always", "look"))),
        ),
        description="look from enemy vantage points until the flag is found, go for it, carry "
                    "it home",
    ),
    "AA": Tactic(
        "AA",
        (
            TacticState("look", "lookout", on_end=(("flag_known", "attack"),),
                        interrupts=(("threatened", "retreat"), ("carrying", "return"),
                                    ("flag_known", "attack"))),
            TacticState("attack", "attack",
                        interrupts=(("threatened", "retreat"), ("carrying", "return"))),
            TacticState("retreat", "retreat",
                        on_end=(("carrying", "return"), ("flag_known", "attack"),
                                ("always", "look"))),
            TacticState("return", "hold",
                        on_end=(("carrying", "return"), ("flag_known", "attack"),
                                ("always", "look"))),
        ),
        description="as AS, but retreat to a safe own point when an opponent is close, then resume",
    ),
}

TEAM_TACTICS: dict[str, tuple[str, ...]] = {  # the paper's Table 1, robots R1, R2, R3
    "E1": ("DL", "DC", "DR"),
    "E2": ("DL", "AS", "DR"),
    "E3": ("AA", "DC", "AS"),
    "E4": ("AS", "AA", "AS"),
}


@dataclass(frozen=True)
class CompiledTactics:
    """The tactic tables as the simulator reads them (see ``sim.py`` for the shapes)."""

    tactic_names: tuple[str, ...]
    state_names: tuple[tuple[str, ...], ...]  # per tactic
    team_tactic_names: tuple[str, ...]
    members: tuple[tuple[str, ...], ...]  # per team tactic: the tactic of each opponent
    tac_cdf: np.ndarray  # (T, Q, C) float64
    tac_fixed: np.ndarray  # (T, Q) int64
    tac_end: np.ndarray  # (T, Q, J, 3) int64
    tac_int: np.ndarray  # (T, Q, I, 3) int64
    tac_zone: np.ndarray  # (T, 2) float64
    team_tac: np.ndarray  # (S, m) int64


def choice_names(config: CTFConfig) -> tuple[str, ...]:
    """What a tactic state may emit: relative macro-action names, then the selectors."""
    return macro_action_names(config) + tuple(SELECTORS)


def _parse_condition(text: str, where: str) -> tuple[int, int]:
    words = text.strip().split()
    negate = 0
    if len(words) == 2 and words[0] == "not":
        negate, words = 1, words[1:]
    if len(words) != 1 or words[0] not in CONDITIONS:
        raise ValidationError(
            f"{where}: condition {text!r} is not one of {sorted(CONDITIONS)} (optionally 'not ...')"
        )
    return CONDITIONS[words[0]], negate


def _rules(rules, states: dict[str, int], where: str) -> list[tuple[int, int, int]]:
    out = []
    for i, rule in enumerate(rules):
        if len(rule) != 2:
            raise ValidationError(f"{where}[{i}]: expected (condition, next state), got {rule!r}")
        cond, neg = _parse_condition(rule[0], f"{where}[{i}]")
        if rule[1] not in states:
            raise ValidationError(
                f"{where}[{i}]: next state {rule[1]!r} is not one of {sorted(states)}"
            )
        out.append((cond, neg, states[rule[1]]))
    return out


def compile_tactics(
    config: CTFConfig,
    tactics: Mapping[str, Tactic],
    team_tactics: Mapping[str, Sequence[str]],
    n_opponents: int,
) -> CompiledTactics:
    """Turn tactics and team tactics into the simulator's tables; raise ``ValidationError``."""
    if not tactics:
        raise ValidationError("tactics: at least one tactic is needed")
    if not team_tactics:
        raise ValidationError("team_tactics: at least one team tactic is needed")
    for key, tac in tactics.items():
        if not isinstance(tac, Tactic):
            raise ValidationError(f"tactic {key!r}: expected a Tactic, got {type(tac).__name__}")
        if not tac.states:
            raise ValidationError(f"tactic {key!r}: needs at least one state")
    names = choice_names(config)
    index = {n: i for i, n in enumerate(names)}
    tactic_names = tuple(tactics)
    n_t = len(tactic_names)
    n_q = max(max(len(t.states), 1) for t in tactics.values())
    n_j = max(1, max((len(s.on_end) for t in tactics.values() for s in t.states), default=1))
    n_i = max(1, max((len(s.interrupts) for t in tactics.values() for s in t.states), default=1))
    tac_cdf = np.zeros((n_t, n_q, len(names)))
    tac_cdf[:, :, :] = 1.0
    tac_fixed = np.full((n_t, n_q), index["hold"], dtype=np.int64)  # padding rows: hold
    tac_end = np.full((n_t, n_q, n_j, 3), -1, dtype=np.int64)
    tac_int = np.full((n_t, n_q, n_i, 3), -1, dtype=np.int64)
    tac_zone = np.zeros((n_t, 2))
    state_names = []
    for t, key in enumerate(tactic_names):
        tac = tactics[key]
        where = f"tactic {key!r}"
        states = {}
        for q, st in enumerate(tac.states):
            if st.name in states:
                raise ValidationError(f"{where}: state name {st.name!r} is used twice")
            states[st.name] = q
        state_names.append(tuple(states))
        try:
            tac_zone[t] = config.zone(tac.zone)
        except Exception as exc:  # ConfigError -> name the tactic
            raise ValidationError(f"{where}: zone: {exc}") from exc
        for q, st in enumerate(tac.states):
            sw = f"{where}, state {st.name!r}"
            weights = {st.action: 1.0} if isinstance(st.action, str) else dict(st.action)
            row = np.zeros(len(names))
            for name, w in weights.items():
                if name not in index:
                    raise ValidationError(
                        f"{sw}: action {name!r} is not a macro-action or selector; expected one "
                        f"of {', '.join(names)}"
                    )
                if not np.isfinite(w) or w < 0:
                    raise ValidationError(f"{sw}: action weight of {name!r} must be >= 0, got {w}")
                row[index[name]] += float(w)
            if row.sum() <= 0:
                raise ValidationError(f"{sw}: action weights sum to zero")
            row /= row.sum()
            tac_cdf[t, q] = np.cumsum(row)
            nz = np.flatnonzero(row)
            tac_fixed[t, q] = nz[0] if nz.size == 1 else -1
            for i, rule in enumerate(_rules(st.on_end, states, f"{sw}: on_end")):
                tac_end[t, q, i] = rule
            for i, rule in enumerate(_rules(st.interrupts, states, f"{sw}: interrupts")):
                tac_int[t, q, i] = rule
    team_names = tuple(team_tactics)
    team_tac = np.zeros((len(team_names), n_opponents), dtype=np.int64)
    members = []
    for s, key in enumerate(team_names):
        mem = tuple(team_tactics[key])
        if not mem:
            raise ValidationError(f"team tactic {key!r}: names no individual tactic")
        for name in mem:
            if name not in tactics:
                raise ValidationError(
                    f"team tactic {key!r}: {name!r} is not one of the tactics {list(tactic_names)}"
                )
        chosen = tuple(mem[j % len(mem)] for j in range(n_opponents))
        members.append(chosen)
        team_tac[s] = [tactic_names.index(n) for n in chosen]
    return CompiledTactics(
        tactic_names, tuple(state_names), team_names, tuple(members),
        np.ascontiguousarray(tac_cdf), tac_fixed, tac_end, tac_int, tac_zone, team_tac,
    )
