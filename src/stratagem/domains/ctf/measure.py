"""Measurements that need the opponents' hidden state: the informed reference team,
switch timing and detection delays (DESIGN.md §7 "what makes the domain fit", §8).

The engine's ``simulate`` sees only what our robots see. The numbers here need what they
do not: the opponents' current team tactic. The engine's rollout template has a variant
for that, ``regime_episodes``, compiled for domains that expose their opponents' regimes
(capture the flag's ``sim.opponent_regime`` and ``sim.opponent_behaviour``); it runs the
same random streams (``stream_key(seed, iteration, 0, e)``, common random numbers), so an
episode here is the same episode as in ``simulate(..., crn=True)``: for a plain
controller its returns equal the engine's exactly (a test checks it). This module builds
its tables and reads its results.

**Informed reference team.** It holds the nodes of all r stratagems (as a fused
controller does, blocks in stratagem order) and always knows every opponent's
current team tactic. The *matching* team tactic is the one most opponents play
now (a mixed team: the plurality; a tie goes to the tactic an opponent switched to
most recently, then to the lowest index); the matching stratagem is C_s for E_s
(``match[s]``, default s). At each of its decision points (its macro-action
ended, as for any controller) robot k follows its stratagem's own edge if it is in
the matching stratagem, else it *enters the matching stratagem's start node* (its
own start node in that stratagem). At the start it is in the start node of the
stratagem matching the opponents' starting tactic. It is a reference, not a
controller: no finite-state controller over our observations can read the
opponents' tactic. (What it does on a change is an *answer table*, by default the
start node, ``start_answers`` below; ``stratagem.domains.ctf.answers`` learns better ones.)

**Switch timing.** Per episode: its length, the step of the first opponent switch
(an opponent's team tactic changes *and with it its own tactic*: E1 -> E2 keeps R1 on
DL, which changes nothing on the field and is not counted; -1: none) and the number of
switches; and the changes of the opponents' team tactic (the plurality, as the
informed team reads it), with the tactic after each and whether some opponent's own
tactic changed with it (a *team switch*) (``stratagem.domains.ctf.detection`` measures
detection on these against a placebo).

**Detection delay** (every pair, robots already there counted as 0; the placebo
measure of ``detection`` counts only the others). After opponent j switches from E_s
to E_s' at step t, per robot: 0 if the node it plays during step t is already in C_s'
(``owner[k, node] == match[s']``); else the steps until it plays one (1: it enters one
at its decision after step t itself, as ``detection`` counts); -1 (censored) if the
game ends first (a decision after the last step comes too late) or opponent j switches
again first. At most ``MAX_EVENTS`` switches per episode are followed.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from stratagem.controller import Controller
from stratagem.domains.base import Domain
from stratagem.engine.kernel import kernels_for
from stratagem.errors import ValidationError

MAX_EVENTS = 48  # switches followed per episode for detection delays
STAY = -1  # an answer table's entry: follow the own stratagem's edge


@dataclass
class Measured:
    """Per-episode results of ``measure``."""

    returns: np.ndarray  # (E,) discounted return
    lengths: np.ndarray  # (E,) primitive steps
    first_switch: np.ndarray  # (E,) step of the first opponent switch, -1: none
    n_switches: np.ndarray  # (E,) opponent switches
    delays: np.ndarray  # (E, MAX_EVENTS, agents): 0 already in C_s', else steps until it
    # plays a C_s' node (1: entered at its decision after the switch's step); -1 censored,
    # -2 no event
    switch_from: np.ndarray  # (E, MAX_EVENTS) team tactic before each followed switch (-1 none)
    switch_to: np.ndarray  # (E, MAX_EVENTS) team tactic after it
    start_tactic: np.ndarray  # (E,) the opponents' team tactic at the start (the plurality)
    switch_step: np.ndarray  # (E, MAX_EVENTS) step of each followed switch (-1 none)
    team_switch_step: np.ndarray  # (E, MAX_EVENTS) steps where the opponents' team tactic
    # (the plurality, as the informed team reads it) changed, -1 none
    team_switch_to: np.ndarray  # (E, MAX_EVENTS) the team tactic after each (-1 none)
    team_switch_own: np.ndarray  # (E, MAX_EVENTS) bool: some opponent's own tactic changed
    # with it (a team switch, as detection counts them)
    owners: np.ndarray  # (E, H + 1, agents) int8 stratagem of each robot's node after the
    # decisions of step t (0: the start), -1 after the end; (1, H + 1, agents) unless traced
    index_changes: np.ndarray  # (E,) changes of an opponent's team index, own tactic or not
    match: np.ndarray | None = None  # (S,) the stratagem answering each team tactic

    def detected_delays(self) -> np.ndarray:
        """Every uncensored delay (one per followed switch and robot)."""
        d = self.delays
        return d[d >= 0]

    def censored_fraction(self) -> float:
        """Share of (switch, robot) pairs whose robot never got there in time."""
        d = self.delays
        n = int((d >= -1).sum())
        return float((d == -1).sum() / n) if n else float("nan")


def _check(domain: Domain) -> None:
    if domain.module != "stratagem.domains.ctf.sim":
        raise ValidationError(f"these measurements need a capture-the-flag domain, got "
                              f"{domain.name!r} ({domain.module})")


def measure(domain: Domain, controller: Controller, n_episodes: int, seed: int,
            iteration: int, match: Sequence[int] | None = None,
            trace: bool = False) -> Measured:
    """Run ``controller`` against ``domain``: returns, switch timing, detection delays.

    ``controller`` may be fused (its ``node_owner`` says which stratagem each node is
    in); all nodes of a plain controller count as stratagem 0. ``match[s]``: the
    stratagem answering team tactic s (default s). ``trace``: keep every robot's
    stratagem at every step (``Measured.owners``, for ``detection``)."""
    _check(domain)
    n_s = len(domain.info["team_tactics"])
    m = np.arange(n_s, dtype=np.int64) if match is None else np.asarray(match, dtype=np.int64)
    owner = (np.zeros(controller.action.shape, dtype=np.int64) if controller.node_owner is None
             else np.asarray(controller.node_owner, dtype=np.int64))
    entry = np.zeros((max(int(m.max()) + 1, 1), controller.n_agents), dtype=np.int64)
    answer = np.full((controller.n_agents, controller.n_nodes, entry.shape[0]), -1, dtype=np.int64)
    return _measure(domain, controller.action, controller.next, controller.start, owner, entry,
                    answer, m, False, n_episodes, seed, iteration, trace)


def informed_tables(stratagems: Sequence[Controller]):
    """The union of the stratagems' nodes: action, next (own edges), owner, entry nodes."""
    if not stratagems:
        raise ValidationError("the informed team needs at least one stratagem")
    ref = stratagems[0]
    for c in stratagems:
        if c.n_agents != ref.n_agents or c.next.shape[2] != ref.next.shape[2]:
            raise ValidationError("stratagems disagree in agents or observations")
    sizes = [c.n_nodes for c in stratagems]
    offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
    action = np.concatenate([c.action for c in stratagems], axis=1).astype(np.int64)
    nxt = np.concatenate([c.next + o for c, o in zip(stratagems, offsets, strict=True)],
                         axis=1).astype(np.int64)
    owner = np.concatenate([np.full((ref.n_agents, q), i, dtype=np.int64)
                            for i, q in enumerate(sizes)], axis=1)
    entry = np.stack([c.start + o for c, o in zip(stratagems, offsets, strict=True)]).astype(
        np.int64)
    return action, nxt, owner, entry


def _matches(domain: Domain, stratagems: Sequence[Controller],
             match: Sequence[int] | None) -> np.ndarray:
    """``match`` checked against the domain's team tactics (default: C_s answers E_s)."""
    n_s = len(domain.info["team_tactics"])
    m = np.arange(n_s, dtype=np.int64) if match is None else np.asarray(match, dtype=np.int64)
    if m.shape != (n_s,) or m.min() < 0 or m.max() >= len(stratagems):
        raise ValidationError(f"match must give a stratagem index in [0, {len(stratagems)}) "
                              f"for each of the {n_s} team tactics, got {m.tolist()}")
    return m


def measure_informed(domain: Domain, stratagems: Sequence[Controller], n_episodes: int,
                     seed: int, iteration: int, match: Sequence[int] | None = None,
                     answers: np.ndarray | None = None, trace: bool = False) -> Measured:
    """The informed reference team built from ``stratagems`` (see the module docstring).

    ``answers`` (``stratagem.domains.ctf.answers``): what a robot does when the matching
    stratagem changes; default: it enters the new stratagem's start node."""
    _check(domain)
    m = _matches(domain, stratagems, match)
    action, nxt, owner, entry = informed_tables(stratagems)
    table = (start_answers(stratagems) if answers is None
             else _checked(answers, owner, len(stratagems)))
    return _measure(domain, action, nxt, entry[0], owner, entry, table, m, True, n_episodes,
                    seed, iteration, trace)


# --- answer tables: what the informed team does when the matching stratagem changes ---


def stay_answers(stratagems: Sequence[Controller]) -> np.ndarray:
    """``(agents, nodes, r)`` all -1: the team never answers (told only the start)."""
    action, _, _, _ = informed_tables(stratagems)
    return np.full((*action.shape, len(stratagems)), STAY, dtype=np.int64)


def start_answers(stratagems: Sequence[Controller]) -> np.ndarray:
    """``(agents, nodes, r)``: every answer enters the new stratagem's start node.

    (Entries ``[k, q, t]`` with q a node of C_t are never read: they stay -1.)"""
    _, _, owner, entry = informed_tables(stratagems)
    table = stay_answers(stratagems)
    table[:, :, :] = entry.T[:, None, :]
    table[owner[:, :, None] == np.arange(len(stratagems))] = STAY
    return table


def check_answers(answers: np.ndarray, stratagems: Sequence[Controller]) -> np.ndarray:
    """The table as int64, or ``ValidationError`` naming the shape or the first bad entry.

    An entry must be -1 or a node of the target stratagem."""
    return _checked(answers, informed_tables(stratagems)[2], len(stratagems))


def _checked(answers: np.ndarray, owner: np.ndarray, r: int) -> np.ndarray:
    """``check_answers`` with the node owners already built."""
    a = np.asarray(answers)
    want = (*owner.shape, r)
    if a.shape != want:
        raise ValidationError(f"answers must have shape (agents, nodes, stratagems) = {want}, "
                              f"got {a.shape}")
    if not np.issubdtype(a.dtype, np.integer):
        raise ValidationError(f"answers must hold integers, got dtype {a.dtype}")
    a = a.astype(np.int64)
    for k, q, t in zip(*np.nonzero(a != STAY), strict=True):
        node = a[k, q, t]
        if not 0 <= node < owner.shape[1] or owner[k, node] != t:
            raise ValidationError(f"answers[{k}, {q}, {t}] = {node}: an answer toward stratagem "
                                  f"{t} must be -1 or one of its nodes")
    return a


def _measure(domain, action, nxt, start, owner, entry, answer, match, informed, n_episodes,
             seed, iteration, trace=False) -> Measured:
    if n_episodes < 1:
        raise ValidationError(f"n_episodes must be at least 1, got {n_episodes}")
    out = kernels_for(domain.module).regime_episodes(
               domain.params, np.ascontiguousarray(action, dtype=np.int64),
               np.ascontiguousarray(nxt, dtype=np.int64),
               np.ascontiguousarray(start, dtype=np.int64),
               np.ascontiguousarray(owner, dtype=np.int64),
               np.ascontiguousarray(entry, dtype=np.int64),
               np.ascontiguousarray(answer, dtype=np.int64),
               np.ascontiguousarray(match, dtype=np.int64), bool(informed), int(n_episodes),
               int(domain.horizon), float(domain.discount), int(seed), int(iteration),
               bool(trace), MAX_EVENTS)
    return Measured(*out, match=np.asarray(match, dtype=np.int64))
