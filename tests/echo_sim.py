"""A small Python-domain simulator for the tests, importable by worker processes
(cheap to import: a pool's workers unpickle its factory by importing this module)."""

from __future__ import annotations

from functools import partial

from stratagem.domains.python import python_domain

NAMES = ("a", "b")
ACTIONS = (("x0", "x1", "x2"), ("y0", "y1"))
OBS = (("p0", "p1"), ("q0", "q1", "q2"))


class Echo:
    """No randomness of its own: step t pays ``(a + 3 b) * 6**t`` (a, b the agents'
    macro-actions), so an episode's return spells out every action the team took; agent a
    then sees ``a % 2``, agent b ``(a + b) % 3``. ``scale`` multiplies the rewards."""

    def __init__(self, scale: float = 1.0):
        self.scale = scale

    def reset(self, seed):
        self.t = 0

    def step(self, actions):
        a, b = actions["a"], actions["b"]
        reward = self.scale * (a + 3 * b) * 6**self.t
        self.t += 1
        return {"a": a % 2, "b": (a + b) % 3}, reward, False


def echo_domain(horizon=2, scale=1.0, reward_range=None, name="echo"):
    return python_domain(name, partial(Echo, scale), NAMES, ACTIONS, OBS, horizon, 1.0,
                         reward_range=reward_range)
