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

Speed (issue 14): each thread works through chunks of samples with buffers reused
from sample to sample; a sample's reached chain is copied into flat per-node
tables (``_flat_chain``) and swept with two and four states as vectors of states
(``_sweep_flat``, ``engine.simd``); range checks and the grouping of repeated
controllers are one compiled pass (``_check_and_group``). Measured with 1 thread,
CPU time, 50 random 3-node controllers x 100 steps: Dec-Tiger 645 -> 375 -> 142 us,
recycling 1140 -> 600 -> 184 us per batch (the last step: the chain search without
reference counting in its loop, and the vector sweep), the same values to the bit.

Limits: ``MAX_PAIRS`` (state, joint node) pairs and ``MAX_JOINT_NEXT`` (joint
node, joint observation) entries per controller, any number of agents within
them; past them ``check_exact_size`` says so.
"""

from __future__ import annotations

import math
from pathlib import Path

import numba
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numba import njit, prange

from stratagem.controller import Controller, SampleBatch
from stratagem.engine.domain import TabularModel
from stratagem.engine.simd import node_step2, node_step4
from stratagem.errors import ValidationError
from stratagem.numba_cache import drop_stale

# the kernels below compile engine.simd's steps in, and numba keys a cached function on its
# own file only: the engine's numba cache goes when any engine source changed
drop_stale(Path(__file__).parent)

MAX_PAIRS = 2_000_000  # state x joint-node pairs beyond which we refuse (memory)
MAX_ENTRIES = 50_000_000  # (s, q, s', o) transition entries beyond which we refuse
MAX_JOINT_NEXT = 2**24  # (joint node, joint observation) entries of one sample's batched table
DENSE_MAX = 1024  # largest (state, joint node) chain the batched scorer solves by dense LU
VI_TOL = 1e-12  # relative error bound at which infinite-horizon value iteration stops
VI_MAX_SWEEPS = 10_000_000  # value-iteration sweeps beyond which the batched scorer gives up
_CHUNKS_PER_THREAD = 4  # sample chunks per numba thread of the batched scorer (balance)
DEDUP_MIN = 8  # batches of at least this many samples are valued once per distinct controller
# Batches of at most this many (distinct) controllers run on one thread: waking a second one
# costs more than it gains there (issue 14, 3-node controllers x 100 steps, 1 / 2 threads:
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


def exact_values(
    model: TabularModel,
    batch: SampleBatch,
    discount: float | None = None,
    horizon: int | None = None,
    tables: _Tables | None = None,
) -> np.ndarray:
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
    if horizon is None and not converged.all():  # pragma: no cover - a discount within ~1e-6 of 1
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


@njit(cache=True)
def _check_and_group(action, nxt, start, n_actions, group):
    """Range checks of a batch's tables, and (if ``group``) its distinct controllers.

    Returns (bad, first, inverse, n_first): bad is 0, 1 (an action outside its agent's
    range) or 2 (a node index outside [0, nodes)); first[:n_first] are the samples that
    begin a group of equal controllers and inverse[i] the group of sample i (with
    ``group`` false, n_first = N and first, inverse are empty). Equal controllers are
    found by hashing their tables into an open-addressing table.
    """
    n = action.shape[0]
    q = action.shape[2]
    a2 = action.reshape(n, -1)
    x2 = nxt.reshape(n, -1)
    bad_action = False
    bad_node = False
    for i in range(n):
        for k in range(action.shape[1]):
            for j in range(q):
                v = action[i, k, j]
                if v < 0 or v >= n_actions[k]:
                    bad_action = True
        for j in range(x2.shape[1]):
            if x2[i, j] < 0 or x2[i, j] >= q:
                bad_node = True
        for k in range(start.shape[1]):
            if start[i, k] < 0 or start[i, k] >= q:
                bad_node = True
    empty = np.empty(0, dtype=np.int64)
    if bad_action:
        return 1, empty, empty, n
    if bad_node:
        return 2, empty, empty, n
    if not group:
        return 0, empty, empty, n
    size = 1
    while size < 2 * n:
        size *= 2
    slots = np.full(size, -1, dtype=np.int64)
    first = np.empty(n, dtype=np.int64)
    inverse = np.empty(n, dtype=np.int64)
    n_first = 0
    mask = np.uint64(size - 1)
    for i in range(n):
        h = np.uint64(1469598103934665603)
        for j in range(a2.shape[1]):
            h = (h ^ np.uint64(a2[i, j])) * np.uint64(1099511628211)
        for j in range(x2.shape[1]):
            h = (h ^ np.uint64(x2[i, j])) * np.uint64(1099511628211)
        for k in range(start.shape[1]):
            h = (h ^ np.uint64(start[i, k])) * np.uint64(1099511628211)
        slot = np.intp((h ^ (h >> np.uint64(29))) & mask)
        while True:
            g = slots[slot]
            if g < 0:
                slots[slot] = n_first
                first[n_first] = i
                inverse[i] = n_first
                n_first += 1
                break
            r = first[g]
            same = True
            for j in range(a2.shape[1]):
                if a2[i, j] != a2[r, j]:
                    same = False
                    break
            if same:
                for j in range(x2.shape[1]):
                    if x2[i, j] != x2[r, j]:
                        same = False
                        break
            if same:
                for k in range(start.shape[1]):
                    if start[i, k] != start[r, k]:
                        same = False
                        break
            if same:
                inverse[i] = g
                break
            slot = (slot + 1) & (size - 1)
    return 0, first[:n_first], inverse, n_first


@njit(cache=True)
def _reach(Ot_nz, split, mult, action, nxt, start, i, index, order, ja, ptr, obs, dest, node):
    """The joint nodes of sample i reachable from its start node, found breadth first.

    Fills ja[:m], the joint action of each reached node (the start node first), and
    the chain's edges in CSR form: edges of node r are ptr[r]..ptr[r+1]-1, each a joint
    observation ``obs[e]`` (one that can occur under ja[r]) and the reached index
    ``dest[e]`` of the next joint node. Unreached joint nodes never affect the value.

    The buffers are the caller's, reused from sample to sample (allocating them per
    sample cost a third of a Dec-Tiger value); ``index`` (qj,) must hold -1 everywhere
    and is left so. Returns (m, n_edges), or (-1, 0) if ``order`` (and ``ja``, ``ptr``)
    or (-2, 0) if ``obs`` (and ``dest``) is too small: the caller grows it
    (``_grow_reach``) and calls again. (Growing the buffers in here, inside the loop,
    made numba keep reference counts in the loop: 13x slower, issue 14.)
    """
    n_agents = action.shape[1]
    n_nodes = action.shape[2]
    jo_count = split.shape[0]
    q0 = 0
    for k in range(n_agents):
        q0 = q0 * n_nodes + start[i, k]
    index[q0] = 0
    order[0] = q0
    m = 1
    n_edges = 0
    head = 0
    ptr[0] = 0
    full = 0
    while head < m and full == 0:
        q = order[head]
        rest = q
        for k in range(n_agents - 1, -1, -1):  # last agent fastest, as np.ravel_multi_index
            node[k] = rest % n_nodes
            rest //= n_nodes
        a = 0
        for k in range(n_agents):
            a += action[i, k, node[k]] * mult[k]
        ja[head] = a
        for o in range(jo_count):
            if not Ot_nz[a, o]:
                continue
            q2 = 0
            for k in range(n_agents):
                q2 = q2 * n_nodes + nxt[i, k, node[k], split[o, k]]
            if index[q2] < 0:
                if m == order.shape[0]:
                    full = -1
                    break
                index[q2] = m
                order[m] = q2
                m += 1
            if n_edges == obs.shape[0]:
                full = -2
                break
            obs[n_edges] = o
            dest[n_edges] = index[q2]
            n_edges += 1
        head += 1
        ptr[head] = n_edges
    for r in range(m):  # leave index as it came: -1 everywhere
        index[order[r]] = -1
    if full != 0:
        return full, 0
    return m, n_edges


@njit(cache=True)
def _grow_reach(full, qj, order, ja, ptr, obs, dest):
    """The buffers of ``_reach`` with the one it found too small (``full``) doubled."""
    if full == -1:  # the node queue (only past 2**20 joint nodes): at most qj
        size = min(qj, 2 * order.shape[0])
        order = np.empty(size, dtype=np.int64)
        ja = np.empty(size, dtype=np.int64)
        ptr = np.zeros(size + 1, dtype=np.int64)
    else:
        obs = np.empty(2 * obs.shape[0], dtype=np.int64)
        dest = np.empty(2 * dest.shape[0], dtype=np.int64)
    return order, ja, ptr, obs, dest


@njit(cache=True)
def _flat_chain(T, Ot, R, ja, ptr, obs, dest, m, n_edges, wo, dof, tr, rr):
    """The reached chain's numbers laid out for ``_sweep_flat``, in the given buffers
    (replaced by larger ones where too small): per edge e its observation weights
    ``wo[e S + s'] = Ot[a, obs[e], s']`` and the offset ``dof[e] = dest[e] S`` of its
    next node's values; per node r ``tr[(r S + s') S + s] = T[s, a, s']`` (the end state
    first: ``engine.simd`` reads it a row of start states at a time) and ``rr[r S + s] =
    R[s, a]``. The same numbers as the tables, only contiguous per node."""
    s_count = T.shape[0]
    if wo.shape[0] < n_edges * s_count:
        wo = np.empty(2 * n_edges * s_count)
        dof = np.empty(2 * n_edges, dtype=np.uintp)
    if rr.shape[0] < m * s_count:
        tr = np.empty(2 * m * s_count * s_count)
        rr = np.empty(2 * m * s_count)
    for r in range(m):
        a = ja[r]
        for e in range(ptr[r], ptr[r + 1]):
            dof[e] = dest[e] * s_count
            for s2 in range(s_count):
                wo[e * s_count + s2] = Ot[a, obs[e], s2]
        for s in range(s_count):
            rr[r * s_count + s] = R[s, a]
            for s2 in range(s_count):
                tr[(r * s_count + s2) * s_count + s] = T[s, a, s2]
    return wo, dof, tr, rr


@njit(cache=True, inline="always", error_model="numpy")
def _sweep_flat(s_count, m, ptr, wo, dof, tr, rr, v, src, dst, u, gamma):
    """v[dst:] = R + gamma P v[src:] over the reached chain of m nodes (flat, ``_flat_chain``).

    Per pair (r, s): ``u[s'] = sum_e wo[e, s'] v[dest[e], s']`` over r's edges in
    order, then ``R[s, a] + gamma sum_s' T[s, a, s'] u[s']``, each sum from 0.0 (the
    order of operations fixes the numbers to the bit: keep it). Two and four states
    run as vectors of states (``engine.simd``: the same operations per state); other
    counts loop.
    """
    if s_count == 2:
        for r in range(m):
            node_step2(v, src, dst, ptr[r], ptr[r + 1], wo, dof, tr, rr, r, gamma)
    elif s_count == 4:
        for r in range(m):
            node_step4(v, src, dst, ptr[r], ptr[r + 1], wo, dof, tr, rr, r, gamma)
    else:
        src = np.uintp(src)
        dst = np.uintp(dst)
        sc = np.uintp(s_count)
        for r in range(m):
            lo = ptr[r]
            hi = ptr[r + 1]
            for s2 in range(sc):
                acc = 0.0
                for e in range(lo, hi):
                    acc += wo[np.uintp(e) * sc + s2] * v[src + dof[e] + s2]
                u[s2] = acc
            rb = np.uintp(r) * sc
            for s in range(sc):
                acc = 0.0
                for s2 in range(sc):
                    acc += tr[(rb + s2) * sc + s] * u[s2]
                v[dst + rb + s] = rr[rb + s] + gamma * acc


@njit(cache=True)
def _dense_solve(T, Ot, R, ja, ptr, obs, dest, gamma):
    """V (m, S) from (I - gamma P) V = R by LU with partial pivoting."""
    m_count = ja.shape[0]
    s_count = T.shape[0]
    n = m_count * s_count
    m = np.zeros((n, n))
    b = np.empty(n)
    for r in range(m_count):
        a = ja[r]
        for s in range(s_count):
            row = r * s_count + s
            m[row, row] += 1.0
            b[row] = R[s, a]
            for s2 in range(s_count):
                t = T[s, a, s2]
                if t == 0.0:
                    continue
                for e in range(ptr[r], ptr[r + 1]):
                    w = t * Ot[a, obs[e], s2]
                    if w != 0.0:
                        m[row, dest[e] * s_count + s2] -= gamma * w
    for c in range(n):
        p = c
        best = abs(m[c, c])
        for r in range(c + 1, n):
            if abs(m[r, c]) > best:
                best = abs(m[r, c])
                p = r
        if p != c:
            for j in range(n):
                tmp = m[c, j]
                m[c, j] = m[p, j]
                m[p, j] = tmp
            tmp = b[c]
            b[c] = b[p]
            b[p] = tmp
        piv = m[c, c]
        for r in range(c + 1, n):
            f = m[r, c] / piv
            if f != 0.0:
                for j in range(c, n):
                    m[r, j] -= f * m[c, j]
                b[r] -= f * b[c]
    x = np.empty(n)
    for r in range(n - 1, -1, -1):
        acc = b[r]
        for j in range(r + 1, n):
            acc -= m[r, j] * x[j]
        x[r] = acc / m[r, r]
    return x.reshape((m_count, s_count))


@njit(parallel=True, cache=True, error_model="numpy")
def _batch_values(T, Ot, Ot_nz, R, b0, split, mult, action, nxt, start, gamma, sweeps, infinite,
                  dense_max, tol, n_chunks):
    """Exact value of each sample: ``sweeps`` steps of the horizon, or the infinite-horizon fixed
    point (dense LU up to ``dense_max`` pairs, else value iteration until
    gamma/(1-gamma) |dV| <= tol max(1, |V|), at most ``sweeps`` sweeps).

    The samples run in ``n_chunks`` chunks (``_CHUNKS_PER_THREAD`` per thread), each
    with its own buffers reused from sample to sample; every value is computed alone,
    so the numbers do not depend on the chunking or the thread count. (The chunk count
    is an argument: ``numba.get_num_threads()`` in here stops numba caching the kernel.)"""
    n_samples = action.shape[0]
    s_count = T.shape[0]
    n_agents = action.shape[1]
    qj = action.shape[2]**n_agents
    values = np.empty(n_samples)
    converged = np.ones(n_samples, dtype=np.bool_)
    n_chunks = max(1, min(n_samples, n_chunks))
    bound = gamma / (1.0 - gamma) if infinite else 0.0
    for c in prange(n_chunks):
        cap = min(qj, 1 << 20)
        index = np.full(qj, -1, dtype=np.int64)
        order = np.empty(cap, dtype=np.int64)
        ja = np.empty(cap, dtype=np.int64)
        ptr = np.zeros(cap + 1, dtype=np.int64)
        obs = np.empty(64, dtype=np.int64)
        dest = np.empty(64, dtype=np.int64)
        node = np.zeros(n_agents, dtype=np.int64)
        wo = np.empty(0)
        dof = np.empty(0, dtype=np.uintp)
        tr = np.empty(0)
        rr = np.empty(0)
        v = np.empty(0)
        u = np.empty(s_count)
        for i in range(c * n_samples // n_chunks, (c + 1) * n_samples // n_chunks):
            m, n_edges = _reach(Ot_nz, split, mult, action, nxt, start, i, index, order, ja, ptr,
                                obs, dest, node)
            while m < 0:
                order, ja, ptr, obs, dest = _grow_reach(m, qj, order, ja, ptr, obs, dest)
                m, n_edges = _reach(Ot_nz, split, mult, action, nxt, start, i, index, order, ja,
                                    ptr, obs, dest, node)
            if infinite and m * s_count <= dense_max:
                dense = _dense_solve(T, Ot, R, ja[:m], ptr[:m + 1], obs[:n_edges],
                                     dest[:n_edges], gamma)
                acc = 0.0
                for s in range(s_count):
                    acc += b0[s] * dense[0, s]
                values[i] = acc
                continue
            wo, dof, tr, rr = _flat_chain(T, Ot, R, ja, ptr, obs, dest, m, n_edges, wo, dof,
                                          tr, rr)
            n = m * s_count
            if v.shape[0] < 2 * n:
                v = np.empty(4 * n)
            v[:2 * n] = 0.0
            ok = not infinite
            src = 0
            for _ in range(sweeps):
                _sweep_flat(s_count, m, ptr, wo, dof, tr, rr, v, src, n - src, u, gamma)
                src = n - src
                if infinite:
                    delta = 0.0
                    size = 1.0
                    for j in range(n):
                        d = abs(v[src + j] - v[n - src + j])
                        if d > delta:
                            delta = d
                        if abs(v[src + j]) > size:
                            size = abs(v[src + j])
                    if bound * delta <= tol * size:
                        ok = True
                        break
            converged[i] = ok
            acc = 0.0
            for s in range(s_count):
                acc += b0[s] * v[src + s]
            values[i] = acc
    return values, converged
