"""Training a stratagem: ``train`` (G-DICE, the selection, the polish, the re-scoring).

``train`` is the usual entry point: G-DICE on a domain with the Monte Carlo
scorer (or any scorer), run by ``stratagem.gdice_loop.run_gdice`` (progress,
metrics, checkpoints, Ctrl-C; ``run_gdice``, ``Interrupted`` and
``load_checkpoint`` are importable from here too), then (unless ``polish=None``)
the chosen controller polished by local search over its table entries
(``stratagem.polish``: exact values on a tabular model, common random numbers and
a paired test otherwise), then the result re-scored on fresh episodes.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from stratagem import gdice
from stratagem import polish as polishing
from stratagem.checkpoint import CHECKPOINT_SECONDS
from stratagem.controller import Controller, ControllerDistribution, SampleBatch
from stratagem.engine import FINAL_ITERATION, simulate
from stratagem.engine.domain import Domain
from stratagem.engine.rng import FUSION_SEED_STRIDE, Stream
from stratagem.engine.simulate import Reads, count_reads
from stratagem.errors import ConfigError, StratagemError, ValidationError
from stratagem.gdice_loop import Interrupted, load_checkpoint, run_gdice  # noqa: F401 - Interrupted re-exported
from stratagem.search_space import embed  # noqa: F401 (training.embed, with train_sizes)


@dataclass
class TrainResult:
    """The outcome of ``train``."""

    controller: Controller  # the best joint controller found
    value: float  # its mean return over ``final_episodes`` fresh episodes
    stderr: float  # standard error of that mean
    state: gdice.GDiceState  # the final optimiser state
    seconds: float  # wall time of the optimisation (this process)
    polish: dict | None = None  # value_before / value_after / evaluations ... (None: not run)


def mc_scorer(domain: Domain, config: gdice.GDiceConfig, backend=None) -> gdice.Scorer:
    """Score a batch by its mean simulated return over ``config.n_episodes`` episodes."""

    def score(batch: SampleBatch, iteration: int) -> np.ndarray:
        return simulate(domain, batch, config.n_episodes, seed=config.seed, iteration=iteration,
                        crn=config.crn, backend=backend).mean

    return score


def mc_reader(domain: Domain, config: gdice.GDiceConfig) -> gdice.Reader:
    """The rows read by the elites' episodes of ``mc_scorer`` (G-DICE's ``update="read"``).

    The episodes are recounted (``engine.simulate.count_reads``, the same streams), which
    costs ``n_elites / n_samples`` of the scoring: the elites are known only after it.
    """
    return domains_reader([domain], [config.seed], max(1, config.n_episodes), config.crn)


def domains_reader(domains: list[Domain], seeds: list[int], n_episodes: int,
                   crn: bool) -> gdice.Reader:
    """The rows read by ``n_episodes`` episodes on each domain (its seed beside it), summed."""
    def read(elites: SampleBatch, indices: np.ndarray, iteration: int) -> Reads:
        if crn:  # every sample saw the same streams
            return _summed_reads(domains, seeds, elites, n_episodes, iteration, True)
        # elite j was sample indices[j] of the scored batch: its own streams
        each = [_summed_reads(domains, seeds, elites.slice(j, j + 1), n_episodes, iteration,
                              False, offset=int(i)) for j, i in enumerate(indices)]
        return Reads(np.concatenate([r.entries for r in each]),
                     np.concatenate([r.reads for r in each]))

    return read


def _summed_reads(domains: list[Domain], seeds: list[int], batch: SampleBatch, n_episodes: int,
                  iteration: int, crn: bool, offset: int = 0) -> Reads:
    """``count_reads`` of ``batch`` on every domain (with its seed), summed over the domains."""
    parts = [count_reads(d, batch, n_episodes, seed=seed, iteration=iteration, crn=crn,
                         offset=offset) for d, seed in zip(domains, seeds, strict=True)]
    return Reads(sum(r.entries for r in parts), sum(r.reads for r in parts))


SELECT_ITERATION = int(Stream.SELECT)  # stream that picks the returned controller among candidates


def _select(state: gdice.GDiceState, domains: list[Domain], config: gdice.GDiceConfig,
            backend, incumbent: SampleBatch | None = None) -> tuple[SampleBatch, str]:
    """The best-ever sample or the final distribution's mode, whichever scores higher.

    The best-ever sample's training score is the maximum of many noisy estimates,
    so it flatters a lucky controller (the winner's curse), the more so the
    longer the run. Both candidates are re-scored on ``final_episodes`` fresh
    episodes of a selection stream; the value reported is then measured on yet
    another stream, so the selection does not bias it.

    An ``incumbent`` (a smaller controller embedded, ``train(incumbent=...)``) is a
    third candidate, and then all are scored exactly where the domain's exact value
    fits (``_exact_polish_model``), else on common episodes of the selection stream:
    what was already found is not lost to noise.
    """
    best = gdice.best_batch(state)
    mode = state.dist.mode()
    if incumbent is not None:
        return _select_with(best, mode, incumbent, domains, config, backend)
    if all(np.array_equal(a, b) for a, b in zip(best.take(0), mode.take(0), strict=True)):
        return best, "best-sample"
    scores = []
    for cand in (best, mode):
        scores.append(np.mean([
            simulate(d, cand, config.final_episodes, seed=config.seed,
                     iteration=SELECT_ITERATION, backend=backend).mean[0]
            for d in domains]))
    return (best, "best-sample") if scores[0] >= scores[1] else (mode, "distribution-mode")


def _select_with(best, mode, incumbent, domains, config, backend) -> tuple[SampleBatch, str]:
    """``_select`` with an incumbent: exact scores where they fit, else paired ones."""
    cands = [(best, "best-sample"), (mode, "distribution-mode"), (incumbent, "incumbent")]
    model = _exact_polish_model(domains, incumbent.take(0))
    if model is not None:
        from stratagem.engine.exact import exact_values

        d = domains[0]
        scores = [float(exact_values(model, c, d.discount, d.horizon)[0]) for c, _ in cands]
    else:
        scores = [float(np.mean([
            simulate(d, c, config.final_episodes, seed=config.seed, iteration=SELECT_ITERATION,
                     crn=True, backend=backend).mean[0] for d in domains])) for c, _ in cands]
    best_i = int(np.argmax(scores))  # ties: the earlier candidate (G-DICE's own first)
    return cands[best_i]


def train(
    domain: Domain,
    config: gdice.GDiceConfig,
    *,
    scorer: gdice.Scorer | None = None,
    reader: gdice.Reader | None = None,
    prior: ControllerDistribution | None = None,
    run_dir: Path | None = None,
    resume: bool = False,
    checkpoint_every: int | None = None,
    checkpoint_seconds: float | None = CHECKPOINT_SECONDS,
    progress: bool = False,
    backend=None,
    label: str | None = None,
    final_domains: list[Domain] | None = None,
    polish: polishing.PolishConfig | None = polishing.DEFAULT,
    incumbent=None,
) -> TrainResult:
    """Optimise a joint controller for ``domain`` with G-DICE and re-score the best.

    ``scorer`` defaults to the Monte Carlo mean over ``config.n_episodes``
    episodes (and ``reader``, which ``update="read"`` needs, to its episodes'
    reads: ``mc_reader``); ``prior`` replaces the uniform start distribution (fusion).
    With ``resume`` the state is read from ``run_dir``'s checkpoint. The
    controller returned is the best sample seen or the final distribution's
    mode, whichever does better on fresh episodes (``_select``); its value is
    the mean over ``config.final_episodes`` further fresh episodes (a stream
    never used in training or selection), averaged over ``final_domains`` if given.
    Before that re-scoring, ``polish`` (``None``: off, the paper's G-DICE alone)
    improves the chosen controller one table entry at a time (``_polish``).
    ``incumbent`` (a controller of at most ``config.n_nodes`` nodes, e.g. the result of
    a smaller training: ``train_sizes``) is embedded (``embed``) and competes in the
    selection, scored exactly where the domain allows; the polish then starts from the
    winner, so with exact scoring the result is never below the incumbent.
    """
    config.validate()
    if incumbent is not None:
        incumbent = embed(incumbent, config.n_nodes)
        if (incumbent.action.shape[1] != domain.n_agents
                or incumbent.next.shape[3] != domain.n_obs):
            raise ConfigError(f"incumbent: {incumbent.action.shape[1]} agents and "
                              f"{incumbent.next.shape[3]} observations, the domain has "
                              f"{domain.n_agents} and {domain.n_obs}")
    if config.update == "read" and reader is None:
        if scorer is not None:
            raise ConfigError("update='read' with your own scorer needs its reader too: the "
                              "rows each elite's scored episodes read (train(reader=...))")
        reader = mc_reader(domain, config)
    if scorer is None:
        scorer = mc_scorer(domain, config, backend)
    if resume:
        if run_dir is None:
            raise StratagemError("resume needs a run directory")
        state = load_checkpoint(run_dir, domain, config)
    else:
        state = gdice.init(config, domain.n_agents, domain.n_actions, domain.n_obs,
                           domain.action_mask(), domain.obs_counts(), prior=prior)
    t0 = time.perf_counter()
    state = run_gdice(scorer, state, config, run_dir=run_dir, checkpoint_every=checkpoint_every,
                      checkpoint_seconds=checkpoint_seconds, progress=progress,
                      label=label or f"G-DICE {domain.name}", reader=reader)
    seconds = time.perf_counter() - t0
    domains = final_domains or [domain]
    if incumbent is not None:
        polishing.Space.of(state.dist).check(incumbent.take(0))
    best, chosen = _select(state, domains, config, backend, incumbent)
    polish_info = None
    if polish is not None:
        best, polish_info = _polish(best, state, domains, config, polish, backend)
    returns = np.concatenate([
        simulate(d, best, config.final_episodes, seed=config.seed, iteration=FINAL_ITERATION,
                 backend=backend).returns[0]
        for d in domains
    ])
    action, nxt, start = (t.copy() for t in best.take(0))
    controller = Controller(
        action, nxt, start,
        agent_names=domain.agent_names, action_names=domain.action_names,
        obs_names=domain.obs_names,
        meta={"domain": domain.name, "horizon": int(domain.horizon),
              "discount": float(domain.discount), "value_mc": float(returns.mean()),
              "stderr_mc": float(returns.std(ddof=1) / np.sqrt(returns.size)),
              "final_episodes": int(returns.size), "selected": chosen,
              "gdice": config.to_dict()},
    )
    if polish_info is not None:  # the controller file holds no timings: reruns match
        controller.meta["polish"] = {k: v for k, v in polish_info.items() if k != "seconds"}
    controller.meta.update(recipe_meta(domain))
    return TrainResult(controller, float(returns.mean()),
                       float(returns.std(ddof=1) / np.sqrt(returns.size)), state, seconds,
                       polish_info)


def train_sizes(domain: Domain, config: gdice.GDiceConfig, sizes, **kwargs) -> list[TrainResult]:
    """Train with each node count of ``sizes`` (increasing), each from the last one's result.

    Every training after the first gets the previous controller as its ``incumbent``,
    so (with exact scoring) more nodes never end below fewer. ``kwargs`` go to every
    ``train`` call (a ``run_dir`` is not shared: give none). Returns the results, smallest
    first; the last is the largest controller.
    """
    sizes = [int(n) for n in sizes]
    if not sizes or any(b <= a for a, b in zip(sizes, sizes[1:], strict=False)) or sizes[0] < 1:
        raise ConfigError(f"train_sizes needs increasing node counts >= 1, got {sizes}")
    if kwargs.get("run_dir") is not None or "incumbent" in kwargs:
        raise ConfigError("train_sizes runs several trainings: no run_dir or incumbent")
    results: list[TrainResult] = []
    for n in sizes:
        results.append(train(domain, replace(config, n_nodes=n),
                             incumbent=results[-1].controller if results else None, **kwargs))
    return results


def recipe_meta(domain: Domain) -> dict:
    """The controller ``meta`` fields that rebuild ``domain`` (``domain_spec``, ``domain_args``,
    ``domain_sha256``, as the command line stores them), for a domain of the registry other
    than capture the flag, whose controllers carry the whole game instead; else none."""
    from stratagem.domains.registry import CTF

    doc = getattr(domain, "recipe", None)
    if not doc or doc.get("name") == CTF:
        return {}
    out = {"domain_spec": doc["name"], "domain_args": dict(doc.get("args", {}))}
    return out | ({"domain_sha256": doc["sha256"]} if doc.get("sha256") else {})


def _polish(best: SampleBatch, state: gdice.GDiceState, domains: list[Domain],
            config: gdice.GDiceConfig, pconfig: polishing.PolishConfig,
            backend) -> tuple[SampleBatch, dict]:
    """Polish ``best`` within the entries G-DICE could sample; exactly where it can.

    One tabular domain whose exact evaluation fits (``engine.exact``) is scored
    exactly at the domain's discount and horizon; anything else by simulation on
    common random numbers with the paired test, summed over ``domains``. When G-DICE
    sampled only controllers that ignore what they see (``tied_iterations >=
    iterations``) the polish climbs among those first and then over every
    observation's row (``_climbs``).
    """
    t0 = time.perf_counter()
    pconfig = replace(pconfig, seed=config.seed)
    space = polishing.Space.of(state.dist)
    blind_first = config.tied_iterations >= config.iterations  # G-DICE sampled blind ones only
    start = tuple(t.copy() for t in best.take(0))
    model, how = _exact_polish_model(domains, start), "exact"
    if model is not None:
        from stratagem.engine.exact import exact_scorer

        scorer = exact_scorer(model, domains[0].discount, domains[0].horizon)
        cost = model.n_states**2 * model.O.shape[-1] * state.dist.n_nodes**model.n_agents
        cap = max(1, int(pconfig.max_work // cost))  # the work of one exact evaluation
        if pconfig.max_evaluations == 0 or pconfig.max_evaluations > cap:
            pconfig = replace(pconfig, max_evaluations=cap)
        result = _climbs(start, space, pconfig, blind_first, scorer=scorer)
    else:  # black box: episodes as G-DICE's, a budget of mc_share of its simulations
        how = "paired-mc"
        episodes = min(pconfig.episodes, config.n_episodes) if config.n_episodes > 1 else 2
        cap = max(1, int(pconfig.mc_share * config.iterations * config.n_samples
                         * config.n_episodes / episodes))
        pconfig = replace(pconfig, episodes=max(2, episodes),
                          confirm_episodes=min(pconfig.confirm_episodes,
                                               pconfig.confirm_ratio * max(2, episodes)),
                          max_evaluations=min(pconfig.max_evaluations or cap, cap))
        result = _climbs(start, space, pconfig, blind_first,
                         returns=crn_returns(domains, config.seed, backend),
                         reads=crn_reads(domains, config.seed),
                         features=_features(domains))
    info = {**result, "scored": how, "seconds": time.perf_counter() - t0,
            "config": pconfig.to_dict()}
    a, n, s = info.pop("tables")
    return SampleBatch(a[None], n[None], s[None]), info


def _features(domains: list[Domain]) -> np.ndarray | None:
    """The domains' common ``obs_features`` (None unless every domain has the same)."""
    feats = [getattr(d, "obs_features", None) for d in domains]
    if any(f is None for f in feats) or any(not np.array_equal(f, feats[0]) for f in feats):
        return None
    return feats[0]


def _climbs(start, space: polishing.Space, pconfig: polishing.PolishConfig, blind_first: bool,
            **scoring) -> dict:
    """The polish's result (``to_dict`` and ``tables``): one climb, or with ``blind_first``
    a blind one (``polish(blind=True)``) and then one over every observation's row from
    its result, each within ``pconfig``'s budget (so up to twice it in all), the second on
    fresh streams with restarts of its own; with racing the second tries, at every step,
    the moves a blind controller can make (macro-actions, node moves) before the single
    observation rows, so it goes on with the blind climb's kind of progress while that
    pays and opens the observations when it stops; with racing its random restarts start from blind
    controllers, as the blind twin's do (on a blind domain, every observation 0, the
    second climb is the first one's kind again). The totals (evaluations, steps, climbs;
    ``from_restart``: either climb's best came from a restart) are over both; each
    climb's own numbers are kept as ``blind_phase`` and ``second_phase``."""
    if not blind_first:
        r = polishing.polish(start, space, pconfig, **scoring)
        return {**r.to_dict(), "tables": r.tables}
    first = polishing.polish(start, space, pconfig, blind=True, **scoring)
    # the climb over every row keeps the blind climb's moves as its first stratum (node
    # moves: a node's next node after all observations), the single rows second
    opened = replace(pconfig, node_moves=True) if pconfig.race else pconfig
    second = polishing.polish(first.tables, space, opened, climb_key=1,
                              blind_restarts=pconfig.race,
                              first_stream=polishing.POLISH_ITERATION
                              + max(first.evaluations, first.streams),
                              **scoring)
    return {**second.to_dict(), "tables": second.tables, "value_before": first.value_before,
            "evaluations": first.evaluations + second.evaluations,
            "steps": first.steps + second.steps, "climbs": first.climbs + second.climbs,
            "from_restart": first.from_restart or second.from_restart,
            "blind_phase": first.to_dict(), "second_phase": second.to_dict()}


def _exact_polish_model(domains: list[Domain], start):
    """The tabular model of a single domain, if its exact evaluation fits (else None)."""
    from stratagem.domains.tabular import TabularModel
    from stratagem.engine.exact import exact_value

    if len(domains) != 1:
        return None
    d = domains[0]
    model = d.info.get("model") if isinstance(d.info, dict) else None
    if not isinstance(model, TabularModel):
        return None
    try:
        exact_value(model, start, d.discount, d.horizon)  # refuses what does not fit
    except ValidationError:
        return None
    return model


def crn_reads(domains: list[Domain], seed: int) -> polishing.ReadsOf:
    """The reads of ``crn_returns``' episodes (summed over the domains), for the polish."""
    seeds = [seed + FUSION_SEED_STRIDE * j for j in range(len(domains))]

    def reads(batch: SampleBatch, stream: int, n: int) -> Reads:
        return _summed_reads(domains, seeds, batch, n, stream, True)

    return reads


def crn_returns(domains: list[Domain], seed: int, backend=None) -> polishing.Returns:
    """Per-episode returns on common random numbers, for the black-box polish.

    With several domains the returns of each are concatenated (episode streams
    seeded per domain, as ``fusion.meta_scorer`` does).
    """
    from stratagem.engine.simulate import MAX_SIMULATIONS

    def returns(batch: SampleBatch, stream: int, n: int) -> np.ndarray:
        chunk = max(1, MAX_SIMULATIONS // n)
        parts = []
        for lo in range(0, len(batch), chunk):
            sub = batch.slice(lo, min(len(batch), lo + chunk))
            parts.append(np.concatenate([
                simulate(d, sub, n, seed=seed + FUSION_SEED_STRIDE * j, iteration=stream,
                         crn=True,
                         backend=backend).returns
                for j, d in enumerate(domains)], axis=1))
        return np.concatenate(parts, axis=0)

    return returns
