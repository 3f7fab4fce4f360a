"""The opponents' tactic interpreter and the sensing of the capture-the-flag simulator.

Jitted helpers of ``stratagem.domains.ctf.sim`` (which calls them from ``reset`` and
``step``): small inlined accessors (points, distances, draws from a cumulative
distribution, waypoints, starting a macro-action, observation bits), the
interpreter of the opponents' finite-state tactic tables (a state's choice,
selectors resolved at run time, on-end and interrupt rules, switching team tactic
at a decision point) and ``_sense`` (distances, condition bits and flag knowledge
after a step). Like the rest of the simulator they are compiled without reference
counting and never allocate (see ``sim``'s docstring, Speed).

numba keys the on-disk cache of a function on its own file only (a callee or a
constant from another file is not checked), so the package drops its numba cache
whenever any of its files changed (``_cache.py``, ``stratagem.numba_cache``).
"""

# ruff: noqa: F403, F405 - the layout's constants come in by the star import from sim_layout

from __future__ import annotations

from stratagem.compat import njit_no_nrt
from stratagem.domains.ctf.sim_layout import *  # the layout: PI_K, I_ACT, C_*, ...
from stratagem.domains.ctf.sim_layout import _EPS
from stratagem.engine.rng import randint, uniform

# See sim's docstring (Speed) for why the simulator is compiled without NRT.
_jit = njit_no_nrt(cache=True)  # numba's private _nrt=False, kept in stratagem.compat
_inline = njit_no_nrt(cache=True, inline="always")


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
def _sees(pf, fst, r, o, d2):
    """Whether opponent robot r notices robot o (squared distance d2) in its field of view:
    o lies within half the view's angle of r's heading (a full view: always)."""
    c = pf[PF_FOV_COS]
    if c < -1.0:
        return True
    along = (fst[o, F_X] - fst[r, F_X]) * fst[r, F_HX] + (fst[o, F_Y] - fst[r, F_Y]) * fst[r, F_HY]
    if c >= 0.0:  # at most half a circle: o must be ahead, cos^2 compared without a root
        return along >= 0.0 and along * along >= c * c * d2 - _EPS
    return along >= 0.0 or along * along <= c * c * d2 + _EPS  # more than half: behind, narrowly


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


@_inline
def _reconsider(pf, pi, ist, fst, r, j, rng):
    """Opponent j (robot r) at a decision point: its own draw from ``u[j]``, or, when the team
    switches together, the first opponent's draw from ``u[0]`` for the whole team (the
    others follow at once, restarting their tables where their own tactic changed, and
    never draw). Returns True when r's own tactic changed (its table then restarts)."""
    if pi[PI_TOGETHER] == 0:
        return _switch(pf, pi, ist, r, j, rng)
    if j != 0:
        return False
    s = ist[r, I_TEAMTAC]
    changed = _switch(pf, pi, ist, r, 0, rng)
    s_next = ist[r, I_TEAMTAC]
    if s_next != s:
        n_blue = pi[PI_N_BLUE]
        n_red = pi[PI_N_RED]
        for k in range(1, n_red):
            o = n_blue + k
            ist[o, I_TEAMTAC] = s_next
            tac = pi[pi[PO_TEAM] + s_next * n_red + k]
            if tac != ist[o, I_TACTIC]:
                ist[o, I_TACTIC] = tac
                ist[o, I_FSM] = 0
                ist[o, I_NEEDDEC] = 0
                _choose(pf, pi, ist, fst, o, rng)
    return changed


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
            if d2 <= far2 + _EPS and (blue or _sees(pf, fst, r, o, d2)):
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
        holder = g[G_HOLD_RED] if blue else g[G_HOLD_BLUE]  # carries the enemy flag, or -1
        if holder >= 0:  # a carried flag is where its carrier is
            dx = fst[holder, F_X] - x
            dy = fst[holder, F_Y] - y
            if dx * dx + dy * dy <= sight2 + _EPS:
                bits |= 1 << C_FLAG_SEEN
            if holder == r:
                bits |= 1 << C_CARRYING
        elif _d2_to(pf, pi, team, k + enemy_flag, x, y) <= sight2 + _EPS:
            bits |= 1 << C_FLAG_SEEN
        thief = g[G_HOLD_BLUE] if blue else g[G_HOLD_RED]  # carries the own flag, or -1
        if thief >= 0:
            bits |= 1 << C_FLAG_TAKEN
            d2 = fst[r, N_F + thief - o_lo]
            if d2 <= pf[PF_CHASE2] + _EPS and (blue or _sees(pf, fst, r, thief, d2)):
                bits |= 1 << C_CARRIER_NEAR
        if not blue and ist[r, I_KNOWN] < 0:  # the opponents remember what they have seen
            cand = ist[r, I_CAND]
            # every enemy point is at least ``reach`` away in y alone: when that is beyond
            # sight, no candidate is in sight (the rounded distances below are never
            # smaller than its square, so the same points are seen as without the bound)
            reach = y + pf[PF_NEAR_DEPTH]
            if reach <= 0.0 or reach * reach <= sight2 + _EPS:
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
