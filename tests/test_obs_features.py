"""Domain.obs_features: capture the flag's bit table agrees with its observation names,
and a Python domain's features are checked."""

from __future__ import annotations

import numpy as np
import pytest

from stratagem.domains import ctf
from stratagem.domains.python import python_domain
from stratagem.errors import ConfigError


@pytest.mark.parametrize("game", [ctf.CTFConfig(n_blue=2, n_red=3), ctf.version2(n_blue=3)])
def test_ctf_features_are_the_bits_of_each_observation_name(game):
    d = ctf.make_domain(game, "E2")
    f = d.obs_features
    letters = ctf.obs_letters(game)
    assert f.shape == (game.n_blue, 2 ** len(letters), len(letters)) and f.dtype == bool
    for o, name in enumerate(d.obs_names[0]):
        for j, c in enumerate(letters):
            assert name[2 * j] == c and f[1, o, j] == (name[2 * j + 1] == "1")


def test_python_domain_features_are_checked():
    kw = dict(factory=object, agent_names=("a", "b"), action_names=(("x",), ("x", "y")),
              obs_names=(("p", "q", "r"), ("p",)), horizon=5)
    ok = python_domain("d", **kw, obs_features=np.zeros((2, 3, 2), bool))
    assert ok.obs_features.shape == (2, 3, 2)
    for bad in (np.zeros((2, 2, 2), bool), np.zeros((2, 3, 2), int), np.zeros((3, 2), bool)):
        with pytest.raises(ConfigError, match="obs_features must be a bool array of shape"):
            python_domain("d", **kw, obs_features=bad)
