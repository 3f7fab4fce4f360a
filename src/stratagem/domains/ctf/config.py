"""The capture-the-flag configuration and field geometry (DESIGN.md §7; paper Section VI-A).

Every number of the domain is a field of ``CTFConfig``. Vantage points are named
per territory in a fixed order: the front row ``F1..F5`` (left to right), the
middle row ``M1, M2`` and the back row ``B1..B3``; absolute names prefix the team
(``bF1`` is blue's front-left point, ``rB2`` red's middle back-row point). Our
team is blue (``y < 0``); red (``y > 0``) is the opposition. The field is
mirrored in ``y``, so a red robot's "own F1" is at the mirror image of blue's.

Team-relative point indices (what tactics and macro-actions use): ``0..K-1`` are
the team's own points in the order above, ``K..2K-1`` the enemy's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from stratagem.errors import ConfigError

TEAMS = ("blue", "red")  # team 0 is ours (the agents the controllers drive), team 1 the opposition
TEAM_PREFIX = ("b", "r")
SENTRY_NAMES = ("left", "right", "centre", "front", "back")
MAX_TEAM = 8  # robots per team at most (n_blue, n_red)
MAX_STEPS = 100_000  # longest horizon, Tag pursuit and time out of action, in primitive steps
MAX_LENGTH = 1e6  # largest field size, speed and range, in field units
MAX_ROW = 30  # vantage points per row at most (front_x, middle_x, back_x)
MAX_POINTS = 62  # vantage points per territory at most (flag candidates are bits of an int64)
MAX_REWARD = 1e9  # largest reward, penalty or cost (returns stay finite over any horizon)


@dataclass(frozen=True)
class CTFConfig:
    """Capture the flag, made concrete (DESIGN.md §7). Distances in field units."""

    width: float = 10.0  # the field spans x in [0, width]
    half_depth: float = 9.0  # the field spans y in [-half_depth, half_depth]; boundary y = 0
    front_x: tuple[float, ...] = (1.0, 3.0, 5.0, 7.0, 9.0)  # x of the front-row points F1..
    front_depth: float = 2.0  # |y| of the front row
    middle_x: tuple[float, ...] = (2.0, 8.0)  # x of the middle-row points M1..
    middle_depth: float = 4.5  # |y| of the middle row
    back_x: tuple[float, ...] = (1.0, 5.0, 9.0)  # x of the back-row points B1.. (Pincer targets)
    back_depth: float = 7.0  # |y| of the back row
    home_depth: float = 9.0  # |y| of the home bases (robots start and respawn there)
    home_x: tuple[float, ...] = (4.0, 6.0, 0.0)  # x of the home bases, robot i at home_x[i % n]
    # (no home base shares an x with a vantage point: no robot runs straight up a row's line)
    carry_home: bool = True  # a capture is the enemy flag carried back into the own territory
    # (version 3, RoboFlag's rule); False: touching it scores (version 2, ctf-v2.toml)
    flag_weights: tuple[float, ...] = ()  # weight of each vantage point as the flag's place,
    # in point order F1.., M1.., B1..; () draws it uniformly over all points
    left_flank_x: float = 3.0  # the left flank is x <= this
    right_flank_x: float = 7.0  # the right flank is x >= this (the centre lies between)
    sentry_loops: tuple[tuple[str, str, str], ...] = (
        ("F1", "F2", "M1"),  # left: the left flank's front triangle
        ("F5", "F4", "M2"),  # right: its mirror image
        ("F2", "F3", "F4"),  # centre: the middle of the front row
        ("F1", "F3", "F5"),  # front: the whole front row
        ("B1", "B2", "B3"),  # back: the back row, in front of the flag candidates
    )  # Sentry(p1, p2, p3) loops in own territory, in SENTRY_NAMES order
    pincer_routes: tuple[tuple[str, str, str], ...] = (
        ("F1", "F2", "M1"),  # approaches to enemy B1 for roles 1, 2, 3
        ("M1", "F3", "M2"),  # approaches to enemy B2
        ("F4", "F5", "M2"),  # approaches to enemy B3
    )  # Pincer(p1, p2, p3, p4): enemy points p_i per back-row target p4, in back_x order
    n_blue: int = 3  # our team's size (the agents the controllers drive), <= MAX_TEAM
    n_red: int = 3  # the opposition's size, <= MAX_TEAM
    speed: float = 1.0  # distance a robot covers per primitive step (straight lines)
    tag_range: float = 1.5  # a Tag catches an intruder within this distance (= close_range:
    # bit c, "opponent in close proximity", is the warning that a tagger is in reach)
    tag_steps: int = 5  # longest Tag pursuit, in primitive steps
    far_range: float = 4.0  # "opponent further away" bit, and how far a tagger sees intruders
    chase_range: float = 4.0  # a Tag pursues the carrier of its own flag within this distance,
    # in any zone of its territory (the carry rule; a large value: anywhere)
    close_range: float = 1.5  # "opponent in close proximity" bit
    ally_range: float = 3.0  # "allied robot in the vicinity" bit
    sight_range: float = 3.0  # the enemy flag is in sight within this distance
    capture_range: float = 0.5  # a robot this close to the enemy flag captures it
    noise: float = 0.01  # probability that each of bits b-f of a macro-observation flips
    out_steps: int = 3  # primitive steps a tagged robot is out of action after respawning
    tag_cooldown: int = 0  # steps a robot that tags sits out where it made the catch (0:
    # none; with some, two intruders at once beat one defender: the paper's pincer)
    opponent_fov: float = 120.0  # degrees: an opponent notices our robots only within this
    # angle around its heading (the direction of its last move), the paper's robot that,
    # "without noticing B1 from behind", continues its patrol; 360: all around. It limits the
    # opponents' robot bits (near, close, intruder, carrier near) and their Tag's target;
    # flags are seen all around, and our robots' sensing and Tag do not change
    retreat_depth: float = 2.5  # a retreat goes to an own vantage point at least this deep
    step_cost: float = 1.0  # cost per robot of ours per primitive step
    tag_reward: float = 10.0  # reward when one of ours tags an enemy
    tagged_penalty: float = 10.0  # penalty when one of ours is tagged
    capture_reward: float = 500.0  # reward for capturing the enemy flag
    captured_penalty: float = 500.0  # penalty when our flag is captured
    horizon: int = 100  # primitive steps per episode, <= MAX_STEPS
    discount: float = 1.0  # discount per primitive step
    dirichlet_concentration: float = 1.0  # pi(u): each switching row ~ Dirichlet(concentration)
    reconsider_steps: int = 3  # an opponent reconsiders its team tactic at least this often
    switch_together: bool = False  # E(u): the opposing team switches as one, at the draws of
    # its first robot from u[0] (the others follow at once; their own rows are not used);
    # False: each opponent switches on its own from u[k] (the paper's)

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Raise ``ConfigError`` naming the first field of the wrong type or out of its range."""
        for f in fields(self):
            _check_type(f.name, getattr(self, f.name), f.default)
        lengths = ("width", "half_depth", "speed", "tag_range", "far_range", "chase_range",
                   "close_range", "ally_range", "sight_range", "capture_range")
        for name in lengths:
            if not getattr(self, name) > 0:
                raise ConfigError(f"CTFConfig.{name} must be > 0, got {getattr(self, name)}")
            if getattr(self, name) > MAX_LENGTH:
                raise ConfigError(f"CTFConfig.{name} must be at most MAX_LENGTH = {MAX_LENGTH:g}"
                                  f", got {getattr(self, name)}")
        for name, high in (("n_blue", MAX_TEAM), ("n_red", MAX_TEAM), ("tag_steps", MAX_STEPS),
                           ("horizon", MAX_STEPS), ("reconsider_steps", MAX_STEPS)):
            value = getattr(self, name)
            if value < 1:
                raise ConfigError(f"CTFConfig.{name} must be >= 1, got {value}")
            if value > high:
                raise ConfigError(f"CTFConfig.{name} must lie in [1, {high}], got {value}")
        for name in ("out_steps", "tag_cooldown"):
            if not 0 <= getattr(self, name) <= MAX_STEPS:
                raise ConfigError(f"CTFConfig.{name} must lie in [0, {MAX_STEPS}], got "
                                  f"{getattr(self, name)}")
        crossing = 2 * self.half_depth / MAX_STEPS  # slowest speed that crosses in MAX_STEPS
        if self.speed < crossing:
            raise ConfigError(f"CTFConfig.speed must be at least 2 * half_depth / MAX_STEPS = "
                              f"{crossing:g} (the field's depth in at most {MAX_STEPS} steps), "
                              f"got {self.speed}")
        for name in ("step_cost", "tag_reward", "tagged_penalty", "capture_reward",
                     "captured_penalty"):  # magnitudes: the sign is in the rules (reward_range)
            if not 0 <= getattr(self, name) <= MAX_REWARD:
                raise ConfigError(f"CTFConfig.{name} must lie in [0, MAX_REWARD = "
                                  f"{MAX_REWARD:g}], got {getattr(self, name)}")
        if not 0.0 < self.opponent_fov <= 360.0:
            raise ConfigError(f"CTFConfig.opponent_fov must lie in (0, 360] degrees, got "
                              f"{self.opponent_fov}")
        if not 0.0 <= self.noise <= 0.5:
            raise ConfigError(f"CTFConfig.noise must lie in [0, 0.5], got {self.noise}")
        if not 0.0 <= self.discount <= 1.0:
            raise ConfigError(f"CTFConfig.discount must lie in [0, 1], got {self.discount}")
        if not self.dirichlet_concentration > 0:
            raise ConfigError("CTFConfig.dirichlet_concentration must be > 0, "
                              f"got {self.dirichlet_concentration}")
        for name in ("front_depth", "middle_depth", "back_depth", "home_depth"):
            d = getattr(self, name)
            if not 0 < d <= self.half_depth:
                raise ConfigError(f"CTFConfig.{name} must lie in (0, half_depth], got {d}")
        if not 0 <= self.retreat_depth <= self.half_depth:
            raise ConfigError(f"CTFConfig.retreat_depth must lie in [0, half_depth], got "
                              f"{self.retreat_depth}")
        for name in ("left_flank_x", "right_flank_x"):
            if not 0 <= getattr(self, name) <= self.width:
                raise ConfigError(f"CTFConfig.{name} must lie in [0, width={self.width}], got "
                                  f"{getattr(self, name)}")
        if self.left_flank_x > self.right_flank_x:
            raise ConfigError(f"CTFConfig.left_flank_x ({self.left_flank_x}) must not exceed "
                              f"right_flank_x ({self.right_flank_x}): the centre lies between")
        for name in ("front_x", "middle_x", "back_x"):
            if len(getattr(self, name)) > MAX_ROW:
                raise ConfigError(f"CTFConfig.{name} holds {len(getattr(self, name))} points, "
                                  f"more than MAX_ROW = {MAX_ROW}")
            for x in getattr(self, name):
                if not 0 <= x <= self.width:
                    raise ConfigError(f"CTFConfig.{name} holds {x}, outside [0, width={self.width}]")
        if not self.back_x:
            raise ConfigError("CTFConfig.back_x must hold at least one point (the Pincer targets)")
        if self.n_points > MAX_POINTS:
            raise ConfigError(f"CTFConfig: {self.n_points} vantage points per territory, more "
                              f"than MAX_POINTS = {MAX_POINTS} (every point is a flag candidate)")
        if not self.home_x:
            raise ConfigError("CTFConfig.home_x must hold at least one home base")
        if len(self.home_x) > MAX_TEAM:
            raise ConfigError(f"CTFConfig.home_x holds {len(self.home_x)} bases, more than "
                              f"MAX_TEAM = {MAX_TEAM}")
        for x in self.home_x:
            if not 0 <= x <= self.width:
                raise ConfigError(f"CTFConfig.home_x holds {x}, outside [0, width={self.width}]")
        if self.flag_weights:
            if len(self.flag_weights) != self.n_points:
                raise ConfigError(f"CTFConfig.flag_weights must hold one weight per vantage point "
                                  f"({self.n_points}: {', '.join(self.point_labels())}), got "
                                  f"{len(self.flag_weights)}")
            if any(w < 0 for w in self.flag_weights) or not sum(self.flag_weights) > 0:
                raise ConfigError(f"CTFConfig.flag_weights must be >= 0 with a positive sum, got "
                                  f"{self.flag_weights}")
        if len(self.sentry_loops) != len(SENTRY_NAMES):
            raise ConfigError(f"CTFConfig.sentry_loops must hold {len(SENTRY_NAMES)} loops "
                              f"({', '.join(SENTRY_NAMES)}), got {len(self.sentry_loops)}")
        if len(self.pincer_routes) != len(self.back_x):
            raise ConfigError(f"CTFConfig.pincer_routes must hold one route per back-row point "
                              f"({len(self.back_x)}), got {len(self.pincer_routes)}")
        labels = set(self.point_labels())
        for name in ("sentry_loops", "pincer_routes"):
            for i, route in enumerate(getattr(self, name)):
                if len(route) != 3:
                    raise ConfigError(f"CTFConfig.{name}[{i}] must name 3 points, got {route}")
                for label in route:
                    if label not in labels:
                        raise ConfigError(f"CTFConfig.{name}[{i}] names {label!r}; expected one "
                                          f"of {sorted(labels)}")

    # --- geometry ---------------------------------------------------------------------

    def point_labels(self) -> tuple[str, ...]:
        """Per-territory point labels in index order: F1.., M1.., B1.."""
        return (tuple(f"F{i + 1}" for i in range(len(self.front_x)))
                + tuple(f"M{i + 1}" for i in range(len(self.middle_x)))
                + tuple(f"B{i + 1}" for i in range(len(self.back_x))))

    @property
    def n_points(self) -> int:
        """Vantage points per territory (K)."""
        return len(self.front_x) + len(self.middle_x) + len(self.back_x)

    @property
    def n_back(self) -> int:
        """Flag candidates per territory (B)."""
        return len(self.back_x)

    def own_points(self) -> np.ndarray:
        """``(K, 2)`` own-territory points of blue (``y < 0``); red's are mirrored."""
        rows = ([(x, -self.front_depth) for x in self.front_x]
                + [(x, -self.middle_depth) for x in self.middle_x]
                + [(x, -self.back_depth) for x in self.back_x])
        return np.array(rows, dtype=np.float64)

    def points(self) -> np.ndarray:
        """``(2K, 2)`` absolute vantage points: blue's K then red's K."""
        blue = self.own_points()
        red = blue * np.array([1.0, -1.0])
        return np.concatenate([blue, red])

    def point_names(self) -> tuple[str, ...]:
        """Absolute names of the 2K points (``bF1`` .. ``rB3``)."""
        return tuple(p + lab for p in TEAM_PREFIX for lab in self.point_labels())

    def team_points(self) -> np.ndarray:
        """``(2, 2K, 2)``: team-relative coordinates (own points first) for blue and red."""
        pts = self.points()
        k = self.n_points
        red = np.concatenate([pts[k:], pts[:k]])
        return np.ascontiguousarray(np.stack([pts, red]))

    def back_indices(self) -> np.ndarray:
        """Own-relative indices of the back-row points (the Pincer targets)."""
        k = self.n_points
        return np.arange(k - self.n_back, k, dtype=np.int64)

    def flag_distribution(self) -> np.ndarray:
        """``(K,)`` probability of each own vantage point holding the flag (point order)."""
        w = (np.ones(self.n_points) if not self.flag_weights
             else np.asarray(self.flag_weights, dtype=np.float64))
        return w / w.sum()

    def home_positions(self) -> np.ndarray:
        """``(n_blue + n_red, 2)`` start (and respawn) positions: robot i at home_x[i % len]."""
        rows = []
        for team, n in ((0, self.n_blue), (1, self.n_red)):
            y = -self.home_depth if team == 0 else self.home_depth
            rows += [(self.home_x[i % len(self.home_x)], y) for i in range(n)]
        return np.array(rows, dtype=np.float64)

    def zone(self, name: str | tuple[float, float]) -> tuple[float, float]:
        """An x-interval by name (``left``, ``centre``, ``right``, ``all``) or as given."""
        named = {
            "left": (0.0, self.left_flank_x),
            "centre": (self.left_flank_x, self.right_flank_x),
            "right": (self.right_flank_x, self.width),
            "all": (0.0, self.width),
        }
        if isinstance(name, str):
            if name not in named:
                raise ConfigError(f"zone {name!r} is not one of {sorted(named)} or (x_lo, x_hi)")
            return named[name]
        lo, hi = (float(v) for v in name)
        if not lo <= hi:
            raise ConfigError(f"zone {name!r} must be (x_lo, x_hi) with x_lo <= x_hi")
        return lo, hi

    def min_capture_steps(self) -> int:
        """Fewest primitive steps from the start to a score, for either team.

        The touch rule: from a home base to within ``capture_range`` of an enemy flag
        candidate. The carry rule: that, plus the way back from the pick-up (at least
        the candidate's depth less ``capture_range``) to strictly past the boundary; a
        lower bound whatever the route, printed by ``reproduce`` as the fastest
        capture-and-return."""
        homes = self.home_positions()[: self.n_blue]  # the field is mirrored
        cand = self.points()[self.n_points:][self.flag_distribution() > 0]
        d = np.linalg.norm(homes[:, None, :] - cand[None, :, :], axis=2)
        reach = np.maximum(1, np.ceil((d - self.capture_range) / self.speed - 1e-9))
        if self.carry_home:
            back = np.floor(np.maximum(cand[:, 1] - self.capture_range, 0.0) / self.speed
                            + 1e-9) + 1
            reach = reach + back[None, :]
        return int(reach.min())

    def reentry_steps(self) -> int:
        """Fewest steps from a home base back into enemy territory (strictly past y = 0)."""
        return int(math.floor(self.home_depth / self.speed + 1e-9)) + 1

    def as_dict(self) -> dict:
        """The fields as plain values (for run directories and reports)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


# Fields added to CTFConfig after games were first stored whole (a run's config.toml, a
# controller's meta.domain_config, reproduce's [experiment.game]): the value that a stored
# game without the field was played with, where that is not today's default. A file a
# user writes lists what it changes and takes today's defaults; a stored game is complete
# as of its day, so what it lacks it did not have (``configfile.parse_domain_config``,
# ``stored=True``).
STORED_BEFORE: dict[str, object] = {
    "opponent_fov": 360.0,  # the opponents saw all around them
}


def stored_game(table):
    """A stored game table with the fields it predates filled in as it was played."""
    return {**{k: v for k, v in STORED_BEFORE.items() if k not in table}, **dict(table)}


# The fields by which version 2 of the game differs from today's (DESIGN.md §7): flags
# captured by touching them, a shallow field, home bases right behind the front row.
# ``stratagem/data/configs/ctf-v2.toml`` holds the same values.
VERSION2 = {
    "half_depth": 5.0, "front_depth": 1.0, "middle_depth": 2.5, "back_depth": 4.0,
    "home_depth": 5.0, "home_x": (3.0, 5.0, 7.0), "carry_home": False,
    "opponent_fov": 360.0,  # the opponents saw all around them
}


def version2(**changes) -> CTFConfig:
    """The version-2 game (a touch captures; the old field), with ``changes`` on top."""
    return CTFConfig(**{**VERSION2, **changes})


def _is_finite_real(value) -> bool:
    """A real number that is not a boolean, and finite as a float (a huge int is not)."""
    if not isinstance(value, int | float | np.integer | np.floating) or isinstance(
            value, bool | np.bool_):
        return False
    try:
        return math.isfinite(value)
    except OverflowError:  # an int beyond the range of a float
        return False


def _check_type(name: str, value, default) -> None:
    """Raise ``ConfigError`` unless ``value`` is of the kind of the field's ``default``."""
    if isinstance(default, bool):
        if not isinstance(value, bool | np.bool_):
            raise ConfigError(f"CTFConfig.{name} must be true or false, got {value!r}")
    elif isinstance(default, int):
        if not isinstance(value, int | np.integer) or isinstance(value, bool | np.bool_):
            raise ConfigError(f"CTFConfig.{name} must be an integer, got {value!r}")
    elif isinstance(default, float):
        if not _is_finite_real(value):
            raise ConfigError(f"CTFConfig.{name} must be a finite number, got {value!r}")
    elif default and isinstance(default[0], tuple):
        if not (isinstance(value, tuple | list) and all(
                isinstance(route, tuple | list) and all(isinstance(p, str) for p in route)
                for route in value)):
            raise ConfigError(f"CTFConfig.{name} must be a sequence of (point, point, point) "
                              f"label triples, got {value!r}")
    elif not (isinstance(value, tuple | list)
              and all(_is_finite_real(x) for x in value)):
        raise ConfigError(f"CTFConfig.{name} must be a sequence of finite numbers, got {value!r}")


def macro_action_names(config: CTFConfig, team: int | None = None) -> tuple[str, ...]:
    """Macro-action names in index order: team-relative (``team=None``) or absolute.

    Relative names (used by tactics): ``Move(own.F1)`` .. ``Move(enemy.B3)``,
    ``Sentry(left)`` .., ``Pincer(enemy.B1)`` .., ``Tag``. Absolute names for team 0
    (ours) or 1: ``Move(bF1)`` .., ``Pincer(rB1)`` .. (blue's Pincers target red points).
    """
    labels = config.point_labels()
    if team is None:
        own = [f"own.{lab}" for lab in labels]
        enemy = [f"enemy.{lab}" for lab in labels]
    else:
        own = [TEAM_PREFIX[team] + lab for lab in labels]
        enemy = [TEAM_PREFIX[1 - team] + lab for lab in labels]
    backs = enemy[config.n_points - config.n_back:]
    return (tuple(f"Move({p})" for p in own + enemy)
            + tuple(f"Sentry({s})" for s in SENTRY_NAMES)
            + tuple(f"Pincer({p})" for p in backs)
            + ("Tag",))
