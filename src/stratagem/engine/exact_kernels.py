"""The numba kernels of the batched exact scorer (``stratagem.engine.exact.exact_values``).

``_check_and_group`` checks a batch's tables and groups its repeated controllers in
one compiled pass; ``_batch_values`` values every distinct controller, in parallel
over chunks of samples: ``_reach`` finds the joint nodes reachable from the start
through observations that can occur (``_grow_reach`` enlarges its buffers),
``_flat_chain`` copies the reached chain into flat per-node tables, and the value
is a dense LU solve (``_dense_solve``) where the chain is small, else sweeps of
``_sweep_flat`` (two and four states as vectors, ``engine.simd``). The module
docstring of ``stratagem.engine.exact`` gives the equations and the measured speed.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numba import njit, prange

from stratagem.engine.simd import node_step2, node_step4
from stratagem.numba_cache import drop_stale

# the kernels below compile engine.simd's steps in, and numba keys a cached function on its
# own file only: the engine's numba cache goes when any engine source changed
drop_stale(Path(__file__).parent)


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
    made numba keep reference counts in the loop: 13x slower.)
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

    The samples run in ``n_chunks`` chunks (``exact._CHUNKS_PER_THREAD`` per thread), each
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
