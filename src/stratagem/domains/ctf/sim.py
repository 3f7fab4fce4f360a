"""The capture-the-flag black-box simulator: the numba functions of the Domain interface.

This module is what ``Domain.module`` names (``stratagem.engine.domain``): the
engine's one rollout loop calls ``make_state``, ``reset``, ``step`` and
``snapshot`` below. The rules are DESIGN.md §7 (paper Section VI-A); every
number lives in ``params`` (built by ``stratagem.domains.ctf.make_domain``), so
another opponent, other switching weights or another config never recompile.

One primitive step, in order:

1. our robots whose macro-action was just chosen (``started``) begin it;
2. each opponent at a decision point (its macro-action ended last step, or
   ``reconsider_steps`` steps passed since its last decision point) may switch
   team tactic (``u[k, s, :]``); at a macro-action's end it moves its tactic's
   finite-state table on and starts the next macro-action, inside one it keeps
   its macro-action unless it switched; then every active opponent checks its
   state's interrupts (e.g. "intruder in my zone -> Tag");
3. every active Tag picks its target: the nearest opposing robot inside the
   tagger's own territory, within ``far_range``, inside the tagger's zone; none
   ends the Tag;
4. all active robots move at once, ``speed`` per step in straight lines (a leg
   that reaches its waypoint stops there, so a leg of length d takes ceil(d / speed)
   steps; a zero-length macro-action still lasts one step);
5. catches: a Tag whose target is now within ``tag_range`` and still in the
   tagger's territory tags it: the victim respawns at its start, is out of
   action for ``out_steps`` steps and its macro-action ends, as does the Tag;
   a tagged carrier drops the flag, which goes back to its point; the tagger
   sits out ``tag_cooldown`` steps where it is (0 by default); Tags also end
   after ``tag_steps`` steps;
6. captures. The carry rule (``carry_home``, version 3, RoboFlag's): a robot
   within ``capture_range`` of the enemy flag lying at its point picks it up
   (one carrier per flag, the lowest index first), and the team scores when its
   carrier is inside its own territory. The touch rule (version 2): a robot
   within ``capture_range`` of the enemy flag scores. A score ends the game; both
   teams scoring in the same step is a draw, no flag reward;
7. sensing: condition bits for every robot (bits b-f of our macro-observations
   are OR-ed over the macro-action: the state it starts in and the state after
   each of its steps; bit g, carrying the enemy flag, is read at the end), and the
   opponents' flag knowledge.

A Tag pursues the robot that carries the tagger's own flag first when it is within
``chase_range``, in any zone of the tagger's territory; otherwise the nearest
intruder as in step 3. A carried
flag is where its carrier is (for sight).

Rewards (our team): ``-step_cost`` per robot of ours per step, ``+tag_reward``
per enemy we tag, ``-tagged_penalty`` per robot of ours tagged,
``+capture_reward`` / ``-captured_penalty`` for the capture.

Macro-actions are indexed team-relative (the same set for both teams; for our
team "own" is blue, so the relative index is the absolute one):
``0..2K-1`` Move(point), ``2K..2K+4`` Sentry(loop), then ``B`` Pincers (one per
enemy back-row point), then Tag. An opponent's tactic may also emit a
*selector* (index ``>= n_macro``) that resolves to a macro-action at run time
(``SEL_*`` in ``sim_layout``). See ``tactics.py`` for the tactic tables.

The constants of the memory layout live in ``sim_layout`` (re-exported here, so
``sim.PI_K`` and the like still work), the opponents' tactic interpreter and the
sensing in ``sim_tactics``; this module keeps the Domain interface and the step.

Speed: numba updates an array's reference count atomically each time the array
crosses a call boundary, which took ~40% of the step time. So ``params`` is two
flat arrays (floats ``pf``, ints ``pi``) whose blocks are found through offsets
in ``pi``'s header, the state is three arrays, small helpers are inlined, and
every function but ``make_state`` is compiled without reference counting
(``_nrt=False``): none of them allocates, and the engine's loop holds the
references. (An allocation inside them fails to compile, which keeps it so.)
"""

# ruff: noqa: F403, F405 - the layout's constants come in by the star import from sim_layout

from __future__ import annotations

import numpy as np
from numba import njit

from stratagem.compat import njit_no_nrt
from stratagem.domains.ctf.sim_layout import *  # the layout, re-exported: sim.PI_K, ...
from stratagem.domains.ctf.sim_layout import _EPS
from stratagem.domains.ctf.sim_tactics import (
    _begin,
    _choose,
    _d2_to,
    _draw_cdf,
    _next_state,
    _obs_bits,
    _reconsider,
    _sees,
    _sense,
    _waypoint,
)
from stratagem.engine.rng import uniform

# See the module docstring (Speed) for why the simulator is compiled without NRT.
_jit = njit_no_nrt(cache=True)  # numba's private _nrt=False, kept in stratagem.compat
_inline = njit_no_nrt(cache=True, inline="always")


@njit(cache=True)
def make_state(params):
    """One episode's state: per-robot ints, per-robot floats, globals."""
    pi = params[1]
    n, m = pi[PI_N_BLUE], pi[PI_N_RED]
    return (
        np.zeros((n + m, N_I), dtype=np.int64),
        np.zeros((n + m, N_F + max(n, m)), dtype=np.float64),
        np.zeros(N_G, dtype=np.int64),
    )


@_jit
def reset(params, state, rng):
    """Draw both flags, put every robot on its start, start the opponents' tactics."""
    pf, pi = params
    ist, fst, g = state
    n_blue = pi[PI_N_BLUE]
    n_red = pi[PI_N_RED]
    k = pi[PI_K]
    ist[:, :] = 0
    fst[:, :] = 0.0
    g[:] = 0
    g[G_HOLD_RED] = -1
    g[G_HOLD_BLUE] = -1
    g[G_FLAG_BLUE] = _draw_cdf(rng, pf, pi[PO_FLAGCDF], k)
    g[G_FLAG_RED] = _draw_cdf(rng, pf, pi[PO_FLAGCDF], k)
    o_home = pi[PO_HOME]
    for r in range(n_blue + n_red):
        fst[r, F_X] = pf[o_home + 2 * r]
        fst[r, F_Y] = pf[o_home + 2 * r + 1]
        _face_enemy(fst, r, r < n_blue)
        ist[r, I_ACT] = -1
        ist[r, I_TGT] = -1
        ist[r, I_KNOWN] = -1
        ist[r, I_CAND] = pi[PI_CAND_MASK]
        ist[r, I_TEAMTAC] = -1
        ist[r, I_TACTIC] = -1
    shared = _draw_cdf(rng, pf, pi[PO_SCDF], pi[PI_N_TEAM])  # the team starts together in E_s
    for j in range(n_red):
        r = n_blue + j
        s = pi[pi[PO_INIT] + j]
        if s < 0:
            s = shared
        ist[r, I_TEAMTAC] = s
        ist[r, I_TACTIC] = pi[pi[PO_TEAM] + s * n_red + j]
    _sense(pf, pi, ist, fst, g)
    for r in range(n_blue, n_blue + n_red):
        _choose(pf, pi, ist, fst, r, rng)


@_inline
def _head(fst, r, dx, dy, f):
    """Robot r's heading after a move along (dx, dy); f is 1 / the length of (dx, dy)."""
    fst[r, F_HX] = dx * f
    fst[r, F_HY] = dy * f


@_inline
def _face_enemy(fst, r, blue):
    """A robot at its start faces the enemy territory (ours lies at y < 0)."""
    fst[r, F_HX] = 0.0
    fst[r, F_HY] = 1.0 if blue else -1.0


@_inline
def _move(pf, pi, ist, fst, r, team, tag_act, speed):
    """Move robot r one step along its macro-action; mark it done when the action ends."""
    x, y = fst[r, F_X], fst[r, F_Y]
    act = ist[r, I_ACT]
    if act == tag_act:  # towards this step's pursuit point
        dx = fst[r, F_TX] - x
        dy = fst[r, F_TY] - y
        d2 = dx * dx + dy * dy
        if d2 <= 0.0:
            return
        f = speed / np.sqrt(d2)
        _head(fst, r, dx, dy, f / speed)
        if d2 <= speed * speed + _EPS:
            fst[r, F_X] = fst[r, F_TX]
            fst[r, F_Y] = fst[r, F_TY]
        else:
            fst[r, F_X] = x + dx * f
            fst[r, F_Y] = y + dy * f
        return
    role = pi[pi[PO_ROLE] + r]
    phase = ist[r, I_PHASE]
    tx, ty, last = _waypoint(pf, pi, team, act, phase, role)
    dx = tx - x
    dy = ty - y
    d2 = dx * dx + dy * dy
    while d2 <= _EPS and phase < last:  # skip legs of length zero
        phase += 1
        tx, ty, last = _waypoint(pf, pi, team, act, phase, role)
        dx = tx - x
        dy = ty - y
        d2 = dx * dx + dy * dy
    f = 0.0
    if d2 > 0.0:
        f = speed / np.sqrt(d2)
        _head(fst, r, dx, dy, f / speed)
    if d2 <= speed * speed * (1.0 + 1e-9) + _EPS:
        fst[r, F_X] = tx
        fst[r, F_Y] = ty
        if phase >= last:
            ist[r, I_DONE] = 1
        else:
            phase += 1
    else:
        fst[r, F_X] = x + dx * f
        fst[r, F_Y] = y + dy * f
    ist[r, I_PHASE] = phase


@_jit
def step(params, state, actions, started, obs, done, rng):
    """One primitive step of the game (see the module docstring for the order)."""
    pf, pi = params
    ist, fst, g = state
    n_blue = pi[PI_N_BLUE]
    n_robots = n_blue + pi[PI_N_RED]
    tag_act = pi[PI_N_MACRO] - 1
    g[G_CAP_BLUE] = 0
    g[G_CAP_RED] = 0
    g[G_TAGS_BLUE] = 0
    g[G_TAGS_RED] = 0
    # 1. our robots begin newly chosen macro-actions; out-of-action robots count down
    for r in range(n_blue):
        if started[r]:
            _begin(ist, r, actions[r])
            ist[r, I_ACC] = _obs_bits(ist[r, I_SENSE])  # what it senses as it starts counts
    for r in range(n_robots):
        ist[r, I_TAGGED] = 0
        ist[r, I_DONE] = 0
        if ist[r, I_OUT] > 0:
            ist[r, I_OUT] -= 1
            ist[r, I_FROZEN] = 1
        else:
            ist[r, I_FROZEN] = 0
    # 2. the opponents decide (maybe switching tactic), then check their interrupts
    n_end, n_int = pi[PI_N_END], pi[PI_N_INT]
    reconsider = pi[PI_RECONSIDER]
    for r in range(n_blue, n_robots):
        if ist[r, I_NEEDDEC]:
            ist[r, I_NEEDDEC] = 0
            ist[r, I_SINCE] = 0
            if not _reconsider(pf, pi, ist, fst, r, r - n_blue, rng):
                q = _next_state(pi, PO_END, n_end, ist[r, I_TACTIC], ist[r, I_FSM],
                                ist[r, I_SENSE])
                if q >= 0:
                    ist[r, I_FSM] = q
            _choose(pf, pi, ist, fst, r, rng)
        elif ist[r, I_SINCE] >= reconsider and not ist[r, I_FROZEN]:
            ist[r, I_SINCE] = 0  # a decision point inside a long macro-action
            if _reconsider(pf, pi, ist, fst, r, r - n_blue, rng):
                _choose(pf, pi, ist, fst, r, rng)
        ist[r, I_SINCE] += 1
        if not ist[r, I_FROZEN]:
            q = _next_state(pi, PO_INT, n_int, ist[r, I_TACTIC], ist[r, I_FSM], ist[r, I_SENSE])
            if q >= 0 and q != ist[r, I_FSM]:
                ist[r, I_FSM] = q
                _choose(pf, pi, ist, fst, r, rng)
    # 3. every active Tag picks its target (positions at the start of the step)
    far2 = pf[PF_FAR2] + _EPS
    o_zone = pi[PO_ZONE]
    for r in range(n_robots):
        if ist[r, I_FROZEN] or ist[r, I_ACT] != tag_act:
            continue
        blue = r < n_blue
        if blue:
            zlo, zhi = -1e300, 1e300
            o_lo, o_hi = n_blue, n_robots
        else:
            zlo = pf[o_zone + 2 * ist[r, I_TACTIC]] - _EPS
            zhi = pf[o_zone + 2 * ist[r, I_TACTIC] + 1] + _EPS
            o_lo, o_hi = 0, n_blue
        best = -1
        best_d2 = far2
        thief = g[G_HOLD_BLUE] if blue else g[G_HOLD_RED]  # carries the tagger's own flag
        if (thief >= 0 and fst[r, N_F + thief - o_lo] <= pf[PF_CHASE2] + _EPS
                and (blue or _sees(pf, fst, r, thief, fst[r, N_F + thief - o_lo]))):
            best = thief  # a carrier in chase range is chased first, whatever the zone
        else:
            for o in range(o_lo, o_hi):
                oy = fst[o, F_Y]
                if ((oy < 0) if blue else (oy > 0)) and zlo <= fst[o, F_X] <= zhi:
                    d2 = fst[r, N_F + o - o_lo]
                    if d2 <= best_d2 and (blue or _sees(pf, fst, r, o, d2)):
                        best_d2 = d2
                        best = o
        ist[r, I_TGT] = best
        if best < 0:
            ist[r, I_DONE] = 1  # no intruder left
        else:
            fst[r, F_TX] = fst[best, F_X]
            fst[r, F_TY] = fst[best, F_Y]
    # 4. everyone moves at once
    speed = pf[PF_SPEED]
    for r in range(n_robots):
        if not ist[r, I_FROZEN] and not ist[r, I_DONE]:
            _move(pf, pi, ist, fst, r, 0 if r < n_blue else 1, tag_act, speed)
    # 5. catches
    reward = 0.0
    tag2 = pf[PF_TAG2] + _EPS
    o_home = pi[PO_HOME]
    for r in range(n_robots):
        v = ist[r, I_TGT]
        if v < 0 or ist[r, I_FROZEN] or ist[r, I_TAGGED] or ist[r, I_ACT] != tag_act:
            continue
        vy = fst[v, F_Y]
        if ist[v, I_TAGGED] or not ((vy < 0) if r < n_blue else (vy > 0)):
            continue
        dx = fst[r, F_X] - fst[v, F_X]
        dy = fst[r, F_Y] - vy
        if dx * dx + dy * dy > tag2:
            continue
        ist[v, I_TAGGED] = 1
        ist[v, I_DONE] = 1
        ist[v, I_OUT] = pi[PI_OUT_STEPS]
        fst[v, F_TAGX] = fst[v, F_X]
        fst[v, F_TAGY] = vy
        if g[G_HOLD_RED] == v:  # a tagged carrier drops the flag: it goes back to its point
            g[G_HOLD_RED] = -1
        elif g[G_HOLD_BLUE] == v:
            g[G_HOLD_BLUE] = -1
        fst[v, F_X] = pf[o_home + 2 * v]
        fst[v, F_Y] = pf[o_home + 2 * v + 1]
        _face_enemy(fst, v, v < n_blue)
        ist[r, I_DONE] = 1
        ist[r, I_OUT] = pi[PI_TAG_COOL]  # the tagger sits out where it is (0: not at all)
        if r < n_blue:
            g[G_TAGS_BLUE] += 1
            reward += pf[PF_TAG_REWARD]
        else:
            g[G_TAGS_RED] += 1
            reward -= pf[PF_TAGGED_PENALTY]
    # 6. Tag time limits and captures
    tag_steps = pi[PI_TAG_STEPS]
    cap2 = pf[PF_CAP2] + _EPS
    k = pi[PI_K]
    flag_of_red = k + g[G_FLAG_RED]  # team-relative for blue
    flag_of_blue = k + g[G_FLAG_BLUE]  # team-relative for red
    carry = pi[PI_CARRY] != 0
    for r in range(n_robots):
        if ist[r, I_FROZEN] or ist[r, I_TAGGED]:
            continue
        ist[r, I_ELAPSED] += 1
        if ist[r, I_ACT] == tag_act and ist[r, I_ELAPSED] >= tag_steps:
            ist[r, I_DONE] = 1
        if r < n_blue:
            if (g[G_HOLD_RED] < 0
                    and _d2_to(pf, pi, 0, flag_of_red, fst[r, F_X], fst[r, F_Y]) <= cap2):
                if carry:
                    g[G_HOLD_RED] = r  # picked up: it scores once it is carried home
                else:
                    g[G_CAP_BLUE] = 1
        elif (g[G_HOLD_BLUE] < 0
              and _d2_to(pf, pi, 1, flag_of_blue, fst[r, F_X], fst[r, F_Y]) <= cap2):
            if carry:
                g[G_HOLD_BLUE] = r
            else:
                g[G_CAP_RED] = 1
    if carry:  # a carrier inside its own territory scores
        h = g[G_HOLD_RED]
        if h >= 0 and fst[h, F_Y] < 0:
            g[G_CAP_BLUE] = 1
        h = g[G_HOLD_BLUE]
        if h >= 0 and fst[h, F_Y] > 0:
            g[G_CAP_RED] = 1
    terminal = False
    if g[G_CAP_BLUE] and g[G_CAP_RED]:
        terminal = True  # both teams capture in the same step: a draw, no flag reward
    elif g[G_CAP_BLUE]:
        reward += pf[PF_CAPTURE_REWARD]
        terminal = True
    elif g[G_CAP_RED]:
        reward -= pf[PF_CAPTURED_PENALTY]
        terminal = True
    reward -= pf[PF_STEP_COST] * n_blue
    # 7. sensing, our macro-observations, the opponents' next decisions
    _sense(pf, pi, ist, fst, g)
    noise = pf[PF_NOISE]
    for r in range(n_blue):
        d = ist[r, I_DONE] != 0
        done[r] = d
        if d:
            acc = ist[r, I_ACC]
            o = 1 if fst[r, F_Y] > 0 else 0
            for bit in range(1, N_OBS_BITS):
                v = (acc >> bit) & 1
                if uniform(rng) < noise:
                    v ^= 1
                o |= v << bit
            if g[G_HOLD_RED] == r:
                o |= 1 << OBS_G  # carrying (only ever set under the carry rule)
            obs[r] = o & pi[PI_OBS_MASK]
    for r in range(n_blue, n_robots):
        if ist[r, I_DONE]:
            ist[r, I_NEEDDEC] = 1
    g[G_T] += 1
    return reward, terminal


@_jit
def snapshot(params, state, out):
    """The globals, then per robot: x, y, act, out, tagged, tag_x, tag_y, s, tactic, fsm."""
    ist, fst, g = state
    for i in range(N_G):
        out[i] = g[i]
    for r in range(ist.shape[0]):
        base = SNAP_HEADER + r * SNAP_ROBOT
        out[base + 0] = fst[r, F_X]
        out[base + 1] = fst[r, F_Y]
        out[base + 2] = ist[r, I_ACT]
        out[base + 3] = ist[r, I_OUT]
        out[base + 4] = ist[r, I_TAGGED]
        out[base + 5] = fst[r, F_TAGX]
        out[base + 6] = fst[r, F_TAGY]
        out[base + 7] = ist[r, I_TEAMTAC]
        out[base + 8] = ist[r, I_TACTIC]
        out[base + 9] = ist[r, I_FSM]


# --- the opponents' hidden regimes, for the engine's regime loop (``regime_episodes``) ---


@njit(cache=True)
def regime_counts(params):
    """(opponents, regimes): the red robots, and the team tactics they switch among."""
    pi = params[1]
    return pi[PI_N_RED], pi[PI_N_TEAM]


@njit(cache=True)
def opponent_regime(params, state, j):
    """Opponent j's regime: the index of the team tactic it plays a role of now."""
    return state[0][params[1][PI_N_BLUE] + j, I_TEAMTAC]


@njit(cache=True)
def opponent_behaviour(params, state, j):
    """Opponent j's own tactic now (a regime change that keeps it changes nothing on the
    field: E1 -> E2 leaves R1 on DL)."""
    return state[0][params[1][PI_N_BLUE] + j, I_TACTIC]
