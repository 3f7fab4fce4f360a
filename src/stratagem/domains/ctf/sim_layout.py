"""The memory layout of the capture-the-flag simulator (``stratagem.domains.ctf.sim``).

``params`` is two flat arrays (floats ``pf``, ints ``pi``) whose headers hold the
scalars and sizes and whose ``PO_*`` entries hold the offsets of the blocks; the
state is three arrays (``ist``, ``fst``, ``g``). These indices, the snapshot layout,
the condition bits a tactic tests, the selectors and the macro-observation bits are
plain ints that numba compiles in as constants. ``sim`` re-exports them all
(``sim.PI_K`` and so on).

numba keys the on-disk cache of a function on its own file only (a callee or a
constant from another file is not checked), so the package drops its numba cache
whenever any of its files changed (``_cache.py``, ``stratagem.numba_cache``).
"""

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
PF_CHASE2 = 13  # squared range within which a Tag pursues the carrier of its own flag
PF_NEAR_DEPTH = 14  # |y| of the vantage points nearest the boundary (a bound for sight)
PF_FOV_COS = 15  # cos of half the opponents' field of view; below -1: they see all around
N_PF = 16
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
PI_OBS_MASK = 36  # bits of our macro-observations kept (63 or 127: all; 0: blind, the control)
PI_CARRY = 37  # 1: a capture is the enemy flag carried home (version 3); 0: touching it (v2)
PI_TAG_COOL = 38  # steps a robot that tags sits out where it made the catch
PI_TOGETHER = 39  # E(u): 1 when the opposing team switches as one, at its first robot's draws
N_PI = 40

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
F_HX = 6  # heading: the unit direction of the robot's last move (towards the enemy at a start)
F_HY = 7
N_F = 8  # then one column per opposing robot: squared distance to it after the last step
# g (N_G,) int64 globals:
G_T = 0  # primitive steps taken
G_FLAG_BLUE = 1  # own point index (0..K-1) of blue's flag
G_FLAG_RED = 2  # own point index (0..K-1) of red's flag
G_CAP_BLUE = 3  # blue captured red's flag this step
G_CAP_RED = 4  # red captured blue's flag this step
G_TAGS_BLUE = 5  # tags made by blue this step
G_TAGS_RED = 6  # tags made by red this step
G_HOLD_RED = 7  # the blue robot carrying red's flag, or -1 (carry rule only)
G_HOLD_BLUE = 8  # the red robot carrying blue's flag, or -1
N_G = 9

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
C_CARRYING = 13  # the robot carries the enemy flag
C_FLAG_TAKEN = 14  # an opposing robot carries the own flag
C_CARRIER_NEAR = 15  # ... within chase_range
N_COND = 16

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
OBS_G = 6  # carrying the enemy flag at the end (noise-free; the carry rule only)
N_OBS_BITS = 6  # bits a-f: the paper's six, the noisy ones b-f

_EPS = 1e-9
