"""The MPE worked example (examples/mpe_tag.py): a simulator nobody here wrote."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mpe2", reason="the mpe extra is not installed (pip install 'stratagem[mpe]')")

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "examples"))

import mpe_tag  # noqa: E402

from stratagem import gdice  # noqa: E402
from stratagem.domains.python import PythonDomain, load_domain_spec  # noqa: E402
from stratagem.engine import simulate  # noqa: E402
from stratagem.errors import ConfigError  # noqa: E402
from stratagem.evaluation import evaluate_matrix  # noqa: E402
from stratagem.integrations.macro_pettingzoo import (  # noqa: E402
    MacroAction,
    SwitchingTactics,
    TeamAgent,
    macro_domain,
)
from stratagem.training import train  # noqa: E402

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "mpe_tag.py"


def test_the_example_loads_by_module_and_factory_and_passes_the_pettingzoo_api_test():
    from pettingzoo.test import parallel_api_test

    from stratagem.integrations.pettingzoo import MacroActionParallelEnv

    domain = load_domain_spec(f"{EXAMPLE}:make_domain", tactic="hide", max_cycles=20)
    assert isinstance(domain, PythonDomain) and domain.horizon == 20
    assert domain.action_names[0] == ("chase", "intercept", "flank", "hold0", "hold1")
    parallel_api_test(MacroActionParallelEnv(domain, seed=3), num_cycles=100)


def test_the_evader_switches_tactics_under_e_u_and_keeps_one_otherwise():
    u = np.full((3, 3), 1 / 3)
    env = mpe_tag.make_domain(weights=u, period=2).factory()
    env.reset(5)
    seen = set()
    for _ in range(10):
        env.step({p: 0 for p in mpe_tag.PURSUERS})
        seen.add(env.tactic(mpe_tag.EVADER))
    assert len(seen) > 1
    env = mpe_tag.make_domain("circle").factory()
    env.reset(5)
    for _ in range(10):
        env.step({p: 0 for p in mpe_tag.PURSUERS})
        assert env.tactic(mpe_tag.EVADER) == "circle"


def test_every_agent_must_be_ours_or_an_opponent():
    team = TeamAgent((MacroAction("chase", mpe_tag.chase, steps=3),), mpe_tag.observe,
                     mpe_tag.OBS_NAMES)
    env_fn = lambda: mpe_tag.make_env(10)  # noqa: E731
    with pytest.raises(ConfigError, match=r"neither \['agent_0'\]"):
        macro_domain("t", env_fn, {p: team for p in mpe_tag.PURSUERS}, {}, horizon=10)
    with pytest.raises(ConfigError, match=r"not in the environment \['ghost'\]"):
        macro_domain("t", env_fn, {"ghost": team, **{p: team for p in mpe_tag.PURSUERS}},
                     {"agent_0": mpe_tag.EVADER_TACTICS["flee"]}, horizon=10)
    with pytest.raises(ConfigError, match="termination rule"):
        MacroAction("forever", mpe_tag.chase)
    with pytest.raises(ConfigError, match="row-stochastic"):
        SwitchingTactics(tuple(mpe_tag.EVADER_TACTICS.values()), np.eye(2))


@pytest.mark.slow  # over a second (docs/testing.md)
def test_the_whole_study_runs_stratagems_both_fusions_and_the_matrix():
    matrix, controllers = mpe_tag.study(n_nodes=2, iterations=1, n_samples=4, n_elites=2,
                                        n_episodes=2, final_episodes=4, fusion_iterations=1,
                                        n_weights=2, episodes=4, max_cycles=12)
    assert matrix.rows == ["scripted chase", "C_flee", "C_circle", "C_hide", "C(w)", "C(w-hat)"]
    assert matrix.cols == ["flee", "circle", "hide", "E(u)"]
    assert np.all(np.isfinite(matrix.mean)) and matrix.mean.min() >= 0
    fused = controllers["C(w-hat)"]
    assert fused.n_nodes == 6 and fused.stratagem_names == ("C_flee", "C_circle", "C_hide")
    assert "|" in matrix.to_markdown()


# Each tactic trains for ~3-4 minutes on 2 cores (a Python simulator): a long check, so
# make test-full runs all three and make test none (it keeps make test within 15 minutes;
# the example's whole pipeline runs in make test through the ordinary commands, below, and
# the README's block).
@pytest.mark.slow
@pytest.mark.full
@pytest.mark.parametrize("tactic", mpe_tag.TACTICS)
def test_a_stratagem_beats_random_controllers_and_scripted_pursuit_by_5_standard_errors(tactic):
    domain = mpe_tag.make_domain(tactic)
    # measured (300 episodes a cell, s.e. of the difference): z vs chase / vs random controllers
    # flee 9.9 / 13.7 and circle 12.9 / 10.9 at 10 x 20 x 10; hide 6.1 / 7.7 at this budget
    config = gdice.GDiceConfig(n_nodes=2, iterations=12, n_samples=24, n_elites=4, n_episodes=12,
                               final_episodes=40, seed=2, crn=True)
    stratagem = train(domain, config).controller
    episodes = 300
    m = evaluate_matrix({"stratagem": stratagem, "chase": mpe_tag.scripted_pursuit()},
                        {tactic: domain}, episodes=episodes, seed=1)
    rand_mean, rand_se = mpe_tag.random_controllers(domain, episodes, seed=1)
    z_random = (m.mean[0, 0] - rand_mean) / np.hypot(m.stderr[0, 0], rand_se)
    assert m.z(0, 1, 0) > 5, m.to_markdown()
    assert z_random > 5, (m.mean[0, 0], rand_mean, rand_se)
    assert simulate(domain, stratagem, 2, seed=0).returns.shape == (1, 2)


@pytest.mark.slow  # over a second (docs/testing.md)
def test_the_example_runs_through_the_ordinary_commands(tmp_path, capsys):
    """train per tactic, both fusions and the matrix, from the command line (tiny budgets)."""
    import json

    from stratagem import cli

    spec = f"{EXAMPLE}:tag_domain"
    small = ["--samples", "4", "--elites", "2", "--episodes", "2", "--final-episodes", "6"]

    def run(*argv):
        code = cli.main([str(a) for a in argv] + ["--json"])
        out, err = capsys.readouterr()
        assert code == 0, err
        return json.loads(out)

    paths = []
    for t in mpe_tag.TACTICS:
        out = run("train", "--domain", spec, "--domain-arg", f"tactic={t}", "--domain-arg",
                  "max_cycles=12", "--nodes", "2", "--iterations", "1", *small,
                  "--out", tmp_path / t)
        assert out["domain"] == f"mpe-tag-{t}" and "random (20 controllers)" in out["compare"]
        paths.append(out["controller_path"])
    known = run("fuse", *paths, "--domain-arg", "tactic=switching", "--iterations", "1", *small,
                "--out", tmp_path / "known")
    sampled = run("fuse", *paths, "--variant", "tactic=switching,weights_seed=1", "--variant",
                  "tactic=switching,weights_seed=2", "--iterations", "1", *small,
                  "--out", tmp_path / "sampled")
    assert (known["name"], sampled["name"]) == ("C(w)", "C(w-hat)")
    assert sampled["weights_samples"] == 2
    m = run("evaluate-matrix", *paths, known["controller_path"], sampled["controller_path"],
            *[a for t in (*mpe_tag.TACTICS, "switching") for a in ("--column", f"tactic={t}")],
            "--episodes", "6", "--out", tmp_path / "matrix")
    assert m["cols"] == [f"tactic={t}" for t in (*mpe_tag.TACTICS, "switching")]
    assert m["rows"] == ["C[mpe-tag-flee]", "C[mpe-tag-circle]", "C[mpe-tag-hide]", "C(w)",
                         "C(w-hat)"]
    assert np.isfinite(np.array(m["mean"])).all()
    import tomllib

    cfg = tomllib.loads((tmp_path / "matrix" / "config.toml").read_text())
    assert cfg["domain"]["columns"]["tactic=hide"] == {"tactic": "hide", "max_cycles": 12}
    # the switching column is the E(u) the good-for-one fusion trained against
    assert mpe_tag.tag_domain("switching").name == "mpe-tag-E(u)"
