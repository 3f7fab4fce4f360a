"""The plain-Python reference evaluator against exact values and the numba engine."""

from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import load_problem
from stratagem.controller import ControllerDistribution, SampleBatch
from stratagem.domains.tabular import TabularModel
from stratagem.engine import simulate
from stratagem.engine.exact import exact_value
from stratagem.engine.reference import reference_returns

HORIZON = 15
EPISODES = 3000


def random_model(n_actions=(2, 3), n_obs=(3, 2), n_states=3, seed=0) -> TabularModel:
    """A dense random Dec-POMDP whose agents have different action and observation counts."""
    rng = np.random.default_rng(seed)
    ja, jo = math.prod(n_actions), math.prod(n_obs)
    return TabularModel(
        agent_names=tuple(f"r{k}" for k in range(len(n_actions))),
        state_names=tuple(f"s{i}" for i in range(n_states)),
        action_names=tuple(tuple(f"a{i}" for i in range(a)) for a in n_actions),
        obs_names=tuple(tuple(f"o{i}" for i in range(o)) for o in n_obs),
        T=rng.dirichlet(np.ones(n_states), (n_states, ja)),
        O=rng.dirichlet(np.ones(jo), (ja, n_states)),
        R=rng.normal(0.0, 3.0, (n_states, ja)),
        b0=rng.dirichlet(np.ones(n_states)),
        discount=0.95,
        name="random",
    ).validate()


MODELS = {
    "dectiger": lambda: load_problem("dectiger", 0.9),
    "recycling": lambda: load_problem("recycling"),
    "random-2": lambda: random_model(),
    "random-3": lambda: random_model((2, 2, 3), (2, 3, 2), 4, seed=5),
}


def random_controllers(model: TabularModel, n_nodes: int, n: int, seed: int) -> SampleBatch:
    dist = ControllerDistribution.uniform(
        model.n_agents, n_nodes, max(model.n_actions), max(model.n_obs),
        action_mask=model.to_domain(1).action_mask(), obs_counts=np.array(model.n_obs),
        learn_start=True,
    )
    return dist.sample(n, np.random.default_rng(seed))


@pytest.mark.parametrize("name", list(MODELS))
def test_reference_matches_exact_value(name):
    model = MODELS[name]()
    batch = random_controllers(model, 3, 3, seed=2)
    for i in range(len(batch)):
        action, nxt, start = batch.take(i)
        returns = np.array(reference_returns(model, action, nxt, start, EPISODES, HORIZON,
                                             seed=100 + i))
        exact = exact_value(model, (action, nxt, start), horizon=HORIZON)
        stderr = returns.std(ddof=1) / math.sqrt(EPISODES)
        assert abs(returns.mean() - exact) <= 3 * max(stderr, 1e-9), (name, i, exact, stderr)


@pytest.mark.parametrize("name", ["dectiger", "random-3"])
def test_reference_agrees_with_the_numba_engine(name):
    model = MODELS[name]()
    batch = random_controllers(model, 3, 4, seed=8)
    engine = simulate(model.to_domain(HORIZON), batch, EPISODES, seed=3)
    for i in range(len(batch)):
        ref = np.array(reference_returns(model, *batch.take(i), EPISODES, HORIZON, seed=i))
        se = math.hypot(ref.std(ddof=1) / math.sqrt(EPISODES), engine.stderr[i])
        assert abs(ref.mean() - engine.mean[i]) <= 3 * max(se, 1e-9), (name, i)


def test_reference_is_reproducible_and_uses_the_given_discount():
    model = random_model()
    action, nxt, start = random_controllers(model, 2, 1, seed=0).take(0)
    a = reference_returns(model, action, nxt, start, 50, 10, seed=7)
    assert a == reference_returns(model, action, nxt, start, 50, 10, seed=7)
    assert a != reference_returns(model, action, nxt, start, 50, 10, seed=8)
    one = reference_returns(model, action, nxt, start, 1, 1, discount=0.0, seed=7)
    assert one[0] in set(model.R[:, model.joint_action(action[np.arange(2), start])].tolist())
    returns = np.array(reference_returns(model, action, nxt, start, EPISODES, 5, 1.0, seed=1))
    exact = exact_value(model, (action, nxt, start), discount=1.0, horizon=5)
    assert abs(returns.mean() - exact) <= 3 * returns.std(ddof=1) / math.sqrt(EPISODES)
