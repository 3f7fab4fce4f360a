"""Upper bounds: the fully observable MDP's value is never below any controller's."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import load_problem
from stratagem.engine.exact import exact_value
from stratagem.errors import ValidationError
from stratagem.polish import Space
from stratagem.upper_bound import mdp_upper_bound, mdp_values

SHIPPED = ["2generals", "boxPushingUAI07", "broadcastChannel", "dectiger", "dectiger_skewed",
           "Grid3x3corners", "GridSmall", "mabc", "Mars", "prisoners", "recycling", "relay4",
           "wirelessDelay", "wirelessWithOverhead"]


@pytest.mark.parametrize("name", SHIPPED)
@pytest.mark.slow  # over a second (docs/testing.md)
def test_no_controller_beats_the_mdp_bound(name):
    model = load_problem(name)
    finite = mdp_upper_bound(model, 0.9, 100)
    infinite = mdp_upper_bound(model, 0.9)
    rng = np.random.default_rng(0)
    d = model.to_domain(100, 0.9)
    nodes = 1 if model.n_states > 50 else 2
    space = Space.uniform(model.n_agents, nodes, d.n_actions, d.n_obs, d.action_mask(),
                          d.obs_counts())
    # every 1-node controller (each agent repeats one action), and random ones
    singles = [(np.array(a)[:, None], np.zeros((model.n_agents, 1, d.n_obs), int),
                np.zeros(model.n_agents, int))
               for a in np.ndindex(*model.n_actions)]
    randoms = [space.random(rng) for _ in range(4)]
    if model.n_states > 50:  # keep it fast: exact values cost more there
        singles, randoms = singles[::5], randoms[:2]
    for c in singles + randoms:
        assert exact_value(model, c, 0.9, 100) <= finite + 1e-9 * max(1.0, abs(finite))
        assert exact_value(model, c, 0.9) <= infinite + 1e-6 * max(1.0, abs(infinite))


def test_one_state_problem_bound_is_the_best_joint_action_forever():
    model = load_problem("prisoners")  # one state: observing it is worth nothing
    steps = (1 - 0.9**50) / (1 - 0.9)
    assert mdp_upper_bound(model, 0.9, 50) == pytest.approx(model.R.max() * steps)
    assert mdp_upper_bound(model, 0.9) == pytest.approx(model.R.max() / (1 - 0.9), abs=1e-6)


def test_finite_horizon_bound_tends_to_the_infinite_one():
    model = load_problem("recycling")
    v100 = mdp_values(model, 0.9, 400)
    np.testing.assert_allclose(v100, mdp_values(model, 0.9), atol=1e-6)


def test_bound_refuses_an_infinite_horizon_without_discount():
    with pytest.raises(ValidationError, match="discount below 1"):
        mdp_upper_bound(load_problem("dectiger"), 1.0)
    with pytest.raises(ValidationError, match="discount"):
        mdp_upper_bound(load_problem("dectiger"), 1.5, 10)


def test_mdp_values_arguments_and_messages():
    model = load_problem("dectiger")
    np.testing.assert_array_equal(mdp_values(model, horizon=3),
                                  mdp_values(model, model.discount, 3))  # None: the model's
    np.testing.assert_allclose(mdp_values(model, 0.0), model.R.max(axis=1) + 1e-9)  # myopic
    np.testing.assert_array_equal(mdp_values(model, 1.0, 0), np.zeros(model.n_states))
    for kwargs, message in (
            ({"discount": 1.5}, "discount must lie in [0, 1], got 1.5"),
            ({"discount": 0.9, "horizon": -1}, "horizon must be non-negative, got -1"),
            ({"discount": 1.0}, "the infinite-horizon bound needs a discount below 1; give a "
                                "horizon instead"),
            ({"discount": 0.9, "max_iterations": 2},
             "value iteration did not reach 1e-09 in 2 sweeps")):
        with pytest.raises(ValidationError) as info:
            mdp_values(model, **kwargs)
        assert str(info.value) == message, kwargs
