"""Python domains: the protocol, the pool, seeds across worker counts, errors, adapters."""

from __future__ import annotations

import os
import random
import time

import numpy as np
import pytest

from conftest import load_problem
from stratagem import gdice
from stratagem.controller import Controller, ControllerDistribution
from stratagem.domains.python import PythonDomain, PythonDomainError, load_domain_spec, python_domain
from stratagem.domains.python_pool import PythonPool, episode_return, episode_seed
from stratagem.domains.python_tabular import tabular_python_domain
from stratagem.engine import simulate, simulate_stochastic, trace
from stratagem.engine.rng import stream_key
from stratagem.errors import ConfigError, StratagemError
from stratagem.executor import TeamExecutor
from stratagem.training import train

GAMMA = 0.9
NAMES = ("a", "b")


class Relay:
    """Two agents acting asynchronously: macro-action m lasts m + 1 primitive steps.

    The reward of a primitive step is random plus 0.1 per running macro-action
    index; a macro-action's end brings one of 3 random observations; from step 12
    on, each step ends the episode with probability 0.2. ``fault`` plants a bad
    behaviour at the third simulator call of every episode.
    """

    def __init__(self, fault: str | None = None, fail_after: int | None = None):
        self.fault, self.fail_after, self.calls_total = fault, fail_after, 0

    def reset(self, seed):
        if self.fault == "hang-reset":
            time.sleep(30)
        self.rng = random.Random(seed)
        self.left = dict.fromkeys(NAMES, 0)
        self.act = dict.fromkeys(NAMES, 0)
        self.t = self.calls = 0

    def step(self, actions):
        self.calls += 1
        self.calls_total += 1
        if self.fail_after is not None and self.calls_total > self.fail_after:
            raise RuntimeError("the simulator's server went away")
        if self.calls == 3 and self.fault == "raise":
            raise ValueError("boom")
        if self.calls == 3 and self.fault == "hang":
            time.sleep(30)
        if self.calls == 3 and self.fault == "exit":
            os._exit(3)  # a simulator that takes its process down
        for name, m in actions.items():
            self.left[name], self.act[name] = m + 1, m
        reward, weight, steps = 0.0, 1.0, 0
        while True:
            reward += weight * (self.rng.random() + 0.1 * sum(self.act.values()))
            weight *= GAMMA
            steps += 1
            self.t += 1
            ended = {}
            for name in NAMES:
                self.left[name] -= 1
                if self.left[name] == 0:
                    ended[name] = self.rng.randrange(3)
            if self.t >= 12 and self.rng.random() < 0.2:
                return {}, reward, True, steps
            if self.calls == 3 and self.fault == "badobs" and ended:
                return {**ended, "b": 7}, reward, False, steps
            if self.calls == 3 and self.fault == "notuple":
                return [ended, reward]
            if self.calls == 3 and self.fault == "nobody":
                return {}, reward, False, steps
            if ended:
                return ended, reward, False, steps


def relay_domain(fault=None, time_limit=10.0, fail_after=None) -> PythonDomain:
    from functools import partial

    return python_domain("relay", partial(Relay, fault, fail_after), NAMES,
                         (("m0", "m1", "m2"), ("m0", "m1")), (("o0", "o1", "o2"),) * 2,
                         horizon=20, discount=GAMMA, time_limit=time_limit)


def random_batch(domain, n=4, nodes=3, seed=0):
    dist = ControllerDistribution.uniform(domain.n_agents, nodes, domain.n_actions, domain.n_obs,
                                          domain.action_mask(), domain.obs_counts())
    return dist.sample(n, np.random.default_rng(seed))


def test_episode_seed_is_the_engines_stream_key():
    for args in [(0, 0, 0, 0), (7, 3, 11, 999), (2**40, 2**31 - 1, 5, 2**20)]:
        assert episode_seed(*args) == int(stream_key(*args))


def test_python_tabular_domain_agrees_with_the_numba_engine():
    model = load_problem("dectiger", 0.9)
    batch = random_batch(model.to_domain(15), n=2, seed=3)
    numba = simulate(model.to_domain(horizon=15), batch, 1500, seed=1)
    python = simulate(tabular_python_domain(model, horizon=15), batch, 1500, seed=1)
    diff = numba.mean - python.mean
    se = np.hypot(numba.stderr, python.stderr)
    assert np.all(np.abs(diff) < 4 * se), (numba.mean, python.mean, se)
    assert np.all(python.lengths == 15)


@pytest.mark.slow  # over a second (docs/testing.md)
def test_the_same_seed_gives_the_same_numbers_for_one_and_two_workers():
    domain = relay_domain()
    batch = random_batch(domain, n=3)
    one = simulate(domain, batch, 12, seed=5, iteration=2)
    with PythonPool(2, progress=True) as pool:
        two = simulate(domain, batch, 12, seed=5, iteration=2, backend=pool)
        crn2 = simulate(domain, batch, 12, seed=5, crn=True, backend=pool)
        dist = ControllerDistribution.uniform(2, 3, 3, 3, domain.action_mask(), domain.obs_counts())
        stoch2 = simulate_stochastic(domain, dist, 30, seed=4, backend=pool)
    np.testing.assert_array_equal(one.returns, two.returns)
    np.testing.assert_array_equal(one.lengths, two.lengths)
    np.testing.assert_array_equal(simulate(domain, batch, 12, seed=5, crn=True).returns, crn2.returns)
    np.testing.assert_array_equal(simulate_stochastic(domain, dist, 30, seed=4).returns, stoch2.returns)
    assert len(np.unique(one.returns)) > 30  # episodes and samples do differ
    assert not np.array_equal(one.returns, simulate(domain, batch, 12, seed=6, iteration=2).returns)
    assert np.all(one.lengths <= domain.horizon)


def test_an_episode_replays_through_the_executor_and_the_engine():
    domain = relay_domain()
    batch = random_batch(domain, n=1, seed=9)
    c = Controller(*batch.take(0),
                   agent_names=domain.agent_names, action_names=domain.action_names,
                   obs_names=domain.obs_names)
    res = simulate(domain, c, 5, seed=3)
    env = domain.factory()
    for e in range(5):
        team = TeamExecutor(c)
        env.reset(episode_seed(3, 0, 0, e))
        acts = team.reset()
        deciding, total, weight, t = list(NAMES), 0.0, 1.0, 0
        while t < domain.horizon:
            index = [domain.action_names[k].index(acts[k]) for k in range(2)]
            obs, r, done, steps = env.step({a: index[NAMES.index(a)] for a in deciding})
            total += weight * r
            weight *= GAMMA**steps
            t += steps
            if done:
                break
            deciding = sorted(obs)
            acts = team.act([obs.get(a) for a in NAMES])
        assert total == pytest.approx(res.returns[0, e], rel=1e-12)
        assert episode_return(domain, c, seed=3, episode=e)[0] == res.returns[0, e]


def test_gdice_trains_on_a_python_domain_and_a_failed_run_resumes(tmp_path):
    config = gdice.GDiceConfig(n_nodes=2, iterations=4, n_samples=8, n_elites=2, n_episodes=6,
                               final_episodes=20, seed=1)
    whole = train(relay_domain(), config)
    # the simulator fails during iteration 3 (calls: about 8 samples x 6 episodes x 8 per iteration)
    with pytest.raises(PythonDomainError, match="step raised RuntimeError"):
        train(relay_domain(fail_after=800), config, run_dir=tmp_path)
    resumed = train(relay_domain(), config, run_dir=tmp_path, resume=True)
    assert 1 <= sum(1 for _ in open(tmp_path / "metrics.jsonl")) <= 4
    np.testing.assert_array_equal(resumed.controller.action, whole.controller.action)
    np.testing.assert_array_equal(resumed.controller.next, whole.controller.next)
    assert resumed.value == whole.value
    assert whole.state.history[-1]["best_ever"] >= whole.state.history[0]["elite_mean"]


@pytest.mark.parametrize("fault, pattern", [
    ("raise", r"episode 0 of sample 0 \(seed 2, iteration 0\), step 2 \(agents deciding: .*\): "
              r"step raised ValueError: boom"),
    ("badobs", r"episode 0 of sample 0 .*step 2, agent 'b': macro-observation 7 is not an index "
               r"in \[0, 3\)"),
    ("notuple", r"episode 0 of sample 0 .*step 2: step must return \(observations, reward, done"),
    ("nobody", r"episode 0 of sample 0 .*step 2: no agent's macro-action ended"),
])
def test_a_faulty_simulator_gets_an_error_naming_episode_step_and_agent(fault, pattern):
    with pytest.raises(PythonDomainError, match=pattern):
        simulate(relay_domain(fault), random_batch(relay_domain()), 3, seed=2)


@pytest.mark.slow  # over a second (docs/testing.md)
def test_a_hung_simulator_is_stopped_by_the_time_limit_here_and_in_a_worker():
    domain = relay_domain("hang", time_limit=0.5)
    pattern = r"episode 0 of sample 0 .*time limit of 0.5 s, in step 2"
    t0 = time.monotonic()
    with pytest.raises(PythonDomainError, match=pattern):
        simulate(domain, random_batch(domain, n=1), 2, seed=2)
    with PythonPool(2) as pool, pytest.raises(PythonDomainError, match="time limit of 0.5 s"):
        simulate(domain, random_batch(domain, n=2), 2, seed=2, backend=pool)
    assert time.monotonic() - t0 < 25  # not the 30 s of the hang


@pytest.mark.slow  # over a second (docs/testing.md)
def test_a_simulator_hung_in_reset_is_reported_in_reset_here_and_in_a_worker():
    domain = relay_domain("hang-reset", time_limit=0.5)
    pattern = r"episode 0 of sample 0 .*time limit of 0.5 s, in reset;"
    t0 = time.monotonic()
    with pytest.raises(PythonDomainError, match=pattern):
        simulate(domain, random_batch(domain, n=1), 2, seed=2)
    # in the pool every episode hangs: whichever worker's limit runs out first is reported
    in_pool = r"episode [01] of sample [01] .*time limit of 0.5 s, in reset;"
    with PythonPool(2) as pool, pytest.raises(PythonDomainError, match=in_pool):
        simulate(domain, random_batch(domain, n=2), 2, seed=2, backend=pool)
    assert time.monotonic() - t0 < 25  # not the 30 s of the hang


@pytest.mark.slow  # over a second (docs/testing.md)
def test_a_worker_process_that_dies_gets_a_clear_error_and_the_pool_recovers():
    with PythonPool(2) as pool:
        with pytest.raises(PythonDomainError, match="a worker process died"):
            simulate(relay_domain("exit"), random_batch(relay_domain(), n=2), 2, backend=pool)
        domain = relay_domain()
        batch = random_batch(domain, n=5)
        np.testing.assert_array_equal(simulate(domain, batch, 3, seed=1, backend=pool).returns,
                                      simulate(domain, batch, 3, seed=1).returns)


def test_pettingzoo_adapter_runs_a_python_domain_and_replays_the_engine():
    pytest.importorskip("pettingzoo")
    from pettingzoo.test import parallel_api_test

    from stratagem.integrations.pettingzoo import MacroActionParallelEnv

    domain = relay_domain()
    parallel_api_test(MacroActionParallelEnv(domain, seed=1), num_cycles=200)
    batch = random_batch(domain, n=1, seed=4)
    action, nxt, start = (t[0] for t in (batch.action, batch.next, batch.start))
    res = simulate(domain, batch, 4, seed=8)
    env = MacroActionParallelEnv(domain, seed=8)
    for e in range(4):
        obs, infos = env.reset()
        nodes = list(start)
        total = 0.0
        while env.agents:
            acts = {a: int(action[k, nodes[k]]) for k, a in enumerate(NAMES) if infos[a]["mac_done"]}
            obs, rewards, _, _, infos = env.step(acts)
            total += rewards["a"]
            for k, a in enumerate(NAMES):
                if infos[a]["mac_done"]:
                    nodes[k] = nxt[k, nodes[k], obs[a]]
        assert total == pytest.approx(res.returns[0, e], rel=1e-12)
        assert env.t == res.lengths[0, e]


def test_load_domain_spec_finds_factories_and_explains_mistakes(tmp_path):
    spec = tmp_path / "my_sim.py"
    spec.write_text("from test_python_domain import relay_domain\n"
                      "def make(time_limit=10.0):\n    return relay_domain(time_limit=time_limit)\n"
                      "def bad():\n    return 3\nNOT_CALLABLE = 1\n")
    d = load_domain_spec(f"{spec}:make", time_limit=3.0)
    assert isinstance(d, PythonDomain) and d.time_limit == 3.0
    assert load_domain_spec("stratagem.domains.ctf:make_domain").n_agents >= 1
    for bad, pattern in [("nocolon", "expected MODULE:FACTORY"),
                         ("no_such_module_xyz:f", "cannot import 'no_such_module_xyz'"),
                         (f"{tmp_path}/missing.py:f", "no file"),
                         (f"{spec}:absent", "has no 'absent'"),
                         (f"{spec}:NOT_CALLABLE", "not a function"),
                         (f"{spec}:bad", "returned a int, expected a stratagem Domain")]:
        with pytest.raises(ConfigError, match=pattern):
            load_domain_spec(bad)
    with pytest.raises(ConfigError, match="unexpected keyword"):
        load_domain_spec(f"{spec}:make", horizon=3)


def test_bad_settings_are_refused():
    with pytest.raises(ConfigError, match="factory must be callable"):
        python_domain("x", 3, NAMES, (("m",),) * 2, (("o",),) * 2, horizon=5)
    with pytest.raises(ConfigError, match="horizon"):
        python_domain("x", Relay, NAMES, (("m",),) * 2, (("o",),) * 2, horizon=0)
    with pytest.raises(ConfigError, match="workers"):
        PythonPool(0)
    with pytest.raises(StratagemError, match="python domain 'relay'.*agent 'b'"):
        trace(relay_domain("badobs"), Controller(np.zeros((2, 1), int), np.zeros((2, 1, 3), int),
                                                 np.zeros(2, int)))


def test_trace_records_a_python_domain_episode_step_by_step():
    domain = relay_domain()
    c = Controller(*random_batch(domain, n=1, seed=2).take(0))
    res = simulate(domain, c, 3, seed=4)
    for e in range(3):
        tr = trace(domain, c, seed=4, episode=e)
        assert len(tr.rewards) == res.lengths[0, e]
        assert np.sum(tr.rewards * GAMMA ** np.arange(len(tr.rewards))) == pytest.approx(
            res.returns[0, e], rel=1e-12)
        assert tr.started[0].all() and np.array_equal(tr.started[1:], tr.done[:-1])
        assert np.all(tr.actions == np.take_along_axis(c.action, tr.nodes.T, axis=1).T)


@pytest.mark.slow  # starting Ray takes ~20 s here
@pytest.mark.ray
def test_ray_tasks_give_the_numbers_of_local_workers():
    pytest.importorskip("ray", reason="the Ray extra is not installed (pip install 'stratagem[ray]')")
    from stratagem.engine.backends import RayBackend

    domain = relay_domain()
    batch = random_batch(domain, n=3)
    backend = RayBackend(num_cpus=2, chunks=3)
    try:
        remote = simulate(domain, batch, 10, seed=5, iteration=1, backend=backend)
        with pytest.raises(PythonDomainError, match="step raised ValueError: boom"):
            simulate(relay_domain("raise"), batch, 2, seed=5, backend=backend)
    finally:
        backend.shutdown()
    local = simulate(domain, batch, 10, seed=5, iteration=1)
    np.testing.assert_array_equal(remote.returns, local.returns)
    np.testing.assert_array_equal(remote.lengths, local.lengths)


def test_a_pool_progress_bar_gives_way_to_the_training_bar(tmp_path):
    config = gdice.GDiceConfig(n_nodes=2, iterations=2, n_samples=4, n_elites=2, n_episodes=2,
                               final_episodes=4, seed=1)
    with PythonPool(1, progress=True) as pool:
        result = train(relay_domain(), config, backend=pool, progress=True)
    assert result.state.iteration == 2


def test_make_backend_builds_a_pool_that_also_runs_numba_domains():
    from stratagem.domains.python_pool import PythonPool as make_pool

    pool = make_pool(workers=1)
    assert isinstance(pool, PythonPool) and pool.workers == 1
    domain = load_problem("dectiger", 0.9).to_domain(horizon=5)
    batch = random_batch(domain, n=2)
    np.testing.assert_array_equal(simulate(domain, batch, 10, seed=1, backend=pool).returns,
                                  simulate(domain, batch, 10, seed=1).returns)


_LAMBDA_FACTORY = '''
from functools import partial

from stratagem.domains.dpomdp import load_dpomdp, problem_path
from stratagem.domains.python_tabular import tabular_python_domain


def make(horizon=6):
    base = tabular_python_domain(load_dpomdp(problem_path("dectiger")).with_discount(0.9),
                                 horizon=int(horizon))
    factory = base.factory
    # a lambda: the standard pickler cannot send it to worker processes
    return base.__class__(**{**base.__dict__, "params": (lambda: factory(), *base.params[1:])})
'''


def test_a_domain_with_closures_reaches_workers_as_its_recipe(tmp_path):
    """Workers rebuild a load_domain_spec domain from (spec, args): no object, no bytes loaded;
    built any other way, a domain the transport cannot send is refused up front."""
    (tmp_path / "lam.py").write_text(_LAMBDA_FACTORY)
    domain = load_domain_spec(f"{tmp_path / 'lam.py'}:make", horizon=6)
    assert domain.info["recipe"] == (f"{(tmp_path / 'lam.py').resolve()}:make", {"horizon": 6})
    batch = random_batch(domain, n=3)
    with PythonPool(1) as one, PythonPool(2) as two:
        np.testing.assert_array_equal(simulate(domain, batch, 40, seed=2, backend=one).returns,
                                      simulate(domain, batch, 40, seed=2, backend=two).returns)
        bare = domain.__class__(**{**domain.__dict__, "info": {}})
        with pytest.raises(ConfigError, match="cannot be sent to worker processes"):
            simulate(bare, batch, 40, seed=2, backend=two)


def test_a_backend_is_taken_by_its_type_not_by_a_name_it_claims():
    """A PythonPool runs itself, the local backend the default pool; anything else, even
    an object named "ray" or "local", is refused with the kinds that work."""
    from types import SimpleNamespace

    from stratagem.domains import python_pool
    from stratagem.engine.backends import LocalBackend
    from stratagem.errors import ConfigError

    pool = python_pool.PythonPool(workers=1)
    assert python_pool._runner(pool) == pool.run
    assert python_pool._runner(LocalBackend()) == python_pool.default_pool().run
    assert python_pool._runner(None) == python_pool.default_pool().run
    for name in ("ray", "local", "pool"):
        with pytest.raises(ConfigError, match=f"backend '{name}' cannot run a python domain"):
            python_pool._runner(SimpleNamespace(name=name))
