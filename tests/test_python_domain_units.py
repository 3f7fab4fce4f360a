"""``python_domain``'s checks, each alone and at its edge, and what it hands to the Domain."""

from __future__ import annotations

import numpy as np
import pytest

from stratagem.domains.python import DEFAULT_TIME_LIMIT, python_domain
from stratagem.errors import ConfigError

AGENTS = ("a", "b")
ACTIONS = (("x", "y"), ("x", "y", "z"))
OBS = (("o0", "o1"), ("o0", "o1", "o2"))


def _make(**kw):
    args = {"name": "toy", "factory": dict, "agent_names": AGENTS, "action_names": ACTIONS,
            "obs_names": OBS, "horizon": 5}
    args.update(kw)
    return python_domain(**args)


@pytest.mark.parametrize("change, message", [
    ({"factory": 3}, "python domain 'toy': factory must be callable, got int"),
    ({"action_names": (("x",),)}, "python domain 'toy': action_names needs a non-empty list "
     "per agent (2 agents), got 1 lists"),
    ({"action_names": (("x",), ())}, "python domain 'toy': action_names needs a non-empty list "
     "per agent (2 agents), got 2 lists"),
    ({"obs_names": (("o",), ("o",), ("o",))}, "python domain 'toy': obs_names needs a "
     "non-empty list per agent (2 agents), got 3 lists"),
    ({"obs_names": ((), ("o",))}, "python domain 'toy': obs_names needs a non-empty list per "
     "agent (2 agents), got 2 lists"),
    ({"horizon": 0}, "python domain 'toy': horizon must be at least 1, got 0"),
    ({"horizon": 0.5}, "python domain 'toy': horizon must be at least 1, got 0.5"),
    ({"time_limit": 0}, "python domain 'toy': time_limit must be > 0 seconds or None"),
    ({"time_limit": -1.0}, "python domain 'toy': time_limit must be > 0 seconds or None"),
    ({"obs_features": np.zeros((2, 3), bool)}, "python domain 'toy': obs_features must be a "
     "bool array of shape (2, 3, features), got bool (2, 3)"),
    ({"obs_features": np.zeros((2, 2, 1), bool)}, "python domain 'toy': obs_features must be a "
     "bool array of shape (2, 3, features), got bool (2, 2, 1)"),
    ({"obs_features": np.zeros((2, 3, 1, 1), bool)}, "python domain 'toy': obs_features must "
     "be a bool array of shape (2, 3, features), got bool (2, 3, 1, 1)"),
    ({"obs_features": np.zeros((2, 3, 1), int)}, "python domain 'toy': obs_features must be a "
     "bool array of shape (2, 3, features), got int64 (2, 3, 1)"),
])
def test_each_bad_argument_alone_is_named(change, message):
    with pytest.raises(ConfigError) as info:
        _make(**change)
    assert str(info.value) == message


def test_the_edges_are_accepted_and_every_setting_reaches_the_domain():
    d = _make(horizon=1, time_limit=0.25)
    assert d.horizon == 1 and d.time_limit == 0.25 and d.params[1] == 0.25
    assert d.snapshot_size == 1 and d.info == {} and d.obs_features is None
    assert d.time_limit is not None and _make().time_limit == DEFAULT_TIME_LIMIT
    assert _make(time_limit=None).time_limit is None
    features = np.zeros((2, 3, 2), bool)
    features[1, 2, 1] = True
    d = _make(time_limit=3, snapshot_size=4, info={"k": 1}, reward_range=(-2.0, 3.0),
              obs_features=features.tolist(), discount=0.9)
    assert isinstance(d.time_limit, float) and d.time_limit == 3.0
    assert d.snapshot_size == 4 and d.info == {"k": 1} and d.reward_range == (-2.0, 3.0)
    assert d.discount == 0.9
    np.testing.assert_array_equal(d.obs_features, features)
    assert d.params == (dict, 3.0, "toy", AGENTS, OBS) and d.factory is dict
    assert d.action_names == ACTIONS and d.obs_names == OBS and d.name == "toy"
