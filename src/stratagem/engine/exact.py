"""Exact value of a deterministic joint controller on a tabular Dec-POMDP.

The pair (state s, joint node q) is a Markov chain under a deterministic joint
FSC. Its value solves the linear system (Bernstein, Amato et al. 2009, eq. 1)

    V(s, q) = R(s, a(q)) + gamma * sum_{s', o} T(s' | s, a(q)) O(o | a(q), s') V(s', next(q, o))

over all S x Q^n pairs; the controller's value is sum_s b0(s) V(s, q0). With a
finite ``horizon`` the same operator is applied ``horizon`` times instead (the
exact expectation of what the simulator estimates, any discount including 1).
This is the independent check of the simulator, and a noise-free G-DICE scorer.

``exact_value`` (scipy, one controller) is the reference. ``exact_values`` and
``exact_scorer`` compute the same numbers for a whole batch in one numba call,
in parallel over the samples: per joint node q and end state s' the sum over
joint observations is taken first, ``U(q, s') = sum_o O(o | a(q), s') V(s',
next(q, o))``, then ``V(s, q) = R(s, a(q)) + gamma sum_s' T(s' | s, a(q)) U(q, s')``,
which costs Q^n S (JO + S) per step of the horizon instead of Q^n S^2 JO, and
only over the joint nodes reachable from the start node through observations
that can occur. The infinite-horizon value is a dense LU solve of
``(I - gamma P) V = R`` where the chain is small, and value iteration to a proven
1e-12 relative bound otherwise. A controller drawn several times in one batch is
valued once.

Speed: each thread works through chunks of samples with buffers reused
from sample to sample; a sample's reached chain is copied into flat per-node
tables (``_flat_chain``) and swept with two and four states as vectors of states
(``_sweep_flat``, ``engine.simd``); range checks and the grouping of repeated
controllers are one compiled pass (``_check_and_group``); those kernels are
``stratagem.engine.exact_kernels``. Measured with 1 thread,
CPU time, 50 random 3-node controllers x 100 steps: Dec-Tiger 645 -> 375 -> 142 us,
recycling 1140 -> 600 -> 184 us per batch (the last step: the chain search without
reference counting in its loop, and the vector sweep), the same values to the bit.

Limits: ``MAX_PAIRS`` (state, joint node) pairs and ``MAX_JOINT_NEXT`` (joint
node, joint observation) entries per controller, any number of agents within
them; past them ``check_exact_size`` says so.
"""

from __future__ import annotations

import math

import numba
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from stratagem.controller import Controller, SampleBatch
from stratagem.engine.domain import TabularModel
from stratagem.engine.exact_kernels import _batch_values, _check_and_group
from stratagem.errors import ValidationError

MAX_PAIRS = 2_000_000  # state x joint-node pairs beyond which we refuse (memory)
MAX_ENTRIES = 50_000_000  # (s, q, s', o) transition entries beyond which we refuse
MAX_JOINT_NEXT = 2**24  # (joint node, joint observation) entries of one sample's batched table
DENSE_MAX = 1024  # largest (state, joint node) chain the batched scorer solves by dense LU
VI_TOL = 1e-12  # relative error bound at which infinite-horizon value iteration stops
VI_MAX_SWEEPS = 10_000_000  # value-iteration sweeps beyond which the batched scorer gives up
_CHUNKS_PER_THREAD = 4  # sample chunks per numba thread of the batched scorer (balance)
DEDUP_MIN = 8  # batches of at least this many samples are valued once per distinct controller
# Batches of at most this many (distinct) controllers run on one thread: waking a second one
# costs more than it gains there (3-node controllers x 100 steps, 1 / 2 threads:
# 1 sample 11.3 / 13.1 us, 2 samples 13.2 / 13.6 us, 4 samples 20.0 / 18.4 us)
SERIAL_MAX_SAMPLES = 2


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




# --- the batched scorer (numba, parallel over samples) --------------------------------


def check_exact_size(model: TabularModel, n_nodes: int, horizon: int | None = None) -> None:
    """Raise ``ValidationError`` unless the batched exact scorer can take ``n_nodes`` per agent."""
    n = model.n_agents
    qj = n_nodes**n
    jo = math.prod(model.n_obs)
    pairs = model.n_states * qj
    if pairs > MAX_PAIRS:
        raise ValidationError(
            f"exact evaluation of {n_nodes}-node controllers for {n} agents on {model.name} "
            f"needs {pairs} (state, joint node) pairs ({model.n_states} states x "
            f"{n_nodes}^{n} joint nodes); the limit is MAX_PAIRS = {MAX_PAIRS}: use Monte "
            f"Carlo (--score mc) or fewer nodes")
    if qj * jo > MAX_JOINT_NEXT:
        raise ValidationError(
            f"exact evaluation of {n_nodes}-node controllers for {n} agents on {model.name} "
            f"needs a next-joint-node table of {qj * jo} entries ({n_nodes}^{n} joint nodes x "
            f"{jo} joint observations); the limit is MAX_JOINT_NEXT = {MAX_JOINT_NEXT}: use "
            f"Monte Carlo (--score mc) or fewer nodes")


class _Tables:
    """The model's arrays in the layout the batched kernel reads."""

    def __init__(self, model: TabularModel):
        self.T = np.ascontiguousarray(model.T, dtype=np.float64)  # (S, JA, S)
        self.Ot = np.ascontiguousarray(np.transpose(model.O, (0, 2, 1)), dtype=np.float64)  # (JA, JO, S)
        self.R = np.ascontiguousarray(model.R, dtype=np.float64)  # (S, JA)
        self.b0 = np.ascontiguousarray(model.b0, dtype=np.float64)  # (S,)
        self.Ot_nz = np.ascontiguousarray(self.Ot.max(axis=2) > 0)  # (JA, JO) can o occur
        self.split = np.ascontiguousarray(model.split_joint_obs(), dtype=np.int64)  # (JO, n)
        n = model.n_agents
        mult = np.ones(n, dtype=np.int64)
        for k in range(n - 2, -1, -1):
            mult[k] = mult[k + 1] * model.n_actions[k + 1]
        self.mult = mult  # (n,) joint action = sum_k action_k * mult[k]
        self.n_actions = np.asarray(model.n_actions, dtype=np.int64)  # (n,)
        self.sizes_checked: set = set()  # (n_nodes, horizon) that passed check_exact_size


def exact_values(model: TabularModel, batch: SampleBatch, discount: float | None = None,
                 horizon: int | None = None, tables: _Tables | None = None) -> np.ndarray:
    """(N,) exact values of every joint controller of ``batch``, in one parallel numba call.

    The same numbers as ``exact_value`` of each sample (to rounding, ~1e-12 relative).
    """
    gamma = model.discount if discount is None else float(discount)
    if horizon is None and gamma >= 1.0:
        raise ValidationError(
            "the infinite-horizon value needs a discount below 1; give a horizon instead")
    if horizon is not None and int(horizon) < 0:
        raise ValidationError(f"horizon must be at least 0, got {horizon}")
    action = np.ascontiguousarray(batch.action, dtype=np.int64)
    nxt = np.ascontiguousarray(batch.next, dtype=np.int64)
    start = np.ascontiguousarray(batch.start, dtype=np.int64)
    if action.ndim != 3 or action.shape[1] != model.n_agents:
        raise ValidationError(f"batch has tables of shape {action.shape}; expected "
                              f"(samples, {model.n_agents} agents, nodes)")
    n_nodes = action.shape[2]
    if nxt.shape[:3] != action.shape or start.shape != action.shape[:2]:
        raise ValidationError("controller tables disagree in shape (action, next, start)")
    if nxt.shape[3] < max(model.n_obs):
        raise ValidationError(f"controllers handle {nxt.shape[3]} observations, {model.name} "
                              f"has up to {max(model.n_obs)}")
    t = tables or _Tables(model)
    if (n_nodes, horizon) not in t.sizes_checked:
        check_exact_size(model, n_nodes, horizon)
        t.sizes_checked.add((n_nodes, horizon))
    # range checks and grouping of repeated controllers in one compiled pass (numpy's
    # reductions and np.unique cost more than the values of a small batch): G-DICE draws
    # the same controller many times once its distribution narrows, and each distinct
    # one is valued once (the kernel's numbers per controller are the same)
    bad, first, inverse, n_first = _check_and_group(action, nxt, start, t.n_actions,
                                                    len(action) >= DEDUP_MIN)
    if bad == 1:
        raise ValidationError(f"controller actions outside the agents' ranges {model.n_actions}")
    if bad == 2:
        raise ValidationError(f"controller node indices outside [0, {n_nodes})")
    if n_first < len(action):
        action, nxt, start = action[first], nxt[first], start[first]
    else:
        inverse = None
    if horizon is None:
        dense_max = _dense_limit(model, n_nodes, gamma)
        sweeps = VI_MAX_SWEEPS
    else:
        dense_max = 0
        sweeps = int(horizon)
    threads = numba.get_num_threads()
    args = (t.T, t.Ot, t.Ot_nz, t.R, t.b0, t.split, t.mult, action, nxt, start, gamma, sweeps,
            horizon is None, dense_max, VI_TOL, _CHUNKS_PER_THREAD * threads)
    if len(action) <= SERIAL_MAX_SAMPLES and threads > 1:
        numba.set_num_threads(1)  # this thread's launches only; restored below
        try:
            values, converged = _batch_values(*args)
        finally:
            numba.set_num_threads(threads)
    else:
        values, converged = _batch_values(*args)
    # (a finite horizon runs its sweeps and is done: only value iteration can fall short)
    if horizon is None and not converged.all():  # a discount within ~1e-6 of 1
        raise ValidationError(
            f"the infinite-horizon value iteration did not converge in {VI_MAX_SWEEPS} sweeps "
            f"(discount {gamma}); give a horizon instead")
    return values if inverse is None else values[inverse]


def _dense_limit(model: TabularModel, n_nodes: int, gamma: float) -> int:
    """Chains of up to this many (state, reached joint node) pairs are solved by dense LU.

    LU costs n^3 / 3; value iteration to ``VI_TOL`` about log(VI_TOL (1 - gamma)) /
    log(gamma) sweeps of n (JO + S) each, so LU wins while n^2 stays below about
    3 sweeps (JO + S); never past ``DENSE_MAX`` (its n^2 matrix is per thread).
    """
    if gamma <= 0.0:
        return 0
    sweeps = math.log(VI_TOL * (1.0 - gamma)) / math.log(gamma)
    n = math.sqrt(3.0 * sweeps * (math.prod(model.n_obs) + model.n_states))
    return int(min(DENSE_MAX, n))


def exact_scorer(model: TabularModel, discount: float | None = None, horizon: int | None = None):
    """A G-DICE scorer: the exact value of every sample of a batch (one numba call)."""
    tables = _Tables(model)

    def score(batch: SampleBatch, iteration: int) -> np.ndarray:
        return exact_values(model, batch, discount, horizon, tables)

    return score
