"""The in-process parts of ``stratagem.domains.python_pool``: which episode seeds each
function hands to ``reset`` (checked against ``episode_seed`` of the sample and episode it
names), the counts of reads, one episode's return and trace, the stochastic runner's
defaults, and the worker count read from the environment."""

from __future__ import annotations

from functools import partial

import numpy as np
import pytest

from stratagem.controller import Controller, ControllerDistribution, SampleBatch
from stratagem.domains import python_pool as PP
from stratagem.domains import python_sim
from stratagem.domains.python import python_domain
from stratagem.domains.python_episode import episode_seed
from stratagem.errors import ConfigError

SEEDS: list[int] = []  # the seeds reset() saw, in order (the functions here run in this process)


class SeedSim:
    """Agent a sees bit t of its episode's seed after step t; the reward is that bit plus a
    tenth of a's action, so returns and reads depend on the seed handed to reset."""

    def __init__(self, fail_at=None):
        self.fail_at = fail_at

    def reset(self, seed):
        SEEDS.append(seed)
        self.seed, self.t = seed, 0

    def step(self, actions):
        if self.fail_at is not None and len(SEEDS) == self.fail_at[0] and self.t == self.fail_at[1]:
            raise RuntimeError("stop")
        bit = (self.seed >> self.t) & 1
        self.t += 1
        done = self.t == 3 and self.seed % 3 == 0  # some episodes end a step early
        return {"a": bit, "b": 0}, bit + 0.1 * actions.get("a", 0), done


def _domain(horizon=4, fail_at=None):
    return python_domain("seeds", partial(SeedSim, fail_at), ("a", "b"), (("x", "y"), ("z",)),
                         (("o0", "o1"), ("p0",)), horizon)


def _batch():
    action = np.array([[[0, 1], [0, 0]], [[1, 0], [0, 0]]])
    nxt = np.array([[[[0, 1], [1, 0]], [[0, 0], [0, 0]]], [[[1, 1], [0, 1]], [[0, 0], [1, 1]]]])
    return SampleBatch(action, nxt, np.array([[0, 0], [1, 0]]))


@pytest.mark.parametrize("crn", [False, True])
def test_count_reads_runs_the_episodes_of_each_sample_it_names(crn, monkeypatch):
    monkeypatch.setattr(python_sim, "_ENVS", {})
    d, b = _domain(), _batch()
    SEEDS.clear()
    entries, reads = PP.count_reads(d, b, 3, seed=11, iteration=4, crn=crn, offset=5)
    want = [episode_seed(11, 4, 0 if crn else 5 + i, e) for i in range(2) for e in range(3)]
    assert SEEDS == want
    assert entries.dtype == np.int64 and reads.dtype == np.int64
    # an episode that ends at step 3 reads after steps 1 and 2 only; one that runs to the
    # horizon reads after each of its 4 steps; the start is one entry more
    n_reads = [2 if s % 3 == 0 else 4 for s in want]
    for i in range(2):
        r = sum(n_reads[3 * i: 3 * i + 3])
        assert entries[i].sum(axis=1).tolist() == [r + 3] * 2
        assert reads[i].sum(axis=(1, 2)).tolist() == [r] * 2
    # agent a's reads at its nodes are the seed bits it saw, node by node
    for i in range(2):
        got = np.zeros((2, 2), np.int64)
        for e in range(3):
            s, q = want[i * 3 + e], int(b.start[i, 0])
            for t in range(n_reads[i * 3 + e]):
                o = (s >> t) & 1
                got[q, o] += 1
                q = int(b.next[i, 0, q, o])
        np.testing.assert_array_equal(reads[i, 0], got)
    assert f"local-{id(d.factory)}" in python_sim._ENVS


def test_count_reads_names_the_episode_and_sample_that_failed(monkeypatch):
    monkeypatch.setattr(python_sim, "_ENVS", {})
    SEEDS.clear()
    with pytest.raises(python_sim.PythonDomainError) as info:
        PP.count_reads(_domain(fail_at=(4, 1)), _batch(), 3, seed=11, iteration=4, crn=False,
                       offset=5)
    assert str(info.value).startswith(
        "python domain 'seeds', episode 0 of sample 6 (seed 11, iteration 4, counting reads), "
        "step 1 (agents deciding: ['a', 'b']): step raised RuntimeError: stop")


def _controller(i=0):
    b = _batch()
    return Controller(action=b.action[i], next=b.next[i], start=b.start[i])


def test_one_episodes_return_and_trace_are_those_of_simulate(monkeypatch):
    monkeypatch.setattr(python_sim, "_ENVS", {})
    d, c = _domain(), _controller(1)
    sim = PP.simulate(d, SampleBatch(c.action[None], c.next[None], c.start[None]), 8, seed=3,
                      iteration=2, backend=PP.PythonPool(1))
    lengths = set()
    for e in range(8):
        SEEDS.clear()
        s = episode_seed(3, 2, 0, e)
        n = 3 if s % 3 == 0 else 4
        lengths.add(n)
        assert PP.episode_return(d, c, seed=3, episode=e, iteration=2) == (
            pytest.approx(sim.returns[0, e]), n)
        assert SEEDS == [s]
        tr = PP.trace(d, c, seed=3, episode=e, iteration=2)
        assert tr.rewards.sum() == pytest.approx(sim.returns[0, e])
        assert len(tr.snapshots) == n + 1 and tr.actions.shape == (n, 2)
        assert tr.started.dtype == np.bool_ and tr.done.dtype == np.bool_
        assert tr.obs[:, 0].tolist() == [(s >> t) & 1 for t in range(n)]
    assert lengths == {3, 4}
    assert PP.trace(d, c).rewards.tolist() == PP.trace(d, c, seed=0, iteration=0).rewards.tolist()
    assert PP.episode_return(d, c) == PP.episode_return(d, c, seed=0, episode=0, iteration=0)


class _Recording(PP.PythonPool):
    def run(self, *args):
        self.calls = [*getattr(self, "calls", []), args[1]]
        return super().run(*args)


def test_the_stochastic_runner_uses_its_backend_and_defaults_to_seed_0_stream_0(monkeypatch):
    monkeypatch.setattr(python_sim, "_ENVS", {})
    d = _domain()
    dist = ControllerDistribution.uniform(2, 2, d.n_actions, d.n_obs)
    pool = _Recording(1)
    SEEDS.clear()
    got = PP.simulate_stochastic(d, dist, 5, backend=pool)
    assert pool.calls == ["stochastic"] and got.lengths.shape == (1, 5)
    assert SEEDS == [episode_seed(0, 0, 0, e) for e in range(5)]
    again = PP.simulate_stochastic(d, dist, 5, seed=0, iteration=0, backend=pool)
    np.testing.assert_array_equal(got.returns, again.returns)


def test_the_worker_count_comes_from_the_environment(monkeypatch):
    monkeypatch.delenv(PP.WORKERS_ENV, raising=False)
    assert PP.default_workers() == 1
    monkeypatch.setenv(PP.WORKERS_ENV, "3")
    assert PP.default_workers() == 3
    for raw in ("0", "-2", "two", ""):
        monkeypatch.setenv(PP.WORKERS_ENV, raw)
        with pytest.raises(ConfigError) as info:
            PP.default_workers()
        assert str(info.value) == f"{PP.WORKERS_ENV}={raw!r}: expected a positive integer"
    monkeypatch.setenv(PP.WORKERS_ENV, "100000")
    with pytest.raises(ConfigError, match=PP.WORKERS_ENV):
        PP.default_workers()
    monkeypatch.setenv(PP.WORKERS_ENV, "2")
    monkeypatch.setattr(PP, "_DEFAULT", {})
    pool = PP.default_pool()
    assert pool.workers == 2 and PP.default_pool() is pool and PP._DEFAULT == {2: pool}
    pool.close()


def test_the_pool_as_a_backend_runs_python_domains_itself_and_numba_domains_locally(monkeypatch):
    from stratagem.domains import make
    from stratagem.engine.simulate import simulate_local

    monkeypatch.setattr(python_sim, "_ENVS", {})
    d, b = _domain(), _batch()
    pool = _Recording(1)
    for crn in (False, True):
        got = pool.simulate(d, b, 3, 7, 5, crn)
        want = PP.simulate(d, b, 3, seed=7, iteration=5, crn=crn, backend=PP.PythonPool(1))
        np.testing.assert_array_equal(got.returns, want.returns)
        np.testing.assert_array_equal(got.lengths, want.lengths)
    assert pool.calls == ["batch", "batch"]
    assert (pool.simulate(d, b, 3, 7, 5, True).returns[1]  # crn: sample 1 meets sample 0's
            != pool.simulate(d, b, 3, 7, 5, False).returns[1]).any()  # episodes, else its own
    tiger, _ = make("dectiger")
    rng = np.random.default_rng(0)
    tb = SampleBatch(rng.integers(0, 3, (4, 2, 2)), rng.integers(0, 2, (4, 2, 2, 2)),
                     rng.integers(0, 2, (4, 2)))
    for crn in (False, True):
        np.testing.assert_array_equal(pool.simulate(tiger, tb, 6, 7, 5, crn).returns,
                                      simulate_local(tiger, tb, 6, 7, 5, crn).returns)
    assert (simulate_local(tiger, tb, 6, 7, 5, True).returns
            != simulate_local(tiger, tb, 6, 7, 5, False).returns).any()
    assert pool.calls == ["batch"] * 4  # the numba domain never reached the pool's runner


def test_closing_a_pool_waits_for_its_workers_and_cancels_what_is_queued():
    calls = []

    class Executor:
        def shutdown(self, **kw):
            calls.append(kw)

    pool = PP.PythonPool(2)
    pool.close()  # no executor started: nothing to do
    pool._executor = Executor()
    pool.close()
    assert calls == [{"wait": True, "cancel_futures": True}] and pool._executor is None


# --- what is sent to the workers --------------------------------------------------------

def test_a_domain_is_sent_as_its_recipe_itself_or_refused_with_the_reason(monkeypatch):
    import os
    import pickle
    import sys
    import types
    from types import SimpleNamespace

    from stratagem.domains.pool_guard import PoolStartError

    d = _domain()
    assert PP._sendable(d) == (d, f"{os.getpid()}-{id(d)}-seeds")
    recipe = SimpleNamespace(name="r", info={"recipe": ("m.py:make", {"horizon": 3})})
    sent, _ = PP._sendable(recipe)
    assert sent == PP._Recipe("m.py:make", {"horizon": 3})
    plain = SimpleNamespace(name="plain", info=None)  # no info dict: sent as itself
    assert PP._sendable(plain)[0] is plain

    local = python_domain("local", lambda: SeedSim(), ("a", "b"), (("x", "y"), ("z",)),
                          (("o0", "o1"), ("p0",)), 4)
    with pytest.raises(ConfigError) as info:
        PP._sendable(local)
    msg = str(info.value)
    assert msg.startswith("python domain 'local' cannot be sent to worker processes: ")
    try:
        pickle.dumps(local)
    except Exception as err:
        assert f"{type(err).__name__}: {err}" in msg
    assert msg.endswith("; build it from module-level functions and classes, load it with "
                        "load_domain_spec('module:factory'), or run with one worker")

    session = types.ModuleType("__main__")  # an interactive session: no __file__

    def factory():
        return SeedSim()

    factory.__module__, factory.__qualname__ = "__main__", "factory"
    session.factory = factory
    monkeypatch.setitem(sys.modules, "__main__", session)
    typed = python_domain("typed", factory, ("a", "b"), (("x", "y"), ("z",)),
                          (("o0", "o1"), ("p0",)), 4)
    with pytest.raises(PoolStartError) as info:
        PP._sendable(typed)
    assert str(info.value).startswith(
        "python domain 'typed' uses code defined in this interactive session (the __main__ "
        "module: a notebook, the Python prompt or python -c), which worker processes cannot "
        "import.")
    session.__file__ = "script.py"  # a script's functions: workers re-run the script
    assert PP._sendable(typed)[0] is typed


def test_a_chunk_gets_only_its_samples_tables():
    tables = tuple(np.arange(4)[:, None] * k for k in (1, 10, 100))  # 4 samples
    for lo, hi, first, last in ((4, 8, 1, 3), (4, 9, 1, 3), (0, 3, 0, 1), (3, 12, 1, 4)):
        got, lo2, hi2 = PP._piece("batch", tables, lo, hi, 3)
        assert [t.ravel().tolist() for t in got] == [
            [k * s for s in range(first, last)] for k in (1, 10, 100)]
        assert (lo2, hi2) == (lo - 3 * first, hi - 3 * first)
    assert PP._piece("stochastic", tables, 4, 8, 3) == (tables, 4, 8)


def test_a_worker_builds_a_recipes_domain_once_and_again_for_another_recipe():
    monkey = pytest.MonkeyPatch()
    monkey.setattr(PP, "_BUILT", {})
    try:
        r1 = PP._Recipe("echo_sim:echo_domain", {"horizon": 3})
        d1 = PP._domain_of(r1, "k")
        assert d1.horizon == 3 and PP._domain_of(PP._Recipe("echo_sim:echo_domain",
                                                            {"horizon": 3}), "k") is d1
        d2 = PP._domain_of(PP._Recipe("echo_sim:echo_domain", {"horizon": 5}), "k")
        assert d2.horizon == 5 and PP._BUILT["k"][1] is d2 and list(PP._BUILT) == ["k"]
        plain = _domain()
        assert PP._domain_of(plain, "k") is plain
    finally:
        monkey.undo()


def test_pool_episodes_are_named_when_they_fail_and_lengths_are_integers(monkeypatch):
    monkeypatch.setattr(python_sim, "_ENVS", {})
    SEEDS.clear()
    with pytest.raises(python_sim.PythonDomainError) as info:
        PP.simulate(_domain(fail_at=(4, 1)), _batch(), 3, seed=11, iteration=4,
                    backend=PP.PythonPool(1))
    assert str(info.value).startswith("python domain 'seeds', episode 0 of sample 1 (seed 11, "
                                      "iteration 4), step 1")
    SEEDS.clear()
    got = PP.simulate(_domain(), _batch(), 3, seed=11, iteration=4, backend=PP.PythonPool(1))
    assert got.lengths.dtype == np.int64 and got.returns.dtype == np.float64
    assert SEEDS == [episode_seed(11, 4, i, e) for i in range(2) for e in range(3)]
    SEEDS.clear()
    PP.simulate(_domain(), _batch(), 3, seed=11, iteration=4, crn=True, backend=PP.PythonPool(1))
    assert SEEDS == [episode_seed(11, 4, 0, e) for i in range(2) for e in range(3)]


def test_a_pools_worker_count_is_checked(monkeypatch):
    monkeypatch.setenv(PP.WORKERS_ENV, "2")
    assert PP.PythonPool().workers == 2 and PP.PythonPool(3).workers == 3
    for bad in (0, -1, True, "2", 2.0):
        with pytest.raises(ConfigError) as info:
            PP.PythonPool(bad)
        assert str(info.value) == f"workers must be a positive integer, got {bad!r}"
    assert PP.PythonPool(1, progress=1).progress is True
    assert PP.PythonPool(1).progress is False


def test_waiting_for_workers_wakes_every_poll_and_gives_up_at_the_limit(monkeypatch):
    """A fake clock that the fake wait advances by its timeout: with a limit of 0.6 s and
    POLL_S 0.25 the waits are 0.25, 0.25, 0.1, then the deadline is met (>=) with the future
    still pending; without a limit the waits stay at POLL_S until everything is done."""
    from concurrent.futures import Future

    now = [100.0]
    waits = []
    checks = []

    def fake_wait(pending, timeout, return_when):
        if len(waits) > 20:
            raise AssertionError("the wait never gives up")
        waits.append(None if timeout is None else round(timeout, 9))
        now[0] += timeout or 0.0
        done = {f for f in pending if f.done()}
        return done, set(pending) - done

    monkeypatch.setattr(PP, "POLL_S", 0.25)
    monkeypatch.setattr(PP, "wait", fake_wait)
    monkeypatch.setattr(PP.time, "monotonic", lambda: now[0])
    monkeypatch.setattr(PP, "check_interrupts", lambda: checks.append(now[0]))
    stuck = Future()
    with pytest.raises(PP.FutureTimeout):
        list(PP._completed([stuck], 0.6))
    assert waits == [0.25, 0.25, 0.1] and len(checks) == 3
    waits.clear()
    ready = Future()
    ready.set_result(1)
    assert list(PP._completed([ready], None)) == [ready] and waits == [0.25]
    waits.clear()
    assert list(PP._completed([ready], 5.0)) == [ready] and waits == [0.25]


def test_a_pool_starts_its_spawned_workers_once_and_checks_the_main_guard_first(monkeypatch):
    made, guarded = [], []

    class Executor:
        def __init__(self, **kw):
            made.append(kw)

    monkeypatch.setattr(PP, "ProcessPoolExecutor", Executor)
    monkeypatch.setattr(PP, "check_main_guard", lambda: guarded.append(1))
    pool = PP.PythonPool(3)
    first = pool._pool()
    assert pool._pool() is first and guarded == [1]
    (kw,) = made
    assert kw["max_workers"] == 3 and kw["initializer"] is PP._worker_init
    assert kw["mp_context"].get_start_method() == "spawn"


def test_simulate_defaults_to_seed_0_stream_0_without_common_random_numbers(monkeypatch):
    monkeypatch.setattr(python_sim, "_ENVS", {})
    SEEDS.clear()
    PP.simulate(_domain(), _batch(), 2, backend=PP.PythonPool(1))
    assert SEEDS == [episode_seed(0, 0, i, e) for i in range(2) for e in range(2)]


class _SyncExecutor:
    """Runs each submitted chunk at once in this process, recording (lo, hi) per chunk."""

    def __init__(self):
        self.pieces = []

    def submit(self, fn, *args):
        from concurrent.futures import Future

        sent, key, kind, tables, lo, hi, n_episodes, seed, iteration, crn, offset = args
        self.pieces.append((offset * n_episodes + lo, offset * n_episodes + hi))
        fut = Future()
        fut.set_result(fn(*args))
        return fut


@pytest.mark.parametrize("workers, per_worker, total, expected", [
    (2, 4, 6, [(i, i + 1) for i in range(6)]),  # more chunks than episodes: one each
    (2, 4, 16, [(2 * i, 2 * i + 2) for i in range(8)]),  # workers x chunks, equal
    (3, 1, 7, [(0, 2), (2, 4), (4, 7)]),  # as equal as integers allow, none empty
])
def test_a_pool_cuts_a_call_into_workers_times_chunks_per_worker_pieces(
        workers, per_worker, total, expected, monkeypatch):
    """Load balance: ``workers * chunks_per_worker`` consecutive pieces of near-equal size
    (never more than the episodes, none empty), covering every episode once; the numbers
    are those of one process."""
    monkeypatch.setattr(python_sim, "_ENVS", {})
    fake = _SyncExecutor()
    pool = PP.PythonPool(workers, chunks_per_worker=per_worker)
    monkeypatch.setattr(pool, "_pool", lambda: fake)
    batch = _batch()
    n_episodes = total // 2 if total % 2 == 0 else total
    if total % 2:  # one sample of an odd number of episodes
        batch = SampleBatch(batch.action[:1], batch.next[:1], batch.start[:1])
    got = PP.simulate(_domain(), batch, n_episodes, seed=5, iteration=2, backend=pool)
    assert sorted(fake.pieces) == expected
    local = PP.simulate(_domain(), batch, n_episodes, seed=5, iteration=2,
                        backend=PP.PythonPool(1))
    np.testing.assert_array_equal(got.returns, local.returns)
    np.testing.assert_array_equal(got.lengths, local.lengths)


def test_one_worker_advances_its_bar_every_local_chunk_of_episodes(monkeypatch):
    """In this process a call runs in chunks of LOCAL_CHUNK episodes (the bar moves after
    each), the last one shorter."""
    monkeypatch.setattr(python_sim, "_ENVS", {})
    steps = []

    class Bar(PP._Bar):
        def advance(self, n):
            steps.append(n)

    monkeypatch.setattr(PP, "_Bar", Bar)
    n = 2 * PP.LOCAL_CHUNK + 3  # episodes per sample; two samples
    PP.simulate(_domain(), _batch(), n, seed=1, iteration=0, backend=PP.PythonPool(1))
    total = 2 * n
    chunks = -(-total // PP.LOCAL_CHUNK)
    assert sum(steps) == total and len(steps) == chunks
    assert max(steps) - min(steps) <= 1 and max(steps) <= PP.LOCAL_CHUNK
    steps.clear()  # a call of at most LOCAL_CHUNK episodes is one chunk
    PP.simulate(_domain(), _batch(), PP.LOCAL_CHUNK // 2, seed=1, iteration=0,
                backend=PP.PythonPool(1))
    assert steps == [2 * (PP.LOCAL_CHUNK // 2)]


def test_workers_leave_ctrl_c_to_the_parent():
    import signal

    before = signal.getsignal(signal.SIGINT)
    try:
        PP._worker_init()
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, before)


class _Proc:
    def __init__(self):
        self.terminated = False

    def terminate(self):
        self.terminated = True


class _Killable:
    """An executor with worker processes, recording how it was shut down."""

    def __init__(self, fail=None):
        self._processes = {1: _Proc(), 2: _Proc()}
        self.shutdowns = []
        self.fail = fail
        self.futures = []

    def submit(self, fn, *args):
        from concurrent.futures import Future

        fut = Future()
        if self.fail is not None:
            fut.set_exception(self.fail)
        self.futures.append(fut)
        return fut

    def shutdown(self, wait=True, cancel_futures=False):
        self.shutdowns.append((wait, cancel_futures))


def test_killing_a_pool_ends_its_workers_without_waiting_and_a_later_call_starts_anew():
    pool = PP.PythonPool(2)
    pool._kill()  # nothing started: nothing to do
    fake = _Killable()
    pool._executor = fake
    pool._kill()
    assert all(p.terminated for p in fake._processes.values())
    assert fake.shutdowns == [(False, True)] and pool._executor is None


def _run_with(monkeypatch, executor, completed=None, time_limit=None, n_episodes=3):
    monkeypatch.setattr(python_sim, "_ENVS", {})
    pool = PP.PythonPool(2)
    pool._executor = executor
    monkeypatch.setattr(PP, "check_main_guard", lambda: None)
    if completed is not None:
        monkeypatch.setattr(PP, "_completed", completed)
    domain = python_domain("seeds", partial(SeedSim, None), ("a", "b"), (("x", "y"), ("z",)),
                           (("o0", "o1"), ("p0",)), 4, time_limit=time_limit)
    return pool, lambda: PP.simulate(domain, _batch(), n_episodes, seed=0, iteration=0,
                                     backend=pool)


def test_a_worker_that_dies_ends_the_pool_with_a_clear_error(monkeypatch):
    from concurrent.futures.process import BrokenProcessPool

    fake = _Killable(fail=BrokenProcessPool("gone"))
    pool, call = _run_with(monkeypatch, fake)
    with pytest.raises(python_sim.PythonDomainError, match="a worker process died while running "
                                                           "episodes .*: gone"):
        call()
    assert fake.shutdowns == [(False, True)] and pool._executor is None


def test_workers_that_stop_answering_are_ended_past_the_time_limit(monkeypatch):
    from concurrent.futures import TimeoutError as FutureTimeout

    seen = []

    def stuck(futures, limit):
        seen.append(limit)
        raise FutureTimeout

    fake = _Killable()
    pool, call = _run_with(monkeypatch, fake, stuck, time_limit=2.0, n_episodes=5)
    with pytest.raises(python_sim.PythonDomainError, match=r"stopped answering for \d+ s"):
        call()
    assert fake.shutdowns == [(False, True)] and pool._executor is None
    # the limit: the per-episode limit x the longest chunk x chunks per worker, plus slack
    # (10 episodes in 8 chunks: the longest holds 2)
    assert PP.CHUNKS_PER_WORKER == 4
    assert seen == [pytest.approx(2.0 * 2 * 8 / 2 + PP.CHUNK_SLACK_S)]


def test_ctrl_c_ends_the_workers_and_another_error_cancels_what_is_queued(monkeypatch):
    def interrupted(futures, limit):
        raise KeyboardInterrupt

    fake = _Killable()
    pool, call = _run_with(monkeypatch, fake, interrupted)
    with pytest.raises(KeyboardInterrupt):
        call()
    assert fake.shutdowns == [(False, True)] and pool._executor is None

    def broken(futures, limit):
        raise RuntimeError("elsewhere")

    fake = _Killable()
    pool, call = _run_with(monkeypatch, fake, broken)
    with pytest.raises(RuntimeError, match="elsewhere"):
        call()
    assert fake.shutdowns == [] and pool._executor is fake  # the workers live on
    assert fake.futures and all(f.cancelled() for f in fake.futures)
