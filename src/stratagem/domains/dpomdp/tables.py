"""The tables of the ``.dpomdp`` reader: selector assignment and the reward reduction."""

from __future__ import annotations

import numpy as np

R_CHUNK_ENTRIES = 2**22  # size of the R(s, a, s', o) slab rebuilt at a time for the reduction
ALL = slice(None)  # a '*' that covers a whole axis


def assign(table: np.ndarray, sels: list, value) -> None:
    """``table[sels] = value`` where each selector is an int, ``ALL`` or an index array."""
    for sel in sels:
        if isinstance(sel, np.ndarray):
            break
    else:
        table[tuple(sels)] = value
        return
    arrays = []
    for sel, dim in zip(sels, table.shape, strict=False):
        if isinstance(sel, np.ndarray):
            arrays.append(sel)
        elif isinstance(sel, slice):
            arrays.append(np.arange(dim))
        else:
            arrays.append(np.array([sel]))
    table[np.ix_(*arrays)] = value


def reduced_reward(T: np.ndarray, O: np.ndarray, R_base: np.ndarray, r_detailed: np.ndarray,
                   r_entries: list) -> np.ndarray:
    """R[s, a] = sum_{s', o} T[s, a, s'] O[a, s', o] R(s, a, s', o), where R needs s', o.

    The full table is rebuilt from the R entries in file order, one block of
    (joint actions, start states) at a time, so memory stays bounded. ``R_base`` (S, JA)
    holds R(s, a) where it ignores s' and o; ``r_detailed`` (JA,) marks the joint
    actions where it does not; ``r_entries`` are the (selectors, value) of every R line.
    """
    reward = R_base.copy()  # (S, JA)
    detailed = np.flatnonzero(r_detailed)  # joint actions where R depends on s', o
    if detailed.size == 0:
        return reward
    s, jo = T.shape[0], O.shape[2]
    n_acts = max(1, R_CHUNK_ENTRIES // (s * s * jo))
    n_rows = s if n_acts > 1 else max(1, min(s, R_CHUNK_ENTRIES // (s * jo)))
    rank = {int(a): i // n_acts for i, a in enumerate(detailed)}  # joint action -> block
    blocks: list[list] = [[] for _ in range(-(-detailed.size // n_acts))]
    for entry in r_entries:  # the entries of each block, in file order
        sel = entry[0][0]
        if sel is ALL:
            touched = range(len(blocks))
        elif isinstance(sel, np.ndarray):
            touched = sorted({rank[a] for a in sel.tolist() if a in rank})
        else:
            touched = (rank[sel],) if sel in rank else ()
        for b in touched:
            blocks[b].append(entry)
    for b, entries in enumerate(blocks):
        acts = detailed[b * n_acts : (b + 1) * n_acts]
        for lo in range(0, s, n_rows):
            hi = min(s, lo + n_rows)
            slab = np.zeros((acts.size, hi - lo, s, jo))  # (acts, rows, S', JO)
            for sels, value in entries:
                a_local = _local_acts(sels[0], acts)
                rows = None if a_local is None else _local_rows(sels[1], lo, hi)
                if rows is not None:
                    assign(slab, [a_local, rows, *sels[2:]], value)
            t_block = T[lo:hi][:, acts, :].transpose(1, 0, 2)  # (acts, rows, S')
            expected = np.einsum("ais,aso,aiso->ai", t_block, O[acts], slab)
            flat = slab.reshape(acts.size, hi - lo, -1)
            const = flat.min(axis=2) == flat.max(axis=2)
            reward[lo:hi, acts] = np.where(const, flat[:, :, 0], expected).T
    return reward


def _local_acts(sel, acts: np.ndarray):
    """A joint-action selector as positions in the sorted block ``acts``, or None if it misses."""
    if sel is ALL:
        return ALL
    pos = np.searchsorted(acts, sel)
    if isinstance(sel, np.ndarray):
        hit = acts[np.minimum(pos, acts.size - 1)] == sel
        return pos[hit] if hit.any() else None
    return int(pos) if pos < acts.size and acts[pos] == sel else None


def _local_rows(sel, lo: int, hi: int):
    """A state selector restricted to rows lo..hi-1 of a slab, or None if it misses them."""
    if sel is ALL:
        return ALL
    if isinstance(sel, np.ndarray):
        inside = sel[(sel >= lo) & (sel < hi)] - lo
        return inside if inside.size else None
    return sel - lo if lo <= sel < hi else None
