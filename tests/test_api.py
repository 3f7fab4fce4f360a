"""``import stratagem``: every documented entry point, once, with tiny budgets."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

import stratagem
from stratagem.errors import StratagemError, ValidationError

TINY = dict(n_nodes=2, iterations=2, n_samples=8, n_elites=2, n_episodes=10, final_episodes=50)


@pytest.fixture(scope="module")
def tiger():
    return stratagem.load_problem("dectiger", discount=0.9).to_domain(horizon=10)


@pytest.fixture(scope="module")
def tiger_result(tiger):
    return stratagem.train(tiger, stratagem.GDiceConfig(**TINY, seed=1))


def test_every_name_in_all_resolves_and_is_listed():
    assert set(stratagem.__all__) == {"__version__", *stratagem._EXPORTS}
    for name in stratagem.__all__:
        assert getattr(stratagem, name) is not None, name
        assert name in dir(stratagem)
        assert f"    {name} " in stratagem.__doc__ or name == "__version__", name
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        stratagem.nope  # noqa: B018


def test_import_stratagem_is_light():
    code = ("import sys, stratagem; "
            "bad = [m for m in ('numba', 'matplotlib', 'scipy', 'pettingzoo', 'ray') "
            "if m in sys.modules]; assert not bad, bad; "
            "from stratagem import AgentExecutor; "
            "bad = [m for m in ('numba', 'matplotlib', 'scipy') if m in sys.modules]; "
            "assert not bad, bad")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            timeout=60)
    assert result.returncode == 0, result.stderr


def test_load_problem(tmp_path):
    from stratagem.domains.dpomdp import problem_path

    model = stratagem.load_problem("dectiger")
    assert model.n_agents == 2 and model.discount == 1.0
    assert stratagem.load_problem(problem_path("dectiger"), discount=0.5).discount == 0.5
    bad = tmp_path / "bad.dpomdp"
    text = problem_path("dectiger").read_text()
    bad.write_text(text.replace("start: \nuniform", "start: \n0.9 0.3"))
    with pytest.raises(StratagemError, match="bad.dpomdp"):
        stratagem.load_problem(bad)
    assert stratagem.load_problem(bad, validate=False).n_states == 2


def test_ctf_domain_and_config():
    domain = stratagem.ctf_domain(stratagem.CTFConfig(n_blue=2, n_red=2), opponent="E2")
    assert domain.n_agents == 2 and "E2" in domain.name


def test_train_evaluate_simulate_trace(tiger, tiger_result):
    c = tiger_result.controller
    assert isinstance(c, stratagem.Controller) and c.n_nodes == 2
    res = stratagem.evaluate(tiger, c, episodes=200, seed=3)
    assert res.returns.shape == (1, 200) and np.isfinite(res.stderr[0])
    cell = stratagem.evaluate_matrix({"c": c}, {"tiger": tiger}, episodes=200, seed=3)
    assert cell.mean[0, 0] == pytest.approx(res.mean[0])  # the same evaluation stream
    assert stratagem.simulate(tiger, c, 20, seed=0).returns.shape == (1, 20)
    assert len(stratagem.trace(tiger, c, seed=0).rewards) == 10
    with pytest.raises(ValidationError, match="call .to_domain"):
        stratagem.evaluate(stratagem.load_problem("dectiger"), c)


def test_evaluate_a_stochastic_controller(tiger, tiger_result):
    dist = tiger_result.state.dist
    res = stratagem.evaluate(tiger, dist, episodes=100)
    assert res.returns.shape == (1, 100)


def test_fuse(tiger, tiger_result):
    other = stratagem.train(tiger, stratagem.GDiceConfig(**TINY, seed=2)).controller
    fused = stratagem.fuse([tiger_result.controller, other], [tiger],
                           stratagem.GDiceConfig(**TINY), names=["s1", "s2"]).controller
    assert fused.n_nodes == 4 and fused.stratagem_names == ("s1", "s2")
    robot = stratagem.AgentExecutor(fused, 0)
    assert robot.current_stratagem in ("s1", "s2")


def test_controller_files_and_executors(tmp_path, tiger, tiger_result):
    path = tmp_path / "tiger.json"
    stratagem.save_controller(path, tiger_result.controller)
    loaded = stratagem.load_controller(path)
    np.testing.assert_array_equal(loaded.action, tiger_result.controller.action)
    assert stratagem.evaluate(tiger, path, episodes=50).mean[0] == pytest.approx(
        stratagem.evaluate(tiger, loaded, episodes=50).mean[0])
    robot = stratagem.AgentExecutor.from_file(path, 0)
    assert robot.reset() in tiger.action_names[0]
    team = stratagem.TeamExecutor.from_file(path)
    assert len(team.reset()) == 2


@pytest.mark.slow  # over a second (docs/testing.md)
def test_render(tmp_path, tiger, tiger_result):
    png = stratagem.render(tiger, tiger_result.controller, tmp_path / "tiger.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(StratagemError, match="capture the flag"):
        stratagem.render(tiger, tiger_result.controller, tmp_path / "tiger.gif")
    with pytest.raises(ValidationError, match="writes .gif or .png"):
        stratagem.render(tiger, tiger_result.controller, tmp_path / "tiger.mp4")
    domain = stratagem.ctf_domain(opponent="E1")
    from stratagem.domains import ctf

    team = ctf.scripted_controller(domain, "sweep")
    out = stratagem.render(domain, team, tmp_path / "ctf.png", seed=1)
    assert out.exists() and out.read_bytes()[:4] == b"\x89PNG"
    gif = stratagem.render(domain, team, tmp_path / "ctf.gif", seed=1)
    assert gif.read_bytes()[:4] == b"GIF8"
