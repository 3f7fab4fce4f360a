"""The PettingZoo adapter: the parallel API, busy agents, and scores equal to the engine's."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("pettingzoo")

from pettingzoo.test import parallel_api_test  # noqa: E402

from stratagem.controller import Controller  # noqa: E402
from stratagem.domains import ctf  # noqa: E402
from stratagem.domains.tabular import TabularModel  # noqa: E402
from stratagem.engine import simulate  # noqa: E402
from stratagem.errors import ValidationError  # noqa: E402
from stratagem.executor import TeamExecutor  # noqa: E402
from stratagem.gdice import GDiceConfig  # noqa: E402
from stratagem.integrations.pettingzoo import MacroActionParallelEnv  # noqa: E402
from stratagem.training import train  # noqa: E402


@pytest.fixture(scope="module")
def ctf_domain():
    return ctf.make_domain(opponent="E1")


def uneven_model() -> TabularModel:
    """Two agents with different action and observation counts (2 and 3 actions, 3 and 2 obs)."""
    rng = np.random.default_rng(0)
    s, ja, jo = 3, 2 * 3, 3 * 2
    t = rng.dirichlet(np.ones(s), size=(s, ja))
    o = rng.dirichlet(np.ones(jo), size=(ja, s))
    return TabularModel(
        agent_names=("left", "right"), state_names=("s0", "s1", "s2"),
        action_names=(("a0", "a1"), ("b0", "b1", "b2")),
        obs_names=(("x0", "x1", "x2"), ("y0", "y1")),
        T=t, O=o, R=rng.normal(size=(s, ja)), b0=np.full(s, 1 / s), discount=0.95, name="uneven",
    ).validate()


def run_episodes(env: MacroActionParallelEnv, controller: Controller, n: int, seed: int):
    """Returns of ``n`` episodes of a controller driven through the env by TeamExecutor."""
    team = TeamExecutor(controller)
    agents = env.possible_agents
    out = []
    for e in range(n):
        _, infos = env.reset(seed=seed) if e == 0 else env.reset()
        team.reset()
        total = 0.0
        while env.agents:
            actions = {a: team.agents[k].action_index for k, a in enumerate(agents)
                       if infos[a]["mac_done"]}
            obs, rewards, _, _, infos = env.step(actions)
            total += rewards[agents[0]]
            if env.agents:
                team.act([obs[a] if infos[a]["mac_done"] else None for a in agents])
        out.append(total)
    return np.array(out)


def test_parallel_api_test_passes_on_capture_the_flag(ctf_domain):
    parallel_api_test(MacroActionParallelEnv(ctf_domain, seed=1), num_cycles=400)
    parallel_api_test(MacroActionParallelEnv(ctf_domain, seed=1, pad_actions=True), num_cycles=50)


@pytest.mark.parametrize("pad", [False, True])
def test_parallel_api_test_passes_on_tabular_models(problem, pad):
    parallel_api_test(MacroActionParallelEnv(problem("dectiger").to_domain(horizon=15), seed=2,
                                             pad_actions=pad), num_cycles=100)
    env = MacroActionParallelEnv(uneven_model().to_domain(horizon=15), seed=2, pad_actions=pad)
    parallel_api_test(env, num_cycles=100)
    sizes = [env.action_space(a).n for a in env.possible_agents]
    masks = [env.reset()[1][a]["action_mask"] for a in env.possible_agents]
    assert sizes == ([3, 3] if pad else [2, 3])
    assert [m.tolist() for m in masks] == ([[1, 1, 0], [1, 1, 1]] if pad else [[1, 1], [1, 1, 1]])
    assert [env.observation_space(a).n for a in env.possible_agents] == [3, 2]


def test_reset_is_neutral_and_everyone_decides(ctf_domain):
    env = MacroActionParallelEnv(ctf_domain, seed=0)
    obs, infos = env.reset()
    assert env.agents == list(ctf_domain.agent_names)
    assert obs == dict.fromkeys(env.agents, 0)  # "a0b0c0d0e0f0": nothing seen yet
    for a in env.agents:
        info = infos[a]
        assert info["mac_done"] is True and info["primitive_steps"] == 0 and info["t"] == 0
        assert info["action_mask"].dtype == np.int8 and info["action_mask"].shape == (29,)
        assert info["action_mask"].all()
    assert env.state().shape == (ctf_domain.snapshot_size,)


def test_busy_agents_actions_are_ignored():
    """Two runs that differ only in what busy agents are told behave identically."""
    # flags on F1 only, off every route of the plan: nobody captures, the game runs on
    ctf_domain = ctf.make_domain(ctf.CTFConfig(flag_weights=(1.0,) + (0.0,) * 9), opponent="E1")
    names = ctf_domain.action_names[0]
    plan = [names.index(n) for n in ("Move(rB2)", "Sentry(front)", "Move(bF3)", "Tag")]
    tag = names.index("Tag")
    runs = []
    for busy_action in (None, tag, 0):
        env = MacroActionParallelEnv(ctf_domain, seed=5)
        obs, infos = env.reset()
        log, busy_seen = [], 0
        for cycle in range(60):
            if not env.agents:
                break
            actions = {}
            for k, a in enumerate(env.agents):
                if infos[a]["mac_done"]:
                    actions[a] = plan[(cycle + k) % len(plan)]
                else:
                    busy_seen += 1
                    if busy_action is not None:
                        actions[a] = busy_action  # ignored: its macro-action is still running
            obs, rewards, term, trunc, infos = env.step(actions)
            log.append((obs, rewards, term, trunc,
                        {a: (i["mac_done"], i["primitive_steps"], i["macro_action"])
                         for a, i in infos.items()}))
        runs.append(log)
        assert busy_seen > 10  # the scenario does have busy agents
    assert runs[0] == runs[1] == runs[2]
    # a busy agent keeps running the macro-action it started
    env = MacroActionParallelEnv(ctf_domain, seed=5)
    _, infos = env.reset()
    first = [names.index("Move(rB2)"), names.index("Sentry(back)"), names.index("Move(bF1)")]
    first = first[: len(env.agents)]
    _, _, _, _, infos = env.step(dict(zip(env.agents, first, strict=True)))
    busy = [a for a in env.agents if not infos[a]["mac_done"]]
    assert busy
    _, _, _, _, after = env.step({a: tag for a in env.agents})
    for a in busy:
        assert after[a]["macro_action"] == first[env.agents.index(a)]


def test_bad_actions_are_clear_errors(ctf_domain):
    env = MacroActionParallelEnv(ctf_domain, seed=0)
    env.reset()
    ok = dict.fromkeys(env.agents, 0)
    with pytest.raises(ValidationError, match="'blue2' ended its macro-action"):
        env.step({"blue1": 0})
    with pytest.raises(ValidationError, match="action 29 is not available"):
        env.step({**ok, "blue2": 29})
    with pytest.raises(ValidationError, match="macro-action 'Fly' is not one of"):
        env.step({**ok, "blue2": "Fly"})
    with pytest.raises(ValidationError, match="an action is an index or a macro-action name"):
        env.step({**ok, "blue2": 1.0})
    with pytest.raises(ValidationError, match="unknown agents"):
        env.step({**ok, "red1": 0})
    obs, *_ = env.step({**ok, "blue1": "Move(rB2)", "blue2": np.int64(3)})  # names, numpy ints
    assert set(obs) == set(ctf_domain.agent_names)
    with pytest.raises(ValidationError, match="seed must be a non-negative integer"):
        env.reset(seed=-1)


def test_rewards_sum_to_the_engines_discounted_return(problem):
    """On a discounted model every episode's rewards add up to the engine's return for it."""
    model = problem("dectiger").with_discount(0.9)
    domain = model.to_domain(horizon=12)
    c = Controller(np.array([[0, 1], [0, 2]]), np.array([[[0, 1], [0, 0]], [[1, 0], [0, 1]]]),
                   np.zeros(2, dtype=np.int64), agent_names=model.agent_names,
                   action_names=model.action_names, obs_names=model.obs_names)
    ref = simulate(domain, c, 40, seed=11).returns[0]
    got = run_episodes(MacroActionParallelEnv(domain), c, 40, seed=11)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-9)


def test_trained_and_scripted_controllers_score_as_in_the_engine(ctf_domain):
    config = GDiceConfig(n_nodes=2, iterations=3, n_samples=10, n_elites=2, n_episodes=20,
                         final_episodes=100, seed=0)
    trained = train(ctf_domain, config).controller
    scripted = ctf.scripted_controller(ctf_domain, "sweep")
    n = 300
    env = MacroActionParallelEnv(ctf_domain)
    for c in (trained, scripted):
        # the same streams replay the engine's episodes one for one
        same = run_episodes(env, c, n, seed=4)
        np.testing.assert_allclose(same, simulate(ctf_domain, c, n, seed=4).returns[0], atol=1e-9)
        # independent streams agree in distribution
        ref = simulate(ctf_domain, c, n, seed=1234).returns[0]
        se = np.hypot(same.std(ddof=1), ref.std(ddof=1)) / np.sqrt(n)
        assert abs(same.mean() - ref.mean()) <= 3 * se + 1e-9, (same.mean(), ref.mean(), se)


def test_episode_option_and_render(ctf_domain):
    env = MacroActionParallelEnv(ctf_domain, seed=9, render_mode="ansi")
    env.reset(options={"episode": 7})
    assert env.episode == 7
    env.step(dict.fromkeys(env.agents, "Move(rB2)"))
    text = env.render()
    assert "episode 7" in text and "blue1: Move(rB2)" in text
    env.reset()
    assert env.episode == 8


def test_pettingzoo_is_optional():
    code = ("import sys, stratagem; import stratagem.executor; "
            "assert 'pettingzoo' not in sys.modules and 'gymnasium' not in sys.modules; "
            "sys.modules['pettingzoo'] = None\n"
            "try:\n    import stratagem.integrations.pettingzoo\n"
            "except ImportError as e:\n    print(e)\n")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            timeout=60)
    assert result.returncode == 0, result.stderr
    assert "pip install 'stratagem[pettingzoo]'" in result.stdout
