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
   Tags also end after ``tag_steps`` steps;
6. captures: a robot within ``capture_range`` of the enemy flag ends the game
   (both teams in the same step: a draw, no flag reward);
7. sensing: condition bits for every robot (bits b-f of our macro-observations
   are OR-ed over the macro-action: the state it starts in and the state after
   each of its steps), and the opponents' flag knowledge.

Rewards (our team): ``-step_cost`` per robot of ours per step, ``+tag_reward``
per enemy we tag, ``-tagged_penalty`` per robot of ours tagged,
``+capture_reward`` / ``-captured_penalty`` for the capture.

Macro-actions are indexed team-relative (the same set for both teams; for our
team "own" is blue, so the relative index is the absolute one):
``0..2K-1`` Move(point), ``2K..2K+4`` Sentry(loop), then ``B`` Pincers (one per
enemy back-row point), then Tag. An opponent's tactic may also emit a
*selector* (index ``>= n_macro``) that resolves to a macro-action at run time
(``SEL_*`` below). See ``tactics.py`` for the tactic tables.

Speed: numba updates an array's reference count atomically each time the array
crosses a call boundary, which took ~40% of the step time. So ``params`` is two
flat arrays (floats ``pf``, ints ``pi``) whose blocks are found through offsets
in ``pi``'s header, the state is three arrays, small helpers are inlined, and
every function but ``make_state`` is compiled without reference counting
(``_nrt=False``): none of them allocates, and the engine's loop holds the
references. (An allocation inside them fails to compile, which keeps it so.)
"""

from __future__ import annotations

import numpy as np
from numba import njit

from stratagem.compat import njit_no_nrt
from stratagem.engine.rng import randint, uniform

# --- params = (pf, pi): two flat arrays ----------------------------------------------------
# pf (float64) header:
PF_SPEED = 0  # distance per step
PF_TAG2 = 1  # squared ranges
PF_FAR2 = 2
PF_CLOSE2 = 3
PF_ALLY2 = 4
PF_SIGHT2 = 5
PF_CAP2 = 6
PF_NOISE = 7  # flip probability of bits b-f
PF_STEP_COST = 8
PF_TAG_REWARD = 9
PF_TAGGED_PENALTY = 10
PF_CAPTURE_REWARD = 11
PF_CAPTURED_PENALTY = 12
N_PF = 13
# pi (int64) header: sizes, then the offsets of the blocks (shapes use the sizes).
PI_N_BLUE = 0  # n: our robots (robots 0..n-1)
PI_N_RED = 1  # m: opponents (robots n..n+m-1)
PI_OUT_STEPS = 2
PI_TAG_STEPS = 3
PI_K = 4  # K: vantage points per territory
PI_N_SENTRY = 5  # L: Sentry loops
PI_N_BACK = 6  # B: flag candidates (back-row points) per territory
PI_N_MACRO = 7  # macro-actions: 2K Moves, L Sentries, B Pincers, Tag (last)
PI_N_SAFE = 8  # own points deep enough to retreat to
PI_N_TACTICS = 9  # T: individual tactics
PI_N_STATES = 10  # Q: states per tactic table (padded)
PI_N_CHOICES = 11  # C: macro-actions then selectors
PI_N_END = 12  # J: on-end rules per state (padded)
PI_N_INT = 13  # I: interrupt rules per state (padded)
PI_N_TEAM = 14  # S: team tactics
PO_PTS = 15  # pf block (2, 2K, 2): team-relative point coordinates, own points first
PO_HOME = 16  # pf block (R, 2): start / respawn position of every robot
PO_CDF = 17  # pf block (T, Q, C): cumulative choice distribution of each tactic state
PO_ZONE = 18  # pf block (T, 2): x-interval each tactic guards
PO_UCDF = 19  # pf block (m, S, S): cumulative switching weights u
PO_SENTRY = 20  # pi block (L, 3): own points of each Sentry loop
PO_PINCER = 21  # pi block (B, 4): 3 enemy approach points and the enemy back-row target
PO_BACK = 22  # pi block (B,): own indices of the back-row points
PO_LOOKOUT = 23  # pi block (B,): team-relative enemy point that sees candidate b
PO_SAFE = 24  # pi block (n_safe,): own points at least retreat_depth deep
PO_ROLE = 25  # pi block (R,): role index of each robot in its team
PO_FIXED = 26  # pi block (T, Q): the choice of a deterministic state, else -1
PO_END = 27  # pi block (T, Q, J, 3): (condition, negate, next state) on macro end, -1 pads
PO_INT = 28  # pi block (T, Q, I, 3): interrupts, checked every primitive step
PO_TEAM = 29  # pi block (S, m): individual tactic of each opponent in team tactic s
PO_UDET = 30  # pi block (m, S): next team tactic where a row of u is one-hot, else -1
PO_INIT = 31  # pi block (m,): team tactic each opponent starts in (-1: the shared draw)
PI_RECONSIDER = 32  # an opponent reconsiders its team tactic at least every this many steps
PO_FLAGCDF = 33  # pf block (K,): cumulative distribution of the flag's own point
PO_SCDF = 34  # pf block (S,): cumulative start distribution of the team tactic (shared draw)
PI_CAND_MASK = 35  # bit mask of the own points that may hold a flag (positive weight)
PI_BLIND = 36  # 1: every macro-observation of ours is 0 (a control: observations removed)
N_PI = 37

# --- state = (ist, fst, g) -----------------------------------------------------------------
# ist (R, N_I) int64 per robot:
I_ACT = 0  # current macro-action (team-relative index; -1 before our first choice)
I_PHASE = 1  # leg of a Move / Sentry / Pincer
I_ELAPSED = 2  # active steps spent in the macro-action
I_OUT = 3  # steps left out of action
I_ACC = 4  # macro-observation bits b-f collected so far (observation bit layout)
I_TGT = 5  # robot a Tag pursues this step, or -1
I_TACTIC = 6  # opponents: individual tactic index
I_TEAMTAC = 7  # opponents: team tactic index s
I_FSM = 8  # opponents: state of the tactic's table
I_NEEDDEC = 9  # opponents: the macro-action ended, decide at the next step
I_CAND = 10  # opponents: bit mask of enemy flag candidates not yet ruled out
I_KNOWN = 11  # opponents: enemy flag candidate known to hold the flag, or -1
I_DONE = 12  # the macro-action ended this step
I_TAGGED = 13  # tagged this step
I_SENSE = 14  # condition bits (C_*) after the last step
I_FROZEN = 15  # out of action during this step
I_SINCE = 16  # opponents: primitive steps since the last reconsideration of the team tactic
N_I = 17
# fst (R, N_F + max(n, m)) float64 per robot:
F_X = 0
F_Y = 1
F_TX = 2  # Tag pursuit point of this step
F_TY = 3
F_TAGX = 4  # where the robot was tagged (valid where tagged)
F_TAGY = 5
N_F = 6  # then one column per opposing robot: squared distance to it after the last step
# g (N_G,) int64 globals:
G_T = 0  # primitive steps taken
G_FLAG_BLUE = 1  # own point index (0..K-1) of blue's flag
G_FLAG_RED = 2  # own point index (0..K-1) of red's flag
G_CAP_BLUE = 3  # blue captured red's flag this step
G_CAP_RED = 4  # red captured blue's flag this step
G_TAGS_BLUE = 5  # tags made by blue this step
G_TAGS_RED = 6  # tags made by red this step
N_G = 7

# --- snapshot layout -----------------------------------------------------------------------
SNAP_HEADER = N_G  # the globals G_*
SNAP_ROBOT = 10  # per robot: x, y, act, out, tagged, tag_x, tag_y, team_tactic, tactic, fsm

# --- conditions (bits of I_SENSE) a tactic can test ----------------------------------------
C_ALWAYS = 0
C_FLAG_KNOWN = 1  # the enemy flag's point is known (seen, or all others ruled out)
C_FLAG_SEEN = 2  # the enemy flag is in sight now
C_ENEMY_CLOSE = 3  # an opposing robot within close_range
C_ENEMY_NEAR = 4  # an opposing robot within far_range
C_INTRUDER = 5  # an opposing robot inside own territory within far_range
C_INTRUDER_IN_ZONE = 6  # ... whose x also lies in the tactic's zone
C_IN_ENEMY = 7  # the robot is in enemy territory
C_IN_OWN = 8  # the robot is in its own territory
C_ALLY_NEAR = 9  # an allied robot within ally_range
C_ALLY_PINCER = 10  # an allied robot is executing a Pincer
C_THREATENED = 11  # in enemy territory with an opposing robot within close_range
C_OUT = 12  # out of action (just tagged)
N_COND = 13

# --- selectors: tactic choices resolved at run time ---------------------------------------
SEL_LOOKOUT = 0  # Move to the lookout point of the nearest candidate not yet ruled out
SEL_ATTACK = 1  # Move to the known flag, else Pincer on a random back-row point
SEL_RETREAT = 2  # Move to the nearest own point at least retreat_depth deep
SEL_HOLD = 3  # Move to the nearest own vantage point (stay there)
N_SEL = 4

# --- macro-observation bits ----------------------------------------------------------------
OBS_A = 0  # in the opposition's territory at the end (noise-free)
OBS_B = 1  # enemy flag in sight
OBS_C = 2  # opposing robot within close_range
OBS_D = 3  # opposing robot within far_range
OBS_E = 4  # allied robot within ally_range
OBS_F = 5  # an ally executing a Pincer
N_OBS_BITS = 6

_EPS = 1e-9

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


# --- small accessors (inlined) ---------------------------------------------------------------


@_inline
def _pt(pf, pi, team, p):
    """(x, y) of team-relative point p for ``team``."""
    o = pi[PO_PTS] + (team * 2 * pi[PI_K] + p) * 2
    return pf[o], pf[o + 1]


@_inline
def _d2_to(pf, pi, team, p, x, y):
    """Squared distance from (x, y) to team-relative point p of ``team``."""
    px, py = _pt(pf, pi, team, p)
    return (px - x) * (px - x) + (py - y) * (py - y)


@_inline
def _draw_cdf(rng, pf, lo, n):
    """An index drawn from the cumulative distribution ``pf[lo:lo + n]``."""
    u = uniform(rng) * pf[lo + n - 1]
    for j in range(n - 1):
        if u < pf[lo + j]:
            return j
    return n - 1


@_inline
def _waypoint(pf, pi, team, act, phase, role):
    """(x, y, last_phase) of leg ``phase`` of a Move / Sentry / Pincer macro-action."""
    k2 = 2 * pi[PI_K]
    n_sentry = pi[PI_N_SENTRY]
    if act < k2:
        p = act
        last = 0
    elif act < k2 + n_sentry:
        p = pi[pi[PO_SENTRY] + (act - k2) * 3 + phase % 3]
        last = 3
    else:
        col = role % 3 if phase == 0 else 3
        p = pi[pi[PO_PINCER] + (act - k2 - n_sentry) * 4 + col]
        last = 1
    x, y = _pt(pf, pi, team, p)
    return x, y, last


@_inline
def _begin(ist, r, act):
    """Start macro-action ``act`` for robot r."""
    ist[r, I_ACT] = act
    ist[r, I_PHASE] = 0
    ist[r, I_ELAPSED] = 0
    ist[r, I_ACC] = 0
    ist[r, I_TGT] = -1
    ist[r, I_DONE] = 0


@_inline
def _next_state(pi, block, n_rules, tac, q, sense):
    """Target state of the first rule of ``tac``'s state q whose condition holds, or -1."""
    o = pi[block] + (tac * pi[PI_N_STATES] + q) * n_rules * 3
    for i in range(n_rules):
        cond = pi[o + 3 * i]
        if cond < 0:
            return -1
        v = (sense >> cond) & 1
        if (v == 0) if pi[o + 3 * i + 1] != 0 else (v == 1):
            return pi[o + 3 * i + 2]
    return -1


@_inline
def _obs_bits(bits):
    """Bits b-f of a macro-observation (in observation layout) from condition bits."""
    return ((((bits >> C_FLAG_SEEN) & 1) << OBS_B) | (((bits >> C_ENEMY_CLOSE) & 1) << OBS_C)
            | (((bits >> C_ENEMY_NEAR) & 1) << OBS_D) | (((bits >> C_ALLY_NEAR) & 1) << OBS_E)
            | (((bits >> C_ALLY_PINCER) & 1) << OBS_F))


# --- the opponents' tactics ------------------------------------------------------------------


@_inline
def _random_candidate(mask, n, rng):
    """A uniformly drawn set bit of ``mask`` among bits 0..n-1 (any one if it is empty)."""
    count = 0
    for b in range(n):
        count += (mask >> b) & 1
    if count == 0:
        return randint(rng, n)
    pick = randint(rng, count)
    for b in range(n):
        if (mask >> b) & 1:
            if pick == 0:
                return b
            pick -= 1
    return 0


@_jit
def _select(pf, pi, ist, fst, r, sel, rng):
    """The macro-action a selector resolves to for robot r."""
    team = 0 if r < pi[PI_N_BLUE] else 1
    k = pi[PI_K]
    n_back = pi[PI_N_BACK]
    pincer0 = 2 * k + pi[PI_N_SENTRY]
    x, y = fst[r, F_X], fst[r, F_Y]
    if sel == SEL_LOOKOUT:  # the nearest candidate not yet ruled out (a random one on ties)
        b = ist[r, I_KNOWN]
        if b < 0:
            cand = ist[r, I_CAND]
            best_d2 = 1e300
            for c in range(k):
                if (cand >> c) & 1:
                    d2 = _d2_to(pf, pi, team, pi[pi[PO_LOOKOUT] + c], x, y)
                    if d2 < best_d2 - _EPS:
                        best_d2 = d2
                        b = c
            if b < 0:
                b = _random_candidate(cand, k, rng)
        return pi[pi[PO_LOOKOUT] + b]
    if sel == SEL_ATTACK:
        b = ist[r, I_KNOWN]
        if b < 0:
            return pincer0 + randint(rng, n_back)
        return k + b
    if sel == SEL_RETREAT:
        lo, n = pi[PO_SAFE], pi[PI_N_SAFE]
    else:  # SEL_HOLD: any own vantage point
        lo, n = -1, k
    best = 0
    best_d2 = 1e300
    for i in range(n):
        p = pi[lo + i] if lo >= 0 else i
        d2 = _d2_to(pf, pi, team, p, x, y)
        if d2 < best_d2:
            best_d2 = d2
            best = p
    return best


@_jit
def _choose(pf, pi, ist, fst, r, rng):
    """Start the macro-action of opponent r's current tactic state."""
    tac = ist[r, I_TACTIC]
    q = ist[r, I_FSM]
    row = tac * pi[PI_N_STATES] + q
    c = pi[pi[PO_FIXED] + row]
    if c < 0:
        n_c = pi[PI_N_CHOICES]
        c = _draw_cdf(rng, pf, pi[PO_CDF] + row * n_c, n_c)
    if c >= pi[PI_N_MACRO]:
        c = _select(pf, pi, ist, fst, r, c - pi[PI_N_MACRO], rng)
    _begin(ist, r, c)


@_inline
def _switch(pf, pi, ist, r, j, rng):
    """Opponent j (robot r) at a decision point draws its next team tactic from u[j, s, :].

    Returns True when its individual tactic changed (its table then restarts)."""
    n_s = pi[PI_N_TEAM]
    s = ist[r, I_TEAMTAC]
    s_next = pi[pi[PO_UDET] + j * n_s + s]
    if s_next < 0:
        s_next = _draw_cdf(rng, pf, pi[PO_UCDF] + (j * n_s + s) * n_s, n_s)
    if s_next == s:
        return False
    ist[r, I_TEAMTAC] = s_next
    tac = pi[pi[PO_TEAM] + s_next * pi[PI_N_RED] + j]
    if tac == ist[r, I_TACTIC]:
        return False
    ist[r, I_TACTIC] = tac
    ist[r, I_FSM] = 0
    return True


# --- sensing -------------------------------------------------------------------------------


@_jit
def _sense(pf, pi, ist, fst, g):
    """Distances, condition bits and flag knowledge of every robot after a step."""
    n_blue = pi[PI_N_BLUE]
    n_robots = n_blue + pi[PI_N_RED]
    k = pi[PI_K]
    n_back = pi[PI_N_BACK]
    pincer0 = 2 * k + pi[PI_N_SENTRY]
    close2, far2, ally2, sight2 = pf[PF_CLOSE2], pf[PF_FAR2], pf[PF_ALLY2], pf[PF_SIGHT2]
    o_zone = pi[PO_ZONE]
    for b in range(n_blue):
        for o in range(n_blue, n_robots):
            dx = fst[b, F_X] - fst[o, F_X]
            dy = fst[b, F_Y] - fst[o, F_Y]
            d2 = dx * dx + dy * dy
            fst[b, N_F + o - n_blue] = d2
            fst[o, N_F + b] = d2
    for r in range(n_robots):
        blue = r < n_blue
        team = 0 if blue else 1
        x = fst[r, F_X]
        y = fst[r, F_Y]
        own_y = -y if blue else y  # > 0 in own territory
        bits = 1 << C_ALWAYS
        if own_y > 0:
            bits |= 1 << C_IN_OWN
        elif own_y < 0:
            bits |= 1 << C_IN_ENEMY
        if ist[r, I_OUT] > 0:
            bits |= 1 << C_OUT
        if blue:
            zlo, zhi = -1e300, 1e300
            o_lo, o_hi, a_lo, a_hi = n_blue, n_robots, 0, n_blue
        else:
            zlo = pf[o_zone + 2 * ist[r, I_TACTIC]] - _EPS
            zhi = pf[o_zone + 2 * ist[r, I_TACTIC] + 1] + _EPS
            o_lo, o_hi, a_lo, a_hi = 0, n_blue, n_blue, n_robots
        for o in range(o_lo, o_hi):
            d2 = fst[r, N_F + o - o_lo]
            if d2 <= far2 + _EPS:
                bits |= 1 << C_ENEMY_NEAR
                if d2 <= close2 + _EPS:
                    bits |= 1 << C_ENEMY_CLOSE
                oy = fst[o, F_Y]
                if (oy < 0) if blue else (oy > 0):
                    bits |= 1 << C_INTRUDER
                    if zlo <= fst[o, F_X] <= zhi:
                        bits |= 1 << C_INTRUDER_IN_ZONE
        for a in range(a_lo, a_hi):
            if a == r:
                continue
            dx = fst[a, F_X] - x
            dy = fst[a, F_Y] - y
            if dx * dx + dy * dy <= ally2 + _EPS:
                bits |= 1 << C_ALLY_NEAR
            act = ist[a, I_ACT]
            if pincer0 <= act < pincer0 + n_back and ist[a, I_OUT] == 0:
                bits |= 1 << C_ALLY_PINCER
        if own_y < 0 and (bits >> C_ENEMY_CLOSE) & 1:
            bits |= 1 << C_THREATENED
        enemy_flag = g[G_FLAG_RED] if blue else g[G_FLAG_BLUE]
        if _d2_to(pf, pi, team, k + enemy_flag, x, y) <= sight2 + _EPS:
            bits |= 1 << C_FLAG_SEEN
        if not blue and ist[r, I_KNOWN] < 0:  # the opponents remember what they have seen
            cand = ist[r, I_CAND]
            for c in range(k):
                if (cand >> c) & 1:
                    if _d2_to(pf, pi, team, k + c, x, y) <= sight2 + _EPS:
                        if c == enemy_flag:
                            ist[r, I_KNOWN] = c
                        else:
                            cand &= ~(1 << c)
            ist[r, I_CAND] = cand
            if ist[r, I_KNOWN] < 0 and cand != 0 and (cand & (cand - 1)) == 0:
                for c in range(k):
                    if (cand >> c) & 1:
                        ist[r, I_KNOWN] = c
        if ist[r, I_KNOWN] >= 0:
            bits |= 1 << C_FLAG_KNOWN
        ist[r, I_SENSE] = bits
        if blue:
            ist[r, I_ACC] |= _obs_bits(bits)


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
    g[G_FLAG_BLUE] = _draw_cdf(rng, pf, pi[PO_FLAGCDF], k)
    g[G_FLAG_RED] = _draw_cdf(rng, pf, pi[PO_FLAGCDF], k)
    o_home = pi[PO_HOME]
    for r in range(n_blue + n_red):
        fst[r, F_X] = pf[o_home + 2 * r]
        fst[r, F_Y] = pf[o_home + 2 * r + 1]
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
def _move(pf, pi, ist, fst, r, team, tag_act, speed):
    """Move robot r one step along its macro-action; mark it done when the action ends."""
    x, y = fst[r, F_X], fst[r, F_Y]
    act = ist[r, I_ACT]
    if act == tag_act:  # towards this step's pursuit point
        dx = fst[r, F_TX] - x
        dy = fst[r, F_TY] - y
        d2 = dx * dx + dy * dy
        if d2 <= speed * speed + _EPS:
            fst[r, F_X] = fst[r, F_TX]
            fst[r, F_Y] = fst[r, F_TY]
        elif d2 > 0.0:
            f = speed / np.sqrt(d2)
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
    if d2 <= speed * speed * (1.0 + 1e-9) + _EPS:
        fst[r, F_X] = tx
        fst[r, F_Y] = ty
        if phase >= last:
            ist[r, I_DONE] = 1
        else:
            phase += 1
    else:
        f = speed / np.sqrt(d2)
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
            if not _switch(pf, pi, ist, r, r - n_blue, rng):
                q = _next_state(pi, PO_END, n_end, ist[r, I_TACTIC], ist[r, I_FSM],
                                ist[r, I_SENSE])
                if q >= 0:
                    ist[r, I_FSM] = q
            _choose(pf, pi, ist, fst, r, rng)
        elif ist[r, I_SINCE] >= reconsider and not ist[r, I_FROZEN]:
            ist[r, I_SINCE] = 0  # a decision point inside a long macro-action
            if _switch(pf, pi, ist, r, r - n_blue, rng):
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
        for o in range(o_lo, o_hi):
            oy = fst[o, F_Y]
            if ((oy < 0) if blue else (oy > 0)) and zlo <= fst[o, F_X] <= zhi:
                d2 = fst[r, N_F + o - o_lo]
                if d2 <= best_d2:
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
        fst[v, F_X] = pf[o_home + 2 * v]
        fst[v, F_Y] = pf[o_home + 2 * v + 1]
        ist[r, I_DONE] = 1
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
    for r in range(n_robots):
        if ist[r, I_FROZEN] or ist[r, I_TAGGED]:
            continue
        ist[r, I_ELAPSED] += 1
        if ist[r, I_ACT] == tag_act and ist[r, I_ELAPSED] >= tag_steps:
            ist[r, I_DONE] = 1
        if r < n_blue:
            if _d2_to(pf, pi, 0, flag_of_red, fst[r, F_X], fst[r, F_Y]) <= cap2:
                g[G_CAP_BLUE] = 1
        elif _d2_to(pf, pi, 1, flag_of_blue, fst[r, F_X], fst[r, F_Y]) <= cap2:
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
            obs[r] = 0 if pi[PI_BLIND] else o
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
