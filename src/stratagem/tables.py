"""Compiled helpers for G-DICE's per-iteration table work (issue 14).

``ask`` draws every table entry of ``n_samples`` controllers and ``tell`` counts
the elites' entries, mixes them into the distribution and renormalises its rows.
On the small tables of G-DICE (a few hundred entries) numpy spends its time on
the overhead of some sixty calls per iteration, more than the work; these
functions do the same arithmetic in one compiled pass each.

They reproduce the numpy expressions they replace operation for operation (the
same IEEE operations in the same order, no fused multiply-add: numba's default
``fastmath=False``), so a run gives the same numbers to the bit; the uniforms of
a draw still come from the same ``numpy.random.Generator`` calls. Sums over the
rows of a table are left to numpy (``ndarray.sum``), whose pairwise order for
rows of eight or more entries is its own.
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
