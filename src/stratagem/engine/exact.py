"""Exact value of a deterministic joint controller on a tabular Dec-POMDP.

The pair (state s, joint node q) is a Markov chain under a deterministic joint
FSC. Its value solves the linear system (Bernstein, Amato et al. 2009, eq. 1)

    V(s, q) = R(s, a(q)) + gamma * sum_{s', o} T(s' | s, a(q)) O(o | a(q), s') V(s', next(q, o))

over all S x Q^n pairs; the controller's value is sum_s b0(s) V(s, q0). With a
finite ``horizon`` the same operator is applied ``horizon`` times instead (the
exact expectation of what the simulator estimates, any discount including 1).
This is the independent check of the simulator, and a noise-free G-DICE scorer.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from stratagem.controller import Controller, SampleBatch
from stratagem.engine.domain import TabularModel
from stratagem.errors import ValidationError

MAX_PAIRS = 2_000_000  # state x joint-node pairs beyond which we refuse (memory)
MAX_ENTRIES = 50_000_000  # (s, q, s', o) transition entries beyond which we refuse


def _chain(model: TabularModel, action: np.ndarray, nxt: np.ndarray):
    """Reward vector and transition matrix of the (s, joint node) chain."""
    n_agents, n_nodes = action.shape
    s_count = model.n_states
    qj = n_nodes**n_agents
    if s_count * qj > MAX_PAIRS:
        raise ValidationError(
            f"exact evaluation needs {s_count * qj} (state, joint node) pairs; "
            f"the limit is {MAX_PAIRS}: use Monte Carlo (--score mc)"
        )
    nodes = np.stack(np.unravel_index(np.arange(qj), (n_nodes,) * n_agents), axis=1)  # (QJ, n)
    acts = action[np.arange(n_agents)[None, :], nodes]  # (QJ, n) individual actions
    ja = model.joint_action(acts)  # (QJ,)
    split = model.split_joint_obs()  # (JO, n)
    # next joint node for every (q, jo)
    nxt_ind = nxt[np.arange(n_agents)[None, None, :], nodes[:, None, :], split[None, :, :]]
    q_next = np.ravel_multi_index(tuple(np.moveaxis(nxt_ind, -1, 0)), (n_nodes,) * n_agents)
    # rows index (s, q) as s * QJ + q; one block of (S, S', JO) entries per joint node
    per_node = s_count * s_count * split.shape[0]
    if per_node * qj > MAX_ENTRIES:
        raise ValidationError(
            f"exact evaluation would build {per_node * qj} transition entries (limit "
            f"{MAX_ENTRIES}): use Monte Carlo (--score mc)"
        )
    r = model.R[:, ja]  # (S, QJ)
    rows, cols, vals = [], [], []
    for q in range(qj):
        w = model.T[:, ja[q], :, None] * model.O[ja[q]][None, :, :]  # (S, S', JO)
        s_i, s2_i, jo_i = np.nonzero(w)
        rows.append(s_i * qj + q)
        cols.append(s2_i * qj + q_next[q, jo_i])
        vals.append(w[s_i, s2_i, jo_i])
    n = s_count * qj
    p = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(n, n))
    return r.reshape(-1), p, qj


def exact_value(
    model: TabularModel,
    controller: Controller | tuple[np.ndarray, np.ndarray, np.ndarray],
    discount: float | None = None,
    horizon: int | None = None,
) -> float:
    """Expected discounted return from b0 (infinite horizon unless ``horizon`` is given)."""
    if isinstance(controller, Controller):
        action, nxt, start = controller.action, controller.next, controller.start
    else:
        action, nxt, start = controller
    gamma = model.discount if discount is None else float(discount)
    r, p, qj = _chain(model, np.asarray(action), np.asarray(nxt))
    if horizon is None:
        if gamma >= 1.0:
            raise ValidationError(
                "the infinite-horizon value needs a discount below 1; give a horizon instead"
            )
        v = spla.spsolve((sp.identity(p.shape[0], format="csc") - gamma * p).tocsc(), r)
    else:
        v = np.zeros_like(r)
        for _ in range(int(horizon)):
            v = r + gamma * (p @ v)
    n_nodes = action.shape[1]
    q0 = int(np.ravel_multi_index(tuple(np.asarray(start)), (n_nodes,) * action.shape[0]))
    return float(model.b0 @ v.reshape(model.n_states, qj)[:, q0])


def exact_scorer(model: TabularModel, discount: float | None = None, horizon: int | None = None):
    """A G-DICE scorer: the exact value of every sample of a batch."""

    def score(batch: SampleBatch, iteration: int) -> np.ndarray:
        return np.array([exact_value(model, batch.take(i), discount, horizon)
                         for i in range(len(batch))])

    return score
