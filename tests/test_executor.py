"""The on-robot executor: follows the tables, speaks names, and needs no numba."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from collections import Counter

import numpy as np
import pytest

from stratagem.controller import Controller
from stratagem.controller_io import FORMAT, StochasticController, controller_from_dict
from stratagem.errors import ValidationError
from stratagem.executor import AgentExecutor, TeamExecutor, agent_seed

# A hand-written two-node controller for one scout: Move out; on "enemy" Tag, on "clear"
# keep moving; after a Tag go back to moving whatever it saw.
SCOUT = {
    "format": FORMAT,
    "kind": "deterministic",
    "domain": "ctf",
    "agents": [
        {"name": "R1", "actions": ["Move(p3)", "Sentry(left)", "Tag"],
         "observations": ["clear", "enemy"], "start": 0,
         "nodes": [{"action": 0, "next": [0, 1]}, {"action": 2, "next": [0, 0]}]},
        {"name": "R2", "actions": ["Sentry(left)", "Tag"],
         "observations": ["clear", "enemy", "flag"], "start": 1,
         "nodes": [{"action": 0, "next": [0, 1, 1]}, {"action": 1, "next": [1, 0, 0]}]},
    ],
}


@pytest.fixture
def scout_file(tmp_path):
    path = tmp_path / "scout.json"
    path.write_text(json.dumps(SCOUT))
    return path


def test_executor_follows_the_tables(scout_file):
    r1 = AgentExecutor.from_file(scout_file, "R1")
    assert r1.current_action == "Move(p3)" and r1.current_node == 0 and r1.action_index == 0
    assert r1.reset() == "Move(p3)"
    assert r1.act("clear") == "Move(p3)" and r1.current_node == 0
    assert r1.act("enemy") == "Tag" and r1.current_node == 1 and r1.action_index == 2
    assert r1.act("enemy") == "Move(p3)"  # node 1 goes back to node 0 whatever it sees
    assert r1.act(1) == "Tag" and r1.decisions == 4
    assert r1.reset() == "Move(p3)" and r1.current_node == 0 and r1.decisions == 0
    assert r1.current_stratagem is None and r1.agent_name == "R1"


def test_agents_by_index_with_their_own_names(scout_file):
    r2 = AgentExecutor.from_file(scout_file, 1)
    assert r2.agent_name == "R2" and r2.current_action == "Tag" and r2.current_node == 1
    assert r2.observation_names == ("clear", "enemy", "flag")
    assert r2.act("flag") == "Sentry(left)"
    assert r2.act(np.int64(2)) == "Tag"  # numpy integers are indices too


@pytest.mark.parametrize("bad,expected", [
    ("Enemy", "observation 'Enemy' is not one of ['clear', 'enemy']"),
    (2, "observation index 2 is not in [0, 2)"),
    (-1, "observation index -1 is not in [0, 2)"),
    (True, "an observation is a name or an index, got bool"),
    (1.0, "an observation is a name or an index, got float"),
    (None, "an observation is a name or an index, got NoneType"),
])
def test_bad_observations_are_clear_errors(scout_file, bad, expected):
    r1 = AgentExecutor.from_file(scout_file, "R1")
    with pytest.raises(ValidationError) as info:
        r1.act(bad)
    assert str(info.value).startswith(f"agent 'R1': {expected}"), str(info.value)
    assert r1.current_node == 0  # a refused observation changes nothing


def test_bad_agents_are_clear_errors(scout_file):
    with pytest.raises(ValidationError, match=r"no agent named 'R3'.*\['R1', 'R2'\]"):
        AgentExecutor.from_file(scout_file, "R3")
    with pytest.raises(ValidationError, match=r"agent index 2 is not in \[0, 2\)"):
        AgentExecutor.from_file(scout_file, 2)


def test_fused_controller_reports_the_current_stratagem():
    doc = json.loads(json.dumps(SCOUT))
    doc["stratagems"] = ["vs-E1", "vs-E2"]
    for block in doc["agents"]:
        for q, node in enumerate(block["nodes"]):
            node["stratagem"] = q
    r1 = AgentExecutor(controller_from_dict(doc), "R1")
    assert r1.current_stratagem == "vs-E1"
    r1.act("enemy")
    assert r1.current_stratagem == "vs-E2"
    team = TeamExecutor(controller_from_dict(doc))
    assert team.current_stratagems == ["vs-E1", "vs-E2"]


def test_team_executor_advances_only_agents_whose_macro_action_ended(scout_file):
    team = TeamExecutor.from_file(scout_file)
    assert team.reset() == ["Move(p3)", "Tag"]
    assert team.act(["enemy", None]) == ["Tag", "Tag"]  # R2 still busy
    assert team.current_nodes == [1, 1] and team.action_indices == [2, 1]
    assert team.act([None, "flag"]) == ["Tag", "Sentry(left)"]
    with pytest.raises(ValidationError, match="expected 2 observations"):
        team.act(["clear"])


def stochastic_controller() -> StochasticController:
    """One agent, two nodes, three actions, two observations."""
    p_action = np.array([[[0.2, 0.5, 0.3], [0.6, 0.0, 0.4]]])
    p_next = np.array([[[[0.9, 0.1], [0.25, 0.75]], [[0.5, 0.5], [0.0, 1.0]]]])
    p_start = np.array([[0.3, 0.7]])
    return StochasticController(p_action, p_next, p_start, p_action > 0, p_next > 0,
                                p_start > 0, agent_names=("solo",),
                                action_names=(("x", "y", "z"),), obs_names=(("lo", "hi"),))


def _within(count: int, n: int, p: float) -> bool:
    return abs(count - n * p) <= 4 * math.sqrt(n * p * (1 - p)) + 1e-9


def test_stochastic_executor_draws_with_the_table_probabilities():
    c = stochastic_controller()
    robot = AgentExecutor(c, "solo", seed=5)
    n = 20_000
    starts, first, after_hi = Counter(), Counter(), Counter()
    for _ in range(n):
        robot.reset()
        starts[robot.current_node] += 1
        first[(robot.current_node, robot.action_index)] += 1
        robot.act("hi")
        after_hi[robot.current_node] += 1
    assert _within(starts[0], n, 0.3)
    for (q, a), count in first.items():
        assert _within(count, starts[q], c.p_action[0, q, a]), (q, a)
    assert first[(1, 1)] == 0  # a zero-probability action is never drawn
    # after "hi": P(node 1) = 0.3 * 0.75 + 0.7 * 1.0
    assert _within(after_hi[1], n, 0.3 * 0.75 + 0.7)


def test_stochastic_executor_is_reproducible_by_seed():
    c = stochastic_controller()

    def run(seed):
        robot = AgentExecutor(c, 0, seed=seed)
        return [robot.reset()] + [robot.act(o) for o in ["lo", "hi"] * 20]

    assert run(3) == run(3) and run(3) != run(4)
    assert agent_seed(3, 0) != agent_seed(3, 1) and agent_seed(None, 0) is None


def test_team_executor_replays_the_engines_trace():
    """Fed the observations of an engine trace, the executors pick the engine's actions."""
    from stratagem.controller import ControllerDistribution
    from stratagem.domains.dpomdp import load_dpomdp, problem_path
    from stratagem.engine import trace

    model = load_dpomdp(problem_path("dectiger"))
    domain = model.to_domain(horizon=40)
    batch = ControllerDistribution.uniform(2, 3, 3, 2, learn_start=True).sample(
        3, np.random.default_rng(4))
    for i in range(len(batch)):
        c = Controller(*batch.take(i), agent_names=model.agent_names,
                       action_names=model.action_names, obs_names=model.obs_names)
        rec = trace(domain, c, seed=9, episode=i)
        team = TeamExecutor(c)
        team.reset()
        for t in range(len(rec.rewards)):
            assert team.action_indices == rec.actions[t].tolist(), (i, t)
            assert team.current_nodes == rec.nodes[t].tolist(), (i, t)
            team.act([int(o) if d else None for o, d in zip(rec.obs[t], rec.done[t], strict=True)])


def test_executor_imports_neither_numba_nor_matplotlib():
    code = ("import sys, stratagem.executor; "
            "bad = [m for m in ('numba', 'matplotlib', 'scipy') if m in sys.modules]; "
            "assert not bad, bad")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            timeout=60)
    assert result.returncode == 0, result.stderr


def test_stochastic_controller_runs_from_its_file(tmp_path):
    from stratagem.controller_io import save_controller

    save_controller(tmp_path / "s.json", stochastic_controller())
    robot = AgentExecutor.from_file(tmp_path / "s.json", "solo", seed=1)
    seen = {robot.reset()} | {robot.act(o) for o in ["lo", "hi", 0, 1] * 50}
    assert seen == {"x", "y", "z"}


def test_tables_that_do_not_fit_their_names_are_refused():
    c = Controller(np.array([[0, 5]]), np.array([[[1, 0], [0, 1]]]), np.array([0]),
                   agent_names=("x",), action_names=(("a", "b"),), obs_names=(("p", "q"),))
    with pytest.raises(ValidationError, match=r"agent 'x': macro-action indices must lie in"):
        AgentExecutor(c, "x")
