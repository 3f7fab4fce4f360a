"""Capture the flag: the paper's multi-robot domain (Section VI-A; DESIGN.md §7).

Two teams of 2-3 robots (any n vs m) on a 10 x 18 field split at y = 0: ours
(blue, y < 0) is driven by finite-state controllers over macro-actions; the
opposition (red, y > 0) runs hand-coded tactics inside the black-box
simulator. Each territory has 10 vantage points; each team's flag sits on one
of them, drawn per episode. A capture is the enemy flag carried back into the
own territory (RoboFlag's rule, DESIGN.md §7 version 3): a robot within reach
picks it up, a tagged carrier drops it and it goes back to its point.
``version2()`` (or ``ctf-v2.toml``) is the older game, where touching the flag
scored on a shallower field.

Quick start::

    from stratagem.domains import ctf
    from stratagem.engine import simulate

    domain = ctf.make_domain(opponent="E1")            # stationary E^1 = (DL, DC, DR)
    team = ctf.scripted_controller(domain, "sweep")
    print(simulate(domain, team, n_episodes=100, seed=0).mean)

Macro-actions (29, same set and order for both teams; names are ours):
``Move(bF1)..Move(rB3)`` (all 20 points), ``Sentry(left|right|centre|front|back)``,
``Pincer(rB1..rB3)`` and ``Tag``. Macro-observations: 128, bit j of the index is
letter j of ``a b c d e f g`` (a: in enemy territory at the end; b: enemy flag in
sight; c: opponent within 1.5; d: opponent within 4; e: ally within 3; f: an ally
executes a Pincer; g: carrying the enemy flag), named like ``a0b1c0d0e1f0g0``; bits
b-f flip with ``noise``. The version-2 game has the paper's six bits (64).

Switching opponents E(u): ``make_domain(opponent="E1", switching=u)`` with
``u[k, s, s']`` the probability that opponent k moves from team tactic s to s'
at each of its decision points; ``sample_switching_weights`` draws u from pi(u).

Extension point -- your own tactics, no kernel edit. A tactic is data: a small
finite-state table over the shared macro-actions (``Tactic``, ``TacticState``;
see ``stratagem.domains.ctf.tactics`` and ``docs/ctf.md``). The built-in DL, DR,
DC, AS and AA are written the same way::

    guard = ctf.Tactic("GB", (
        ctf.TacticState("patrol", "Sentry(back)", interrupts=(("intruder", "tag"),)),
        ctf.TacticState("tag", "Tag", on_end=(("always", "patrol"),)),
    ), description="guard the back row")
    domain = ctf.make_domain(
        opponent="E5",
        tactics={**ctf.TACTICS, "GB": guard},
        team_tactics={**ctf.TEAM_TACTICS, "E5": ("GB", "AS", "GB")},
    )
"""

from stratagem.domains.ctf import _cache  # noqa: F401  (first: drops stale numba caches)
from stratagem.domains.ctf.config import (
    MAX_STEPS,
    MAX_TEAM,
    VERSION2,
    CTFConfig,
    macro_action_names,
    version2,
)
from stratagem.domains.ctf.domain import (
    MODULE,
    OBS_BITS,
    CTFSnapshot,
    decode_snapshot,
    episode_outcome,
    make_domain,
    obs_bits,
    obs_letters,
    obs_names,
    param_tables,
    reward_range,
    sample_switching_weights,
    scripted_controller,
    validate_switching,
    with_switching,
)
from stratagem.domains.ctf.info import CTFInfo
from stratagem.domains.ctf.tactics import (
    CONDITIONS,
    SELECTORS,
    TACTICS,
    TEAM_TACTICS,
    Tactic,
    TacticState,
    compile_tactics,
)

__all__ = [
    "CONDITIONS", "CTFConfig", "CTFInfo", "CTFSnapshot", "MAX_STEPS", "MAX_TEAM", "MODULE", "OBS_BITS",
    "SELECTORS", "TACTICS", "TEAM_TACTICS", "Tactic", "TacticState", "compile_tactics", "decode_snapshot",
    "episode_outcome", "macro_action_names", "make_domain", "obs_bits", "obs_names",
    "param_tables", "reward_range", "sample_switching_weights", "scripted_controller", "validate_switching",
    "with_switching", "VERSION2", "version2", "obs_letters",
]
