"""A tabular Dec-POMDP written as a Python domain (``stratagem.domains.python``).

The same simulator as the numba ``stratagem.domains.tabular`` (every
macro-action lasts one step: the team earns ``R[s, a]``, the state moves by
``T``, a joint observation is drawn from ``O``), written as a plain Python
object. It is the smallest complete Python domain, a check of the Python-domain
path against the numba engine (the same values up to sampling error; the random
numbers differ), and the baseline of ``benchmarks/bench_python_domain.py``.
"""

from __future__ import annotations

import random
from bisect import bisect_right
from functools import partial
from itertools import accumulate

from stratagem.domains.python import PythonDomain, python_domain
from stratagem.domains.tabular import TabularModel


class TabularEnv:
    """The Python-domain simulator object of a ``TabularModel``."""

    def __init__(self, model: TabularModel):
        self.names = model.agent_names
        n_act = model.n_actions
        self.mult = [1] * model.n_agents  # joint action = sum_k a_k * mult[k] (last agent fastest)
        for k in range(model.n_agents - 2, -1, -1):
            self.mult[k] = self.mult[k + 1] * n_act[k + 1]
        self.reward = model.R.tolist()  # [s][ja]
        self.t_cdf = [[list(accumulate(row)) for row in per_s] for per_s in model.T.tolist()]
        self.o_cdf = [[list(accumulate(row)) for row in per_a] for per_a in model.O.tolist()]
        self.b0_cdf = list(accumulate(model.b0.tolist()))
        self.split = [tuple(int(o) for o in row) for row in model.split_joint_obs()]
        self.state = 0

    def _draw(self, cdf: list[float]) -> int:
        return min(bisect_right(cdf, self._rand() * cdf[-1]), len(cdf) - 1)

    def reset(self, seed: int) -> None:
        """Draw s0 from b0 with a generator seeded by ``seed``."""
        self._rand = random.Random(seed).random
        self.state = self._draw(self.b0_cdf)

    def step(self, actions):
        """Every agent acts (each macro-action lasts one step) and observes."""
        ja = sum(actions[name] * m for name, m in zip(self.names, self.mult, strict=True))
        r = self.reward[self.state][ja]
        self.state = self._draw(self.t_cdf[self.state][ja])
        obs = self.split[self._draw(self.o_cdf[ja][self.state])]
        return dict(zip(self.names, obs, strict=True)), r, False


def tabular_python_domain(model: TabularModel, horizon: int, discount: float | None = None,
                          time_limit: float | None = 60.0) -> PythonDomain:
    """``model`` as a Python domain (compare ``model.to_domain(horizon)``)."""
    gamma = model.discount if discount is None else float(discount)
    return python_domain(f"{model.name}-python", partial(TabularEnv, model), model.agent_names,
                         model.action_names, model.obs_names, horizon, gamma,
                         time_limit=time_limit, info={"model": model},
                         reward_range=model.to_domain(horizon, discount=gamma).reward_range)
