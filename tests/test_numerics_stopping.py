"""When value iteration may stop, and bounds that must stay bounds.

The exact scorer's value iteration and the MDP upper bound both stop on a residual
test; a residual test that is too loose (the ``gamma / (1 - gamma)`` factor dropped,
an absolute test for a relative one) or a bound returned without its margin gives
numbers that are close at a discount of 0.9 and wrong where discounts are near 1.
So these checks use discounts up to 0.999, loose tolerances where a tolerance is an
argument (the error then shows), agents that differ in actions and observations,
several horizons, and independent references: scipy's linear solve of the chain,
policy iteration of the MDP in numpy, and brute force over controllers.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from conftest import load_problem
from stratagem.controller import SampleBatch
from stratagem.engine import exact
from stratagem.engine.exact import exact_value, exact_values
from stratagem.upper_bound import mdp_upper_bound, mdp_values
from test_exact_batch import batch_for, random_model


def unequal_model(seed: int, n_agents: int):
    """The first random model from ``seed`` on with 3 or more states and agents that differ
    in their numbers of actions (each at least 2) and of observations."""
    for s in itertools.count(seed):
        m = random_model(s, n_agents)
        if (m.n_states >= 3 and min(m.n_actions) >= 2 and len(set(m.n_actions)) > 1
                and len(set(m.n_obs)) > 1):
            return m
    raise AssertionError  # pragma: no cover


def chain_values(model, batch, discount):
    """Every (state, joint node) value of each sample, by scipy's sparse solve."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    out = []
    for i in range(len(batch)):
        action, nxt, _ = batch.take(i)
        r, p, _ = exact._chain(model, np.asarray(action), np.asarray(nxt))
        out.append(spla.spsolve((sp.identity(p.shape[0], format="csc") - discount * p).tocsc(), r))
    return out


@pytest.mark.parametrize("discount", [0.9, 0.99, 0.999])
@pytest.mark.parametrize("case", ["recycling", "dectiger", "random2", "random3"])
def test_value_iteration_stops_within_its_promised_error(monkeypatch, case, discount):
    """Forced onto value iteration, the batched scorer is within ``VI_TOL`` (relative to
    the largest value of the chain, at least 1) of the linear solve: the promise its
    stopping rule makes, which a rule without the ``gamma / (1 - gamma)`` factor breaks
    by a factor of up to 999."""
    if case.startswith("random"):
        model = unequal_model(31, int(case[-1]))
    else:
        model = load_problem(case)
    batch = batch_for(model, 2, 6, seed=3)
    monkeypatch.setattr(exact, "_dense_limit", lambda *a: 0)  # value iteration for all
    got = exact_values(model, batch, discount)
    want = np.array([exact_value(model, batch.take(i), discount) for i in range(len(batch))])
    size = np.array([max(1.0, np.abs(v).max()) for v in chain_values(model, batch, discount)])
    err = np.abs(got - want) / size
    assert (err <= 1.5 * exact.VI_TOL).all(), err.max() / exact.VI_TOL


def mdp_optimum(model, gamma):
    """The MDP's optimal values by policy iteration (numpy linear solves)."""
    s = np.arange(model.n_states)
    pi = np.zeros(model.n_states, dtype=int)
    while True:
        v = np.linalg.solve(np.eye(model.n_states) - gamma * model.T[s, pi], model.R[s, pi])
        q = model.R + gamma * np.einsum("sat,t->sa", model.T, v)
        new = q.argmax(axis=1)
        if (q[s, new] <= q[s, pi] + 1e-12).all():
            return v
        pi = new


def mdp_finite(model, gamma, horizon):
    """The finite-horizon MDP's values, written out over every tuple of agents' actions."""
    v = np.zeros(model.n_states)
    for _ in range(horizon):
        new = np.full(model.n_states, -np.inf)
        for acts in itertools.product(*(range(n) for n in model.n_actions)):
            ja = int(model.joint_action(np.array(acts)))
            new = np.maximum(new, model.R[:, ja] + gamma * model.T[:, ja, :] @ v)
        v = new
    return v


MODELS = ["recycling", "dectiger", "relay4", "broadcastChannel", "random2", "random3"]


def _model(case):
    return unequal_model(52, int(case[-1])) if case.startswith("random") else load_problem(case)


@pytest.mark.parametrize("case", MODELS)
@pytest.mark.parametrize("discount", [0.5, 0.9, 0.99])
@pytest.mark.parametrize("tol", [1e-9, 1e-2, 0.5])
def test_the_infinite_horizon_bound_is_above_the_optimum_and_within_twice_its_tol(
        case, discount, tol):
    model = _model(case)
    star = mdp_optimum(model, discount)
    v = mdp_values(model, discount, tol=tol)
    assert (v >= star - 1e-10).all(), (star - v).max()  # still a bound
    assert (v <= star + 2 * tol + 1e-10).all(), (v - star).max()  # and within its promise


@pytest.mark.parametrize("case", MODELS)
@pytest.mark.parametrize("discount", [0.5, 0.95, 1.0])
@pytest.mark.parametrize("horizon", [0, 1, 2, 7, 30])
def test_the_finite_horizon_bound_is_the_mdp_recursion(case, discount, horizon):
    model = _model(case)
    np.testing.assert_allclose(mdp_values(model, discount, horizon),
                               mdp_finite(model, discount, horizon), rtol=1e-12, atol=1e-12)


def one_node_controllers(model) -> SampleBatch:
    """Every joint controller of one node per agent (each agent repeats one action)."""
    acts = np.array(list(itertools.product(*(range(n) for n in model.n_actions))))
    n = len(acts)
    return SampleBatch(acts[:, :, None],
                       np.zeros((n, model.n_agents, 1, max(model.n_obs)), dtype=np.int64),
                       np.zeros((n, model.n_agents), dtype=np.int64))


@pytest.mark.parametrize("seed", range(4))
def test_no_controller_beats_the_bound_with_unequal_agents(seed):
    """Every 1-node joint controller and 60 random 2-node ones of a model whose agents
    differ, at several horizons and discounts (and the infinite horizon)."""
    model = unequal_model(70 + 10 * seed, 2 + seed % 2)
    singles = one_node_controllers(model)
    randoms = batch_for(model, 2, 60, seed)
    for discount, horizon in ((1.0, 1), (1.0, 4), (0.9, 12), (0.99, 40), (0.8, None),
                              (0.99, None)):
        bound = mdp_upper_bound(model, discount, horizon)
        for batch in (singles, randoms):
            best = exact_values(model, batch, discount, horizon).max()
            assert best <= bound + 1e-9 * max(1.0, abs(bound))


@pytest.mark.parametrize("seed", range(3))
def test_a_one_state_bound_is_the_best_joint_action_exactly(seed):
    """With one state, seeing it is worth nothing: the bound is the best 1-node joint
    controller's exact value (brute force), at every horizon and discount."""
    rng = np.random.default_rng(seed)
    model = unequal_model(200 + 50 * seed, 3)
    one = type(model)(model.agent_names, ("s",), model.action_names, model.obs_names,
                      np.ones((1, model.T.shape[1], 1)), model.O[:, :1, :] / model.O[:, :1, :]
                      .sum(-1, keepdims=True), rng.normal(0, 3, (1, model.T.shape[1])),
                      np.ones(1), 0.9, "one-state").validate()
    batch = one_node_controllers(one)
    for discount, horizon in ((1.0, 3), (0.7, 10), (0.95, None)):
        best = exact_values(one, batch, discount, horizon).max()
        bound = mdp_upper_bound(one, discount, horizon)
        assert bound == pytest.approx(best, rel=1e-8, abs=1e-8)
