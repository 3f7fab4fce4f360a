"""Absurd sizes get a checked limit that says how to change it; long calls stop on Ctrl-C (issue 12)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from conftest import load_problem
from stratagem.adversary import SwitchingPrior
from stratagem.controller import ControllerDistribution
from stratagem.engine import simulate, simulate_stochastic, trace
from stratagem.errors import ConfigError, StratagemError
from stratagem.evaluation import check_matrix_size

SRC = str(Path(__file__).resolve().parents[1] / "src")
ENV = {**os.environ, "PYTHONPATH": SRC + os.pathsep + os.environ.get("PYTHONPATH", "")}
sim_mod = sys.modules["stratagem.engine.simulate"]


def _batch(model, n, seed=0, nodes=3):
    dist = ControllerDistribution.uniform(model.n_agents, nodes, max(model.n_actions),
                                          max(model.n_obs))
    return dist.sample(n, np.random.default_rng(seed))


@pytest.mark.parametrize("crn", [False, True])
def test_chunked_simulation_gives_the_numbers_of_one_call(monkeypatch, crn):
    model = load_problem("dectiger")
    domain = model.to_domain(40)
    batch = _batch(model, 7)
    whole = simulate(domain, batch, 25, seed=3, iteration=5, crn=crn)
    calls = []
    real = sim_mod.kernels_for

    def counting(module):
        kern = real(module)

        class Spy:
            def __getattr__(self, name):
                return getattr(kern, name)

            def evaluate(self, *args):
                calls.append(args[1].shape[0])
                return kern.evaluate(*args)

        return Spy()

    monkeypatch.setattr(sim_mod, "kernels_for", counting)
    monkeypatch.setattr(sim_mod, "CHUNK_STEPS", 3 * 25 * 40)  # three samples per kernel call
    chunked = simulate(domain, batch, 25, seed=3, iteration=5, crn=crn)
    assert calls == [3, 3, 1]
    np.testing.assert_array_equal(chunked.returns, whole.returns)
    np.testing.assert_array_equal(chunked.lengths, whole.lengths)
    part = sim_mod.simulate_local(domain, type(batch)(batch.action[2:], batch.next[2:],
                                                      batch.start[2:]), 25, 3, 5, crn, offset=2)
    np.testing.assert_array_equal(part.returns, whole.returns[2:])


def test_interrupt_check_runs_between_chunks_and_can_stop_a_call(monkeypatch):
    model = load_problem("dectiger")
    domain = model.to_domain(10)
    monkeypatch.setattr(sim_mod, "CHUNK_STEPS", 10 * 10)
    seen = []

    def stop():
        seen.append(1)
        if len(seen) == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt), sim_mod.interrupt_check(stop):
        simulate(domain, _batch(model, 5), 10)
    assert len(seen) == 2
    simulate(domain, _batch(model, 5), 10)  # the check is gone afterwards
    assert len(seen) == 2


def test_a_huge_horizon_is_refused_naming_the_limit_and_how_to_raise_it(monkeypatch):
    model = load_problem("dectiger")
    with pytest.raises(ConfigError) as info:
        model.to_domain(10**9)
    msg = str(info.value)
    assert "horizon 1000000000 is more than the limit 100000" in msg
    assert "STRATAGEM_MAX_HORIZON" in msg
    monkeypatch.setenv("STRATAGEM_MAX_HORIZON", "2e9")
    domain = model.to_domain(10**9)  # raised: allowed now
    with pytest.raises(ConfigError, match=r"1000 episodes x horizon 1000000000 = up to "
                                          r"1000000000000 is more than the limit 100000000000 "
                                          r"\(primitive steps, about 6 h .*STRATAGEM_MAX_STEPS"):
        simulate(domain, _batch(model, 1), 1000)
    with pytest.raises(ConfigError, match="STRATAGEM_MAX_STEPS"):
        simulate_stochastic(domain, ControllerDistribution.uniform(2, 2, 3, 2), 1000)
    monkeypatch.setenv("STRATAGEM_MAX_HORIZON", "lots")
    with pytest.raises(ConfigError, match="STRATAGEM_MAX_HORIZON='lots' is not a number"):
        model.to_domain(100)


def test_a_domain_built_around_the_check_is_still_refused_by_the_engine():
    from dataclasses import replace

    model = load_problem("dectiger")
    domain = replace(model.to_domain(10), horizon=10**9)
    with pytest.raises(ConfigError, match="dectiger: horizon 1000000000 is more than"):
        simulate(domain, _batch(model, 1), 1)
    with pytest.raises(ConfigError, match="dectiger: horizon 1000000000"):
        trace(domain, _controller(model), seed=0)


def _controller(model):
    from stratagem.controller import Controller

    b = _batch(model, 1)
    a, n, s = b.take(0)
    return Controller(a, n, s)


def test_an_episode_index_beyond_64_bits_is_refused():
    domain = load_problem("dectiger").to_domain(10)
    c = _controller(load_problem("dectiger"))
    with pytest.raises(ConfigError, match=r"episode index 100000000000000000000 is outside "
                                          r"\[0, 2\*\*63 - 1\]"):
        trace(domain, c, episode=10**20)
    with pytest.raises(ConfigError, match="seed -1 is outside"):
        simulate(domain, c, 10, seed=-1)
    trace(domain, c, episode=2**63 - 1)  # the largest is fine


def test_too_many_switching_weights_are_refused_before_drawing():
    prior = SwitchingPrior(2, 4)
    with pytest.raises(ConfigError) as info:
        prior.draw_many(100_000, np.random.default_rng(0))
    assert "switching weights to draw: 100000 is more than the limit 10000" in str(info.value)
    assert "STRATAGEM_MAX_WEIGHTS" in str(info.value)
    assert len(prior.draw_many(3, np.random.default_rng(0))) == 3


def test_fusion_refuses_too_many_training_opponents():
    from stratagem import gdice
    from stratagem.fusion import fuse

    model = load_problem("dectiger")
    d = model.to_domain(10)
    with pytest.raises(ConfigError, match="training opponents .*: 10001 is more than the limit"):
        fuse([_controller(model)], [d] * 10_001, gdice.GDiceConfig(n_nodes=3))


def test_an_evaluation_matrix_of_ten_million_opponents_is_refused():
    with pytest.raises(ConfigError, match="opponents \\(matrix columns\\): 10000000 is more than"):
        check_matrix_size(3, 10_000_000, 100)
    with pytest.raises(ConfigError, match="simulations, more than MAX_SIMULATIONS"):
        check_matrix_size(1000, 5000, 1000)
    check_matrix_size(3, 6, 1000)
    assert issubclass(ConfigError, StratagemError)


LONG_SIMULATION = textwrap.dedent("""
    import sys
    import numpy as np
    from stratagem.api import load_problem
    from stratagem.controller import ControllerDistribution
    from stratagem.engine import simulate
    model = load_problem("dectiger")
    domain = model.to_domain(1000)
    batch = ControllerDistribution.uniform(2, 3, 3, 2).sample(20000, np.random.default_rng(0))
    simulate(domain, batch, 4, seed=0)  # compile, small
    try:  # "started" inside: a Ctrl-C that lands as it is printed is still caught
        print("started", flush=True)
        simulate(domain, batch, 1000, seed=0)  # 2e10 steps: many minutes in one kernel call
    except KeyboardInterrupt:
        print("stopped", flush=True)
        sys.exit(130)
    print("finished", flush=True)
""")


@pytest.mark.slow  # over a second (docs/testing.md)
def test_ctrl_c_stops_a_long_simulation_between_chunks():
    p = subprocess.Popen([sys.executable, "-c", LONG_SIMULATION], env=ENV, text=True,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert p.stdout.readline().strip() == "started", p.stderr.read()
    p.send_signal(signal.SIGINT)
    try:
        out, err = p.communicate(timeout=90)  # unchunked, this call runs for many minutes
    except subprocess.TimeoutExpired:
        p.kill()
        p.communicate()
        pytest.fail("Ctrl-C did not stop the simulation")
    assert p.returncode == 130 and out.strip() == "stopped", (out, err)


@pytest.mark.slow  # over a second (docs/testing.md)
def test_ctrl_c_stops_a_long_gdice_iteration_with_exit_130(tmp_path):
    """One Ctrl-C in an iteration that would take minutes: exit 130 soon, resumable."""
    out = tmp_path / "run"
    base = [sys.executable, "-m", "stratagem", "solve", "dectiger", "--nodes", "2",
            "--elites", "2", "--episodes", "1000", "--horizon", "1000", "--out", str(out)]
    first = subprocess.run([*base[:-2], "--samples", "4", "--iterations", "1", "--horizon",
                            "10", "--out", str(tmp_path / "warm"), "--quiet"], env=ENV,
                           capture_output=True, text=True, timeout=300)  # compile the kernel
    assert first.returncode == 0, first.stderr
    p = subprocess.Popen([*base, "--samples", "4000", "--iterations", "3"], env=ENV, text=True,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    for line in p.stdout:  # the header line comes just before G-DICE starts
        if "run directory" in line:
            break
    p.send_signal(signal.SIGINT)
    try:
        _, err = p.communicate(timeout=120)  # the iteration alone: 4e9 steps, many minutes
    except subprocess.TimeoutExpired:
        p.kill()
        p.communicate()
        pytest.fail("one Ctrl-C did not stop a long G-DICE iteration")
    assert p.returncode == 130, err
    assert "Traceback" not in err and "interrupted" in err, err
