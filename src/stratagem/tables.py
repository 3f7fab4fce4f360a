"""Compiled helpers for G-DICE's per-iteration table work.

``ask`` draws every table entry of ``n_samples`` controllers and ``tell`` counts
the elites' entries, mixes them into the distribution and renormalises its rows.
On the small tables of G-DICE (a few hundred entries) numpy spends its time on
the overhead of some sixty calls per iteration, more than the work; these
functions do the same arithmetic in one compiled pass each.

They reproduce the numpy expressions they replace operation for operation (the
same IEEE operations in the same order, no fused multiply-add: numba's default
``fastmath=False``), so a run gives the same numbers to the bit; the uniforms of
a draw still come from the same ``numpy.random.Generator`` calls, logarithms from
``np.log``. Sums follow numpy's pairwise order (``numpy_sum``) for runs of up to
128 entries; longer tables keep the numpy code (``gdice._update``,
``ControllerDistribution.entropy``). ``tests/test_tables.py`` holds each against
the numpy form it replaced.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, error_model="numpy")
def draw_rows(p, u):
    """Categorical draws from every row of ``p (R, C)`` for uniforms ``u (n, R)``: (n, R) int64.

    The numbers of ``controller._draw``'s numpy form: ``cdf = cumsum(p)``, ``x = u *
    cdf[-1]``, index = ``min(#{j: cdf[j] <= x}, C - 1)`` (every entry counted).
    """
    n_rows, n_cols = p.shape
    cdf = np.empty((n_rows, n_cols))
    for r in range(n_rows):
        acc = p[r, 0]
        cdf[r, 0] = acc
        for j in range(1, n_cols):
            acc = acc + p[r, j]
            cdf[r, j] = acc
    out = np.empty((u.shape[0], n_rows), dtype=np.int64)
    for i in range(u.shape[0]):
        for r in range(n_rows):
            x = u[i, r] * cdf[r, n_cols - 1]
            count = 0
            for j in range(n_cols):
                if cdf[r, j] <= x:
                    count += 1
            out[i, r] = min(count, n_cols - 1)
    return out


@njit(cache=True, error_model="numpy")
def mix_elites(tables, elites, p, mask, keep, alpha):
    """``where(mask, keep * p + alpha * freq, 0)`` for one table of a distribution.

    tables (N, R) int64: the samples' entries of the table's R rows; elites (E,) the
    elite samples; p, mask (R, C). ``freq[r, c]`` is the share of elites whose row r
    holds c, as ``controller.frequencies`` computes it (count / E: a mean of zeros
    and ones is exact in any order). ``keep`` is ``1 - alpha`` as the caller computed it.
    """
    n_rows, n_cols = p.shape
    counts = np.zeros((n_rows, n_cols))
    for e in range(elites.shape[0]):
        i = elites[e]
        for r in range(n_rows):
            counts[r, tables[i, r]] += 1.0
    n = elites.shape[0]
    out = np.empty((n_rows, n_cols))
    for r in range(n_rows):
        for c in range(n_cols):
            if mask[r, c]:
                out[r, c] = keep * p[r, c] + alpha * (counts[r, c] / n)
            else:
                out[r, c] = 0.0
    return out


@njit(cache=True, error_model="numpy")
def divide_rows(p, sums):
    """``p / sums`` (rows of p (R, C) by sums (R, 1)); ``ok`` false if a sum is ``<= 0``."""
    n_rows, n_cols = p.shape
    out = np.empty((n_rows, n_cols))
    ok = True
    for r in range(n_rows):
        s = sums[r, 0]
        if s <= 0:
            ok = False
        for c in range(n_cols):
            out[r, c] = p[r, c] / s
    return out, ok


@njit(cache=True, error_model="numpy")
def _rows(a):
    """A C-contiguous array as (rows, last axis)."""
    return a.reshape((a.size // a.shape[-1], a.shape[-1]))


@njit(cache=True, error_model="numpy")
def draw_tables(p_action, p_next, p_start, u_action, u_next, u_start):
    """``draw_rows`` for the three tables of a distribution in one call (``sample``).

    p_*: the C-contiguous tables; u_*: the Generator's uniforms, shaped (n, *rows, 1).
    Returns the (n, agents, nodes), (n, agents, nodes, obs), (n, agents) tables.
    """
    n = u_action.shape[0]
    action = draw_rows(_rows(p_action), u_action.reshape((n, u_action.size // n)))
    nxt = draw_rows(_rows(p_next), u_next.reshape((n, u_next.size // n)))
    start = draw_rows(_rows(p_start), u_start.reshape((n, u_start.size // n)))
    return (action.reshape(u_action.shape[:-1]), nxt.reshape(u_next.shape[:-1]),
            start.reshape(u_start.shape[:-1]))


PAIRWISE_BLOCK = 128  # numpy's pairwise sum splits runs longer than this (not done here)


@njit(cache=True, error_model="numpy")
def numpy_sum(a, lo, n):
    """``a[lo:lo + n].sum()`` as numpy adds a contiguous float64 run, for n <= 128.

    Below 8 entries one after another from 0.0; up to 128 in eight interleaved partial
    sums combined as ((0+1)+(2+3))+((4+5)+(6+7)), the rest added after (numpy's
    ``pairwise_sum``, whose longer runs split in two: callers keep to 128 entries;
    ``tests/test_tables`` checks the equality against the numpy installed).
    """
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[lo + i]
        return res
    r0 = a[lo]
    r1 = a[lo + 1]
    r2 = a[lo + 2]
    r3 = a[lo + 3]
    r4 = a[lo + 4]
    r5 = a[lo + 5]
    r6 = a[lo + 6]
    r7 = a[lo + 7]
    i = 8
    while i < n - (n % 8):
        r0 += a[lo + i]
        r1 += a[lo + i + 1]
        r2 += a[lo + i + 2]
        r3 += a[lo + i + 3]
        r4 += a[lo + i + 4]
        r5 += a[lo + i + 5]
        r6 += a[lo + i + 6]
        r7 += a[lo + i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


@njit(cache=True, error_model="numpy")
def _update_table(tables, elites, p, mask, keep, alpha):
    """``mix_elites`` then ``normalised`` of one table (rows of at most PAIRWISE_BLOCK).

    The row sums are numpy's (``numpy_sum``), the division ``divide_rows``.
    """
    mixed = mix_elites(tables, elites, p, mask, keep, alpha)
    n_rows, n_cols = mixed.shape
    flat = mixed.reshape(mixed.size)
    sums = np.empty((n_rows, 1))
    for r in range(n_rows):
        sums[r, 0] = numpy_sum(flat, r * n_cols, n_cols)
    return divide_rows(mixed, sums)


@njit(cache=True, error_model="numpy")
def update_tables(action, nxt, start, elites, p_action, p_next, p_start, m_action, m_next,
                  m_start, keep, alpha):
    """G-DICE's update of the three tables in one call (no entropy floor, rows <= 128).

    The numbers of ``mix_elites``, numpy's row sum and ``divide_rows`` for each table;
    returns the three normalised tables (in their shapes) and ``ok`` (every row sum > 0).
    """
    n = action.shape[0]
    a, ok_a = _update_table(action.reshape((n, action.size // max(n, 1))), elites,
                            _rows(p_action), _rows(m_action), keep, alpha)
    x, ok_x = _update_table(nxt.reshape((n, nxt.size // max(n, 1))), elites, _rows(p_next),
                            _rows(m_next), keep, alpha)
    s, ok_s = _update_table(start.reshape((n, start.size // max(n, 1))), elites,
                            _rows(p_start), _rows(m_start), keep, alpha)
    return (a.reshape(p_action.shape), x.reshape(p_next.shape), s.reshape(p_start.shape),
            ok_a and ok_x and ok_s)


@njit(cache=True, error_model="numpy")
def _table_entropy(p, log_p):
    """``float(-where(p > 0, p log p, 0).sum(-1).mean())`` of one table, given numpy's logs.

    ``log_p`` is ``np.log(np.where(p > 0, p, 1))`` (numpy's log: its values, not libm's);
    rows and row count at most ``PAIRWISE_BLOCK``.
    """
    flat = p.reshape(p.size)
    logs = log_p.reshape(log_p.size)
    n_cols = p.shape[-1]
    n_rows = p.size // n_cols
    terms = np.empty(p.size)
    for j in range(p.size):
        terms[j] = flat[j] * logs[j] if flat[j] > 0 else 0.0
    rows = np.empty(n_rows)
    for r in range(n_rows):
        rows[r] = -numpy_sum(terms, r * n_cols, n_cols)
    return numpy_sum(rows, 0, n_rows) / n_rows


@njit(cache=True, error_model="numpy")
def entropy(p_action, log_action, p_next, log_next):
    """``ControllerDistribution.entropy`` from the tables and numpy's logs of them."""
    return 0.5 * (_table_entropy(p_action, log_action) + _table_entropy(p_next, log_next))


@njit(cache=True, error_model="numpy")
def positive_or_one(p_action, p_next):
    """``where(p > 0, p, 1)`` of both tables, flat and one after the other (the logs'
    argument for ``entropy``: one ``np.log`` call for both tables)."""
    a = p_action.reshape(p_action.size)
    x = p_next.reshape(p_next.size)
    out = np.empty(a.size + x.size)
    for j in range(a.size):
        out[j] = a[j] if a[j] > 0 else 1.0
    for j in range(x.size):
        out[a.size + j] = x[j] if x[j] > 0 else 1.0
    return out


@njit(cache=True, error_model="numpy")
def rank_scores(values, threshold, n_elites):
    """``tell``'s bookkeeping of one iteration's scores (1-D float64, at most 128) in one call.

    Returns (finite, top, n_kept, elite_mean, sample_mean): ``finite`` false if a score
    is NaN or infinite (the rest is then empty); ``top`` the ``n_elites`` best samples,
    best first, ties in sample order (``np.argsort(-values, kind="stable")[:n_elites]``);
    ``n_kept`` how many of them score at least ``threshold`` (a prefix of ``top``: it is
    sorted); ``elite_mean``, ``sample_mean`` are ``values[top].mean()`` and
    ``values.mean()`` as numpy computes them (``numpy_sum``, then the division).
    """
    n = values.shape[0]
    for i in range(n):
        if not np.isfinite(values[i]):
            return False, np.empty(0, dtype=np.int64), 0, np.nan, np.nan
    order = np.argsort(-values, kind="mergesort")  # stable: the permutation numpy's is
    top = order[:n_elites].copy()
    n_kept = 0
    while n_kept < top.shape[0] and values[top[n_kept]] >= threshold:
        n_kept += 1
    top_values = values[top]
    elite_mean = numpy_sum(top_values, 0, top.shape[0]) / top.shape[0]
    return True, top, n_kept, elite_mean, numpy_sum(values, 0, n) / n
