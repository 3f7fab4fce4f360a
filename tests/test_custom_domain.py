"""The domain-authoring example (examples/custom_domain.py, docs/domains.md) runs as documented."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
sys.path.insert(0, str(EXAMPLES))  # the engine imports the domain module by name

import custom_domain as patrol  # noqa: E402

from stratagem.controller import Controller, ControllerDistribution  # noqa: E402
from stratagem.engine import simulate, trace  # noqa: E402
from stratagem.engine.rng import new_stream  # noqa: E402
from stratagem.errors import ConfigError  # noqa: E402
from stratagem.gdice import GDiceConfig  # noqa: E402
from stratagem.training import train  # noqa: E402

QUIET, WEST, EAST = range(3)
MOVE_W, MOVE_C, MOVE_E, WATCH = range(4)


def fixed(domain, *actions) -> Controller:
    """One node per guard that repeats ``actions[k]`` forever."""
    n = domain.n_agents
    return Controller(np.array([[a] for a in actions]), np.zeros((n, 1, 3), dtype=np.int64),
                      np.zeros(n, dtype=np.int64), agent_names=domain.agent_names,
                      action_names=domain.action_names, obs_names=domain.obs_names)


@pytest.fixture(scope="module")
def exact_west():
    """The intruder always comes west; no sensor noise."""
    return patrol.make_domain(patrol.PatrolConfig(noise=0.0), tactic="west")


def test_module_is_what_the_engine_imports(exact_west):
    assert exact_west.module == "custom_domain" and exact_west.n_agents == 2
    assert exact_west.action_names[0] == ("Move(W)", "Move(C)", "Move(E)", "Watch")


@pytest.mark.slow  # over a second (docs/testing.md)
def test_hand_worked_catch(exact_west):
    """guard1 Move(W) from C takes 4 steps and catches the intruder at step 3; guard2 Watches.

    t=0..2: guard1 walks 4 -> 3 -> 2 -> 1; the intruder's timer runs 3 -> 0 and at step 3
    (t=2) it appears at cell 1, next to guard1: caught, +10. guard2 (Watch, 3 steps) saw it
    from cell 4 (3 cells away) and ends at t=2 with "west"; guard1 ends at t=3 at the vault.
    """
    rec = trace(exact_west, fixed(exact_west, MOVE_W, WATCH), seed=0)
    assert rec.rewards[:4].tolist() == [0.0, 0.0, 10.0, 0.0]
    assert rec.done[:4, 0].tolist() == [False, False, False, True]  # Move(W): 4 steps
    assert rec.done[:4, 1].tolist() == [False, False, True, False]  # Watch: 3 steps
    assert rec.obs[2, 1] == WEST and rec.obs[3, 0] == WEST
    assert rec.started[3].tolist() == [False, True]  # guard2 chose again right after its end
    guard_cells = rec.snapshots[1:5, 3]
    assert guard_cells.tolist() == [3.0, 2.0, 1.0, 0.0]
    assert rec.snapshots[3, 1] == -1  # the intruder is gone after the catch
    assert len(rec.rewards) == exact_west.horizon  # nobody steals: the horizon ends it
    assert rec.total == 10.0 * 10  # caught every 3 steps: at t = 2, 5, ..., 29


def test_hand_worked_steal(exact_west):
    """Both guards Watch at C: the intruder appears at t=2, lingers 3 steps, steals at t=5."""
    rec = trace(exact_west, fixed(exact_west, WATCH, WATCH), seed=0)
    assert len(rec.rewards) == 6 and rec.rewards.tolist() == [0, 0, 0, 0, 0, -20.0]
    assert rec.obs[2].tolist() == [WEST, WEST]  # seen from C, 3 cells away
    assert rec.obs[5].tolist() == [WEST, WEST]


@pytest.mark.slow  # over a second (docs/testing.md)
def test_functions_called_directly(exact_west):
    """The four functions work from Python too (the PettingZoo adapter calls them so)."""
    d = exact_west
    state = patrol.make_state(d.params)
    rng = new_stream(0)
    patrol.reset(d.params, state, rng)
    acts = np.array([MOVE_C, MOVE_E])
    started = np.ones(2, dtype=np.bool_)
    obs, done = np.zeros(2, dtype=np.int64), np.zeros(2, dtype=np.bool_)
    reward, terminal = patrol.step(d.params, state, acts, started, obs, done, rng)
    assert done.tolist() == [True, False]  # Move(C) from C: one step; Move(E): four
    assert (reward, terminal) == (0.0, False) and obs[0] == QUIET
    out = np.zeros(d.snapshot_size)
    patrol.snapshot(d.params, state, out)
    assert out.tolist() == [1.0, -1.0, 2.0, 4.0, 5.0]


def test_tactics_are_params_not_code():
    west = patrol.make_domain(tactic="west")
    mine = patrol.make_domain(tactic=(0.9, 0.8, 0.1))
    assert [type(p) for p in west.params] == [type(p) for p in mine.params]
    assert mine.name == "patrol-2-custom" and mine.info["tactic_probs"] == (0.9, 0.8, 0.1)
    with pytest.raises(ConfigError, match="three probabilities"):
        patrol.make_domain(tactic=(0.5, 2.0, 0.1))
    with pytest.raises(ConfigError, match="not one of"):
        patrol.make_domain(tactic="sneaky")
    with pytest.raises(ConfigError, match="length must be >= 5"):
        patrol.make_domain(patrol.PatrolConfig(length=3))


def test_alternating_intruder_alternates():
    d = patrol.make_domain(patrol.PatrolConfig(noise=0.0), tactic="alternate")
    firsts = set()
    for episode in range(6):
        rec = trace(d, fixed(d, MOVE_W, MOVE_E), seed=0, episode=episode)
        assert rec.total == 100.0  # the split team catches every appearance at once
        seen = np.flatnonzero(rec.rewards == 10.0)  # caught at t = 2, 5, 8, ...
        seen[0] = 3  # the first is reported when the walks to the vaults end (4 steps)
        # guard1 holds W (Move(W) there lasts one step), guard2 E: who saw it tells the side
        assert rec.done[seen].all()
        west = rec.obs[seen, 0] == WEST
        assert np.array_equal(~west, rec.obs[seen, 1] == EAST)
        assert np.all(west[1:] != west[:-1])  # it alternates
        firsts.add(bool(west[0]))
    assert firsts == {True, False}  # and the first side is drawn


@pytest.mark.slow  # over a second (docs/testing.md)
def test_gdice_beats_random_controllers():
    domain = patrol.make_domain(tactic="alternate")
    randoms = ControllerDistribution.uniform(domain.n_agents, 2, domain.n_actions,
                                             domain.n_obs).sample(40, np.random.default_rng(0))
    random_value = simulate(domain, randoms, 100, seed=1).mean.mean()
    result = train(domain, GDiceConfig(n_nodes=2, iterations=10, n_samples=30, n_elites=4,
                                       n_episodes=30, final_episodes=300, seed=0))
    split = simulate(domain, patrol.split_guards(domain), 300, seed=2).mean[0]
    assert random_value < 20.0
    assert result.value > random_value + 50.0
    assert result.value >= 0.9 * split, (result.value, split)


def test_the_pettingzoo_adapter_runs_it():
    pytest.importorskip("pettingzoo")
    from pettingzoo.test import parallel_api_test

    from stratagem.integrations.pettingzoo import MacroActionParallelEnv

    parallel_api_test(MacroActionParallelEnv(patrol.make_domain(), seed=0), num_cycles=100)
