"""A plain-Python evaluator of deterministic joint controllers on a tabular model.

The independent check of the numba engine (DESIGN.md §5) and the speed baseline
of ``benchmarks/bench_engine.py``. Same event semantics as
``kernel_template.evaluate`` on a tabular Dec-POMDP: every agent starts in its
start node; per primitive step the team earns ``R[s, a]`` (discounted by
``discount ** t``), the state moves by ``T``, a joint observation is drawn from
``O`` and every agent (whose one-step macro-action has ended) moves to
``next[k, q_k, o_k]``. The random numbers come from ``random.Random(seed)``, so
agreement with the engine is statistical, not bit for bit.

It is written to be fair as a baseline: the model is turned into nested Python
lists of cumulative rows once, a draw is one ``random()`` and one ``bisect``, no
function of ours is called per step, and the loop touches only local names;
there is no numpy in the inner loop.
"""

from __future__ import annotations

import random
from bisect import bisect_right
from itertools import accumulate

import numpy as np

from stratagem.engine.domain import TabularModel


def reference_returns(
    model: TabularModel,
    action: np.ndarray,  # (agents, nodes) macro-action of each node
    nxt: np.ndarray,  # (agents, nodes, obs) next node after each observation
    start: np.ndarray,  # (agents,) start node
    n_episodes: int,
    horizon: int,
    discount: float | None = None,  # None: the model's
    seed: int = 0,
) -> list[float]:
    """Discounted returns of ``n_episodes`` episodes of one deterministic joint controller."""
    gamma = model.discount if discount is None else float(discount)
    n_agents = model.n_agents
    n_act = model.n_actions
    mult = [1] * n_agents  # joint action = sum_k a_k * mult[k] (last agent fastest)
    for k in range(n_agents - 2, -1, -1):
        mult[k] = mult[k + 1] * n_act[k + 1]
    # per agent, per node: the macro-action's contribution to the joint action index
    ja_part = [[int(a) * mult[k] for a in action[k]] for k in range(n_agents)]
    nxt_l = [[[int(q) for q in row] for row in nxt[k]] for k in range(n_agents)]
    split = [tuple(int(o) for o in row) for row in model.split_joint_obs()]  # jo -> obs
    reward = model.R.tolist()  # [s][ja]
    t_cdf = [[_cdf(row) for row in per_s] for per_s in model.T.tolist()]  # [s][ja]
    o_cdf = [[_cdf(row) for row in per_a] for per_a in model.O.tolist()]  # [ja][s']
    b0_cdf = _cdf(model.b0.tolist())
    agents = range(n_agents)
    start_nodes = [int(q) for q in start]

    rand = random.Random(seed).random
    bisect = bisect_right
    returns = []
    for _ in range(n_episodes):
        s = bisect(b0_cdf, rand())
        nodes = list(start_nodes)
        total = 0.0
        weight = 1.0
        for _ in range(horizon):
            ja = 0
            for k in agents:
                ja += ja_part[k][nodes[k]]
            total += weight * reward[s][ja]
            weight *= gamma
            s = bisect(t_cdf[s][ja], rand())
            obs = split[bisect(o_cdf[ja][s], rand())]
            for k in agents:
                nodes[k] = nxt_l[k][nodes[k]][obs[k]]
        returns.append(total)
    return returns


def _cdf(row: list[float]) -> list[float]:
    """A row's cumulative sums scaled to end at 1, its last entry a sentinel above 1.

    ``bisect_right(cdf, u)`` for ``u`` in [0, 1) is then the index the engine's
    ``categorical_cdf`` draws (the first j with ``u * total < cumsum[j]``), and is
    never past the end.
    """
    cdf = list(accumulate(row))
    total = cdf[-1]
    cdf = [c / total for c in cdf]
    cdf[-1] = 2.0
    return cdf
