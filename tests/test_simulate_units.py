"""Unit tests of ``engine.simulate``'s Python parts (issue 15): the batch and size checks
with their messages, the results' statistics, the chunking of long calls (each chunk at
its global offset, the same numbers as one call), the interrupt checks between chunks,
the dispatch to a Python runner or a backend, and the arguments the kernels get. The
kernels are replaced by a numpy fake that records its calls. Fast: no kernel runs."""

from __future__ import annotations

import importlib
from types import SimpleNamespace

import numpy as np
import pytest

from stratagem.controller import Controller, ControllerDistribution, SampleBatch
from stratagem.errors import ConfigError, ValidationError

sim = importlib.import_module("stratagem.engine.simulate")  # the package exports the function


class FakeKernels:
    """Stands in for a domain's kernel module: numbers that depend on every argument."""

    def __init__(self):
        self.calls = []

    def evaluate(self, params, action, nxt, start, n_episodes, horizon, discount, seed,
                 iteration, crn, offset):
        self.calls.append(("evaluate", params, action.copy(), nxt.copy(), start.copy(),
                           n_episodes, horizon, discount, seed, iteration, crn, offset))
        for a in (action, nxt, start):
            assert a.dtype == np.int64 and a.flags.c_contiguous
        n = action.shape[0]
        sample = offset + np.arange(n)[:, None]
        episode = np.arange(n_episodes)[None, :]
        ident = action.reshape(n, -1).sum(1)[:, None] * 7 + nxt.reshape(n, -1).sum(1)[:, None] \
            + start.sum(1)[:, None] * 3
        r = (sample * 1000.0 + episode + ident * 0.5 + seed * 1e-3 + iteration * 1e-4
             + (0.25 if crn else 0.0) + discount + horizon * 10)
        ln = (sample * 100 + episode + horizon).astype(np.int64)
        return r.ravel(), ln.ravel()

    def evaluate_stochastic(self, params, a_cdf, n_cdf, s_cdf, n_episodes, horizon, discount,
                            seed, iteration):
        self.calls.append(("stochastic", params, a_cdf, n_cdf, s_cdf, n_episodes, horizon,
                           discount, seed, iteration))
        return np.arange(n_episodes, dtype=float) + seed, np.full(n_episodes, horizon)

    def trace(self, params, action, nxt, start, horizon, discount, seed, iteration, episode,
              snapshot_size):
        self.calls.append(("trace", params, action, nxt, start, horizon, discount, seed,
                           iteration, episode, snapshot_size))
        for a in (action, nxt, start):
            assert a.dtype == np.int64 and a.flags.c_contiguous
        t = 3
        cap = horizon + 1
        snaps = np.arange(cap * snapshot_size, dtype=float).reshape(cap, snapshot_size)
        k = action.shape[0]
        grid = np.arange(horizon * k).reshape(horizon, k)
        return (snaps, grid, grid + 1, grid % 2 == 0, grid % 3 == 0, grid + 2,
                np.arange(horizon, dtype=float), t)


@pytest.fixture
def kern(monkeypatch):
    fake = FakeKernels()
    seen = []
    monkeypatch.setattr(sim, "kernels_for", lambda module: seen.append(module) or fake)
    fake.modules = seen
    return fake


def domain(**kw):
    base = dict(name="toy", module="toy.module", params=("p", 1), agent_names=("a", "b"),
                n_agents=2, n_actions=3, n_obs=2, horizon=6, discount=0.5, snapshot_size=2,
                runner=None)
    base.update(kw)
    return SimpleNamespace(**base)


def batch(n, rng=None, nodes=2, agents=2, obs=2, actions=3):
    rng = rng or np.random.default_rng(n)
    return SampleBatch(rng.integers(0, actions, (n, agents, nodes)),
                       rng.integers(0, nodes, (n, agents, nodes, obs)),
                       rng.integers(0, nodes, (n, agents)))


# --- SimResult ---------------------------------------------------------------------------------

def test_result_statistics():
    returns = np.array([[1.0, 2.0, 6.0], [0.0, -3.0, 3.0]])
    res = sim.SimResult(returns, np.array([[1, 2, 3], [4, 5, 6]]))
    np.testing.assert_allclose(res.mean, [3.0, 0.0])
    np.testing.assert_allclose(res.stderr, [np.std([1, 2, 6], ddof=1) / np.sqrt(3), 3 / np.sqrt(3)])
    assert res.steps == 21 and type(res.steps) is int
    one = sim.SimResult(np.array([[4.0], [5.0], [6.0]]), np.ones((3, 1), dtype=np.int64))
    np.testing.assert_array_equal(one.stderr, [0.0, 0.0, 0.0])
    two = sim.SimResult(np.array([[4.0, 6.0]]), np.ones((1, 2), dtype=np.int64))
    np.testing.assert_allclose(two.stderr, [1.0])


# --- the checks ----------------------------------------------------------------------------------

def test_a_batch_that_fits_passes():
    sim._check_batch(domain(), batch(4))
    # more observation columns than the domain emits: fine (padded tables)
    sim._check_batch(domain(n_obs=1), batch(2))
    # one macro-action: index 0 everywhere fits, also in an empty batch
    sim._check_batch(domain(n_actions=1), batch(3, actions=1))
    sim._check_batch(domain(n_actions=1), batch(0, actions=1))


@pytest.mark.parametrize(("make", "message"), [
    (lambda: batch(3, agents=3), "controller has 3 agents, domain 'toy' has 2"),
    (lambda: batch(3, agents=1), "controller has 1 agents, domain 'toy' has 2"),
    (lambda: SampleBatch(batch(3).action, batch(3).next[:, :, :1], batch(3).start),
     "controller tables disagree in shape (action, next, start)"),
    (lambda: SampleBatch(batch(3).action, batch(2).next, batch(3).start),
     "controller tables disagree in shape (action, next, start)"),
    (lambda: SampleBatch(batch(3).action, batch(3).next, batch(3).start[:, :1]),
     "controller tables disagree in shape (action, next, start)"),
    (lambda: SampleBatch(batch(3).action, batch(3).next, batch(2).start),
     "controller tables disagree in shape (action, next, start)"),
    (lambda: batch(3, obs=1), "controller handles 1 observations, domain 'toy' emits 2"),
    (lambda: batch(3, actions=4), "controller uses macro-action indices outside [0, 3)"),
    (lambda: _edit(batch(3), "action", -1), "controller uses macro-action indices outside [0, 3)"),
    (lambda: _edit(batch(3), "next", 2), "controller node indices outside [0, 2)"),
    (lambda: _edit(batch(3), "start", 2), "controller node indices outside [0, 2)"),
])
def test_a_batch_that_does_not_fit_is_refused(make, message):
    with pytest.raises(ValidationError) as err:
        sim._check_batch(domain(), make())
    assert str(err.value) == message


def _edit(b, table, value):
    t = getattr(b, table).copy()
    t.flat[-1] = value
    return SampleBatch(**{**vars(b), table: t})


def test_an_empty_batch_passes_the_index_checks():
    sim._check_batch(domain(), batch(0))


def test_size_checks(monkeypatch):
    monkeypatch.setattr(sim, "MAX_SIMULATIONS", 12)
    sim._check_size(3, 4)  # at the limit
    with pytest.raises(ValidationError, match="^4 controllers x 4 episodes = 16 simulations"):
        sim._check_size(4, 4)
    with pytest.raises(ValidationError) as err:
        sim._check_size(13, 1)
    assert str(err.value) == (
        "13 controllers x 1 episodes = 13 simulations in one call, more than MAX_SIMULATIONS "
        "= 12 (stratagem.engine.simulate); use fewer samples or episodes")
    with pytest.raises(ConfigError, match="seed -1 is outside"):
        sim._check_size(1, 1, None, -1)
    with pytest.raises(ConfigError, match="^toy: horizon must be a positive integer, got 0$"):
        sim._check_size(1, 1, domain(horizon=0))
    with pytest.raises(ConfigError, match=r"^simulation: 3 episodes x horizon 6 = up to 18 "):
        monkeypatch.setattr("stratagem.limits.MAX_STEPS", 17)
        sim._check_size(1, 3, domain())
    sim._check_size(1, 2, domain(horizon=8), 2**63 - 1)  # 16 steps, the largest seed


def test_chunk_sizes():
    assert sim._chunk_samples(10, 5, 4) == 10  # small: one call
    big = sim.CHUNK_STEPS
    assert sim._chunk_samples(10, big // 4, 2) == 2  # 2 samples of big/4 episodes x 2 steps
    assert sim._chunk_samples(10, big, 3) == 1  # at least one
    assert sim._chunk_samples(10, 0, 0) == 10  # no division by zero
    assert sim._chunk_samples(7, 1, big // 5) == 5
    assert sim._chunk_samples(3, 1, big // 5) == 3  # never more than the batch
    assert sim._chunk_samples(big, 1, 1) == big  # one step per sample: big samples a call
    assert sim._chunk_samples(10, big // 2, 1) == 2  # horizon 1 counts as 1, not more


# --- simulate: the kernel's arguments, chunks, interrupt checks, dispatch --------------------------

@pytest.mark.parametrize("crn", [False, True])
def test_simulate_calls_the_kernel_once_with_its_arguments(kern, crn):
    dom, b = domain(horizon=np.int64(6), discount=np.float32(0.5)), batch(4)
    res = sim.simulate(dom, b, 3, seed=9, iteration=np.int64(2), crn=crn)
    (call,) = kern.calls
    assert kern.modules == ["toy.module"]
    name, params, action, nxt, start, *rest = call
    assert name == "evaluate" and params == ("p", 1)
    for got, want in zip((action, nxt, start), (b.action, b.next, b.start), strict=True):
        np.testing.assert_array_equal(got, want)
    assert rest == [3, 6, 0.5, 9, 2, crn, 0]
    assert [type(x) for x in rest] == [int, int, float, int, int, bool, int]
    assert res.returns.shape == (4, 3) and res.lengths.shape == (4, 3)
    r, ln = FakeKernels().evaluate(("p", 1), b.action, b.next, b.start, 3, 6, 0.5, 9, 2, crn, 0)
    np.testing.assert_array_equal(res.returns, r.reshape(4, 3))
    np.testing.assert_array_equal(res.lengths, ln.reshape(4, 3))


def test_simulate_takes_a_controller_and_other_integer_dtypes(kern):
    b = batch(1)
    c = Controller(b.action[0].astype(np.int32), b.next[0].astype(np.int16),
                   b.start[0].astype(np.int32))
    res = sim.simulate(domain(), c, 2, seed=1)
    assert res.returns.shape == (1, 2)
    np.testing.assert_array_equal(kern.calls[0][2], b.action)
    np.testing.assert_array_equal(kern.calls[0][4], b.start)


def test_simulate_defaults_to_seed_0_iteration_0_and_no_crn(kern):
    sim.simulate(domain(), batch(2), 3)
    assert kern.calls[0][-4:] == (0, 0, False, 0)
    sim.simulate_stochastic(domain(), ControllerDistribution.uniform(2, 2, 3, 2), 3)
    assert kern.calls[1][-2:] == (0, 0)
    b = batch(1)
    sim.trace(domain(), Controller(b.action[0], b.next[0], b.start[0]))
    assert kern.calls[2][-4:-1] == (0, 0, 0)  # seed, iteration, episode


@pytest.mark.parametrize(("n", "episodes", "horizon", "per_call"), [
    (7, 4, 5, 2), (6, 4, 5, 3), (5, 1, 3, 1), (9, 2, 2, 4),
])
def test_a_long_call_runs_in_chunks_with_the_numbers_of_one_call(monkeypatch, kern, n, episodes,
                                                                 horizon, per_call):
    dom, b = domain(horizon=horizon), batch(n, np.random.default_rng(n + 1))
    whole = sim.simulate(dom, b, episodes, seed=3, iteration=5, crn=True)
    kern.calls.clear()
    monkeypatch.setattr(sim, "CHUNK_STEPS", per_call * episodes * horizon)
    ticks = []
    with sim.interrupt_check(lambda: ticks.append(len(kern.calls))):
        chunked = sim.simulate(dom, b, episodes, seed=3, iteration=5, crn=True)
    np.testing.assert_array_equal(chunked.returns, whole.returns)
    np.testing.assert_array_equal(chunked.lengths, whole.lengths)
    assert chunked.returns.dtype == np.float64 and chunked.lengths.dtype == np.int64
    offsets = [c[-1] for c in kern.calls]
    assert offsets == list(range(0, n, per_call))
    assert [c[2].shape[0] for c in kern.calls] == [min(per_call, n - o) for o in offsets]
    assert all(c[1] == ("p", 1) and c[5:10] == (episodes, horizon, 0.5, 3, 5) for c in kern.calls)
    assert ticks == list(range(1, len(offsets) + 1))  # after every chunk
    assert sim._INTERRUPT_CHECKS == []


def test_local_offset_shifts_every_chunk(monkeypatch, kern):
    dom, b = domain(horizon=2), batch(5)
    monkeypatch.setattr(sim, "CHUNK_STEPS", 2 * 3 * 2)
    sim.simulate_local(dom, b, 3, 1, 0, False, offset=10)
    assert [c[-1] for c in kern.calls] == [10, 12, 14]
    kern.calls.clear()
    sim.simulate_local(dom, b, 3, 1, 0, False)  # offset 0 by default
    assert [c[-1] for c in kern.calls] == [0, 2, 4]


def test_an_interrupt_check_stops_between_chunks_and_is_removed(monkeypatch, kern):
    monkeypatch.setattr(sim, "CHUNK_STEPS", 2 * 6)

    def stop():
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt), sim.interrupt_check(stop):
        sim.simulate(domain(), batch(6), 2)
    assert len(kern.calls) == 1 and sim._INTERRUPT_CHECKS == []
    # several checks, all called; a check added by a check does not run in the same round
    order = []
    with sim.interrupt_check(lambda: order.append("a")), sim.interrupt_check(
            lambda: order.append("b")):
        sim.simulate(domain(), batch(2), 2)
    assert order == ["a", "b", "a", "b"]
    # a call that fits in one chunk is one kernel call, with no checks after it
    order.clear()
    monkeypatch.setattr(sim, "CHUNK_STEPS", 2 * 6 * 2)  # exactly 2 samples of 2 episodes
    with sim.interrupt_check(lambda: order.append("c")):
        sim.simulate(domain(), batch(2), 2)
    assert order == []


def test_simulate_refuses_before_any_work(kern):
    with pytest.raises(ValidationError, match="^n_episodes must be at least 1, got 0$"):
        sim.simulate(domain(), batch(2), 0)
    with pytest.raises(ValidationError, match="controller has 3 agents"):
        sim.simulate(domain(), batch(2, agents=3), 0)  # the batch first
    with pytest.raises(ConfigError, match="seed"):
        sim.simulate(domain(), batch(2), 1, seed=-3)
    with pytest.raises(ConfigError, match="^toy: horizon must be a positive integer, got 0$"):
        sim.simulate(domain(horizon=0), batch(2), 1)
    assert kern.calls == []


def test_simulate_hands_a_python_domain_or_a_backend_the_call(kern):
    calls = []
    runner = SimpleNamespace(simulate=lambda *a: calls.append(("runner", *a)) or "r")
    backend = SimpleNamespace(simulate=lambda *a: calls.append(("backend", *a)) or "b")
    b = batch(2)
    dom = domain(runner=runner)
    assert sim.simulate(dom, b, 4, seed=2, iteration=3, crn=True, backend="bk") == "r"
    assert calls == [("runner", dom, b, 4, 2, 3, True, "bk")]
    calls.clear()
    dom = domain()
    assert sim.simulate(dom, b, 4, seed=2, iteration=3, crn=True, backend=backend) == "b"
    assert calls == [("backend", dom, b, 4, 2, 3, True)]
    assert kern.calls == []


# --- the stochastic policy and the trace -------------------------------------------------------

def test_simulate_stochastic_counts_one_controller(monkeypatch, kern):
    monkeypatch.setattr(sim, "MAX_SIMULATIONS", 3)
    dist = ControllerDistribution.uniform(2, 2, 3, 2)
    assert sim.simulate_stochastic(domain(), dist, 3).returns.shape == (1, 3)
    with pytest.raises(ValidationError, match="^1 controllers x 4 episodes"):
        sim.simulate_stochastic(domain(), dist, 4)


def test_simulate_stochastic(kern):
    dist = ControllerDistribution.uniform(2, 2, 3, 2)
    res = sim.simulate_stochastic(domain(horizon=np.int64(5)), dist, 4, seed=7, iteration=2)
    (call,) = kern.calls
    name, params, a_cdf, n_cdf, s_cdf, *rest = call
    want = dist.cdfs()
    for got, w in zip((a_cdf, n_cdf, s_cdf), want, strict=True):
        np.testing.assert_array_equal(got, w)
    assert rest == [4, 5, 0.5, 7, 2] and [type(x) for x in rest] == [int, int, float, int, int]
    np.testing.assert_array_equal(res.returns, [[7, 8, 9, 10]])
    np.testing.assert_array_equal(res.lengths, [[5, 5, 5, 5]])
    with pytest.raises(ValidationError) as err:
        sim.simulate_stochastic(domain(), ControllerDistribution.uniform(3, 2, 3, 2), 4)
    assert str(err.value) == "controller has 3 agents, domain 'toy' has 2"
    with pytest.raises(ConfigError, match="seed"):
        sim.simulate_stochastic(domain(), dist, 4, seed=-1)
    with pytest.raises(ConfigError, match="^toy: horizon must be a positive integer, got 0$"):
        sim.simulate_stochastic(domain(horizon=0), dist, 4)
    calls = []
    runner = SimpleNamespace(simulate_stochastic=lambda *a: calls.append(a) or "r")
    dom = domain(runner=runner)
    assert sim.simulate_stochastic(dom, dist, 4, 1, 2, backend="bk") == "r"
    assert calls == [(dom, dist, 4, 1, 2, "bk")] and len(kern.calls) == 1


def test_trace_slices_the_recorded_steps(kern):
    b = batch(1)
    c = Controller(b.action[0].astype(np.int32), b.next[0].astype(np.int32),
                   b.start[0].astype(np.int32))
    tr = sim.trace(domain(horizon=5, snapshot_size=3), c, seed=4, episode=6, iteration=2)
    (call,) = kern.calls
    assert call[0] == "trace" and call[1] == ("p", 1)
    np.testing.assert_array_equal(call[2], c.action)
    assert call[5:] == (5, 0.5, 4, 2, 6, 3)
    assert tr.snapshots.shape == (4, 3) and tr.actions.shape == (3, 2)
    grid = np.arange(10).reshape(5, 2)[:3]
    np.testing.assert_array_equal(tr.actions, grid)
    np.testing.assert_array_equal(tr.nodes, grid + 1)
    np.testing.assert_array_equal(tr.started, grid % 2 == 0)
    np.testing.assert_array_equal(tr.done, grid % 3 == 0)
    np.testing.assert_array_equal(tr.obs, grid + 2)
    np.testing.assert_array_equal(tr.rewards, [0, 1, 2])
    assert tr.total == 3.0 and type(tr.total) is float
    for bad, what in (({"seed": -1}, "seed -1"), ({"episode": -2}, "episode index -2")):
        with pytest.raises(ConfigError, match=f"^{what} is outside"):
            sim.trace(domain(), c, **bad)
    with pytest.raises(ConfigError, match="toy: horizon"):
        sim.trace(domain(horizon=0), c)
    with pytest.raises(ValidationError, match="agents"):
        sim.trace(domain(n_agents=3), c)
    calls = []
    dom = domain(runner=SimpleNamespace(trace=lambda *a: calls.append(a) or "t"))
    assert sim.trace(dom, c, 1, 2, 3) == "t" and calls == [(dom, c, 1, 2, 3)]
    assert len(kern.calls) == 1


# --- a Ctrl-C buried in numba's SystemError ------------------------------------------------------

def test_kernel_call_turns_a_buried_ctrl_c_into_keyboard_interrupt():
    assert sim._kernel_call(lambda a, b: a + b, 2, 3) == 5

    def buried(how):
        def fn():
            try:
                raise KeyboardInterrupt
            except KeyboardInterrupt as ki:
                if how == "cause":  # SystemError -cause-> RuntimeError -context-> Ctrl-C
                    try:
                        raise RuntimeError("unpickling")
                    except RuntimeError as inner:
                        raise SystemError("result with an exception set") from inner
                try:  # SystemError -context-> RuntimeError -cause-> Ctrl-C
                    raise RuntimeError("unpickling") from ki
                except RuntimeError:
                    raise SystemError("result with an exception set") from None
        return fn

    with pytest.raises(KeyboardInterrupt) as err:
        sim._kernel_call(buried("context"))
    assert err.value.__cause__ is None and err.value.__suppress_context__
    with pytest.raises(KeyboardInterrupt):
        sim._kernel_call(buried("cause"))

    def plain():
        raise SystemError("other")

    with pytest.raises(SystemError, match="other"):
        sim._kernel_call(plain)
