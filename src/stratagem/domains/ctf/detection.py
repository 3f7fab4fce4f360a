"""Does a team detect a tactic switch? Measured against a placebo (DESIGN.md §8).

A robot that happens to be in the matching stratagem when the opponents switch,
or that wanders into it at its usual rate, would look as if it detected the switch.
So detection is counted only where it could show:

* a **switch** is a change of the opponents' team tactic (the one most of them
  play, as the informed reference team reads it: ``measure``) at a step where some
  opponent's own individual tactic changed (E1 -> E2 keeps R1 on DL: nothing
  changed on the field), at a step t before the game ends; its **target** is the
  stratagem that answers the new team tactic (``match[s']``);
* a **pair** is (robot, switch) where the robot is *not* in the target when the
  switch comes (the node it plays during step t);
* its **delay** is the primitive steps from the switch until the robot plays a
  node of the target (1 if it enters at the decisions of step t itself); it is
  *never* if the game ends first;
* the **share** is the fraction of pairs whose delay is at most ``window`` steps
  (default 10);
* the **placebo** applies the switch times and targets of another episode (the
  next one, cyclically: episodes are independent draws) to this episode's robots,
  with the same rules. A team that does not react to what it sees enters the
  target at the same rate after a placebo as after a real switch.

``detection_minus_placebo`` is the difference of the two shares with a paired
standard error: episodes are the unit, each contributing its real and its placebo
pairs (a ratio estimator's delta-method linearisation, so the s.e. accounts for the
pairs of one episode not being independent). A placebo made from the same episode
(``placebo_shift=0``) gives exactly 0.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numba import njit

from stratagem.errors import ValidationError

DEFAULT_WINDOW = 10  # steps within which entering the target counts as detecting the switch
Z95 = 1.959964


@njit(cache=True)
def _delays(owners, lengths, ev_step, ev_to, ev_own, match, src):
    """Per (episode, event of episode src[e], robot): -2 no pair, -1 never, else the delay."""
    n_e, _, n_a = owners.shape
    n_v = ev_step.shape[1]
    out = np.full((n_e, n_v, n_a), -2, dtype=np.int64)
    for e in range(n_e):
        f = src[e]
        length = lengths[e]
        for v in range(n_v):
            t = ev_step[f, v]
            if t < 1 or t >= length or not ev_own[f, v]:  # no switch, or one at or after
                continue  # this episode's end
            target = match[ev_to[f, v]]
            for k in range(n_a):
                if owners[e, t - 1, k] == target:  # already there: not a pair
                    continue
                d = -1
                for u in range(t, length):
                    if owners[e, u, k] == target:
                        d = u - t + 1
                        break
                out[e, v, k] = d
    return out


@dataclass(frozen=True)
class Detection:
    """Detection of real switches against a placebo (see the module docstring)."""

    window: int  # steps
    share: float  # real pairs entering the target within ``window`` steps
    placebo_share: float  # the same for the placebo pairs
    difference: float  # share - placebo_share
    se: float  # its paired standard error (episodes the unit)
    interval: tuple[float, float]  # 95% normal interval of the difference
    pairs: int  # real (robot, switch) pairs counted
    placebo_pairs: int
    median_delay: float | None  # over the real pairs that enter before the end
    mean_delay: float | None
    never_fraction: float | None  # real pairs whose robot never enters before the end
    placebo_never_fraction: float | None

    def as_dict(self) -> dict:
        return {f: getattr(self, f) for f in self.__dataclass_fields__}


def pair_delays(measured, placebo_shift: int = 0) -> np.ndarray:
    """``(E, MAX_EVENTS, agents)`` delays of the pairs (-2 no pair, -1 never), real switches
    (``placebo_shift=0``) or those of the episode ``placebo_shift`` further on."""
    owners = measured.owners
    n = measured.lengths.size
    if owners.shape[0] != n:
        raise ValidationError("detection needs the robots' stratagems at every step: measure "
                              "with trace=True")
    if measured.match is None:
        raise ValidationError("detection needs the measurement's match table")
    src = (np.arange(n, dtype=np.int64) + int(placebo_shift)) % n
    return _delays(owners, measured.lengths, measured.team_switch_step,
                   measured.team_switch_to, measured.team_switch_own,
                   np.asarray(measured.match, dtype=np.int64), src)


def detection(measured, window: int = DEFAULT_WINDOW, placebo_shift: int = 1) -> Detection:
    """Real-switch detection minus its placebo (``measure(..., trace=True)``'s result)."""
    if isinstance(window, bool) or not isinstance(window, int | np.integer) or window < 1:
        raise ValidationError(f"window must be a positive number of steps, got {window!r}")
    real = pair_delays(measured, 0)
    fake = pair_delays(measured, placebo_shift)
    n_r, h_r = (real >= -1).sum(axis=(1, 2)), ((real >= 1) & (real <= window)).sum(axis=(1, 2))
    n_p, h_p = (fake >= -1).sum(axis=(1, 2)), ((fake >= 1) & (fake <= window)).sum(axis=(1, 2))
    n_eps = n_r.size
    mr, mp = n_r.mean(), n_p.mean()
    share = float(h_r.sum() / n_r.sum()) if n_r.sum() else float("nan")
    placebo = float(h_p.sum() / n_p.sum()) if n_p.sum() else float("nan")
    diff = share - placebo
    if n_r.sum() and n_p.sum() and n_eps > 1:
        z = (h_r - share * n_r) / mr - (h_p - placebo * n_p) / mp
        se = float(z.std(ddof=1) / np.sqrt(n_eps))
    else:
        se = float("nan")
    entered = real[real >= 1]
    pairs = int(n_r.sum())
    return Detection(
        window=int(window), share=share, placebo_share=placebo, difference=float(diff), se=se,
        interval=(float(diff - Z95 * se), float(diff + Z95 * se)), pairs=pairs,
        placebo_pairs=int(n_p.sum()),
        median_delay=float(np.median(entered)) if entered.size else None,
        mean_delay=float(entered.mean()) if entered.size else None,
        never_fraction=float((real == -1).sum() / pairs) if pairs else None,
        placebo_never_fraction=float((fake == -1).sum() / n_p.sum()) if n_p.sum() else None)


def no_switch_control(fused, stratagems):
    """C(w) with its inter-controller transitions disabled after the start.

    Every edge of the fused controller that leads into another stratagem's node is
    replaced by the stratagem's own edge (where the stratagem itself goes), so each
    robot stays, to the end, in the stratagem its (learned) start node is in; edges
    inside a stratagem and the start node are fusion's own. ``fused`` holds the
    stratagems' nodes in blocks in stratagem order (as ``stratagem.fusion.fuse`` makes
    it)."""
    from stratagem.domains.ctf.measure import informed_tables

    if fused.node_owner is None:
        raise ValidationError("the no-switch control needs a fused controller (node_owner)")
    action, own_next, owner, _ = informed_tables(stratagems)
    if (owner.shape != fused.node_owner.shape or not np.array_equal(owner, fused.node_owner)
            or not np.array_equal(action, fused.action)):
        raise ValidationError("the fused controller's node blocks are not these stratagems' "
                              "(in stratagem order)")
    k = np.arange(fused.n_agents)[:, None, None]
    q = np.arange(fused.n_nodes)[None, :, None]
    cross = owner[k, fused.next] != owner[k, q]
    nxt = np.where(cross, own_next, fused.next).astype(np.int64)
    return replace(fused, next=nxt, node_owner=fused.node_owner.copy(),
                   meta={**fused.meta, "no_switch_control": True})
