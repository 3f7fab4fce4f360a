"""Stratagem fusion (paper Section IV, Fig. 2; DESIGN.md §8).

Agent k's *unified controller* holds the nodes of all r of its stratagems
C_k^1..C_k^r (node blocks in stratagem order). Its outputs are frozen to the
stratagems' outputs (a one-hot mask), its intra-stratagem edges stay available,
and what is learned is where to go after each (node, macro-observation) across
the whole union, and the start node:

* ``mask_next[k, q, o, q']`` allows q's own stratagem edge and every node of the
  *other* stratagems (the inter-controller transitions whose weights are w);
* the prior puts ``1 - switch_prior`` on the own edge and spreads
  ``switch_prior`` over the other stratagems' nodes, so fusion starts from the
  stratagems and learns when to switch;
* the start node is drawn from the stratagems' own start nodes (uniform prior).

The weights are optimised by G-DICE against a *meta black-box*: the mean over
the training switching weights u(1..m) of the simulated return (eq. 4).
``good-for-one`` C(w) is m = 1 with a known u; ``good-for-all`` C(w-hat) uses
u(1..m) drawn from pi(u).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from stratagem import gdice, limits
from stratagem.controller import Controller, ControllerDistribution, SampleBatch
from stratagem.engine import simulate
from stratagem.engine.domain import Domain
from stratagem.engine.rng import FUSION_SEED_STRIDE
from stratagem.errors import ValidationError
from stratagem.training import TrainResult, domains_reader, train

DEFAULT_SWITCH_PRIOR = 0.1  # prior mass on the inter-controller transitions (fuse, reproduce)


def _check_compatible(stratagems: Sequence[Controller]) -> None:
    if len(stratagems) < 1:
        raise ValidationError("fusion needs at least one stratagem")
    first = stratagems[0]
    for i, c in enumerate(stratagems[1:], start=1):
        if c.n_agents != first.n_agents:
            raise ValidationError(
                f"stratagem {i} has {c.n_agents} agents, stratagem 0 has {first.n_agents}"
            )
        if c.n_obs != first.n_obs:
            raise ValidationError(
                f"stratagem {i} handles {c.n_obs} observations, stratagem 0 handles {first.n_obs}"
            )


def fusion_prior(stratagems: Sequence[Controller], n_actions: int, obs_counts=None,
                 switch_prior: float = DEFAULT_SWITCH_PRIOR) -> tuple[ControllerDistribution, np.ndarray]:
    """The unified controllers' prior and ``node_owner (agents, nodes)``."""
    _check_compatible(stratagems)
    if not 0.0 <= switch_prior < 1.0:
        raise ValidationError(f"switch_prior must lie in [0, 1), got {switch_prior}")
    n_agents, n_obs = stratagems[0].n_agents, stratagems[0].n_obs
    sizes = [c.n_nodes for c in stratagems]
    offsets = np.concatenate([[0], np.cumsum(sizes)])
    total = int(offsets[-1])
    owner = np.concatenate([np.full(s, i) for i, s in enumerate(sizes)])
    p_action = np.zeros((n_agents, total, n_actions))
    mask_action = np.zeros_like(p_action, dtype=bool)
    p_next = np.zeros((n_agents, total, n_obs, total))
    mask_next = np.zeros_like(p_next, dtype=bool)
    p_start = np.zeros((n_agents, total))
    mask_start = np.zeros_like(p_start, dtype=bool)
    counts = np.full(n_agents, n_obs) if obs_counts is None else np.asarray(obs_counts)
    for s, c in enumerate(stratagems):
        lo = int(offsets[s])
        others = owner != s
        for k in range(n_agents):
            for q in range(c.n_nodes):
                u = lo + q
                p_action[k, u, c.action[k, q]] = 1.0
                mask_action[k, u, c.action[k, q]] = True
                for o in range(n_obs):
                    own = lo + int(c.next[k, q, o])
                    if o >= counts[k] or not others.any():
                        mask_next[k, u, o, own] = True  # padded observation: nothing to learn
                        p_next[k, u, o, own] = 1.0
                        continue
                    mask_next[k, u, o, own] = True
                    mask_next[k, u, o, others] = True
                    p_next[k, u, o, others] = switch_prior / others.sum()
                    p_next[k, u, o, own] = 1.0 - switch_prior
            start = lo + int(c.start[k])
            mask_start[k, start] = True
            p_start[k, start] = 1.0
    dist = ControllerDistribution(p_action, p_next, p_start, mask_action, mask_next, mask_start)
    return dist.normalised(), np.broadcast_to(owner, (n_agents, total)).copy()


def _streams(domains: Sequence[Domain], config: gdice.GDiceConfig) -> tuple[list[int], int]:
    """The seed of each training domain and the episodes each gets per sample (Eq. (4))."""
    seeds = [config.seed + FUSION_SEED_STRIDE * j for j in range(len(domains))]
    return seeds, max(1, config.n_episodes // len(domains))


def meta_scorer(domains: Sequence[Domain], config: gdice.GDiceConfig, backend=None):
    """Eq. (4): mean over the training switching weights of the simulated return.

    Each of the m domains (one per u(i)) gets ``max(1, n_episodes // m)`` episodes,
    so the cost per sample stays that of ``n_episodes`` simulations.
    """
    seeds, per = _streams(domains, config)

    def score(batch: SampleBatch, iteration: int) -> np.ndarray:
        total = np.zeros(len(batch))
        for d, seed in zip(domains, seeds, strict=True):
            total += simulate(d, batch, per, seed=seed, iteration=iteration, crn=config.crn,
                              backend=backend).mean
        return total / len(domains)

    return score


def meta_reader(domains: Sequence[Domain], config: gdice.GDiceConfig) -> gdice.Reader:
    """The rows read by ``meta_scorer``'s episodes (G-DICE's ``update="read"``)."""
    seeds, per = _streams(domains, config)
    return domains_reader(list(domains), seeds, per, config.crn)


def fuse(
    stratagems: Sequence[Controller],
    domains: Sequence[Domain],
    config: gdice.GDiceConfig,
    *,
    names: Sequence[str] | None = None,
    switch_prior: float = DEFAULT_SWITCH_PRIOR,
    run_dir=None,
    resume: bool = False,
    progress: bool = False,
    backend=None,
    label: str = "fusion",
) -> TrainResult:
    """Learn the inter-controller transitions of the unified controllers against ``domains``."""
    if not domains:
        raise ValidationError("fusion needs at least one training domain (switching weights)")
    limits.check("MAX_WEIGHTS", len(domains), "training opponents (switching weights):",
                 "each is simulated every iteration")
    ref = domains[0]
    for c in stratagems:
        if c.n_agents != ref.n_agents:
            raise ValidationError(
                f"a stratagem has {c.n_agents} agents but the domain has {ref.n_agents}"
            )
    prior, owner = fusion_prior(stratagems, ref.n_actions, ref.obs_counts(), switch_prior)
    fconfig = gdice.GDiceConfig(**{**config.to_dict(), "n_nodes": prior.n_nodes,
                                   "learn_start": True})
    reader = meta_reader(domains, fconfig) if fconfig.update == "read" else None
    result = train(ref, fconfig, scorer=meta_scorer(domains, fconfig, backend), reader=reader,
                   prior=prior,
                   run_dir=run_dir, resume=resume, progress=progress, backend=backend,
                   label=label, final_domains=list(domains), polish=None)
    c = result.controller
    c.node_owner = owner
    c.stratagem_names = tuple(names or (f"C{i + 1}" for i in range(len(stratagems))))
    c.meta["fusion"] = {"switch_prior": switch_prior, "n_training_weights": len(domains)}
    return result


def stratagem_of(controller: Controller, nodes: np.ndarray) -> np.ndarray:
    """Which stratagem each entry of ``nodes (T, agents)`` belongs to."""
    if controller.node_owner is None:
        raise ValidationError("this controller is not fused: it has no node_owner table")
    k = np.arange(controller.n_agents)[None, :]
    return controller.node_owner[k, nodes]
