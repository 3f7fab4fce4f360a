"""G-DICE: graph-based direct cross-entropy optimisation of controllers.

Omidshafiei, Agha-mohammadi, Amato, Liu, How, Vian: "Graph-based cross entropy
method for solving multi-robot decentralized POMDPs", ICRA 2016; used by the
paper's Section III to compute each stratagem and by Section IV for fusion.

Per iteration (DESIGN.md §4):

1. ``ask``: sample ``n_samples`` joint controllers; agent k's i-th sample pairs
   with the other agents' i-th (one distribution per agent: decentralised).
2. The caller scores them (Monte Carlo mean return, or an exact value).
3. ``tell``: sort descending; keep the best ``n_elites`` whose value is at least
   the running threshold (the worst kept elite of the last update: the
   level-set rule); if none survive, skip the update; otherwise set
   ``p <- (1 - alpha) p + alpha * elite_frequency`` for every table entry and
   move the threshold up. Optionally mix every row with ``entropy_floor`` of
   the uniform distribution over its allowed entries (entropy injection).
   With ``update="read"`` (not in the paper) an elite counts in a row only if
   its scored episodes read that row (entered the node, for a macro-action row;
   looked up the next node after that observation, for a next-node row); where
   it did not, its entry was a draw from ``p`` that no episode tested, and it
   contributes ``p`` itself, the draw's expectation. The update then has the
   paper's expected value without the noise of untested draws, and a row no
   elite read keeps its distribution (see ``read_frequency``).
4. The best sample ever seen is kept; ``run`` re-scores it with fresh episodes
   at the end.
5. Collapse (not in the paper; ``restart`` turns it off): when the
   distribution's entropy, as a share of the uniform distribution's, falls
   below ``collapse_entropy`` and the best-ever value has not improved for
   ``stall_iterations`` iterations, G-DICE has stopped searching. It then
   restarts from a widened distribution around the best-ever controller:
   ``(1 - restart_width) * onehot(best) + restart_width * uniform`` for every
   row, with the level-set threshold reset, so the next iterations search the
   neighbourhood of the best-ever instead of resampling one controller.

``tell`` returns the next state and one row of metrics; the run loop
(``gdice_loop.run_gdice``) keeps the history (``GDiceState.history``, which the
checkpoint stores).

All optimiser state is one plain dataclass (``GDiceState``): arrays and numbers
that serialise to JSON / ``.npz`` without pickling. Randomness for sampling is
drawn from ``numpy.random.default_rng([seed, iteration, 0])``, so a resumed run
continues with exactly the numbers an uninterrupted one would have used.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np

from stratagem.controller import ControllerDistribution, SampleBatch, frequencies
from stratagem.errors import ConfigError, ValidationError
from stratagem.tables import PAIRWISE_BLOCK, divide_rows, mix_elites, rank_scores, update_tables

if TYPE_CHECKING:
    from stratagem.engine.simulate import Reads

Scorer = Callable[[SampleBatch, int], np.ndarray]  # (batch, iteration) -> (N,) values
# (elites' batch, their indices in the scored batch, iteration) -> what their episodes read
Reader = Callable[[SampleBatch, np.ndarray, int], "Reads"]
UPDATES = ("all", "read")  # GDiceConfig.update
MAX_TABLE_ENTRIES = 2**27  # largest distribution table init allocates (agents x nodes x ...)


@dataclass(frozen=True)
class GDiceConfig:
    """Settings of one G-DICE run (published ranges in DESIGN.md §4)."""

    n_nodes: int = 5  # controller nodes per agent
    iterations: int = 50  # G-DICE iterations
    n_samples: int = 50  # joint controllers sampled per iteration
    n_elites: int = 5  # best samples kept for the update
    alpha: float = 0.2  # learning rate of the distribution update, in (0, 1]
    n_episodes: int = 100  # simulations per sample (Monte Carlo scorer)
    final_episodes: int = 1000  # fresh simulations re-scoring the best controller
    seed: int = 0  # seeds sampling and simulation
    entropy_floor: float = 0.0  # mix this share of uniform into every row after an update
    crn: bool = False  # common random numbers: the same episode streams for every sample
    learn_start: bool = False  # learn the start node (fusion) instead of fixing node 0
    restart: bool = True  # on a collapse restart around the best-ever (off: the paper's G-DICE)
    collapse_entropy: float = 0.5  # a collapse: the entropy below this share of the uniform's
    stall_iterations: int = 10  # a collapse also needs no new best-ever for this many iterations
    restart_width: float = 1.0  # share of uniform mixed into the best-ever on a restart
    update: str = "all"  # all: every elite's entries count (the paper); read: only the rows its episodes read
    tied_iterations: int = 0  # first N iterations: blind samples (>= iterations: polish blind first)
    share_rows: float = 0.0  # --update read: K pseudo-elites pull each row to its node's pooled choice

    def validate(self) -> GDiceConfig:
        """Raise ``ConfigError`` naming the first field out of range."""
        positive = ("n_nodes", "iterations", "n_samples", "n_elites", "n_episodes", "final_episodes")
        for name in positive:
            value = getattr(self, name)
            if not _is_int(value) or value < 1:
                raise ConfigError(f"{name} must be a positive integer, got {value!r}")
        from stratagem.engine.simulate import MAX_SIMULATIONS

        for what, count in (("n_samples x n_episodes", self.n_samples * self.n_episodes),
                            ("final_episodes", self.final_episodes)):
            if count > MAX_SIMULATIONS:
                raise ConfigError(f"{what} = {count} simulations at once, more than "
                                  f"MAX_SIMULATIONS = {MAX_SIMULATIONS}; use fewer")
        if self.n_elites > self.n_samples:
            raise ConfigError(
                f"n_elites ({self.n_elites}) must not exceed n_samples ({self.n_samples})"
            )
        if not (_is_real(self.alpha) and 0.0 < self.alpha <= 1.0):
            raise ConfigError(f"alpha must lie in (0, 1], got {self.alpha!r}")
        if not _is_int(self.stall_iterations) or self.stall_iterations < 1:
            raise ConfigError(f"stall_iterations must be a positive integer, "
                              f"got {self.stall_iterations!r}")
        for name in ("collapse_entropy", "restart_width"):
            value = getattr(self, name)
            if not (_is_real(value) and 0.0 < value <= 1.0):
                raise ConfigError(f"{name} must lie in (0, 1], got {value!r}")
        if not (_is_real(self.entropy_floor) and 0.0 <= self.entropy_floor < 1.0):
            raise ConfigError(f"entropy_floor must lie in [0, 1), got {self.entropy_floor!r}")
        if not _is_int(self.seed) or self.seed < 0:
            raise ConfigError(f"seed must be a non-negative integer, got {self.seed!r}")
        if not _is_int(self.tied_iterations) or self.tied_iterations < 0:
            raise ConfigError(f"tied_iterations must be a non-negative integer, "
                              f"got {self.tied_iterations!r}")
        if not (_is_real(self.share_rows) and 0.0 <= self.share_rows < math.inf):
            raise ConfigError(f"share_rows must be a finite number >= 0, got {self.share_rows!r}")
        if self.share_rows > 0 and self.update != "read":
            raise ConfigError("share_rows needs update='read' (it weighs each row's own reads)")
        if self.update not in UPDATES:
            raise ConfigError(f"update must be one of {', '.join(map(repr, UPDATES))}, "
                              f"got {self.update!r}")
        for name in ("crn", "learn_start", "restart"):
            if not isinstance(getattr(self, name), bool | np.bool_):
                raise ConfigError(f"{name} must be true or false, got {getattr(self, name)!r}")
        return self

    def to_dict(self) -> dict:
        """Plain dict (for TOML / JSON)."""
        return asdict(self)


def _is_int(value) -> bool:
    """An integer that is not a boolean (``True`` is no count)."""
    return isinstance(value, int | np.integer) and not isinstance(value, bool | np.bool_)


def _is_real(value) -> bool:
    """A real number that is not a boolean (NaN is one; the range checks then refuse it)."""
    return isinstance(value, int | float | np.integer | np.floating) and not isinstance(
        value, bool | np.bool_)


@dataclass
class GDiceState:
    """Everything G-DICE knows between iterations."""

    dist: ControllerDistribution  # current sampling distribution
    iteration: int = 0  # iterations completed
    threshold: float = -math.inf  # level-set threshold: worst elite of the last update
    best_action: np.ndarray | None = None  # (agents, nodes) best sample seen
    best_next: np.ndarray | None = None  # (agents, nodes, obs)
    best_start: np.ndarray | None = None  # (agents,)
    best_value: float = -math.inf  # its training score
    history: list[dict] = field(default_factory=list)  # per-iteration metrics (the run loop's)
    last_improvement: int = 0  # iteration at which best_value last rose (or the last restart)
    restarts: int = 0  # collapse restarts so far


def check_table_size(config: GDiceConfig, n_agents: int, n_actions: int, n_obs: int) -> None:
    """Raise ``ConfigError`` if ``init`` would allocate a table above ``MAX_TABLE_ENTRIES``."""
    q = config.n_nodes
    entries = n_agents * q * max(n_actions, n_obs * q)  # the larger of p_action and p_next
    if entries > MAX_TABLE_ENTRIES:
        raise ConfigError(
            f"n_nodes = {q} needs {entries} entries per distribution table (p_next: "
            f"{n_agents} agents x {q} nodes x {n_obs} observations x {q} nodes), more than "
            f"MAX_TABLE_ENTRIES = {MAX_TABLE_ENTRIES} (stratagem.gdice); use fewer nodes")


def init(
    config: GDiceConfig,
    n_agents: int,
    n_actions: int,
    n_obs: int,
    action_mask: np.ndarray | None = None,
    obs_counts: np.ndarray | None = None,
    prior: ControllerDistribution | None = None,
) -> GDiceState:
    """A fresh state: uniform over allowed entries, or ``prior`` (fusion's prior)."""
    config.validate()
    if prior is None:
        check_table_size(config, n_agents, n_actions, n_obs)
        prior = ControllerDistribution.uniform(
            n_agents, config.n_nodes, n_actions, n_obs, action_mask, obs_counts,
            learn_start=config.learn_start,
        )
    return GDiceState(dist=prior.normalised())


def ask(state: GDiceState, config: GDiceConfig) -> SampleBatch:
    """The joint controllers to score in this iteration (deterministic given the seed)."""
    rng = np.random.default_rng([config.seed, state.iteration, 0])
    batch = state.dist.sample(config.n_samples, rng)
    if state.iteration < config.tied_iterations:
        batch = tie(batch, state.dist.mask_next)
    return batch


def real_observations(mask_next: np.ndarray) -> np.ndarray:
    """(agents, obs) whether an observation is real (padded ones only lead to node 0)."""
    return mask_next[:, 0].all(axis=-1)


def tie(batch: SampleBatch, mask_next: np.ndarray) -> SampleBatch:
    """``batch`` with every real observation's next node that of observation 0.

    The tied phase of ``tied_iterations``: each sampled controller ignores what it
    sees (its transitions are those of the blind controller it contains), and the
    distribution's rows, updated from tied elites, stay equal across observations.
    """
    nxt = batch.next.copy()
    real = real_observations(mask_next)
    for k in range(nxt.shape[1]):
        cols = np.flatnonzero(real[k])
        nxt[:, k][:, :, cols] = nxt[:, k, :, :1]
    return SampleBatch(batch.action, nxt, batch.start)


def _tied_reads(reads, mask_next: np.ndarray):
    """A node's tied row counts as read by an elite when any real observation's row was."""
    real = real_observations(mask_next)[None, :, None, :]  # (1, agents, 1, obs)
    any_read = (reads.reads * real).sum(axis=-1, keepdims=True)
    return replace(reads, reads=np.where(real, any_read, reads.reads))


def tell(
    state: GDiceState, config: GDiceConfig, batch: SampleBatch, values: np.ndarray,
    seconds: float = 0.0, reader: Reader | None = None,
) -> tuple[GDiceState, dict]:
    """Update the distribution from scored samples; returns the next state and its metrics.

    ``reader`` (needed with ``update="read"``, unused otherwise) says which rows the
    elites' scored episodes read (``training.mc_reader``).
    """
    if config.update == "read" and reader is None:
        raise ConfigError("update='read' needs a reader: the rows each elite's scored "
                          "episodes read (training.mc_reader)")
    values = np.asarray(values, dtype=np.float64)
    if values.shape != (len(batch),):
        raise ConfigError(f"expected {len(batch)} values, got shape {values.shape}")
    if len(values) == 0:
        raise ConfigError("no scored samples to update from (an empty batch)")
    finite, top, n_kept, elite_mean, sample_mean = _rank(values, state.threshold, config.n_elites)
    if not finite:
        raise ConfigError("scores must be finite (a scorer returned NaN or infinity)")
    elites = top[:n_kept]  # the best n_elites at or above the level-set threshold
    dist, threshold = state.dist, state.threshold
    if elites.size:
        if config.update == "read":
            sub = SampleBatch(*(t[elites] for t in (batch.action, batch.next, batch.start)))
            reads = _checked(reader(sub, elites, state.iteration), sub)
            if state.iteration < config.tied_iterations:
                reads = _tied_reads(reads, dist.mask_next)
            dist = _read_update(dist, sub, reads, config)
        else:
            dist = _update(dist, batch, elites, config)
        threshold = float(values[elites[-1]])
    best_i = int(top[0])
    new = replace(state, dist=dist, threshold=threshold, iteration=state.iteration + 1)
    if values[best_i] > state.best_value:
        new.best_action, new.best_next, new.best_start = (t.copy() for t in batch.take(best_i))
        new.best_value = float(values[best_i])
        new.last_improvement = new.iteration
    entropy = dist.entropy()
    top_entropy = _uniform_entropy(dist)
    share = 0.0 if top_entropy <= 0 else float(entropy / top_entropy)  # relative_entropy
    restarted = False
    if (config.restart and share < config.collapse_entropy
            and new.iteration - new.last_improvement >= config.stall_iterations):
        new = restart(new, config)
        restarted = True
    metrics = {
        "iteration": new.iteration,
        "best": float(values[best_i]),
        "best_ever": new.best_value,
        "elite_mean": elite_mean,
        "sample_mean": sample_mean,
        "threshold": threshold,
        "n_elites_kept": int(elites.size),
        "entropy": entropy,
        "entropy_share": share,
        "restarted": restarted,
        "seconds": float(seconds),
    }
    return new, metrics


def _rank(values: np.ndarray, threshold: float, n_elites: int):
    """(finite, top, n_kept, elite_mean, sample_mean) of ``tables.rank_scores``; numpy's
    form of the same numbers for more than ``PAIRWISE_BLOCK`` samples."""
    if len(values) <= PAIRWISE_BLOCK:
        finite, top, n_kept, elite_mean, sample_mean = rank_scores(
            np.ascontiguousarray(values), float(threshold), int(n_elites))
        return finite, top, n_kept, float(elite_mean), float(sample_mean)
    if not np.all(np.isfinite(values)):
        return False, np.empty(0, dtype=np.int64), 0, math.nan, math.nan
    top = np.argsort(-values, kind="stable")[:n_elites]  # best first
    n_kept = int(np.count_nonzero(values[top] >= threshold))  # a prefix: top is sorted
    return True, top, n_kept, float(values[top].mean()), float(values.mean())


def _uniform_like(dist: ControllerDistribution) -> ControllerDistribution:
    return ControllerDistribution(
        dist.mask_action.astype(float), dist.mask_next.astype(float),
        dist.mask_start.astype(float), dist.mask_action, dist.mask_next, dist.mask_start,
    ).normalised()


def relative_entropy(dist: ControllerDistribution) -> float:
    """``dist.entropy()`` as a share of the uniform distribution's over the same masks (0..1)."""
    top = _uniform_entropy(dist)
    return 0.0 if top <= 0 else float(dist.entropy() / top)


_UNIFORM_ENTROPY: dict[tuple, float] = {}  # masks -> entropy of the uniform distribution


def _uniform_entropy(dist: ControllerDistribution) -> float:
    """``_uniform_like(dist).entropy()``, remembered per masks (they rarely change in a run)."""
    key = tuple((m.shape, m.dtype.str, m.tobytes())
                for m in (dist.mask_action, dist.mask_next, dist.mask_start))
    top = _UNIFORM_ENTROPY.get(key)
    if top is None:
        if len(_UNIFORM_ENTROPY) >= 64:
            _UNIFORM_ENTROPY.clear()
        top = _UNIFORM_ENTROPY[key] = _uniform_like(dist).entropy()
    return top


def restart(state: GDiceState, config: GDiceConfig) -> GDiceState:
    """The collapse response: a widened distribution around the best-ever controller.

    Every row becomes ``(1 - restart_width) * onehot(best) + restart_width * uniform``
    over its allowed entries; the level-set threshold is reset (the samples of the
    widened distribution are worse than the collapsed elites, and must still count).
    """
    if state.best_action is None:
        return state
    d, w = state.dist, config.restart_width
    uni = _uniform_like(d)
    hot = ControllerDistribution(
        frequencies(state.best_action[None], d.p_action.shape[-1]),
        frequencies(state.best_next[None], d.n_nodes),
        frequencies(state.best_start[None], d.n_nodes),
        d.mask_action, d.mask_next, d.mask_start,
    )
    # masked entries of the best (padding, frozen rows) carry no weight after normalising
    widened = ControllerDistribution(
        (1 - w) * np.where(d.mask_action, hot.p_action, 0.0) + w * uni.p_action,
        (1 - w) * np.where(d.mask_next, hot.p_next, 0.0) + w * uni.p_next,
        (1 - w) * np.where(d.mask_start, hot.p_start, 0.0) + w * uni.p_start,
        d.mask_action, d.mask_next, d.mask_start,
    ).normalised()
    return replace(state, dist=widened, threshold=-math.inf, last_improvement=state.iteration,
                   restarts=state.restarts + 1)


def _update(dist: ControllerDistribution, batch: SampleBatch, elites: np.ndarray,
            config: GDiceConfig) -> ControllerDistribution:
    """``p <- (1 - alpha) p + alpha * elite_frequency`` (and the entropy floor), normalised.

    The numbers of the numpy form (``frequencies``, the mix, ``normalised``), computed
    by ``stratagem.tables`` in one compiled pass per table: numpy spent more on call
    overhead than on these small tables.
    """
    a = config.alpha
    keep = 1 - a
    elites = np.ascontiguousarray(elites, dtype=np.int64)
    tables = (dist.p_action, dist.p_next, dist.p_start)
    if config.entropy_floor == 0 and all(p.shape[-1] <= PAIRWISE_BLOCK for p in tables):
        # one compiled call for the three tables (numpy's row sums, written out)
        c = np.ascontiguousarray
        pa, pn, ps, ok = update_tables(
            c(batch.action, dtype=np.int64), c(batch.next, dtype=np.int64),
            c(batch.start, dtype=np.int64), elites, *(c(p, dtype=np.float64) for p in tables),
            c(dist.mask_action), c(dist.mask_next), c(dist.mask_start), keep, a)
        if not ok:
            raise ValidationError("a distribution row has no allowed entry (all masked out)")
        return ControllerDistribution(pa, pn, ps, dist.mask_action, dist.mask_next,
                                      dist.mask_start)
    mixed = []
    for tables, p, m in ((batch.action, dist.p_action, dist.mask_action),
                         (batch.next, dist.p_next, dist.mask_next),
                         (batch.start, dist.p_start, dist.mask_start)):
        rows = np.ascontiguousarray(tables, dtype=np.int64).reshape(len(batch), -1)
        flat = mix_elites(rows, elites, np.ascontiguousarray(p, dtype=np.float64).reshape(
            -1, p.shape[-1]), np.ascontiguousarray(m).reshape(-1, m.shape[-1]), keep, a)
        mixed.append(flat.reshape(p.shape))
    if config.entropy_floor > 0:
        return _floored(mixed, dist, config.entropy_floor)
    out = []
    for p in mixed:  # normalised(): the masked entries are zero already
        flat = p.reshape(-1, p.shape[-1])
        q, ok = divide_rows(flat, flat.sum(axis=-1, keepdims=True))
        if not ok:
            raise ValidationError("a distribution row has no allowed entry (all masked out)")
        out.append(q.reshape(p.shape))
    return ControllerDistribution(*out, dist.mask_action, dist.mask_next, dist.mask_start)


def read_frequency(p: np.ndarray, choices: np.ndarray, read: np.ndarray) -> np.ndarray:
    """The elites' frequency of each entry, an elite counting only in the rows it read.

    p: (*rows, size) the distribution; choices: (E, *rows) the elites' entries; read:
    (E, *rows) whether each elite's episodes read the row. Where an elite did not, it
    adds ``p``'s row (the expectation of its untested draw) instead of its one-hot entry,
    so a row no elite read comes out as ``p`` itself.
    """
    onehot = np.zeros((*choices.shape, p.shape[-1]))
    np.put_along_axis(onehot, choices[..., None], 1.0, axis=-1)
    return np.where(read[..., None], onehot, p[None]).mean(axis=0)


def shared_read_frequency(p: np.ndarray, choices: np.ndarray, read: np.ndarray,
                          real: np.ndarray, kappa: float) -> np.ndarray:
    """``read_frequency`` of the next-node table with evidence shared across observations.

    p: (agents, nodes, obs, nodes); choices, read: (E, agents, nodes, obs); real:
    (agents, obs) the real observations. A row read by n of the E elites, c of its
    entries' counts, is estimated as ``r = (c + kappa * m) / (n + kappa)``, where ``m``
    is its node's pooled choice (the elites' next nodes over all real observations they
    read at that node); the row's target is ``w r + (1 - w) p`` with
    ``w = (n + kappa) / (E + kappa)``. So a row with little evidence of its own leans
    toward what the node does after any observation (in capture the flag, rows that
    differ only in noisy bits), the more so the fewer reads it has, and with
    ``kappa = 0`` this is ``read_frequency`` exactly. A node no elite read keeps ``p``;
    padded observations keep ``read_frequency``.
    """
    e = choices.shape[0]
    plain = read_frequency(p, choices, read)
    if kappa <= 0 or e == 0:
        return plain
    onehot = np.zeros((*choices.shape, p.shape[-1]))
    np.put_along_axis(onehot, choices[..., None], 1.0, axis=-1)
    counted = read[..., None] & real[None, :, None, :, None]
    c = (onehot * counted).sum(axis=0)  # (agents, nodes, obs, size)
    n = counted[..., 0].sum(axis=0).astype(np.float64)  # (agents, nodes, obs)
    pooled_c = c.sum(axis=2, keepdims=True)  # the node's choices over its real rows
    pooled_n = n.sum(axis=2, keepdims=True)[..., None]
    m = np.where(pooled_n > 0, pooled_c / np.maximum(pooled_n, 1.0), p)
    r = (c + kappa * m) / (n[..., None] + kappa)
    w = (n[..., None] + kappa) / (e + kappa)
    shared = w * r + (1.0 - w) * p
    use = real[:, None, :, None] & (pooled_n > 0)
    return np.where(use, shared, plain)


def _checked(reads, elites: SampleBatch):
    """``reads`` if its tables have the elites' shapes, else a ``ValidationError``."""
    for name, got, want in (("entries", np.shape(reads.entries), elites.action.shape),
                            ("reads", np.shape(reads.reads), elites.next.shape)):
        if got != want:
            raise ValidationError(f"the reader returned {name} of shape {got} for "
                                  f"{len(elites)} elites, expected {want}")
    return reads


def _read_update(dist: ControllerDistribution, elites: SampleBatch, reads,
                 config: GDiceConfig) -> ControllerDistribution:
    """``update="read"``: ``p <- (1 - alpha) p + alpha * read_frequency`` (and the floor).

    An action row is read when the node is entered, a next-node row when it is looked
    up; the start row is read by every episode.
    """
    a = config.alpha
    mixed = ((1 - a) * dist.p_action + a * read_frequency(dist.p_action, elites.action,
                                                          reads.entries > 0),
             (1 - a) * dist.p_next + a * shared_read_frequency(
                 dist.p_next, elites.next, reads.reads > 0, real_observations(dist.mask_next),
                 config.share_rows),
             (1 - a) * dist.p_start + a * frequencies(elites.start, dist.p_start.shape[-1]))
    if config.entropy_floor > 0:
        return _floored(mixed, dist, config.entropy_floor)
    return ControllerDistribution(*mixed, dist.mask_action, dist.mask_next,
                                  dist.mask_start).normalised()


def _floored(mixed, dist: ControllerDistribution, e: float) -> ControllerDistribution:
    """The three updated tables with ``e`` of the uniform distribution mixed in, normalised."""
    uni = _uniform_like(dist)
    return ControllerDistribution(
        (1 - e) * mixed[0] + e * uni.p_action, (1 - e) * mixed[1] + e * uni.p_next,
        (1 - e) * mixed[2] + e * uni.p_start,
        dist.mask_action, dist.mask_next, dist.mask_start,
    ).normalised()


def best_batch(state: GDiceState) -> SampleBatch:
    """The best controller seen so far, as a batch of one."""
    if state.best_action is None:
        raise ConfigError("no iteration has been run yet: there is no best controller")
    return SampleBatch(state.best_action[None], state.best_next[None], state.best_start[None])
