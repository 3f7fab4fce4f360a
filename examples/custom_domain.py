"""A worked small domain: guards on a corridor against a scripted intruder.

The example of ``docs/domains.md`` (read it alongside): a complete asynchronous
MacDec-POMDP written as a stratagem domain, with its opponent's tactics as data
in ``params``. Run it to train a team with G-DICE and compare it with random
controllers::

    python examples/custom_domain.py

To use it from your own code, put this directory on ``sys.path`` and import it
as ``custom_domain`` (the engine imports ``Domain.module`` by that name, in this
process and in the kernel module it generates)::

    import sys; sys.path.insert(0, "examples")
    import custom_domain
    domain = custom_domain.make_domain(tactic="alternate")

The game (every number is a ``PatrolConfig`` field):

* A corridor of cells ``0 .. length-1``; a vault at each end (W = 0, E = length-1)
  and a post C in the middle. Every guard starts at C.
* Macro-actions of each guard: ``Move(W)``, ``Move(C)``, ``Move(E)`` walk one cell
  per step to that post and end there (so they last max(1, distance) steps: the
  same macro-action takes 1 to 8 steps depending on where the guard stands),
  and ``Watch`` stays put for ``watch_steps`` steps. Guards decide at different
  times: the team is asynchronous.
* The intruder (the opponent, scripted inside the simulator): ``delay`` steps
  after the start, and after each catch, it appears next to a vault (cell 1 or
  length-2). If a guard gets within ``catch_range`` cells of it, it is caught
  (``+catch_reward``); if it stays ``linger`` more steps uncaught it steals from
  the vault (``-steal_penalty``) and the episode ends.
* Its tactic picks the vault: a two-state Markov chain on the side, three
  numbers ``(P(west) first, P(west) after west, P(west) after east)`` held in
  ``params``: ``west``, ``east``, ``random`` and ``alternate`` below, or any triple
  of your own -- another tactic is another params value, never a recompile.
* Macro-observation of a guard when its macro-action ends: ``quiet``, ``west`` or
  ``east``, the side on which it last saw the intruder during the macro-action
  (within ``sight`` cells); with probability ``noise`` it is replaced by a
  uniformly drawn observation.

Against ``random`` or ``alternate`` the team does well only if its guards split:
one holds W and the other E. Random controllers rarely do.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from stratagem.controller import Controller
from stratagem.engine.domain import Domain
from stratagem.engine.rng import randint, uniform
from stratagem.errors import ConfigError

MODULE = __name__  # the engine imports the domain's functions from this module by name

ACTIONS = ("Move(W)", "Move(C)", "Move(E)", "Watch")
OBSERVATIONS = ("quiet", "west", "east")
A_WATCH = 3
TACTICS: dict[str, tuple[float, float, float]] = {
    # (P(west) for the first appearance, P(west) after a west one, P(west) after an east one)
    "west": (1.0, 1.0, 1.0),
    "east": (0.0, 0.0, 0.0),
    "random": (0.5, 0.5, 0.5),
    "alternate": (0.5, 0.0, 1.0),
}


@dataclass(frozen=True)
class PatrolConfig:
    """Every number of the corridor game."""

    n_guards: int = 2  # our team's size
    length: int = 9  # cells 0 .. length-1; vaults at both ends, post C in the middle
    watch_steps: int = 3  # duration of Watch
    delay: int = 3  # steps before the intruder (re)appears
    linger: int = 3  # steps an uncaught intruder waits before it steals
    sight: int = 3  # a guard sees the intruder within this many cells
    catch_range: int = 1  # and catches it within this many
    catch_reward: float = 10.0  # per catch
    steal_penalty: float = 20.0  # when the intruder steals (the episode ends)
    noise: float = 0.1  # probability that a macro-observation is replaced by a random one
    horizon: int = 30  # primitive steps per episode
    discount: float = 1.0  # per primitive step

    def validate(self) -> PatrolConfig:
        """Raise ``ConfigError`` naming the first field out of range."""
        for name in ("n_guards", "watch_steps", "delay", "linger", "horizon"):
            if getattr(self, name) < 1:
                raise ConfigError(f"PatrolConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.length < 5:
            raise ConfigError(f"PatrolConfig.length must be >= 5, got {self.length}")
        if not 0.0 <= self.noise <= 1.0 or not 0.0 <= self.discount <= 1.0:
            raise ConfigError("PatrolConfig.noise and .discount must lie in [0, 1]")
        return self


# --- params layout (built by make_domain; read by the functions below) --------------------
# params = (pi (N_PI,) int64, pf (N_PF,) float64, posts (3,) int64, tactic (3,) float64)
PI_N_GUARDS, PI_LENGTH, PI_WATCH, PI_DELAY, PI_LINGER, PI_SIGHT, PI_CATCH = range(7)
N_PI = 7
PF_CATCH_REWARD, PF_STEAL_PENALTY, PF_NOISE = range(3)
N_PF = 3

# --- state layout (made by make_state) ---------------------------------------------------
# state = (guards (n_guards, N_GUARD) int64, world (N_WORLD,) int64)
G_POS, G_TARGET, G_LEFT, G_SEEN = range(4)  # cell; Move target (-1: Watch); steps left; obs
N_GUARD = 4
W_CELL, W_TIMER, W_SIDE, W_T = range(4)  # intruder cell (-1: absent); its timer; last side; t
N_WORLD = 4


@njit(cache=True)
def make_state(params):
    """One episode's state: per-guard ints and the world's ints."""
    n = params[0][PI_N_GUARDS]
    return np.zeros((n, N_GUARD), dtype=np.int64), np.zeros(N_WORLD, dtype=np.int64)


@njit(cache=True)
def reset(params, state, rng):
    """Every guard at post C, no macro-action yet; the intruder due in ``delay`` steps."""
    pi, posts = params[0], params[2]
    guards, world = state
    for k in range(guards.shape[0]):
        guards[k, G_POS] = posts[1]
        guards[k, G_TARGET] = -1
        guards[k, G_LEFT] = 0
        guards[k, G_SEEN] = 0
    world[W_CELL] = -1
    world[W_TIMER] = pi[PI_DELAY]
    world[W_SIDE] = -1  # no appearance yet
    world[W_T] = 0


@njit(cache=True, inline="always")
def step(params, state, actions, started, obs, done, rng):
    """One primitive step: guards begin / move, the intruder acts, catches, observations."""
    pi, pf, posts, tactic = params
    guards, world = state
    n = guards.shape[0]
    # 1. guards whose macro-action was chosen just now begin it
    for k in range(n):
        if started[k]:
            a = actions[k]
            if a == A_WATCH:
                guards[k, G_TARGET] = -1
                guards[k, G_LEFT] = pi[PI_WATCH]
            else:
                guards[k, G_TARGET] = posts[a]
                guards[k, G_LEFT] = max(1, abs(posts[a] - guards[k, G_POS]))
            guards[k, G_SEEN] = 0
    # 2. guards move one cell towards their target
    for k in range(n):
        target = guards[k, G_TARGET]
        if target >= 0 and guards[k, G_POS] != target:
            guards[k, G_POS] += 1 if target > guards[k, G_POS] else -1
        guards[k, G_LEFT] -= 1
    # 3. the intruder appears when its timer runs out; its tactic picks the side
    was_present = world[W_CELL] >= 0
    if not was_present:
        world[W_TIMER] -= 1
        if world[W_TIMER] <= 0:
            p_west = tactic[0] if world[W_SIDE] < 0 else tactic[1 + world[W_SIDE]]
            side = 0 if uniform(rng) < p_west else 1
            world[W_SIDE] = side
            world[W_CELL] = 1 if side == 0 else pi[PI_LENGTH] - 2
            world[W_TIMER] = pi[PI_LINGER]
    # 4. sensing: guards remember the side where they last saw the intruder
    cell = world[W_CELL]
    if cell >= 0:
        for k in range(n):
            if abs(guards[k, G_POS] - cell) <= pi[PI_SIGHT]:
                guards[k, G_SEEN] = 1 + world[W_SIDE]
    # 5. a catch, else an intruder that lingered long enough steals
    reward = 0.0
    terminal = False
    if cell >= 0:
        caught = False
        for k in range(n):
            if abs(guards[k, G_POS] - cell) <= pi[PI_CATCH]:
                caught = True
        if caught:
            reward += pf[PF_CATCH_REWARD]
            world[W_CELL] = -1
            world[W_TIMER] = pi[PI_DELAY]
        elif was_present:
            world[W_TIMER] -= 1
            if world[W_TIMER] <= 0:
                reward -= pf[PF_STEAL_PENALTY]
                terminal = True
    # 6. macro-actions that ran out end, with their (noisy) macro-observation
    for k in range(n):
        done[k] = guards[k, G_LEFT] <= 0
        if done[k]:
            o = guards[k, G_SEEN]
            if uniform(rng) < pf[PF_NOISE]:
                o = randint(rng, 3)
            obs[k] = o
    world[W_T] += 1
    return reward, terminal


@njit(cache=True)
def snapshot(params, state, out):
    """t, intruder cell (-1: none), intruder timer, then every guard's cell."""
    guards, world = state
    out[0] = world[W_T]
    out[1] = world[W_CELL]
    out[2] = world[W_TIMER]
    for k in range(guards.shape[0]):
        out[3 + k] = guards[k, G_POS]


# --- the Domain record -------------------------------------------------------------------


def make_domain(config: PatrolConfig | None = None,
                tactic: str | tuple[float, float, float] = "random") -> Domain:
    """The corridor game against an intruder tactic (a name of ``TACTICS`` or a triple)."""
    cfg = (config or PatrolConfig()).validate()
    if isinstance(tactic, str):
        if tactic not in TACTICS:
            raise ConfigError(f"tactic {tactic!r} is not one of {list(TACTICS)} (or give a "
                              "triple of P(west))")
        name, probs = tactic, TACTICS[tactic]
    else:
        name, probs = "custom", tuple(float(p) for p in tactic)
        if len(probs) != 3 or not all(0.0 <= p <= 1.0 for p in probs):
            raise ConfigError(f"a tactic is three probabilities of appearing west, got {tactic!r}")
    pi = np.zeros(N_PI, dtype=np.int64)
    pi[[PI_N_GUARDS, PI_LENGTH, PI_WATCH, PI_DELAY, PI_LINGER, PI_SIGHT, PI_CATCH]] = (
        cfg.n_guards, cfg.length, cfg.watch_steps, cfg.delay, cfg.linger, cfg.sight,
        cfg.catch_range)
    pf = np.array([cfg.catch_reward, cfg.steal_penalty, cfg.noise], dtype=np.float64)
    posts = np.array([0, cfg.length // 2, cfg.length - 1], dtype=np.int64)  # W, C, E
    most_catches = cfg.horizon // cfg.delay + 1
    return Domain(
        name=f"patrol-{cfg.n_guards}-{name}",
        module=MODULE,
        params=(pi, pf, posts, np.array(probs, dtype=np.float64)),
        agent_names=tuple(f"guard{k + 1}" for k in range(cfg.n_guards)),
        action_names=(ACTIONS,) * cfg.n_guards,
        obs_names=(OBSERVATIONS,) * cfg.n_guards,
        horizon=cfg.horizon,
        discount=cfg.discount,
        snapshot_size=3 + cfg.n_guards,
        reward_range=(-cfg.steal_penalty, cfg.catch_reward * most_catches),
        info={"config": cfg, "tactic": name, "tactic_probs": probs},
    )


def split_guards(domain: Domain) -> Controller:
    """The hand-made team: guard 1 holds W, guard 2 holds E, others C (one node each)."""
    n = domain.n_agents
    posts = [ACTIONS.index("Move(W)"), ACTIONS.index("Move(E)")]
    action = np.array([[posts[k] if k < 2 else ACTIONS.index("Move(C)")] for k in range(n)],
                      dtype=np.int64)
    return Controller(action, np.zeros((n, 1, len(OBSERVATIONS)), dtype=np.int64),
                      np.zeros(n, dtype=np.int64), agent_names=domain.agent_names,
                      action_names=domain.action_names, obs_names=domain.obs_names,
                      meta={"domain": domain.name, "scripted": "split"})


def main() -> None:
    """Train a team with G-DICE against the alternating intruder; compare with random ones."""
    from stratagem.controller import ControllerDistribution
    from stratagem.engine import simulate
    from stratagem.gdice import GDiceConfig
    from stratagem.training import train

    domain = make_domain(tactic="alternate")
    uniform_dist = ControllerDistribution.uniform(domain.n_agents, 2, domain.n_actions,
                                                  domain.n_obs)
    randoms = uniform_dist.sample(50, np.random.default_rng(0))
    print(f"random 2-node controllers: {simulate(domain, randoms, 200).mean.mean():8.2f}")
    result = train(domain, GDiceConfig(n_nodes=2, iterations=20, n_samples=40, n_elites=4,
                                       n_episodes=50, final_episodes=1000, seed=0))
    print(f"G-DICE (2 nodes):          {result.value:8.2f} ± {result.stderr:.2f}")
    split = simulate(domain, split_guards(domain), 1000, seed=1)
    print(f"hand-made split guards:    {split.mean[0]:8.2f} ± {split.stderr[0]:.2f}")


if __name__ == "__main__":
    # Run as a script this file is ``__main__``; the engine needs it under its module name.
    import importlib
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    importlib.import_module("custom_domain").main()
