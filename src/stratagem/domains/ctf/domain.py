"""Build the capture-the-flag ``Domain``: params, switching opponents E(u), helpers.

``make_domain`` turns a ``CTFConfig``, the opponent's tactics and switching
weights u (paper Section IV: opponent k moves from team tactic s to s' with
probability ``u[k, s, s']`` at each of its decision points) into the params
tuple that ``sim.py`` reads. A stationary opponent E^s is the special case of
an identity u started in s, so one compiled kernel runs both.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from stratagem.controller import Controller
from stratagem.domains.ctf import sim
from stratagem.domains.ctf.config import MAX_STEPS, TEAMS, CTFConfig, macro_action_names
from stratagem.domains.ctf.info import CTFInfo
from stratagem.domains.ctf.tactics import (
    TACTICS,
    TEAM_TACTICS,
    CompiledTactics,
    Tactic,
    compile_tactics,
)
from stratagem.engine.domain import Domain
from stratagem.errors import ConfigError, ValidationError

MODULE = "stratagem.domains.ctf.sim"
OBS_BITS = ("a", "b", "c", "d", "e", "f")  # the paper's six: bit j of an index is OBS_BITS[j]
CARRY_BIT = "g"  # the seventh bit, under the carry rule only: "I carry the enemy flag"
OBS_BIT_MEANINGS = (
    "in the opposition's territory (at the end)",
    "enemy flag in sight",
    "opposing robot in close proximity",
    "opposing robot further away",
    "allied robot in the vicinity",
    "an ally is executing a Pincer",
    "carrying the enemy flag (at the end; carry rule only)",
)


def obs_letters(config: CTFConfig | None = None) -> tuple[str, ...]:
    """The observation bits of ``config``'s game, in bit order (default: today's game).

    Under the carry rule a robot must know whether it holds the flag: a robot that sees
    it from ``sight_range`` and one standing on it read the same six bits, and only the
    carrier should head home. So the carry rule adds bit g (noise-free, as bit a: a
    robot knows what it holds); the touch rule keeps the paper's six."""
    cfg = config if config is not None else CTFConfig()
    return OBS_BITS + ((CARRY_BIT,) if cfg.carry_home else ())


def obs_names(config: CTFConfig | None = None) -> tuple[str, ...]:
    """The macro-observation names: index o is ``a{o>>0&1}b{o>>1&1}...`` (64 or 128)."""
    letters = obs_letters(config)
    return tuple(
        "".join(f"{c}{(o >> j) & 1}" for j, c in enumerate(letters))
        for o in range(1 << len(letters))
    )


def obs_bits(o: int, config: CTFConfig | None = None) -> dict[str, bool]:
    """The bits of observation index ``o`` by letter."""
    return {c: bool((int(o) >> j) & 1) for j, c in enumerate(obs_letters(config))}


def robot_names(config: CTFConfig) -> tuple[str, ...]:
    """Every robot, ours first: blue1.., red1.."""
    return (tuple(f"blue{i + 1}" for i in range(config.n_blue))
            + tuple(f"red{i + 1}" for i in range(config.n_red)))


def validate_switching(u, n_opponents: int, n_tactics: int, atol: float = 1e-6) -> np.ndarray:
    """``u`` as a float64 ``(opponents, S, S)`` array whose rows are distributions."""
    arr = np.asarray(u, dtype=np.float64)
    expected = (n_opponents, n_tactics, n_tactics)
    if arr.shape != expected:
        raise ValidationError(
            f"switching: shape {arr.shape}, expected (opponents, tactics, tactics) = {expected}"
        )
    if not np.all(np.isfinite(arr)):
        raise ValidationError("switching: holds NaN or infinite entries")
    if np.any(arr < 0):
        k, s, t = (int(i) for i in np.argwhere(arr < 0)[0])
        raise ValidationError(f"switching[{k}, {s}, {t}] is negative ({arr[k, s, t]:g})")
    sums = arr.sum(axis=2)
    bad = np.argwhere(np.abs(sums - 1.0) > atol)
    if bad.size:
        k, s = (int(i) for i in bad[0])
        raise ValidationError(
            f"switching[{k}, {s}, :] sums to {sums[k, s]:.6g}, expected 1 (each row is the "
            f"distribution of opponent {k}'s next team tactic from tactic {s})"
        )
    return np.ascontiguousarray(arr / sums[..., None])


def sample_switching_weights(
    n_opponents: int, n_tactics: int, concentration: float, rng: np.random.Generator
) -> np.ndarray:
    """pi(u): every row ``u[k, s, :]`` drawn from a symmetric Dirichlet(concentration)."""
    if not concentration > 0:
        raise ConfigError(f"concentration must be > 0, got {concentration}")
    if n_opponents < 1 or n_tactics < 1:
        raise ConfigError(f"need n_opponents >= 1 and n_tactics >= 1, got {n_opponents}, "
                          f"{n_tactics}")
    alpha = np.full(n_tactics, float(concentration))
    return rng.dirichlet(alpha, size=(n_opponents, n_tactics))


def _lookouts(config: CTFConfig) -> np.ndarray:
    """Team-relative point an opponent goes to to look at each enemy flag candidate: the point.

    Every vantage point is a flag candidate (DESIGN.md §7, version 2), so a looker
    goes to a candidate not yet ruled out and rules out all it sees on the way.
    """
    k = config.n_points
    return k + np.arange(k, dtype=np.int64)


def build_params(config: CTFConfig, compiled: CompiledTactics, u: np.ndarray,
                 initial: np.ndarray, start: np.ndarray | None = None,
                 obs_mask: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The params ``(pf, pi)`` of ``sim.py``: two flat arrays, blocks located by ``pi``."""
    cfg = config
    if obs_mask is None:  # every bit of the game
        obs_mask = (1 << len(obs_letters(cfg))) - 1
    k = cfg.n_points
    labels = cfg.point_labels()
    back = cfg.back_indices()
    own = cfg.own_points()
    safe = np.flatnonzero(np.abs(own[:, 1]) >= cfg.retreat_depth - 1e-9)
    if safe.size == 0:
        raise ConfigError(f"CTFConfig.retreat_depth {cfg.retreat_depth} leaves no own vantage "
                          "point to retreat to")
    u_det = np.full(u.shape[:2], -1, dtype=np.int64)
    one = np.isclose(u, 1.0, atol=1e-12, rtol=0.0)
    rows = one.any(axis=2)
    u_det[rows] = one.argmax(axis=2)[rows]
    n_t, n_q, n_c = compiled.tac_cdf.shape
    n_s = compiled.team_tac.shape[0]
    flags = cfg.flag_distribution()
    start = np.full(n_s, 1.0 / n_s) if start is None else np.asarray(start, dtype=np.float64)
    pf_head = np.zeros(sim.N_PF)
    pf_head[sim.PF_SPEED] = cfg.speed
    pf_head[sim.PF_TAG2] = cfg.tag_range**2
    pf_head[sim.PF_FAR2] = cfg.far_range**2
    pf_head[sim.PF_CLOSE2] = cfg.close_range**2
    pf_head[sim.PF_ALLY2] = cfg.ally_range**2
    pf_head[sim.PF_SIGHT2] = cfg.sight_range**2
    pf_head[sim.PF_CAP2] = cfg.capture_range**2
    pf_head[sim.PF_NOISE] = cfg.noise
    pf_head[sim.PF_STEP_COST] = cfg.step_cost
    pf_head[sim.PF_TAG_REWARD] = cfg.tag_reward
    pf_head[sim.PF_TAGGED_PENALTY] = cfg.tagged_penalty
    pf_head[sim.PF_CAPTURE_REWARD] = cfg.capture_reward
    pf_head[sim.PF_CAPTURED_PENALTY] = cfg.captured_penalty
    pf_head[sim.PF_CHASE2] = cfg.chase_range**2
    pf_head[sim.PF_NEAR_DEPTH] = np.abs(own[:, 1]).min()
    # a full circle takes no test at all (-2 is below every cosine), so today's game is exact
    pf_head[sim.PF_FOV_COS] = (-2.0 if cfg.opponent_fov >= 360.0
                               else np.cos(np.radians(cfg.opponent_fov / 2.0)))
    pi_head = np.zeros(sim.N_PI, dtype=np.int64)
    sizes = {
        sim.PI_N_BLUE: cfg.n_blue, sim.PI_N_RED: cfg.n_red, sim.PI_OUT_STEPS: cfg.out_steps,
        sim.PI_TAG_STEPS: cfg.tag_steps, sim.PI_K: k, sim.PI_N_SENTRY: len(cfg.sentry_loops),
        sim.PI_N_BACK: cfg.n_back, sim.PI_N_MACRO: len(macro_action_names(cfg)),
        sim.PI_N_SAFE: safe.size, sim.PI_N_TACTICS: n_t, sim.PI_N_STATES: n_q,
        sim.PI_N_CHOICES: n_c, sim.PI_N_END: compiled.tac_end.shape[2],
        sim.PI_N_INT: compiled.tac_int.shape[2], sim.PI_N_TEAM: compiled.team_tac.shape[0],
        sim.PI_RECONSIDER: cfg.reconsider_steps,
        sim.PI_CAND_MASK: int(sum(1 << i for i, w in enumerate(flags) if w > 0)),
        sim.PI_OBS_MASK: int(obs_mask),
        sim.PI_CARRY: int(bool(cfg.carry_home)), sim.PI_TAG_COOL: cfg.tag_cooldown,
        sim.PI_TOGETHER: int(bool(cfg.switch_together)),
    }
    for key, value in sizes.items():
        pi_head[key] = value
    float_blocks = {
        sim.PO_PTS: cfg.team_points(),
        sim.PO_HOME: cfg.home_positions(),
        sim.PO_CDF: compiled.tac_cdf,
        sim.PO_ZONE: compiled.tac_zone,
        sim.PO_UCDF: np.cumsum(u, axis=2),
        sim.PO_FLAGCDF: np.cumsum(flags),
        sim.PO_SCDF: np.cumsum(start),
    }
    int_blocks = {
        sim.PO_SENTRY: [[labels.index(p) for p in loop] for loop in cfg.sentry_loops],
        sim.PO_PINCER: [[k + labels.index(p) for p in route] + [k + int(back[b])]
                        for b, route in enumerate(cfg.pincer_routes)],
        sim.PO_BACK: back,
        sim.PO_LOOKOUT: _lookouts(cfg),
        sim.PO_SAFE: safe,
        sim.PO_ROLE: np.concatenate([np.arange(cfg.n_blue), np.arange(cfg.n_red)]),
        sim.PO_FIXED: compiled.tac_fixed,
        sim.PO_END: compiled.tac_end,
        sim.PO_INT: compiled.tac_int,
        sim.PO_TEAM: compiled.team_tac,
        sim.PO_UDET: u_det,
        sim.PO_INIT: initial,
    }
    pf = _pack(pf_head, sim.N_PF, float_blocks, np.float64, pi_head)
    return pf, _pack(pi_head, sim.N_PI, int_blocks, np.int64, pi_head)


def _pack(head: np.ndarray, start: int, blocks: dict, dtype, offsets: np.ndarray) -> np.ndarray:
    """``head`` then every block flattened; each block's offset goes to ``offsets[key]``."""
    parts, size = [head], start
    for key, block in blocks.items():
        offsets[key] = size
        flat = np.asarray(block, dtype=dtype).ravel()
        parts.append(flat)
        size += flat.size
    return np.concatenate(parts)


def param_tables(domain: Domain) -> dict[str, np.ndarray]:
    """The blocks of a CTF domain's params as named, shaped arrays (copies; for inspection)."""
    pf, pi = domain.params
    n, m = int(pi[sim.PI_N_BLUE]), int(pi[sim.PI_N_RED])
    k, nb = int(pi[sim.PI_K]), int(pi[sim.PI_N_BACK])
    t, q, c = (int(pi[i]) for i in (sim.PI_N_TACTICS, sim.PI_N_STATES, sim.PI_N_CHOICES))
    s = int(pi[sim.PI_N_TEAM])
    shapes = {
        "pts": (pf, sim.PO_PTS, (2, 2 * k, 2)), "home": (pf, sim.PO_HOME, (n + m, 2)),
        "tac_cdf": (pf, sim.PO_CDF, (t, q, c)), "tac_zone": (pf, sim.PO_ZONE, (t, 2)),
        "u_cdf": (pf, sim.PO_UCDF, (m, s, s)),
        "sentry": (pi, sim.PO_SENTRY, (int(pi[sim.PI_N_SENTRY]), 3)),
        "pincer": (pi, sim.PO_PINCER, (nb, 4)), "back": (pi, sim.PO_BACK, (nb,)),
        "lookout": (pi, sim.PO_LOOKOUT, (k,)), "safe": (pi, sim.PO_SAFE, (int(pi[sim.PI_N_SAFE]),)),
        "role": (pi, sim.PO_ROLE, (n + m,)), "tac_fixed": (pi, sim.PO_FIXED, (t, q)),
        "tac_end": (pi, sim.PO_END, (t, q, int(pi[sim.PI_N_END]), 3)),
        "tac_int": (pi, sim.PO_INT, (t, q, int(pi[sim.PI_N_INT]), 3)),
        "team_tac": (pi, sim.PO_TEAM, (s, m)), "u_det": (pi, sim.PO_UDET, (m, s)),
        "init_tac": (pi, sim.PO_INIT, (m,)),
        "flag_cdf": (pf, sim.PO_FLAGCDF, (k,)), "start_cdf": (pf, sim.PO_SCDF, (s,)),
    }
    out = {}
    for name, (arr, key, shape) in shapes.items():
        lo = int(pi[key])
        out[name] = arr[lo: lo + int(np.prod(shape))].reshape(shape).copy()
    return out


def reward_range(config: CTFConfig, horizon: int, discount: float) -> tuple[float, float]:
    """Sound bounds on an episode's (discounted) return.

    A robot is tagged only in enemy territory, which it first reaches after
    ``reentry`` steps from its back row, and again no sooner than ``out_steps +
    reentry`` steps after each respawn, so each robot is tagged at most
    ``1 + (H - reentry) // (out_steps + reentry)`` times. No episode is shorter
    than ``min(H, min_capture_steps)``. Costs and penalties at full weight give
    the lower bound (discounting only shrinks them).
    """
    c = config
    h = int(horizon)
    reentry = c.reentry_steps()
    tags = 0 if h < reentry else 1 + (h - reentry) // (c.out_steps + reentry)
    t_min = min(h, c.min_capture_steps())
    early, total = _discounted_steps(t_min, discount), _discounted_steps(h, discount)
    lo = -c.captured_penalty - c.tagged_penalty * c.n_blue * tags - c.step_cost * c.n_blue * total
    hi = c.capture_reward + c.tag_reward * c.n_red * tags - c.step_cost * c.n_blue * early
    return float(lo), float(hi)


def _discounted_steps(n: int, discount: float) -> float:
    """sum_{t < n} discount**t, in closed form (n itself when undiscounted)."""
    if discount == 1.0:
        return float(n)
    return (1.0 - discount**n) / (1.0 - discount)


def _initial(initial_tactic, start: int, n_opponents: int, n_tactics: int) -> np.ndarray:
    if initial_tactic is None:
        init = np.full(n_opponents, start, dtype=np.int64)
    elif np.ndim(initial_tactic) == 0:
        init = np.full(n_opponents, int(initial_tactic), dtype=np.int64)
    else:
        init = np.asarray(initial_tactic, dtype=np.int64)
        if init.shape != (n_opponents,):
            raise ValidationError(f"initial_tactic: shape {init.shape}, expected ({n_opponents},)")
    if np.any((init < -1) | (init >= n_tactics)):
        raise ValidationError(f"initial_tactic: entries must lie in [0, {n_tactics}) or be -1 "
                              f"(the team's shared start draw), got {init.tolist()}")
    return init


def validate_start(start_weights, n_tactics: int) -> np.ndarray:
    """The start distribution of E(u) as a float64 ``(S,)`` distribution (None: uniform)."""
    if start_weights is None:
        return np.full(n_tactics, 1.0 / n_tactics)
    w = np.asarray(start_weights, dtype=np.float64)
    if w.shape != (n_tactics,):
        raise ValidationError(f"start_weights: shape {w.shape}, expected ({n_tactics},) "
                              "(one weight per team tactic)")
    if not np.all(np.isfinite(w)) or np.any(w < 0) or not w.sum() > 0:
        raise ValidationError(f"start_weights must be finite, >= 0, with a positive sum, got "
                              f"{w.tolist()}")
    return w / w.sum()


def make_domain(
    config: CTFConfig | None = None,
    opponent: str = "E1",
    switching: np.ndarray | None = None,
    initial_tactic: int | Sequence[int] | None = None,
    horizon: int | None = None,
    *,
    tactics: Mapping[str, Tactic] | None = None,
    team_tactics: Mapping[str, Sequence[str]] | None = None,
    start_weights: Sequence[float] | np.ndarray | None = None,
    blind: bool = False,
    observed_bits: str | None = None,
) -> Domain:
    """The capture-the-flag simulator against ``opponent``.

    opponent: a team tactic name (``"E1"`` .. ``"E4"``, or one of ``team_tactics``),
        or an individual tactic name (``"DL"``, ...) that every opponent then plays
        (the team-tactic list is then that one entry).
    switching: u, ``(opponents, S, S)`` rows summing to one over the S team tactics;
        None gives the stationary opponent (identity u).
    initial_tactic: team tactic index each opponent starts in (an int for all, or one
        per opponent); -1: every opponent marked -1 starts in the same team tactic E_s,
        s drawn per episode from ``start_weights`` (the start distribution, part of u;
        default uniform). Default: ``opponent``'s index.
    tactics / team_tactics: the library to draw from (default ``TACTICS`` /
        ``TEAM_TACTICS``); pass ``{**TACTICS, "X": my_tactic}`` to add your own.
    blind: every macro-observation of ours is 0 (the same game with the observations
        removed: a controller trained here ignores them; the fitness control of §7).
    observed_bits: the letters of the observation bits our robots keep (``"ab"``:
        territory and flag in sight; the others read 0), a control between blind (``""``,
        the same as ``blind=True``) and the full observation (None, ``"abcdef"``): a
        controller trained here depends on those bits only. ``benchmarks/
        probe_ctf_observation.py`` uses it to measure what each bit is worth.
    """
    cfg = config if config is not None else CTFConfig()
    if not isinstance(cfg, CTFConfig):
        raise ConfigError(f"config must be a CTFConfig, got {type(cfg).__name__}")
    lib = dict(TACTICS if tactics is None else tactics)
    teams = {k: tuple(v) for k, v in (TEAM_TACTICS if team_tactics is None
                                       else team_tactics).items()}
    if opponent in teams:
        start = list(teams).index(opponent)
    elif opponent in lib:
        teams = {opponent: (opponent,)}
        start = 0
    else:
        raise ValidationError(f"opponent {opponent!r} is neither a team tactic {list(teams)} "
                              f"nor a tactic {list(lib)}")
    compiled = compile_tactics(cfg, lib, teams, cfg.n_red)
    n_s = len(compiled.team_tactic_names)
    u = np.eye(n_s)[None].repeat(cfg.n_red, axis=0) if switching is None else (
        validate_switching(switching, cfg.n_red, n_s))
    init = _initial(initial_tactic, start, cfg.n_red, n_s)
    h = cfg.horizon if horizon is None else horizon
    if isinstance(h, bool) or not isinstance(h, int | np.integer) or not 1 <= h <= MAX_STEPS:
        raise ConfigError(f"horizon must be an integer in [1, {MAX_STEPS}], got {h!r}")
    h = int(h)
    start_dist = validate_start(start_weights, n_s)
    letters = obs_letters(cfg)
    bits = _observed_bits(observed_bits, blind, letters)
    mask = sum(1 << letters.index(b) for b in bits)
    params = build_params(cfg, compiled, u, init, start_dist, mask)
    n_robots = cfg.n_blue + cfg.n_red
    actions = macro_action_names(cfg, 0)
    info = CTFInfo(
        config=cfg, opponent=opponent, switching=None if switching is None else u,
        initial_tactic=init, start_weights=start_dist, blind=not bits, observed_bits=bits,
        tactics=compiled.tactic_names,
        tactic_states=compiled.state_names, team_tactics=compiled.team_tactic_names,
        team_members=compiled.members, tactic_library=lib, robots=robot_names(cfg),
        teams=TEAMS, point_names=cfg.point_names(), points=cfg.points(),
        red_action_names=macro_action_names(cfg, 1),
        relative_action_names=macro_action_names(cfg), obs_bits=letters,
        obs_bit_meanings=OBS_BIT_MEANINGS[:len(letters)])
    name = (f"ctf-{cfg.n_blue}v{cfg.n_red}-{opponent}" + ("" if switching is None else "-switching")
            + ("-blind" if not bits else "" if bits == "".join(letters) else f"-sees-{bits}"))
    return Domain(
        name=name,
        module=MODULE,
        params=params,
        agent_names=robot_names(cfg)[: cfg.n_blue],
        action_names=(actions,) * cfg.n_blue,
        obs_names=(obs_names(cfg),) * cfg.n_blue,
        horizon=h,
        discount=float(cfg.discount),
        snapshot_size=sim.SNAP_HEADER + sim.SNAP_ROBOT * n_robots,
        reward_range=reward_range(cfg, h, float(cfg.discount)),
        info=info,
        obs_features=np.repeat(_bit_table(len(letters))[None], cfg.n_blue, axis=0),
    )


def _bit_table(n_bits: int) -> np.ndarray:
    """(2**n_bits, n_bits) bool: bit j of every observation index."""
    o = np.arange(1 << n_bits)
    return ((o[:, None] >> np.arange(n_bits)[None]) & 1).astype(bool)


def _observed_bits(observed_bits: str | None, blind: bool,
                   letters: tuple[str, ...] = OBS_BITS) -> str:
    """The observation letters kept, in bit order; checks ``observed_bits``."""
    every = "".join(letters)
    if observed_bits is None:
        return "" if blind else every
    if not isinstance(observed_bits, str) or set(observed_bits) - set(every):
        raise ConfigError(f"observed_bits must be letters of {every!r}, got {observed_bits!r}")
    if blind and observed_bits:
        raise ConfigError(f"blind=True keeps no observation bit, but observed_bits = "
                          f"{observed_bits!r}; give one of them")
    return "".join(b for b in every if b in observed_bits)


def with_switching(domain: Domain, switching: np.ndarray | None,
                   initial_tactic: int | Sequence[int] | None = None) -> Domain:
    """The same game against the same tactic library with other switching weights u."""
    info: CTFInfo = domain.info
    return make_domain(
        info.config, info.opponent, switching,
        info.initial_tactic if initial_tactic is None else initial_tactic,
        domain.horizon, tactics=info.tactic_library,
        team_tactics=dict(zip(info.team_tactics, info.team_members, strict=True)),
        start_weights=info.start_weights, observed_bits=info.observed_bits,
    )


# --- scripted teams ---------------------------------------------------------------------


def scripted_controller(domain: Domain, kind: str = "middle-flag") -> Controller:
    """A simple deterministic team for baselines and tests.

    ``middle-flag``: everyone moves to the middle enemy flag candidate (1 node).
    ``sweep``: every robot tours all enemy vantage points (the flag candidates), the
        front row left to right, then the deeper rows right to left, robot i starting
        i / n of the way round (one node per point).
    ``idle``: everyone moves to the own back-row point nearest its start and stays.
    """
    cfg: CTFConfig = domain.info.config
    names = domain.action_names[0]
    k, nb = cfg.n_points, cfg.n_back
    labels = cfg.point_labels()
    mid = nb // 2
    n = domain.n_agents
    if kind == "middle-flag":
        action = np.full((n, 1), names.index(f"Move(r{labels[k - nb + mid]})"), dtype=np.int64)
    elif kind == "sweep":
        own = cfg.own_points()
        nf = len(cfg.front_x)
        front = sorted(range(nf), key=lambda i: own[i, 0])
        deep = sorted(range(nf, k), key=lambda i: (-own[i, 0], i))
        tour = [names.index(f"Move(r{labels[i]})") for i in front + deep]
        action = np.array([tour[(i * k) // n:] + tour[:(i * k) // n] for i in range(n)],
                          dtype=np.int64)
    elif kind == "idle":
        homes = cfg.home_positions()[:n]
        own = cfg.own_points()[k - nb:]
        action = np.array(
            [[k - nb + int(np.argmin(np.linalg.norm(own - h, axis=1)))] for h in homes],
            dtype=np.int64)
    else:
        raise ConfigError(f"scripted controller kind {kind!r} is not one of "
                          "'middle-flag', 'sweep', 'idle'")
    q = action.shape[1]
    nxt = np.tile(((np.arange(q) + 1) % q)[None, :, None], (n, 1, domain.n_obs)).astype(np.int64)
    return Controller(
        action=action, next=nxt, start=np.zeros(n, dtype=np.int64),
        agent_names=domain.agent_names, action_names=domain.action_names,
        obs_names=domain.obs_names, meta={"domain": domain.name, "scripted": kind},
    )


# --- snapshots ---------------------------------------------------------------------------


@dataclass
class CTFSnapshot:
    """One decoded snapshot row (the state before a step; events of the step before it)."""

    t: int  # primitive steps taken
    flags: np.ndarray  # (2,) int own point index (0..K-1) of blue's and red's flag
    flag_pos: np.ndarray  # (2, 2) position of blue's and red's flag (its carrier's, if carried)
    carrier: np.ndarray  # (2,) int robot carrying blue's / red's flag, -1: none (carry rule)
    captured: np.ndarray  # (2,) bool: blue captured red's flag / red captured blue's, last step
    tags: np.ndarray  # (2,) int tags made by blue / by red in the last step
    team: np.ndarray  # (R,) int 0 blue, 1 red
    pos: np.ndarray  # (R, 2) robot positions
    action: np.ndarray  # (R,) int team-relative macro-action (-1: none yet)
    action_name: tuple[str, ...]  # (R,) absolute macro-action names ("" for none)
    out: np.ndarray  # (R,) int steps left out of action
    tagged: np.ndarray  # (R,) bool tagged in the last step
    tag_pos: np.ndarray  # (R, 2) where it was tagged (valid where tagged)
    team_tactic: np.ndarray  # (m,) int opponents' team tactic index s
    tactic: tuple[str, ...]  # (m,) opponents' individual tactic names
    tactic_state: tuple[str, ...]  # (m,) opponents' tactic-table state names


def decode_snapshot(domain: Domain, row: np.ndarray) -> CTFSnapshot:
    """A snapshot row of ``trace(...).snapshots`` as named fields (for rendering and tests)."""
    cfg: CTFConfig = domain.info.config
    n, m = cfg.n_blue, cfg.n_red
    row = np.asarray(row, dtype=np.float64)
    per = row[sim.SNAP_HEADER:].reshape(n + m, sim.SNAP_ROBOT)
    flags = row[[sim.G_FLAG_BLUE, sim.G_FLAG_RED]].astype(np.int64)
    pts = cfg.points()
    k = cfg.n_points
    flag_pos = np.stack([pts[flags[0]], pts[k + flags[1]]])
    carrier = row[[sim.G_HOLD_BLUE, sim.G_HOLD_RED]].astype(np.int64)
    for team in (0, 1):
        if carrier[team] >= 0:
            flag_pos[team] = per[carrier[team], :2]
    act = per[:, 2].astype(np.int64)
    names = (domain.action_names[0], domain.info.red_action_names)
    team = np.array([0] * n + [1] * m)
    tactics = domain.info.tactics
    states = domain.info.tactic_states
    tac = per[n:, 8].astype(np.int64)
    fsm = per[n:, 9].astype(np.int64)
    return CTFSnapshot(
        t=int(row[sim.G_T]),
        flags=flags,
        flag_pos=flag_pos,
        carrier=carrier,
        captured=row[[sim.G_CAP_BLUE, sim.G_CAP_RED]] > 0,
        tags=row[[sim.G_TAGS_BLUE, sim.G_TAGS_RED]].astype(np.int64),
        team=team,
        pos=per[:, :2].copy(),
        action=act,
        action_name=tuple(names[team[r]][a] if a >= 0 else "" for r, a in enumerate(act)),
        out=per[:, 3].astype(np.int64),
        tagged=per[:, 4] > 0,
        tag_pos=per[:, 5:7].copy(),
        team_tactic=per[n:, 7].astype(np.int64),
        tactic=tuple(tactics[t] for t in tac),
        tactic_state=tuple(states[t][q] for t, q in zip(tac, fsm, strict=True)),
    )


def episode_outcome(domain: Domain, snapshots: np.ndarray) -> dict[str, int]:
    """Counts over a traced episode: captures and tags by each team, and its length."""
    s = np.asarray(snapshots)
    return {
        "steps": int(s[-1, sim.G_T]),
        "blue_captured": int(s[:, sim.G_CAP_BLUE].sum()),
        "red_captured": int(s[:, sim.G_CAP_RED].sum()),
        "blue_tags": int(s[:, sim.G_TAGS_BLUE].sum()),
        "red_tags": int(s[:, sim.G_TAGS_RED].sum()),
    }

