"""The domains the contract runs on: every registered name, plus the ones no name builds.

``cases()`` reads ``stratagem.domains.registered()`` (with this package's own user
domain, ``contract-coin``, registered while it reads), so a domain registered by
``register(name, factory)`` before the tests are collected is in the contract
without a line here. Each name becomes one ``Case``:

* ``ctf``: capture the flag at two team sizes, ``ctf-2v2`` and ``ctf-3v3``;
* a shipped tabular problem: ``make(name, horizon=TABULAR_HORIZON)``;
* any other registered name (a user's factory): ``make(name)`` with its defaults.

Added to those: ``dectiger-python-twin`` (the Python-protocol twin of Dec-Tiger,
``stratagem.domains.python_tabular``) and ``mpe-tag`` (``examples/mpe_tag.py``, a
``--domain FILE.py:FACTORY`` domain over a PettingZoo environment nobody here
wrote; skipped where the ``mpe`` extra is not installed).

Sizes are small on purpose (short horizons, few episodes): the contract checks
what must hold for any size, and the whole suite runs in about a minute.
"""

from __future__ import annotations

import random
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from functools import cached_property, partial
from pathlib import Path

import numpy as np

from stratagem.controller import Controller, ControllerDistribution
from stratagem.domains import make, register, registered, unregister
from stratagem.domains.python import python_domain
from stratagem.engine.domain import Domain

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
TABULAR_HORIZON = 10  # primitive steps per episode of a shipped tabular problem
CTF_HORIZON = 40  # primitive steps per episode of capture the flag
CTF_TEAM_SIZES = (2, 3)  # capture the flag is run 2 v 2 and 3 v 3
MPE_CYCLES = 8  # primitive steps per episode of the MPE example (a slow Python simulator)
CONTROLLER_NODES = 3  # nodes per agent of the fixed controller every promise runs
CONTROLLER_SEED = 7  # draws the fixed controller and the stochastic policy
# shipped problems built without strict validation, as `stratagem problems` lists them
TABULAR_ARGS = {"example": {"validate": False}}  # MADP's syntax test file: out-of-range entries

COIN = "contract-coin"  # the user domain this package registers


# --- a user's domain, written as a user would: the coin game ------------------------------

COIN_AGENTS = ("caller", "waiter")
COIN_ACTIONS = (("tails", "heads"), ("tails", "heads", "wait"))  # per agent: 2 and 3
COIN_OBS = (("saw-tails", "saw-heads"), ("saw-tails", "saw-heads", "saw-nothing"))
COIN_DURATION = (1, 1, 2)  # primitive steps of tails, heads, wait


class CoinEnv:
    """Two agents call a biased coin flipped every primitive step (a Python domain).

    A call ("tails" or "heads") lasts one step and earns 1 when the coin shows that
    side; ``waiter`` may also ``wait`` two steps and then sees nothing. So the agents
    decide at different times, a call to ``step`` may run two primitive steps, and the
    agents have different action and observation counts. Each step the coin lands on
    its edge with probability ``edge``: the episode ends (a terminal state).
    """

    def __init__(self, bias: float, edge: float, discount: float):
        self.bias, self.edge, self.discount = bias, edge, discount
        self.left = [0, 0]  # primitive steps left of each agent's macro-action
        self.calls = [0, 0]  # each agent's current macro-action

    def reset(self, seed: int) -> None:
        """Start an episode drawn from ``seed`` alone."""
        self.rng = random.Random(seed)
        self.left = [0, 0]

    def step(self, actions):
        """Start the deciding agents' macro-actions; run until one ends or the coin's edge."""
        for name, a in actions.items():
            k = COIN_AGENTS.index(name)
            self.calls[k], self.left[k] = int(a), COIN_DURATION[int(a)]
        reward, weight, steps, obs = 0.0, 1.0, 0, {}
        while not obs:
            heads = int(self.rng.random() < self.bias)
            edge = self.rng.random() < self.edge
            steps += 1
            for k, name in enumerate(COIN_AGENTS):
                self.left[k] -= 1
                if self.left[k] == 0:
                    called = self.calls[k]
                    reward += weight * float(called == heads)
                    obs[name] = heads if called < 2 else 2
            weight *= self.discount
            if edge:
                return obs, reward, True, steps
        return obs, reward, False, steps


def make_coin(bias: float = 0.7, edge: float = 0.05, horizon: int = 8,
              discount: float = 0.95) -> Domain:
    """The coin game: a module-level factory, so worker processes can import it."""
    return coin_domain(COIN, CoinEnv, bias, edge, horizon, discount)


def coin_domain(name: str, env: type[CoinEnv], bias: float, edge: float, horizon: int,
                discount: float) -> Domain:
    """The coin game with simulator class ``env``; its reward range is the sound one."""
    best = sum(2 * discount**t for t in range(horizon))  # both agents right every step
    return python_domain(name, partial(env, float(bias), float(edge), float(discount)),
                         COIN_AGENTS, COIN_ACTIONS, COIN_OBS, horizon, discount,
                         reward_range=(0.0, best))


@contextmanager
def coin_registered() -> Iterator[None]:
    """``contract-coin`` in the registry for the duration (other tests never see it); left
    registered if it was already."""
    was = COIN in registered()
    register(COIN, make_coin, overwrite=True)
    try:
        yield
    finally:
        if not was:
            unregister(COIN)


# --- one case of the contract -----------------------------------------------------------


@dataclass(frozen=True)
class Case:
    """One domain the contract runs on, with the controller and policy every promise uses."""

    id: str  # the test id: the registered name, or what the domain is
    build: Callable[[], Domain] = field(repr=False)  # builds the domain (once per session)
    episodes: int = 16  # episodes of each simulate call
    api_cycles: int = 40  # steps of each episode of PettingZoo's parallel_api_test
    stochastic: bool | None = None  # episodes depend on the seed (None: read from the model)
    needs: str | None = None  # a module the domain imports (the case skips without it)

    @cached_property
    def domain(self) -> Domain:
        """The domain (built on first use)."""
        return self.build()

    @property
    def python(self) -> bool:
        """A Python simulator (episodes in worker processes), not numba kernels."""
        return self.domain.runner is not None

    @property
    def seed_matters(self) -> bool:
        """Another seed gives other episodes: declared, else any random row of the model."""
        if self.stochastic is not None:
            return self.stochastic
        model = self.domain.info.get("model") if isinstance(self.domain.info, dict) else None
        if model is None:
            return True
        return any(np.any((p > 0).sum(axis=-1) > 1) for p in (model.T, model.O, model.b0))

    @cached_property
    def controller(self) -> Controller:
        """A fixed 3-node controller, drawn once: agents and nodes differ."""
        batch = self.space.sample(1, np.random.default_rng(CONTROLLER_SEED))
        d = self.domain
        return Controller(*(t.copy() for t in batch.take(0)), agent_names=d.agent_names,
                          action_names=d.action_names, obs_names=d.obs_names)

    @cached_property
    def policy(self) -> ControllerDistribution:
        """A stochastic policy: random positive weights on every allowed table entry."""
        rng = np.random.default_rng(CONTROLLER_SEED + 1)
        u = self.space
        p = [np.where(m, 0.1 + rng.random(m.shape), 0.0)
             for m in (u.mask_action, u.mask_next, u.mask_start)]
        return ControllerDistribution(*p, u.mask_action, u.mask_next, u.mask_start).normalised()

    @property
    def space(self) -> ControllerDistribution:
        """The uniform distribution over this domain's controllers (start node learnt)."""
        d = self.domain
        return ControllerDistribution.uniform(d.n_agents, CONTROLLER_NODES, d.n_actions,
                                              d.n_obs, d.action_mask(), d.obs_counts(),
                                              learn_start=True)


def _made(name: str, **args) -> Callable[[], Domain]:
    return lambda: make(name, **args)[0]


def _twin() -> Domain:
    from stratagem.domains.dpomdp import load_dpomdp, problem_path
    from stratagem.domains.python_tabular import tabular_python_domain

    return tabular_python_domain(load_dpomdp(problem_path("dectiger")), TABULAR_HORIZON)


def _mpe() -> Domain:
    return make(f"{EXAMPLES / 'mpe_tag.py'}:tag_domain", max_cycles=MPE_CYCLES)[0]


def cases() -> list[Case]:
    """Every registered domain (``contract-coin`` included) and the extras, in that order."""
    from stratagem.domains.registry import CTF, is_tabular

    with coin_registered():
        names = registered()
    out: list[Case] = []
    for name in names:
        if name == CTF:
            out += [Case(f"ctf-{n}v{n}", _made(CTF, team_size=n, horizon=CTF_HORIZON))
                    for n in CTF_TEAM_SIZES]
        elif is_tabular(name):
            out.append(Case(name, _made(name, horizon=TABULAR_HORIZON,
                                        **TABULAR_ARGS.get(name, {}))))
        else:
            out.append(Case(name, _made(name)))
    out.append(Case("dectiger-python-twin", _twin))
    out.append(Case("mpe-tag", _mpe, episodes=3, api_cycles=MPE_CYCLES, needs="mpe2"))
    return out

