"""The capture-the-flag black-box simulator: the numba functions of the Domain interface.

This module is what ``Domain.module`` names (``stratagem.domains.base``): the
engine's one rollout loop calls ``make_state``, ``reset``, ``step`` and
``snapshot`` below. The rules are DESIGN.md §7 (paper Section VI-A); every
number lives in ``params`` (built by ``stratagem.domains.ctf.make_domain``), so
another opponent, other switching weights or another config never recompile.

One primitive step, in order:

1. our robots whose macro-action was just chosen (``started``) begin it;
2. each opponent at a decision point (its macro-action ended last step) may
   switch team tactic (``u[k, s, :]``), moves its tactic's finite-state table
   on and starts the next macro-action; then every active opponent checks its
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
6. captures: a robot within ``capture_range`` of the enemy flag ends the game;
7. sensing: condition bits for every robot (bits b-f of our macro-observations
   are OR-ed over the macro-action's steps), and the opponents' flag knowledge.

Rewards (our team): ``-step_cost`` per robot of ours per step, ``+tag_reward``
per enemy we tag, ``-tagged_penalty`` per robot of ours tagged,
``+capture_reward`` / ``-captured_penalty`` for the capture.

Macro-actions are indexed team-relative (the same set for both teams; for our
team "own" is blue, so the relative index is the absolute one):
``0..2K-1`` Move(point), ``2K..2K+4`` Sentry(loop), then ``B`` Pincers (one per
enemy back-row point), then Tag. An opponent's tactic may also emit a
*selector* (index ``>= n_macro``) that resolves to a macro-action at run time
(``SEL_*`` below). See ``tactics.py`` for the tactic tables.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from stratagem.engine.rng import categorical_cdf, randint, uniform

# --- params layout (the tuple built by domain.build_params) ------------------------------
# params = (pf, pi, pts, sentry, pincer, back, lookout, safe, home, role,
#           tac_cdf, tac_fixed, tac_end, tac_int, tac_zone, team_tac, u_cdf, u_det, init_tac)
#   pf:       (N_PF,) float64 scalars, PF_* below
#   pi:       (N_PI,) int64 scalars, PI_* below
#   pts:      (2, 2K, 2) float64 team-relative point coordinates (own points first)
#   sentry:   (5, 3) int64 own point indices of each Sentry loop
#   pincer:   (B, 4) int64 team-relative points: 3 approaches and the enemy back-row target
#   back:     (B,) int64 own indices of the back-row points (flag candidates)
#   lookout:  (B,) int64 team-relative enemy point from which candidate b is in sight
#   safe:     (n_safe,) int64 own points deep enough to retreat to
#   home:     (R, 2) float64 start / respawn position of every robot (blue first)
#   role:     (R,) int64 role index of every robot in its team (Pincer approach)
#   tac_cdf:  (T, Q, C) float64 cumulative choice distribution of each tactic state
#   tac_fixed:(T, Q) int64 the choice of a deterministic state, else -1
#   tac_end:  (T, Q, J, 3) int64 rules (condition, negate, next state) on macro end; -1 pads
#   tac_int:  (T, Q, I, 3) int64 interrupt rules, checked every primitive step
#   tac_zone: (T, 2) float64 x-interval a tactic guards
#   team_tac: (S, m) int64 individual tactic of each opponent in team tactic s
#   u_cdf:    (m, S, S) float64 cumulative switching weights
#   u_det:    (m, S) int64 the next team tactic where a row is one-hot, else -1
#   init_tac: (m,) int64 team tactic each opponent starts in (-1: uniform per episode)
PF_SPEED = 0
PF_TAG2 = 1  # squared ranges
PF_FAR2 = 2
PF_CLOSE2 = 3
PF_ALLY2 = 4
PF_SIGHT2 = 5
PF_CAP2 = 6
PF_NOISE = 7
PF_STEP_COST = 8
PF_TAG_REWARD = 9
PF_TAGGED_PENALTY = 10
PF_CAPTURE_REWARD = 11
PF_CAPTURED_PENALTY = 12
PF_WIDTH = 13
N_PF = 14

PI_N_BLUE = 0
PI_N_RED = 1
PI_OUT_STEPS = 2
PI_TAG_STEPS = 3
PI_K = 4  # vantage points per territory
PI_N_SENTRY = 5
PI_N_BACK = 6
PI_N_MACRO = 7
N_PI = 8

# --- state layout (the tuple made by make_state) -----------------------------------------
# state = (ist (R, N_I) int64, fst (R, N_F) float64, g (N_G,) int64, d2 (n_blue, n_red) float64)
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
I_CAND = 10  # bit mask of enemy flag candidates not yet ruled out
I_KNOWN = 11  # enemy flag candidate known to hold the flag, or -1
I_DONE = 12  # the macro-action ended this step
I_TAGGED = 13  # tagged this step
I_SENSE = 14  # condition bits (C_*) after the last step
I_FROZEN = 15  # out of action during this step
N_I = 16

F_X = 0
F_Y = 1
F_TX = 2  # Tag pursuit point of this step
F_TY = 3
F_TAGX = 4  # where the robot was tagged (this step)
F_TAGY = 5
N_F = 6

G_T = 0  # primitive steps taken
G_FLAG_BLUE = 1  # back-row index of blue's flag
G_FLAG_RED = 2  # back-row index of red's flag
G_CAP_BLUE = 3  # blue captured red's flag this step
G_CAP_RED = 4  # red captured blue's flag this step
G_TAGS_BLUE = 5  # tags made by blue this step
G_TAGS_RED = 6  # tags made by red this step
N_G = 7

# --- snapshot layout ---------------------------------------------------------------------
SNAP_HEADER = N_G  # t, flag_blue, flag_red, cap_blue, cap_red, tags_blue, tags_red
SNAP_ROBOT = 10  # x, y, act, out, tagged, tag_x, tag_y, team_tactic, tactic, fsm_state

# --- conditions (bits of I_SENSE) a tactic can test ----------------------------------------
C_ALWAYS = 0
C_FLAG_KNOWN = 1  # the enemy flag's candidate is known (seen, or all others ruled out)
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
SEL_LOOKOUT = 0  # Move to the lookout point of a random candidate not yet ruled out
SEL_ATTACK = 1  # Move to the known flag if in sight, else Pincer on it (or on a random candidate)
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


@njit(cache=True)
def make_state(params):
    """One episode's state: per-robot ints and floats, globals, cross-team distances."""
    pi = params[1]
    n_robots = pi[PI_N_BLUE] + pi[PI_N_RED]
    return (
        np.zeros((n_robots, N_I), dtype=np.int64),
        np.zeros((n_robots, N_F), dtype=np.float64),
        np.zeros(N_G, dtype=np.int64),
        np.zeros((pi[PI_N_BLUE], pi[PI_N_RED]), dtype=np.float64),
    )


@njit(cache=True)
def _pair_d2(state, n_blue, r, o):
    """Squared distance between robots r and o of opposite teams."""
    if r < n_blue:
        return state[3][r, o - n_blue]
    return state[3][o, r - n_blue]


@njit(cache=True)
def _waypoint(params, team, act, phase, role):
    """(x, y, last_phase) of leg ``phase`` of a Move / Sentry / Pincer macro-action."""
    pi, pts, sentry, pincer = params[1], params[2], params[3], params[4]
    n_pts = 2 * pi[PI_K]
    if act < n_pts:
        p = act
        last = 0
    elif act < n_pts + pi[PI_N_SENTRY]:
        p = sentry[act - n_pts, phase % 3]
        last = 3
    else:
        b = act - n_pts - pi[PI_N_SENTRY]
        p = pincer[b, role % 3] if phase == 0 else pincer[b, 3]
        last = 1
    return pts[team, p, 0], pts[team, p, 1], last


@njit(cache=True)
def _begin(ist, r, act):
    """Start macro-action ``act`` for robot r."""
    ist[r, I_ACT] = act
    ist[r, I_PHASE] = 0
    ist[r, I_ELAPSED] = 0
    ist[r, I_ACC] = 0
    ist[r, I_TGT] = -1
    ist[r, I_DONE] = 0


@njit(cache=True)
def _nearest_own_point(params, team, x, y, min_depth):
    """Own point (team-relative index) nearest to (x, y) at least ``min_depth`` deep."""
    pts = params[2]
    best = -1
    best_d2 = 1e300
    for p in range(params[1][PI_K]):
        if abs(pts[team, p, 1]) + _EPS < min_depth:
            continue
        dx = pts[team, p, 0] - x
        dy = pts[team, p, 1] - y
        d2 = dx * dx + dy * dy
        if d2 < best_d2:
            best_d2 = d2
            best = p
    return best


@njit(cache=True)
def _random_candidate(mask, n_back, rng):
    """A uniformly drawn set bit of ``mask`` (all candidates if it is empty)."""
    count = 0
    for b in range(n_back):
        if (mask >> b) & 1:
            count += 1
    if count == 0:
        return randint(rng, n_back)
    pick = randint(rng, count)
    for b in range(n_back):
        if (mask >> b) & 1:
            if pick == 0:
                return b
            pick -= 1
    return 0


@njit(cache=True)
def _select(params, state, r, sel, rng):
    """The macro-action a selector resolves to for robot r."""
    pf, pi, pts, lookout, safe = params[0], params[1], params[2], params[6], params[7]
    ist, fst = state[0], state[1]
    team = 0 if r < pi[PI_N_BLUE] else 1
    k = pi[PI_K]
    n_back = pi[PI_N_BACK]
    x, y = fst[r, F_X], fst[r, F_Y]
    if sel == SEL_LOOKOUT:
        b = ist[r, I_KNOWN]
        if b < 0:
            b = _random_candidate(ist[r, I_CAND], n_back, rng)
        return lookout[b]
    if sel == SEL_ATTACK:
        b = ist[r, I_KNOWN]
        if b < 0:
            b = _random_candidate(ist[r, I_CAND], n_back, rng)
            return 2 * k + pi[PI_N_SENTRY] + b
        p = k + params[5][b]
        dx = pts[team, p, 0] - x
        dy = pts[team, p, 1] - y
        if dx * dx + dy * dy <= pf[PF_SIGHT2] + _EPS:
            return p
        return 2 * k + pi[PI_N_SENTRY] + b
    if sel == SEL_RETREAT:
        best = -1
        best_d2 = 1e300
        for i in range(safe.shape[0]):
            p = safe[i]
            dx = pts[team, p, 0] - x
            dy = pts[team, p, 1] - y
            d2 = dx * dx + dy * dy
            if d2 < best_d2:
                best_d2 = d2
                best = p
        return best
    return _nearest_own_point(params, team, x, y, 0.0)


@njit(cache=True)
def _choose(params, state, r, rng):
    """Start the macro-action of opponent r's current tactic state."""
    tac_cdf, tac_fixed = params[10], params[11]
    ist = state[0]
    tac = ist[r, I_TACTIC]
    q = ist[r, I_FSM]
    c = tac_fixed[tac, q]
    if c < 0:
        c = categorical_cdf(rng, tac_cdf[tac, q])
    n_macro = params[1][PI_N_MACRO]
    if c >= n_macro:
        c = _select(params, state, r, c - n_macro, rng)
    _begin(ist, r, c)


@njit(cache=True)
def _rule_holds(sense, cond, negate):
    """Whether condition ``cond`` (negated if asked) holds in the bits ``sense``."""
    v = (sense >> cond) & 1
    return (v == 0) if negate else (v == 1)


@njit(cache=True)
def _decide(params, state, r, j, rng):
    """Opponent j (robot r) at a decision point: maybe switch tactic, then pick a macro-action."""
    team_tac, u_cdf, u_det, tac_end = params[15], params[16], params[17], params[12]
    ist = state[0]
    s = ist[r, I_TEAMTAC]
    s_next = u_det[j, s]
    if s_next < 0:
        s_next = categorical_cdf(rng, u_cdf[j, s])
    restart = False
    if s_next != s:
        ist[r, I_TEAMTAC] = s_next
        tac = team_tac[s_next, j]
        if tac != ist[r, I_TACTIC]:
            ist[r, I_TACTIC] = tac
            ist[r, I_FSM] = 0
            restart = True
    if not restart:
        tac = ist[r, I_TACTIC]
        q = ist[r, I_FSM]
        sense = ist[r, I_SENSE]
        for i in range(tac_end.shape[2]):
            cond = tac_end[tac, q, i, 0]
            if cond < 0:
                break
            if _rule_holds(sense, cond, tac_end[tac, q, i, 1] != 0):
                ist[r, I_FSM] = tac_end[tac, q, i, 2]
                break
    _choose(params, state, r, rng)


@njit(cache=True)
def _interrupt(params, state, r, rng):
    """Check opponent r's interrupts; the first that holds restarts it in its target state."""
    tac_int = params[13]
    ist = state[0]
    tac = ist[r, I_TACTIC]
    q = ist[r, I_FSM]
    sense = ist[r, I_SENSE]
    for i in range(tac_int.shape[2]):
        cond = tac_int[tac, q, i, 0]
        if cond < 0:
            return
        nxt = tac_int[tac, q, i, 2]
        if nxt != q and _rule_holds(sense, cond, tac_int[tac, q, i, 1] != 0):
            ist[r, I_FSM] = nxt
            _choose(params, state, r, rng)
            return


@njit(cache=True)
def _sense(params, state):
    """Distances, condition bits and flag knowledge of every robot after a step."""
    pf, pi, pts, back, tac_zone = params[0], params[1], params[2], params[5], params[14]
    ist, fst, g, d2m = state
    n_blue = pi[PI_N_BLUE]
    n_robots = n_blue + pi[PI_N_RED]
    k = pi[PI_K]
    n_back = pi[PI_N_BACK]
    n_pincer0 = 2 * k + pi[PI_N_SENTRY]
    close2, far2, ally2, sight2 = pf[PF_CLOSE2], pf[PF_FAR2], pf[PF_ALLY2], pf[PF_SIGHT2]
    for b in range(n_blue):
        for o in range(n_blue, n_robots):
            dx = fst[b, F_X] - fst[o, F_X]
            dy = fst[b, F_Y] - fst[o, F_Y]
            d2m[b, o - n_blue] = dx * dx + dy * dy
    for r in range(n_robots):
        team = 0 if r < n_blue else 1
        side = -1.0 if team == 0 else 1.0  # own territory: side * y > 0
        x = fst[r, F_X]
        y = fst[r, F_Y]
        bits = 1 << C_ALWAYS
        if side * y > 0:
            bits |= 1 << C_IN_OWN
        elif side * y < 0:
            bits |= 1 << C_IN_ENEMY
        if ist[r, I_OUT] > 0:
            bits |= 1 << C_OUT
        if team == 0:
            zlo, zhi = -1e300, 1e300
            o_lo, o_hi = n_blue, n_robots
            a_lo, a_hi = 0, n_blue
        else:
            zlo, zhi = tac_zone[ist[r, I_TACTIC], 0], tac_zone[ist[r, I_TACTIC], 1]
            o_lo, o_hi = 0, n_blue
            a_lo, a_hi = n_blue, n_robots
        for o in range(o_lo, o_hi):
            d2 = _pair_d2(state, n_blue, r, o)
            if d2 <= far2 + _EPS:
                bits |= 1 << C_ENEMY_NEAR
                if d2 <= close2 + _EPS:
                    bits |= 1 << C_ENEMY_CLOSE
                if side * fst[o, F_Y] > 0:
                    bits |= 1 << C_INTRUDER
                    if zlo - _EPS <= fst[o, F_X] <= zhi + _EPS:
                        bits |= 1 << C_INTRUDER_IN_ZONE
        for a in range(a_lo, a_hi):
            if a == r:
                continue
            dx = fst[a, F_X] - x
            dy = fst[a, F_Y] - y
            if dx * dx + dy * dy <= ally2 + _EPS:
                bits |= 1 << C_ALLY_NEAR
            act = ist[a, I_ACT]
            if n_pincer0 <= act < n_pincer0 + n_back and ist[a, I_OUT] == 0:
                bits |= 1 << C_ALLY_PINCER
        if (bits >> C_IN_ENEMY) & 1 and (bits >> C_ENEMY_CLOSE) & 1:
            bits |= 1 << C_THREATENED
        enemy_flag = g[G_FLAG_RED] if team == 0 else g[G_FLAG_BLUE]
        p = k + back[enemy_flag]
        dx = pts[team, p, 0] - x
        dy = pts[team, p, 1] - y
        if dx * dx + dy * dy <= sight2 + _EPS:
            bits |= 1 << C_FLAG_SEEN
        if team == 1 and ist[r, I_KNOWN] < 0:
            cand = ist[r, I_CAND]
            for c in range(n_back):
                if (cand >> c) & 1:
                    q = k + back[c]
                    dx = pts[team, q, 0] - x
                    dy = pts[team, q, 1] - y
                    if dx * dx + dy * dy <= sight2 + _EPS:
                        if c == enemy_flag:
                            ist[r, I_KNOWN] = c
                        else:
                            cand &= ~(1 << c)
            ist[r, I_CAND] = cand
            if ist[r, I_KNOWN] < 0 and cand != 0 and (cand & (cand - 1)) == 0:
                for c in range(n_back):
                    if (cand >> c) & 1:
                        ist[r, I_KNOWN] = c
        if ist[r, I_KNOWN] >= 0:
            bits |= 1 << C_FLAG_KNOWN
        ist[r, I_SENSE] = bits
        if team == 0:
            acc = ist[r, I_ACC]
            acc |= ((bits >> C_FLAG_SEEN) & 1) << OBS_B
            acc |= ((bits >> C_ENEMY_CLOSE) & 1) << OBS_C
            acc |= ((bits >> C_ENEMY_NEAR) & 1) << OBS_D
            acc |= ((bits >> C_ALLY_NEAR) & 1) << OBS_E
            acc |= ((bits >> C_ALLY_PINCER) & 1) << OBS_F
            ist[r, I_ACC] = acc


@njit(cache=True)
def reset(params, state, rng):
    """Draw both flags, put every robot on its start, start the opponents' tactics."""
    pi, home, team_tac, init_tac = params[1], params[8], params[15], params[18]
    ist, fst, g, _ = state
    n_blue = pi[PI_N_BLUE]
    n_robots = n_blue + pi[PI_N_RED]
    n_back = pi[PI_N_BACK]
    ist[:, :] = 0
    fst[:, :] = 0.0
    g[:] = 0
    g[G_FLAG_BLUE] = randint(rng, n_back)
    g[G_FLAG_RED] = randint(rng, n_back)
    for r in range(n_robots):
        fst[r, F_X] = home[r, 0]
        fst[r, F_Y] = home[r, 1]
        ist[r, I_ACT] = -1
        ist[r, I_TGT] = -1
        ist[r, I_KNOWN] = -1
        ist[r, I_CAND] = (1 << n_back) - 1
        ist[r, I_TEAMTAC] = -1
        ist[r, I_TACTIC] = -1
    for j in range(n_robots - n_blue):
        r = n_blue + j
        s = init_tac[j]
        if s < 0:
            s = randint(rng, team_tac.shape[0])
        ist[r, I_TEAMTAC] = s
        ist[r, I_TACTIC] = team_tac[s, j]
    _sense(params, state)
    for j in range(n_robots - n_blue):
        _choose(params, state, n_blue + j, rng)


@njit(cache=True)
def _move(params, state, r, team):
    """Move robot r one step along its macro-action; mark it done when it ends."""
    pf, pi, role = params[0], params[1], params[9]
    ist, fst = state[0], state[1]
    speed = pf[PF_SPEED]
    x, y = fst[r, F_X], fst[r, F_Y]
    act = ist[r, I_ACT]
    if act == pi[PI_N_MACRO] - 1:  # Tag: towards this step's pursuit point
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
    phase = ist[r, I_PHASE]
    tx, ty, last = _waypoint(params, team, act, phase, role[r])
    dx = tx - x
    dy = ty - y
    d2 = dx * dx + dy * dy
    while d2 <= _EPS and phase < last:  # skip legs of length zero
        phase += 1
        tx, ty, last = _waypoint(params, team, act, phase, role[r])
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


@njit(cache=True)
def step(params, state, actions, started, obs, done, rng):
    """One primitive step of the game (see the module docstring for the order)."""
    pf, pi, home, tac_zone = params[0], params[1], params[8], params[14]
    ist, fst, g, _ = state
    n_blue = pi[PI_N_BLUE]
    n_robots = n_blue + pi[PI_N_RED]
    tag_act = pi[PI_N_MACRO] - 1
    g[G_CAP_BLUE] = 0
    g[G_CAP_RED] = 0
    g[G_TAGS_BLUE] = 0
    g[G_TAGS_RED] = 0
    # 1. our robots begin newly chosen macro-actions
    for r in range(n_blue):
        if started[r]:
            _begin(ist, r, actions[r])
    for r in range(n_robots):
        ist[r, I_TAGGED] = 0
        ist[r, I_DONE] = 0
        if ist[r, I_OUT] > 0:
            ist[r, I_OUT] -= 1
            ist[r, I_FROZEN] = 1
        else:
            ist[r, I_FROZEN] = 0
    # 2. the opponents decide, then check their interrupts
    for r in range(n_blue, n_robots):
        if ist[r, I_NEEDDEC]:
            ist[r, I_NEEDDEC] = 0
            _decide(params, state, r, r - n_blue, rng)
        if not ist[r, I_FROZEN]:
            _interrupt(params, state, r, rng)
    # 3. every active Tag picks its target (positions at the start of the step)
    far2 = pf[PF_FAR2]
    for r in range(n_robots):
        if ist[r, I_FROZEN] or ist[r, I_ACT] != tag_act:
            continue
        if r < n_blue:
            side = -1.0
            zlo, zhi = -1e300, 1e300
            o_lo, o_hi = n_blue, n_robots
        else:
            side = 1.0
            zlo, zhi = tac_zone[ist[r, I_TACTIC], 0], tac_zone[ist[r, I_TACTIC], 1]
            o_lo, o_hi = 0, n_blue
        best = -1
        best_d2 = far2 + _EPS
        for o in range(o_lo, o_hi):
            ox = fst[o, F_X]
            if side * fst[o, F_Y] <= 0 or ox < zlo - _EPS or ox > zhi + _EPS:
                continue
            d2 = _pair_d2(state, n_blue, r, o)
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
    for r in range(n_robots):
        if not ist[r, I_FROZEN] and not ist[r, I_DONE]:
            _move(params, state, r, 0 if r < n_blue else 1)
    # 5. catches
    reward = 0.0
    tag2 = pf[PF_TAG2]
    for r in range(n_robots):
        v = ist[r, I_TGT]
        if v < 0 or ist[r, I_FROZEN] or ist[r, I_TAGGED] or ist[r, I_ACT] != tag_act:
            continue
        side = -1.0 if r < n_blue else 1.0
        dx = fst[r, F_X] - fst[v, F_X]
        dy = fst[r, F_Y] - fst[v, F_Y]
        if ist[v, I_TAGGED] or side * fst[v, F_Y] <= 0 or dx * dx + dy * dy > tag2 + _EPS:
            continue
        ist[v, I_TAGGED] = 1
        ist[v, I_DONE] = 1
        ist[v, I_OUT] = pi[PI_OUT_STEPS]
        fst[v, F_TAGX] = fst[v, F_X]
        fst[v, F_TAGY] = fst[v, F_Y]
        fst[v, F_X] = home[v, 0]
        fst[v, F_Y] = home[v, 1]
        ist[r, I_DONE] = 1
        if r < n_blue:
            g[G_TAGS_BLUE] += 1
            reward += pf[PF_TAG_REWARD]
        else:
            g[G_TAGS_RED] += 1
            reward -= pf[PF_TAGGED_PENALTY]
    tag_steps = pi[PI_TAG_STEPS]
    for r in range(n_robots):
        if not ist[r, I_FROZEN]:
            ist[r, I_ELAPSED] += 1
            if ist[r, I_ACT] == tag_act and ist[r, I_ELAPSED] >= tag_steps:
                ist[r, I_DONE] = 1
    # 6. captures
    pts, back = params[2], params[5]
    k = pi[PI_K]
    cap2 = pf[PF_CAP2]
    terminal = False
    for r in range(n_robots):
        if ist[r, I_FROZEN] or ist[r, I_TAGGED]:
            continue
        team = 0 if r < n_blue else 1
        p = k + back[g[G_FLAG_RED] if team == 0 else g[G_FLAG_BLUE]]
        dx = pts[team, p, 0] - fst[r, F_X]
        dy = pts[team, p, 1] - fst[r, F_Y]
        if dx * dx + dy * dy <= cap2 + _EPS:
            terminal = True
            if team == 0:
                g[G_CAP_BLUE] = 1
            else:
                g[G_CAP_RED] = 1
    if g[G_CAP_BLUE]:
        reward += pf[PF_CAPTURE_REWARD]
    if g[G_CAP_RED]:
        reward -= pf[PF_CAPTURED_PENALTY]
    reward -= pf[PF_STEP_COST] * n_blue
    # 7. sensing, our macro-observations, the opponents' next decisions
    _sense(params, state)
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
            obs[r] = o
    for r in range(n_blue, n_robots):
        if ist[r, I_DONE]:
            ist[r, I_NEEDDEC] = 1
    g[G_T] += 1
    return reward, terminal


@njit(cache=True)
def snapshot(params, state, out):
    """Header (N_G values), then per robot: x, y, act, out, tagged, tag_x, tag_y, s, tactic, fsm."""
    ist, fst, g, _ = state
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
