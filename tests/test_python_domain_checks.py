"""A user's simulator and the pool around it: the output checks at their bounds, the
declared return range, cached objects that must belong to one domain, and the
stochastic controller's random stream against its exact distribution.

Agents differ (2 and 3 macro-observations, 3 and 2 macro-actions), so a check that
reads agent 0's counts for every agent fails here.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import replace

import numpy as np
import pytest

from echo_sim import NAMES, OBS, echo_domain
from stratagem.controller import ControllerDistribution, SampleBatch
from stratagem.domains import python_pool
from stratagem.domains.python import PythonDomainError, check_transition
from stratagem.domains.python_pool import PythonPool
from stratagem.engine import simulate, simulate_stochastic


@pytest.fixture(scope="module")
def pool():
    """Two worker processes shared by this file's tests (starting them is the slow part)."""
    with PythonPool(2) as p:
        yield p


# --- the output checks at their bounds --------------------------------------------------


@pytest.mark.parametrize("agent,obs,ok", [
    ("a", 0, True), ("a", 1, True), ("a", 2, False), ("a", -1, False),
    ("b", 2, True), ("b", 3, False), ("b", -1, False), ("b", np.int64(2), True),
    ("b", np.array(1), True), ("a", True, False), ("a", 1.0, False),
])
def test_a_macro_observation_must_be_an_index_of_that_agents_own_range(agent, obs, ok):
    d = echo_domain()
    out = ({agent: obs}, 0.5, False)
    if ok:
        assert check_transition(d, out, "here") == ({NAMES.index(agent): int(obs)}, 0.5, False, 1)
    else:
        n = len(OBS[NAMES.index(agent)])
        with pytest.raises(PythonDomainError,
                           match=rf"^here, agent '{agent}': macro-observation .* is not an index "
                                 rf"in \[0, {n}\) \({n} macro-observations\)$"):
            check_transition(d, out, "here")


@pytest.mark.parametrize("reward,steps,ok", [
    (0.0, 1, True), (-1e300, 5, True), (np.float32(2.5), np.int64(2), True),
    (math.inf, 1, False), (-math.inf, 1, False), (math.nan, 1, False),
    (1.0, 0, False), (1.0, -1, False), (True, 1, False),
])
def test_reward_and_steps_at_their_bounds(reward, steps, ok):
    d = echo_domain()
    out = ({"a": 0}, reward, False, steps)
    if ok:
        _, r, _, s = check_transition(d, out, "here")
        assert r == float(reward) and s == int(steps)
    else:
        with pytest.raises(PythonDomainError, match="^here: (reward|steps) must be"):
            check_transition(d, out, "here")


def deterministic(domain, acts) -> SampleBatch:
    """A batch of one-node controllers: agent k always plays ``acts[k]``."""
    n = len(acts)
    return SampleBatch(np.array(acts, dtype=np.int64).reshape(1, n, 1),
                       np.zeros((1, n, 1, domain.n_obs), dtype=np.int64),
                       np.zeros((1, n), dtype=np.int64))


def test_a_return_outside_the_declared_reward_range_stops_the_run():
    # a = 2, b = 1: steps pay 5, 30, 180 (discount 1): the return is 215
    inside = echo_domain(3, reward_range=(0.0, 215.0))
    assert simulate(inside, deterministic(inside, (2, 1)), 3, seed=1).returns.tolist() == [[215.0] * 3]
    low = echo_domain(3, reward_range=(216.0, 300.0))
    with pytest.raises(PythonDomainError, match=r"^python domain 'echo', episode 0 of sample 0 .*"
                       r"return 215 lies outside the domain's reward_range \[216, 300\]"):
        simulate(low, deterministic(low, (2, 1)), 3, seed=1)
    high = echo_domain(3, reward_range=(0.0, 214.9))
    with pytest.raises(PythonDomainError, match=r"reward_range \[0, 214.9\]"):
        simulate(high, deterministic(high, (2, 1)), 3, seed=1)
    # rounding at the edge is no error; no declared range, no check
    edge = echo_domain(3, scale=0.1, reward_range=(0.0, 21.5))
    assert simulate(edge, deterministic(edge, (2, 1)), 2, seed=1).returns[0, 0] == \
        pytest.approx(21.5)
    free = echo_domain(3)
    assert simulate(free, deterministic(free, (2, 1)), 2, seed=1).returns[0, 0] == 215.0


# --- cached objects belong to one domain ------------------------------------------------


_FACTORY = '''
import sys
sys.path.insert(0, {tests!r})
from echo_sim import echo_domain


def make(scale=1.0):
    return echo_domain(2, float(scale))
'''


def test_a_worker_never_reuses_another_recipes_domain_under_the_same_key(tmp_path):
    """A key names the sender's object (its id), which comes back for a new domain once the
    old one is gone: the worker's cached domain must be the one of this recipe."""
    from pathlib import Path

    (tmp_path / "echo_spec.py").write_text(_FACTORY.format(tests=str(Path(__file__).parent)))
    spec = f"{tmp_path / 'echo_spec.py'}:make"
    b = deterministic(echo_domain(), (2, 1))
    tables = (b.action, b.next, b.start)
    got = []
    for scale in (1.0, 10.0, 1.0):
        recipe = python_pool._Recipe(spec, {"scale": scale})
        r, _ = python_pool.run_chunk(recipe, "same-key", "batch", tables, 0, 1, 1, 0, 0, False, 0)
        got.append(float(r[0]))
    assert got == [35.0, 350.0, 35.0]  # (2 + 3) + (2 + 3) * 6, times the scale


def test_two_domains_on_one_pool_keep_their_own_simulators(monkeypatch, tmp_path, pool):
    """Every chunk sent under one key (as when the sender's ids are reused): each domain's
    episodes still come from its own simulator, in worker processes."""
    from pathlib import Path

    from stratagem.domains.python import load_domain_spec

    (tmp_path / "echo_spec2.py").write_text(_FACTORY.format(tests=str(Path(__file__).parent)))
    spec = f"{tmp_path / 'echo_spec2.py'}:make"
    real = python_pool._sendable
    monkeypatch.setattr(python_pool, "_sendable", lambda d: (real(d)[0], "one-key"))
    for scale in (1.0, 10.0, 1.0, 3.0):
        d = load_domain_spec(spec, scale=scale)
        r = simulate(d, deterministic(d, (2, 1)), 8, seed=0, backend=pool).returns
        assert (r == 35.0 * scale).all(), (scale, r)


def test_the_local_simulator_cache_is_per_factory():
    one, ten = echo_domain(2, 1.0), echo_domain(2, 10.0)  # same name, different factories
    for d, want in ((one, 35.0), (ten, 350.0), (one, 35.0)):
        assert simulate(d, deterministic(d, (2, 1)), 2, seed=0).returns[0, 0] == want


# --- the stochastic controller's random stream ------------------------------------------


def random_distribution(domain, seed: int, nodes: int = 2) -> ControllerDistribution:
    rng = np.random.default_rng(seed)
    base = ControllerDistribution.uniform(2, nodes, domain.n_actions, domain.n_obs,
                                          domain.action_mask(), domain.obs_counts(),
                                          learn_start=True)
    return replace(base, p_action=rng.random(base.p_action.shape) + 0.2,
                   p_next=rng.random(base.p_next.shape) + 0.2,
                   p_start=rng.random(base.p_start.shape) + 0.2).normalised()


def exact_return_distribution(dist: ControllerDistribution) -> dict[float, float]:
    """Probability of each two-step return of ``Echo`` under ``dist``, by enumeration."""
    pa, pn, ps = dist.p_action, dist.p_next, dist.p_start
    out: dict[float, float] = {}
    q = pa.shape[1]
    for qa, qb, a0, b0 in itertools.product(range(q), range(q), range(3), range(2)):
        p0 = ps[0, qa] * ps[1, qb] * pa[0, qa, a0] * pa[1, qb, b0]
        oa, ob = a0 % 2, (a0 + b0) % 3
        for ra, rb, a1, b1 in itertools.product(range(q), range(q), range(3), range(2)):
            p = p0 * pn[0, qa, oa, ra] * pn[1, qb, ob, rb] * pa[0, ra, a1] * pa[1, rb, b1]
            ret = float((a0 + 3 * b0) + 6 * (a1 + 3 * b1))
            out[ret] = out.get(ret, 0.0) + p
    return out


@pytest.mark.parametrize("seed", [0, 1])
def test_a_stochastic_controller_draws_its_tables_probabilities_episode_by_episode(seed):
    """The simulator has no randomness: every difference between episodes is the
    controller's draws (start node, actions, next nodes), which must follow its tables
    (a chi-square test against the exact distribution of the 36 possible returns)."""
    d = echo_domain(2)
    dist = random_distribution(d, seed)
    exact = exact_return_distribution(dist)
    assert sum(exact.values()) == pytest.approx(1.0)
    n = 3000
    r = simulate_stochastic(d, dist, n, seed=seed).returns[0]
    keys = sorted(exact)
    seen = np.array([(r == k).sum() for k in keys])
    assert seen.sum() == n  # every return is one of the possible ones
    from scipy import stats

    p = stats.chisquare(seen, n * np.array([exact[k] for k in keys])).pvalue
    assert p > 1e-3, p


def test_a_stochastic_controllers_stream_is_the_seeds_and_not_the_workers(pool):
    d = echo_domain(2)
    dist = random_distribution(d, 4)
    a = simulate_stochastic(d, dist, 400, seed=7).returns
    assert len(np.unique(a)) > 10  # episodes differ
    np.testing.assert_array_equal(a, simulate_stochastic(d, dist, 400, seed=7).returns)
    assert (a != simulate_stochastic(d, dist, 400, seed=8).returns).mean() > 0.5
    assert (a != simulate_stochastic(d, dist, 400, seed=7, iteration=1).returns).mean() > 0.5
    np.testing.assert_array_equal(
        a, simulate_stochastic(d, dist, 400, seed=7, backend=pool).returns)


_STUB_DOMAIN = '''
def make_state(params):
    return {tag!r}


def reset(params, state, rng):
    return None


def step(params, state, actions, started, obs, done, rng):
    return 0.0, True


def snapshot(params, state, out):
    return None
'''


def test_each_domain_module_gets_its_own_compiled_kernels(tmp_path, monkeypatch):
    """The kernel module of a domain imports that domain's functions: two modules whose
    names agree once dots become underscores, and an edit of a module, never share one."""
    import importlib

    from stratagem.engine import kernel

    monkeypatch.setenv("STRATAGEM_KERNEL_DIR", str(tmp_path / "kernels"))
    monkeypatch.setattr(kernel, "_LOADED", {})
    monkeypatch.syspath_prepend(str(tmp_path))
    for package, module in (("doma", "x_y"), ("doma_x", "y")):
        (tmp_path / package).mkdir()
        (tmp_path / package / "__init__.py").write_text("")
        (tmp_path / package / f"{module}.py").write_text(_STUB_DOMAIN.format(tag=package))
    a, b = kernel.kernels_for("doma.x_y"), kernel.kernels_for("doma_x.y")
    assert a is not b and a.__name__ != b.__name__
    assert a.make_state is importlib.import_module("doma.x_y").make_state
    assert b.make_state(None) == "doma_x"
    assert kernel.kernels_for("doma.x_y") is a  # loaded once per process
    files = sorted(p.name for p in (tmp_path / "kernels").glob("*.py"))
    assert len(files) == 2
    # an edited domain gets a kernel file of its own (a new process would load it)
    (tmp_path / "doma" / "x_y.py").write_text(_STUB_DOMAIN.format(tag="edited"))
    monkeypatch.setattr(kernel, "_LOADED", {})
    kernel.kernels_for("doma.x_y")
    assert len(list((tmp_path / "kernels").glob("*.py"))) == 3
