"""Stratagems and fusion on a simulator nobody here wrote: mpe2's ``simple_tag``.

The worked example of ``docs/domains.md`` ("Python domains"), run by
``tests/test_mpe_example.py``. Needs ``pip install 'stratagem[mpe]'``::

    python examples/mpe_tag.py              # a small budget, a few minutes on 2 cores
    python examples/mpe_tag.py --workers 2  # episodes in 2 worker processes

or through the command line, with ``tag_domain`` (its arguments given as
``--domain-arg KEY=VALUE``; see docs/domains.md)::

    stratagem train --domain examples/mpe_tag.py:tag_domain --domain-arg tactic=flee ...

The game: ``simple_tag_v4`` with two pursuers (mpe2's "adversaries", slower)
and one evader (its "good agent", faster) among two round obstacles. **Our
team is the pursuers**; the team earns +10 for every primitive step on which a
pursuer touches the evader (mpe2's adversary reward). The evader is the
opponent, scripted here with three tactics over its raw observation:

* ``flee``: run from the nearest pursuer, pushed back from the walls;
* ``circle``: orbit obstacle 0;
* ``hide``: keep obstacle 1 between itself and the pursuers.

``make_domain(weights=u)`` is E(u): the evader switches tactic every
``period`` steps with probabilities ``u``. Each pursuer's macro-actions are
options over its raw observation (a target point, steered to with mpe2's five
discrete moves): ``chase`` (3 steps), ``intercept`` (aim ahead of the evader,
3 steps), ``flank`` (the far side of the evader from the other pursuer, 3
steps), ``hold0`` / ``hold1`` (the point of obstacle i's orbit nearest the
evader, 4 steps). Its macro-observation, collected over the macro-action, is
``near`` / ``far`` (was the evader ever within ``NEAR`` during it) times where
the evader is at the end: by obstacle 0, by obstacle 1 or ``open``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from stratagem.integrations.macro_pettingzoo import (
    MacroAction,
    SwitchingTactics,
    Tactic,
    TeamAgent,
    macro_domain,
)

TACTICS = ("flee", "circle", "hide")
PURSUERS = ("adversary_0", "adversary_1")
EVADER = "agent_0"
NEAR = 0.35  # distance under which a pursuer sees the evader as near
BY_OBSTACLE = 0.5  # distance under which the evader is "by" an obstacle
ORBIT = 0.3  # radius of the orbits of circle and hold
OBS_NAMES = tuple(f"{d}-{w}" for d in ("near", "far") for w in ("by0", "by1", "open"))

# --- reading mpe2's raw observations (2 pursuers, 1 evader, 2 obstacles) ---------------
# pursuer: vel(2) pos(2) obstacle0(2) obstacle1(2) other pursuer(2) evader(2) evader vel(2)
# evader:  vel(2) pos(2) obstacle0(2) obstacle1(2) pursuer0(2) pursuer1(2); positions relative


def _pursuer_view(obs):
    pos = obs[2:4]
    return pos, obs[0:2], pos + obs[4:6], pos + obs[6:8], pos + obs[8:10], pos + obs[10:12], obs[12:14]


def _evader_view(obs):
    pos = obs[2:4]
    return pos, obs[0:2], pos + obs[4:6], pos + obs[6:8], pos + obs[8:10], pos + obs[10:12]


def steer(pos, vel, target) -> int:
    """mpe2's discrete move (0 stay, 1 -x, 2 +x, 3 -y, 4 +y) that best heads for ``target``."""
    d = np.asarray(target) - (pos + 0.3 * vel)  # aim where we will be, to damp overshoot
    if abs(d[0]) < 0.02 and abs(d[1]) < 0.02:
        return 0
    if abs(d[0]) >= abs(d[1]):
        return 2 if d[0] > 0 else 1
    return 4 if d[1] > 0 else 3


def _unit(v):
    n = float(np.hypot(v[0], v[1]))
    return v / n if n > 1e-9 else np.array([1.0, 0.0])


# --- our macro-actions (options over a pursuer's raw observation) ----------------------


def chase(obs):
    pos, vel, _, _, _, ev, _ = _pursuer_view(obs)
    return steer(pos, vel, ev)


def intercept(obs):
    pos, vel, _, _, _, ev, ev_vel = _pursuer_view(obs)
    return steer(pos, vel, ev + 0.5 * ev_vel)


def flank(obs):
    pos, vel, _, _, mate, ev, _ = _pursuer_view(obs)
    return steer(pos, vel, ev + 0.25 * _unit(ev - mate))


def hold(i: int):
    def policy(obs):
        pos, vel, o0, o1, _, ev, _ = _pursuer_view(obs)
        ob = (o0, o1)[i]
        return steer(pos, vel, ob + ORBIT * _unit(ev - ob))

    return policy


MACRO_ACTIONS = (
    MacroAction("chase", chase, steps=3),
    MacroAction("intercept", intercept, steps=3),
    MacroAction("flank", flank, steps=3),
    MacroAction("hold0", hold(0), steps=4),
    MacroAction("hold1", hold(1), steps=4),
)


def observe(seen) -> int:
    """Macro-observation: was the evader near during the macro-action, and where it is now."""
    near = min(float(np.hypot(*o[10:12])) for o in seen) < NEAR
    _, _, o0, o1, _, ev, _ = _pursuer_view(seen[-1])
    d0, d1 = np.hypot(*(ev - o0)), np.hypot(*(ev - o1))
    where = 0 if d0 < BY_OBSTACLE and d0 <= d1 else 1 if d1 < BY_OBSTACLE else 2
    return (0 if near else 3) + where


# --- the evader's tactics ----------------------------------------------------------------


def _jitter(action: int, rng, p: float = 0.1) -> int:
    return int(rng.integers(5)) if rng.random() < p else action


def flee(obs, rng):
    pos, vel, _, _, p0, p1 = _evader_view(obs)
    near = p0 if np.hypot(*(pos - p0)) < np.hypot(*(pos - p1)) else p1
    away = _unit(pos - near) - 1.5 * np.clip(pos, -1, 1) ** 3  # the walls push back
    return _jitter(steer(pos, vel, pos + away), rng)


def circle(obs, rng):
    pos, vel, o0, _, _, _ = _evader_view(obs)
    r = pos - o0
    tangent = np.array([-r[1], r[0]]) / max(float(np.hypot(*r)), 1e-9)
    target = pos + tangent * 0.3 + (ORBIT + 0.05 - float(np.hypot(*r))) * _unit(r)
    return _jitter(steer(pos, vel, target), rng)


def hide(obs, rng):
    pos, vel, _, o1, p0, p1 = _evader_view(obs)
    target = o1 + (ORBIT + 0.05) * _unit(o1 - (p0 + p1) / 2)
    return _jitter(steer(pos, vel, target), rng)


EVADER_TACTICS = {"flee": Tactic("flee", flee), "circle": Tactic("circle", circle),
                  "hide": Tactic("hide", hide)}


# --- the domain ------------------------------------------------------------------------


def make_env(max_cycles: int):
    from mpe2 import simple_tag_v4

    return simple_tag_v4.parallel_env(num_good=1, num_adversaries=2, num_obstacles=2,
                                      max_cycles=max_cycles, continuous_actions=False)


def make_domain(tactic: str | None = "flee", weights=None, period: int = 8, max_cycles: int = 40,
                time_limit: float | None = 30.0):
    """simple_tag against one evader tactic, or E(u) with ``weights`` (3 x 3, over TACTICS)."""
    from functools import partial

    if weights is not None:
        opponent = SwitchingTactics(tuple(EVADER_TACTICS[t] for t in TACTICS), np.asarray(weights),
                                    period=period)
        name = "mpe-tag-E(u)"
    elif tactic in EVADER_TACTICS:
        opponent, name = EVADER_TACTICS[tactic], f"mpe-tag-{tactic}"
    else:
        raise ValueError(f"tactic must be one of {TACTICS} (or give weights), got {tactic!r}")
    team = TeamAgent(MACRO_ACTIONS, observe, OBS_NAMES)
    domain = macro_domain(name, partial(make_env, max_cycles), {p: team for p in PURSUERS},
                          {EVADER: opponent}, horizon=max_cycles, time_limit=time_limit,
                          reward_range=(0.0, 20.0 * max_cycles))
    # the macro-actions are closures, so worker processes build the domain again from this
    # recipe (what load_domain_spec records) rather than receive it
    domain.info["recipe"] = (f"{Path(__file__).resolve()}:make_domain",
                             {"tactic": tactic, "weights": weights, "period": period,
                              "max_cycles": max_cycles, "time_limit": time_limit})
    return domain


def tag_domain(tactic: str = "flee", period: int = 8, max_cycles: int = 40, stay: float = 8.0,
               weights_seed: int = 0, time_limit: float | None = 30.0):
    """``make_domain`` for the command line: ``tactic`` is flee, circle, hide or switching.

    ``switching`` is E(u) with u one draw from pi(u) (``SwitchingPrior(stay=stay)``)
    seeded by ``weights_seed``: the E(u) of ``study(seed=weights_seed)``.
    """
    if tactic == "switching":
        from stratagem.adversary import SwitchingPrior

        prior = SwitchingPrior(n_opponents=1, n_tactics=len(TACTICS), stay=float(stay))
        weights = prior.draw(np.random.default_rng(int(weights_seed)))[0]
        return make_domain(None, weights=weights, period=period, max_cycles=max_cycles,
                           time_limit=time_limit)
    if tactic not in EVADER_TACTICS:
        raise ValueError(f"tactic must be one of {(*TACTICS, 'switching')}, got {tactic!r}")
    return make_domain(tactic, period=period, max_cycles=max_cycles, time_limit=time_limit)


# --- the whole study: stratagems, both fusions, the matrix -------------------------------


def scripted_pursuit():
    """Both pursuers chase, always: a one-node controller."""
    from stratagem.controller import Controller

    return Controller(np.zeros((2, 1), dtype=np.int64), np.zeros((2, 1, len(OBS_NAMES)), dtype=np.int64),
                      np.zeros(2, dtype=np.int64), agent_names=PURSUERS,
                      action_names=(tuple(m.name for m in MACRO_ACTIONS),) * 2,
                      obs_names=(OBS_NAMES,) * 2)


def study(n_nodes=3, iterations=8, n_samples=20, n_elites=4, n_episodes=8, final_episodes=40,
          fusion_iterations=4, n_weights=3, episodes=100, seed=0, backend=None, progress=False,
          max_cycles=40):
    """Train a stratagem per tactic, fuse them both ways, and evaluate everything.

    Returns (matrix, controllers). Rows: random (one random controller per
    episode, the uniform distribution run as a policy, shown separately),
    scripted chase, one stratagem per tactic, C(w), C(w-hat); columns: each
    tactic and E(u) with the good-for-one weights.
    """
    from stratagem import gdice
    from stratagem.adversary import SwitchingPrior
    from stratagem.evaluation import evaluate_matrix
    from stratagem.fusion import fuse
    from stratagem.training import train

    config = gdice.GDiceConfig(n_nodes=n_nodes, iterations=iterations, n_samples=n_samples,
                               n_elites=n_elites, n_episodes=n_episodes,
                               final_episodes=final_episodes, seed=seed, crn=True)
    stratagems = {}
    for t in TACTICS:
        stratagems[f"C_{t}"] = train(make_domain(t, max_cycles=max_cycles), config,
                                     backend=backend, progress=progress,
                                     label=f"stratagem vs {t}").controller
    prior = SwitchingPrior(n_opponents=1, n_tactics=len(TACTICS), stay=8.0)
    rng = np.random.default_rng(seed)
    u_one = prior.draw(rng)[0]
    fconfig = gdice.GDiceConfig(**{**config.to_dict(), "iterations": fusion_iterations})
    good_for_one = fuse(list(stratagems.values()),
                        [make_domain(weights=u_one, max_cycles=max_cycles)], fconfig,
                        names=list(stratagems), backend=backend, progress=progress,
                        label="fusion C(w)").controller
    training_u = [u[0] for u in prior.draw_many(n_weights, rng)]
    good_for_all = fuse(list(stratagems.values()),
                        [make_domain(weights=u, max_cycles=max_cycles) for u in training_u],
                        fconfig, names=list(stratagems), backend=backend, progress=progress,
                        label="fusion C(w-hat)").controller
    controllers = {"scripted chase": scripted_pursuit(), **stratagems, "C(w)": good_for_one,
                   "C(w-hat)": good_for_all}
    opponents = {t: make_domain(t, max_cycles=max_cycles) for t in TACTICS}
    opponents["E(u)"] = make_domain(weights=u_one, max_cycles=max_cycles)
    matrix = evaluate_matrix(controllers, opponents, episodes=episodes, seed=seed, backend=backend)
    return matrix, controllers


def random_controllers(domain, episodes=100, n_nodes=3, seed=0, backend=None):
    """Mean and s.e. of the uniform controller distribution run as a stochastic policy."""
    from stratagem.controller import ControllerDistribution
    from stratagem.engine import simulate_stochastic
    from stratagem.evaluation import EVAL_ITERATION

    dist = ControllerDistribution.uniform(domain.n_agents, n_nodes, domain.n_actions, domain.n_obs,
                                          domain.action_mask(), domain.obs_counts())
    res = simulate_stochastic(domain, dist, episodes, seed=seed, iteration=EVAL_ITERATION,
                              backend=backend)
    return float(res.mean[0]), float(res.stderr[0])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=1, help="worker processes for episodes")
    parser.add_argument("--iterations", type=int, default=8)
    parser.add_argument("--episodes", type=int, default=100, help="episodes per matrix cell")
    args = parser.parse_args(argv)
    from stratagem.domains.python_pool import PythonPool

    with PythonPool(args.workers) as pool:
        matrix, _ = study(iterations=args.iterations, episodes=args.episodes, backend=pool,
                          progress=True)
        print(matrix.to_markdown())
        for t in TACTICS:
            m, se = random_controllers(make_domain(t), args.episodes, backend=pool)
            print(f"random controllers vs {t}: {m:.2f} ± {se:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
