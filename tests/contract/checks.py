"""The seven promises of the domain contract, one function each (``PROMISES``, in order).

Each takes a ``catalogue.Case`` and a scratch folder, and raises ``AssertionError``
(and nothing else) when its domain breaks the promise. ``test_contract.py`` runs
every one on every case; ``test_contract_can_fail.py`` runs them all on domains
broken on purpose and checks which fail.

1. ``same_seed_same_episodes``: a seed fixes the episodes; another seed changes them
   (where the domain is stochastic).
2. ``threads_and_workers_agree``: 1, 2 and N numba threads, or 1, 2 and 3 worker
   processes of a ``PythonPool`` for a Python domain, give the same numbers.
3. ``interrupted_run_resumes``: G-DICE stopped by Ctrl-C and resumed from its run
   directory ends exactly as the run never stopped.
4. ``executor_replays_episodes``: the on-robot executors, fed an episode's
   macro-observations, choose the engine's macro-actions and nodes, and the episode's
   rewards add up to the return ``simulate`` scored.
5. ``pettingzoo_api``: the PettingZoo adapter passes ``parallel_api_test``, and a
   controller driven through it scores the engine's episodes.
6. ``controller_file_round_trips``: a controller file gives back the same tables
   and the same simulated returns (deterministic and stochastic controllers).
7. ``returns_within_reward_range``: no episode's return leaves ``Domain.reward_range``
   (a domain that declares none, ``reward_range=None``, is an explicit skip).
"""

from __future__ import annotations

import json
import signal
from collections.abc import Callable
from pathlib import Path

import numba
import numpy as np
import pytest

from stratagem.checkpoint import load_state
from stratagem.controller import Controller, SampleBatch
from stratagem.controller_io import load_controller, save_controller
from stratagem.domains.python import PythonDomainError
from stratagem.domains.python_episode import RETURN_RANGE_RTOL
from stratagem.domains.python_pool import PythonPool
from stratagem.engine import simulate, simulate_stochastic, trace
from stratagem.executor import TeamExecutor
from stratagem.gdice import GDiceConfig
from stratagem.training import Interrupted, mc_scorer, train

SEED = 11  # the seed of every episode the checks compare
OTHER_SEED = 12  # a second seed, whose episodes must differ
SAMPLES = 4  # controllers of the batch runs (parallel loops split over samples)
BATCH_SEED = 5  # draws the batch's controllers after the fixed one
WORKERS = (1, 2, 3)  # PythonPool sizes compared (1: this process)
REPLAYED = 2  # episodes replayed by the executor and through the adapter
STOP_AFTER = 2  # G-DICE iterations done before the Ctrl-C
RESUME = dict(n_nodes=2, iterations=4, n_samples=6, n_elites=2, seed=3)  # the G-DICE run
REWARD_RANGE_SAMPLES = 8  # controllers whose returns are held to reward_range

_POOLS: dict[int, PythonPool] = {}  # worker count -> pool, shared by every Python case


def pool(workers: int) -> PythonPool:
    """A pool of ``workers`` processes, started once for every Python domain."""
    if workers not in _POOLS:
        _POOLS[workers] = PythonPool(workers)
    return _POOLS[workers]


def close_pools() -> None:
    """Stop the pools' worker processes."""
    while _POOLS:
        _POOLS.popitem()[1].close()


def batch_of(case, n: int) -> SampleBatch:
    """``n`` controllers: the case's fixed one, then ``n - 1`` drawn from its space."""
    one = case.controller.batch()
    if n == 1:
        return one
    drawn = case.space.sample(n - 1, np.random.default_rng(BATCH_SEED))
    return SampleBatch(*(np.concatenate([a, b]) for a, b in zip(
        (one.action, one.next, one.start), (drawn.action, drawn.next, drawn.start), strict=True)))


def _numbers(case, backend=None, seed: int = SEED, domain=None) -> dict[str, np.ndarray]:
    """Returns and lengths of a batch (with and without common random numbers) and of the
    stochastic policy, on ``domain`` (default: the case's)."""
    d, n = domain or case.domain, case.episodes
    batch = batch_of(case, SAMPLES)
    out = {}
    for label, res in (("batch", simulate(d, batch, n, seed=seed, backend=backend)),
                       ("crn", simulate(d, batch, n, seed=seed, crn=True, backend=backend)),
                       ("policy", simulate_stochastic(d, case.policy, n, seed=seed,
                                                      backend=backend))):
        out[f"{label} returns"], out[f"{label} lengths"] = res.returns, res.lengths
    return out


def _assert_same(a: dict[str, np.ndarray], b: dict[str, np.ndarray], what: str) -> None:
    for key in a:
        assert np.array_equal(a[key], b[key]), f"{what}: {key} differ:\n{a[key]}\n{b[key]}"


def _trace_rows(t) -> tuple:
    return (t.snapshots, t.actions, t.nodes, t.started, t.done, t.obs, t.rewards)


# --- 1. seeds ------------------------------------------------------------------------


def same_seed_same_episodes(case, tmp: Path) -> None:
    """The same seed twice, and on the domain built again: the same returns, lengths and
    traces; another seed: other episodes of some deterministic controller, where the domain
    is stochastic."""
    first = _numbers(case)
    _assert_same(first, _numbers(case), "the same seed twice")
    _assert_same(first, _numbers(case, domain=case.build()), "the domain built again")
    traced = _traces(case, SEED)
    assert _same_traces(traced, _traces(case, SEED)), "the same seed twice: traces differ"
    if not case.seed_matters:
        return
    # deterministic controllers only: a stochastic policy's own draws follow the seed too
    other = _numbers(case, seed=OTHER_SEED)
    same = all(np.array_equal(first[k], other[k]) for k in first if not k.startswith("policy"))
    assert not (same and _same_traces(traced, _traces(case, OTHER_SEED))), (
        f"seeds {SEED} and {OTHER_SEED} give the same episodes of {SAMPLES} deterministic "
        f"controllers (returns {first['batch returns'].tolist()}) and the same traces: the "
        f"episodes ignore the seed")


def _traces(case, seed: int) -> list[tuple]:
    """Every field of episodes 0..REPLAYED-1 of each controller of the batch, traced."""
    batch = batch_of(case, SAMPLES)
    c = case.controller
    out = []
    for i in range(len(batch)):
        one = Controller(*batch.take(i), agent_names=c.agent_names, action_names=c.action_names,
                         obs_names=c.obs_names)
        out += [_trace_rows(trace(case.domain, one, seed=seed, episode=e))
                for e in range(REPLAYED)]
    return out


def _same_traces(a: list[tuple], b: list[tuple]) -> bool:
    return all(x.shape == y.shape and np.array_equal(x, y) for s, t in zip(a, b, strict=True)
               for x, y in zip(s, t, strict=True))


# --- 2. threads and workers ----------------------------------------------------------


def threads_and_workers_agree(case, tmp: Path) -> None:
    """1, 2 and N numba threads (numba domain) or pool workers (Python domain): one answer."""
    if case.python:
        runs = {f"{w} worker(s)": _numbers(case, backend=pool(w) if w > 1 else PythonPool(1))
                for w in WORKERS}
    else:
        old, runs = numba.get_num_threads(), {}
        try:
            for n in sorted({1, 2, numba.config.NUMBA_NUM_THREADS}):
                numba.set_num_threads(min(n, numba.config.NUMBA_NUM_THREADS))
                runs[f"{n} thread(s)"] = _numbers(case)
        finally:
            numba.set_num_threads(old)
    (first, ref), *rest = runs.items()
    for label, got in rest:
        _assert_same(ref, got, f"{first} against {label}")


# --- 3. checkpoint and resume --------------------------------------------------------


def _ctrl_c_during(scorer: Callable, iteration: int) -> Callable:
    """``scorer`` with a Ctrl-C (SIGINT to this process) in the middle of ``iteration``."""
    def score(batch, it):
        if it == iteration:
            signal.raise_signal(signal.SIGINT)
        return scorer(batch, it)

    return score


def _metrics(run: Path) -> list[dict]:
    rows = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    return [{k: v for k, v in row.items() if k != "seconds"} for row in rows]


def interrupted_run_resumes(case, tmp: Path) -> None:
    """G-DICE interrupted by Ctrl-C in iteration ``STOP_AFTER``, then resumed from its run
    directory: the controller, its value, the optimiser state and the metrics of the run
    that was never stopped."""
    d = case.domain
    config = GDiceConfig(**RESUME, n_episodes=min(4, case.episodes),
                         final_episodes=2 * case.episodes)
    whole_dir, cut_dir = tmp / "whole", tmp / "cut"
    whole_dir.mkdir()
    cut_dir.mkdir()
    whole = train(d, config, run_dir=whole_dir, polish=None)
    try:
        train(d, config, run_dir=cut_dir, polish=None,
              scorer=_ctrl_c_during(mc_scorer(d, config), STOP_AFTER - 1))
    except Interrupted as exc:
        dropped = "dropped" in str(exc)
    else:
        raise AssertionError("the Ctrl-C did not stop the run")
    # the iteration the Ctrl-C came in ends within the run loop's grace, or is dropped
    # (a slow simulator) and said so: the checkpoint holds the iterations completed
    assert load_state(cut_dir)[0].iteration == STOP_AFTER - dropped, \
        "not stopped where the Ctrl-C was"
    resumed = train(d, config, run_dir=cut_dir, resume=True, polish=None)
    for key in ("action", "next", "start"):
        assert np.array_equal(getattr(whole.controller, key), getattr(resumed.controller, key)), \
            f"resumed controller's {key} table differs"
    assert (whole.value, whole.stderr) == (resumed.value, resumed.stderr), \
        f"value {whole.value} +- {whole.stderr} uninterrupted, {resumed.value} +- " \
        f"{resumed.stderr} resumed"
    assert whole.controller.meta == resumed.controller.meta
    for key in ("p_action", "p_next", "p_start"):
        assert np.array_equal(getattr(whole.state.dist, key), getattr(resumed.state.dist, key)), \
            f"the optimiser's {key} differs after the resume"
    assert _metrics(cut_dir) == _metrics(whole_dir), "metrics.jsonl differs after the resume"


# --- 4. the executor -----------------------------------------------------------------


def _discounted(rewards: np.ndarray, discount: float) -> float:
    total, weight = 0.0, 1.0
    for r in rewards:
        total += weight * float(r)
        weight *= discount
    return total


def executor_replays_episodes(case, tmp: Path) -> None:
    """``TeamExecutor``, fed each step's macro-observations by name, picks the trace's
    macro-actions and nodes; the trace's rewards add up to ``simulate``'s return."""
    d, c = case.domain, case.controller
    scored = simulate(d, c, REPLAYED, seed=SEED)
    for e in range(REPLAYED):
        rec = trace(d, c, seed=SEED, episode=e)
        team = TeamExecutor(c)
        first = team.reset()
        assert first == [d.action_names[k][a] for k, a in enumerate(rec.actions[0])], \
            f"episode {e}: first macro-actions {first}"
        for t in range(len(rec.rewards)):
            assert team.action_indices == rec.actions[t].tolist(), (e, t, "macro-actions")
            assert team.current_nodes == rec.nodes[t].tolist(), (e, t, "nodes")
            team.act([d.obs_names[k][o] if done else None
                      for k, (o, done) in enumerate(zip(rec.obs[t], rec.done[t], strict=True))])
        assert len(rec.rewards) == scored.lengths[0, e], \
            f"episode {e}: {len(rec.rewards)} steps traced, {scored.lengths[0, e]} simulated"
        ret = _discounted(rec.rewards, d.discount)
        assert np.isclose(ret, scored.returns[0, e], rtol=1e-12, atol=1e-12), \
            f"episode {e}: the trace's return {ret!r}, simulate's {scored.returns[0, e]!r}"


# --- 5. PettingZoo -------------------------------------------------------------------


def pettingzoo_api(case, tmp: Path) -> None:
    """``parallel_api_test`` passes; the adapter's rewards of a controller's episodes, driven
    by ``TeamExecutor``, add up to ``simulate``'s returns."""
    pytest.importorskip("pettingzoo", reason="the pettingzoo extra is not installed")
    from pettingzoo.test import parallel_api_test

    from stratagem.integrations.pettingzoo import MacroActionParallelEnv

    d, c = case.domain, case.controller
    parallel_api_test(MacroActionParallelEnv(d, seed=SEED), num_cycles=case.api_cycles)
    parallel_api_test(MacroActionParallelEnv(d, seed=SEED, pad_actions=True),
                      num_cycles=case.api_cycles)
    from test_pettingzoo import run_episodes  # the adapter driven by TeamExecutor

    got = run_episodes(MacroActionParallelEnv(d, seed=SEED), c, REPLAYED, SEED).tolist()
    want = simulate(d, c, REPLAYED, seed=SEED).returns[0]
    assert np.allclose(got, want, rtol=1e-12, atol=1e-12), \
        f"the adapter's episode returns {got}, simulate's {want.tolist()}"


# --- 6. controller files -------------------------------------------------------------


def controller_file_round_trips(case, tmp: Path) -> None:
    """Saved and loaded: the same tables and names, the same simulated returns."""
    d, c, n = case.domain, case.controller, case.episodes
    save_controller(tmp / "fixed.json", c, d)
    back = load_controller(tmp / "fixed.json")
    for key in ("action", "next", "start"):
        assert np.array_equal(getattr(c, key), getattr(back, key)), f"{key} table differs"
    assert (back.agent_names, back.action_names, back.obs_names) == (
        d.agent_names, d.action_names, d.obs_names), "names differ"
    assert np.array_equal(simulate(d, c, n, seed=SEED).returns,
                          simulate(d, back, n, seed=SEED).returns), "returns differ"
    save_controller(tmp / "policy.json", case.policy, d)
    policy = load_controller(tmp / "policy.json")
    for key in ("p_action", "p_next", "p_start"):
        assert np.array_equal(getattr(case.policy, key), getattr(policy, key)), \
            f"stochastic controller: {key} differs"
    assert np.array_equal(simulate_stochastic(d, case.policy, n, seed=SEED).returns,
                          simulate_stochastic(d, policy, n, seed=SEED).returns), \
        "stochastic controller: returns differ"


# --- 7. reward_range -----------------------------------------------------------------


def returns_within_reward_range(case, tmp: Path) -> None:
    """Every episode of several controllers and of the stochastic policy returns a value
    in ``reward_range`` (up to the rounding the Python pool allows)."""
    d, n = case.domain, case.episodes
    if d.reward_range is None:
        pytest.skip(f"{d.name} declares no reward_range (None: no bounds are known), so no "
                    "return can leave it")
    lo, hi = (float(x) for x in d.reward_range)
    assert np.isfinite(lo) and np.isfinite(hi) and lo <= hi, f"reward_range {d.reward_range}"
    try:
        returns = np.concatenate([
            simulate(d, batch_of(case, REWARD_RANGE_SAMPLES), n, seed=SEED).returns.ravel(),
            simulate_stochastic(d, case.policy, n, seed=SEED).returns.ravel()])
    except PythonDomainError as err:  # the pool checks every Python episode's return itself
        if "reward_range" not in str(err):
            raise
        raise AssertionError(str(err)) from None
    slack = RETURN_RANGE_RTOL * max(1.0, abs(lo), abs(hi))
    outside = returns[(returns < lo - slack) | (returns > hi + slack)]
    assert outside.size == 0, (f"{outside.size} of {returns.size} returns outside reward_range "
                               f"[{lo:g}, {hi:g}], e.g. {outside[:5].tolist()}")


PROMISES: tuple[Callable, ...] = (
    same_seed_same_episodes, threads_and_workers_agree, interrupted_run_resumes,
    executor_replays_episodes, pettingzoo_api, controller_file_round_trips,
    returns_within_reward_range,
)
