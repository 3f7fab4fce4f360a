"""The capture-the-flag commands: train, render, fuse, evaluate-matrix, reproduce, plot.

Budgets are tiny (2-node controllers, a few G-DICE iterations), so these tests
pin the command-line surface (run directories, JSON, resume, messages), not
the quality of the controllers. Most call ``stratagem.cli.main`` in-process;
one runs ``train`` as a real subprocess. ``reproduce --quick`` runs in full
(about 10 s once numba's kernel cache is warm).
"""

from __future__ import annotations

import json
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from stratagem import cli
from stratagem.controller_io import load_controller
from stratagem.domains.ctf.configfile import load_domain_config, parse_domain_config
from stratagem.errors import ConfigError
from stratagem.evaluation import parse_markdown_table
from test_cli import _env, assert_usage_error, run_cli

TINY = ["--nodes", "2", "--iterations", "3", "--samples", "10", "--elites", "2", "--episodes",
        "10", "--final-episodes", "100"]
FUSE_TINY = ["--iterations", "2", "--samples", "10", "--elites", "2", "--episodes", "20",
             "--final-episodes", "60"]


def _with(argv: list[str], option: str, value: str) -> list[str]:
    """``argv`` with the value of ``option`` replaced."""
    i = argv.index(option)
    return [*argv[: i + 1], value, *argv[i + 2:]]


def _train(capsys, out: Path, *extra: str) -> dict:
    code, stdout, err = run_cli(capsys, "train", "--domain", "ctf", *TINY, "--out", out,
                                "--json", *extra)
    assert code == 0, err
    return json.loads(stdout)


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, Path]:
    """Two stratagems (E1, E4), a 2v2 one, and both fusions of the first two."""
    root = tmp_path_factory.mktemp("ctf-cli")
    paths = {}
    for name, extra in (("c1", ["--opponent", "E1"]), ("c4", ["--opponent", "E4", "--seed", "1"]),
                        ("small", ["--opponent", "E2", "--team-size", "2", "--no-compare"])):
        assert cli.main(["train", *TINY, *extra, "--out", str(root / name), "--quiet"]) == 0
        paths[name] = root / name
    for mode, extra in (("known", []), ("sampled", ["--weights-samples", "3"])):
        argv = ["fuse", str(root / "c1" / "controller.json"), str(root / "c4" / "controller.json"),
                "--opponent-switching", mode, *extra, *FUSE_TINY, "--out", str(root / mode),
                "--quiet"]
        assert cli.main(argv) == 0
        paths[mode] = root / mode
    paths["root"] = root
    return paths


# --- train -------------------------------------------------------------------------------


@pytest.mark.slow  # over a second (docs/testing.md)
def test_train_writes_a_stratagem_run_directory(runs):
    run = runs["c1"]
    for name in ("config.toml", "metrics.jsonl", "controller.json", "result.json", "state.json",
                 "state.npz", "learning_curve.png"):
        assert (run / name).is_file(), name
    res = json.loads((run / "result.json").read_text())
    assert res["command"] == "train" and res["name"] == "C1" and res["opponent"] == "E1"
    # (three iterations against three defenders may score no flag: every return the same)
    assert res["iterations"] == 3 and 0 <= res["stderr_mc"] < 100
    assert set(res["compare"]) == {"scripted middle-flag", "scripted sweep",
                                   "random (20 controllers)"}
    assert len((run / "metrics.jsonl").read_text().splitlines()) == 3
    c = load_controller(run / "controller.json")
    assert c.meta["name"] == "C1" and c.meta["opponent"] == "E1"
    assert (c.meta["team_size"], c.meta["opponents"], c.meta["horizon"]) == (3, 3, 100)
    assert c.meta["value_mc"] == pytest.approx(res["value_mc"])
    # the stored game parses back to the game that was played
    assert parse_domain_config(c.meta["domain_config"], "meta").ctf.n_blue == 3
    cfg = tomllib.loads((run / "config.toml").read_text())
    assert cfg["run"]["command"] == "train" and cfg["train"]["opponent"] == "E1"
    assert cfg["gdice"]["n_nodes"] == 2 and cfg["domain"]["ctf"]["speed"] == 1.0


@pytest.mark.slow  # over a second (docs/testing.md)
def test_default_train_against_e1_beats_scripted_and_random_teams(tmp_path, capsys):
    """Issue 3: with default settings, C1 beats both baselines by > 5 s.e. (1000 episodes each)."""
    code, out, err = run_cli(capsys, "train", "--domain", "ctf", "--opponent", "E1",
                             "--out", tmp_path / "r", "--json")
    assert code == 0, err
    res = json.loads(out)
    assert res["final_episodes"] == 1000 and res["nodes"] == 5 and res["iterations"] == 50
    for name, row in res["compare"].items():
        assert row["z"] > 5, (name, row, res["value_mc"], res["stderr_mc"])


def test_train_text_output(tmp_path, capsys):
    code, out, err = run_cli(capsys, "train", "--opponent", "DL", *TINY, "--quiet",
                             "--out", tmp_path / "r")
    assert code == 0, err
    assert "C[DL] against DL" in out and "±" in out and "scripted sweep" in out
    assert "s.e.)" in out and str(tmp_path / "r") in out


@pytest.mark.slow  # over a second (docs/testing.md)
def test_train_json_in_a_subprocess_without_importing_ray(tmp_path):
    argv = ["train", "--opponent", "E2", *TINY, "--no-compare", "--out", str(tmp_path / "r"),
            "--json"]
    script = (f"import sys\nfrom stratagem import cli\ncode = cli.main({argv!r})\n"
              "assert 'ray' not in sys.modules, 'ray was imported'\nsys.exit(code)\n")
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          env=_env(), timeout=300)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert len(lines) == 1, proc.stdout  # exactly one JSON object, nothing else on stdout
    res = json.loads(lines[0])
    assert res["backend"] == "local" and res["compare"] == {}


def test_train_resume_gives_the_uninterrupted_result(tmp_path, capsys):
    short = _with(TINY, "--iterations", "2")
    code, _, err = run_cli(capsys, "train", "--opponent", "E3", *short, "--no-compare",
                           "--out", tmp_path / "cont", "--quiet")
    assert code == 0, err
    code, out, err = run_cli(capsys, "train", "--resume", tmp_path / "cont", "--iterations", "4",
                             "--json")
    assert code == 0, err
    resumed = json.loads(out)
    assert resumed["resumed"] is True and resumed["iterations"] == 4
    longer = _with(TINY, "--iterations", "4")
    straight = _train(capsys, tmp_path / "straight", "--opponent", "E3", *longer, "--no-compare")
    assert straight["value_mc"] == resumed["value_mc"]
    a = json.loads((tmp_path / "cont" / "controller.json").read_text())
    b = json.loads((tmp_path / "straight" / "controller.json").read_text())
    assert a["agents"] == b["agents"]
    code, _, err = run_cli(capsys, "train", "--resume", tmp_path / "cont", "--opponent", "E1")
    assert_usage_error(code, err, "--opponent E1", "E3")


def test_train_with_a_config_file_of_own_tactics(tmp_path, capsys):
    cfg = tmp_path / "game.toml"
    cfg.write_text(
        '[ctf]\nnoise = 0.1\n\n[tactics.GB]\ndescription = "guard the back row"\n'
        '[[tactics.GB.states]]\nname = "patrol"\naction = "Sentry(back)"\n'
        'interrupts = [["intruder", "tag"]]\n[[tactics.GB.states]]\nname = "tag"\n'
        'action = "Tag"\non_end = [["always", "patrol"]]\n\n'
        '[team_tactics]\nE5 = ["GB", "AS", "GB"]\n')
    res = _train(capsys, tmp_path / "r", "--opponent", "E5", "--config", cfg, "--team-size", "2",
                 "--horizon", "60", "--no-compare")
    assert res["team_size"] == 2 and res["horizon"] == 60 and res["name"] == "C5"
    c = load_controller(tmp_path / "r" / "controller.json")
    spec = parse_domain_config(c.meta["domain_config"], "meta")
    assert spec.ctf.noise == 0.1 and spec.ctf.horizon == 60 and spec.ctf.n_red == 2
    assert spec.team_tactic_names == ("E1", "E2", "E3", "E4", "E5") and "GB" in spec.library()


def test_train_against_the_switching_opponent_of_a_shipped_config(tmp_path, capsys):
    res = _train(capsys, tmp_path / "r", "--opponent", "E(u)", "--config", "ctf-custom-tactic",
                 "--no-compare")
    assert res["domain"].endswith("-switching")
    cfg = tomllib.loads((tmp_path / "r" / "config.toml").read_text())
    u = np.array(cfg["domain"]["switching"]["weights"])  # the drawn u is kept with the run
    assert u.shape == (3, 5, 5) and np.allclose(u.sum(axis=2), 1.0)


def test_shipped_configs():
    from stratagem.domains.ctf import CTFConfig

    default = load_domain_config("ctf-default")
    assert default.ctf == CTFConfig() and not default.tactics and default.weights is None
    import dataclasses
    import tomllib

    from stratagem.domains.ctf.configfile import CONFIG_DIR

    listed = tomllib.loads((CONFIG_DIR / "ctf-default.toml").read_text())["ctf"]
    assert set(listed) == {f.name for f in dataclasses.fields(CTFConfig)}  # it names them all
    custom = load_domain_config("ctf-custom-tactic")
    assert custom.team_tactic_names[-1] == "E5" and custom.prior.stay == 8.0
    again = parse_domain_config(custom.to_doc(), "doc")
    assert again.to_doc() == custom.to_doc()


def test_a_shipped_config_by_its_file_name_unless_a_file_here_has_that_name(tmp_path,
                                                                           monkeypatch):
    from stratagem.domains.ctf import version2
    from stratagem.domains.ctf.configfile import CONFIG_DIR, resolve_config_path

    monkeypatch.chdir(tmp_path)
    assert resolve_config_path("ctf-v2.toml") == CONFIG_DIR / "ctf-v2.toml"
    assert load_domain_config("ctf-v2.toml").ctf == load_domain_config("ctf-v2").ctf == version2()
    (tmp_path / "ctf-v2.toml").write_text((CONFIG_DIR / "ctf-default.toml").read_text())
    assert resolve_config_path("ctf-v2.toml") == Path("ctf-v2.toml")  # the file here first
    assert load_domain_config("ctf-v2.toml").ctf != version2()
    with pytest.raises(ConfigError, match="no-such.toml: cannot read the config file"):
        load_domain_config("no-such.toml")


# --- fuse --------------------------------------------------------------------------------


def test_fuse_known_and_sampled(runs):
    for mode, name, m in (("known", "C(w)", 1), ("sampled", "C(w-hat)", 3)):
        run = runs[mode]
        for f in ("config.toml", "weights.json", "metrics.jsonl", "controller.json",
                  "result.json", "learning_curve.png"):
            assert (run / f).is_file(), (mode, f)
        res = json.loads((run / "result.json").read_text())
        assert res["name"] == name and res["weights_samples"] == m
        assert res["stratagem_names"] == ["C1", "C4"] and res["nodes"] == 4
        assert set(res["compare"]) == {"C1 alone", "C4 alone"}
        w = json.loads((run / "weights.json").read_text())
        assert np.array(w["weights"]).shape == (m, 3, 4, 4) and w["mode"] == mode
        c = load_controller(run / "controller.json")
        assert c.stratagem_names == ("C1", "C4") and c.node_owner.shape == (3, 4)
        assert c.meta["fusion"]["mode"] == mode and c.meta["name"] == name


def test_fuse_trains_against_a_weights_file(runs, tmp_path, capsys):
    weights = runs["sampled"] / "weights.json"
    code, out, err = run_cli(capsys, "fuse", runs["c1"] / "controller.json",
                             runs["c4"] / "controller.json", "--opponent-switching", "sampled",
                             "--weights", weights, "--names", "A,B", *FUSE_TINY,
                             "--out", tmp_path / "f", "--json")
    assert code == 0, err
    res = json.loads(out)
    assert res["stratagem_names"] == ["A", "B"] and res["weights_samples"] == 3
    used = json.loads((tmp_path / "f" / "weights.json").read_text())["weights"]
    assert np.allclose(used, json.loads(weights.read_text())["weights"])


def test_fuse_resume(runs, tmp_path, capsys):
    argv = ["fuse", runs["c1"] / "controller.json", runs["c4"] / "controller.json",
            "--opponent-switching", "known", *FUSE_TINY, "--quiet"]
    assert run_cli(capsys, *argv, "--out", tmp_path / "a")[0] == 0
    code, out, err = run_cli(capsys, "fuse", "--resume", tmp_path / "a", "--iterations", "3",
                             "--json")
    assert code == 0, err
    longer = _with(argv, "--iterations", "3")
    code, out2, err = run_cli(capsys, *longer, "--out", tmp_path / "b", "--json")
    assert code == 0, err
    assert json.loads(out)["value_mc"] == json.loads(out2)["value_mc"]


def test_fuse_resumes_after_the_run_and_its_stratagems_moved_together(runs, tmp_path, capsys):
    """A project folder moved (reproduce's layout: the stratagems beside the fusion run):
    the stored absolute paths are gone, the files are found where they moved with the run,
    by their hashes; a moved file with other bytes is not taken."""
    import shutil

    root = tmp_path / "project"
    (root / "strats").mkdir(parents=True)
    for name in ("c1", "c4"):
        shutil.copy(runs[name] / "controller.json", root / "strats" / f"{name}.json")
    argv = ["fuse", root / "strats" / "c1.json", root / "strats" / "c4.json",
            "--opponent-switching", "known", *FUSE_TINY, "--quiet"]
    assert run_cli(capsys, *argv, "--out", root / "run")[0] == 0
    moved = tmp_path / "moved"
    root.rename(moved)
    code, out, err = run_cli(capsys, "fuse", "--resume", moved / "run", "--iterations", "3",
                             "--json")
    assert code == 0, err
    whole = [moved / "strats" / "c1.json", moved / "strats" / "c4.json", *argv[3:]]
    code, out2, err = run_cli(capsys, "fuse", *_with(whole, "--iterations", "3"), "--out",
                              tmp_path / "whole", "--json")
    assert code == 0, err
    assert json.loads(out)["value_mc"] == json.loads(out2)["value_mc"]
    stored = (moved / "run" / "config.toml").read_text()
    assert str(moved / "strats" / "c1.json") in stored and str(root) not in stored
    moved.rename(root := tmp_path / "again")
    (root / "strats" / "c4.json").write_text((root / "strats" / "c1.json").read_text())
    code, _, err = run_cli(capsys, "fuse", "--resume", root / "run", "--iterations", "4",
                           "--quiet")
    assert code == 2 and "is gone" in err, err


# --- evaluate-matrix ---------------------------------------------------------------------


def test_evaluate_matrix(runs, tmp_path, capsys):
    out_dir = tmp_path / "m"
    code, out, err = run_cli(
        capsys, "evaluate-matrix", runs["c1"] / "controller.json", runs["c4"] / "controller.json",
        runs["known"] / "controller.json", "--opponents", "E1", "E4", "E(u)",
        "--switching-weights", runs["sampled"] / "weights.json", "--unseen", "2",
        "--episodes", "50", "--out", out_dir)
    assert code == 0, err
    assert "| C(w) |" in out and "±" in out
    rows, cols, mean, se = parse_markdown_table((out_dir / "matrix.md").read_text())
    assert rows == ["C1", "C4", "C(w)"]
    assert cols == ["E1", "E4", "E(u)", "E(u1)", "E(u2)", "E(u3)", "E(u'1)", "E(u'2)"]
    assert mean.shape == (3, 8) and np.all(se >= 0)
    res = json.loads((out_dir / "result.json").read_text())
    assert np.allclose(res["mean"], mean, atol=0.006)
    assert len((out_dir / "matrix.csv").read_text().splitlines()) == 1 + 3 * 8
    assert (out_dir / "heatmap.png").read_bytes()[:4] == b"\x89PNG"
    w = json.loads((out_dir / "weights.json").read_text())
    assert w["columns"] == cols[2:] and len(w["weights"]) == 6
    # E(u) is the known u of C(w): the fused controller stores it with its game, but the
    # first controller's game (no weights) draws it from pi(u) with the same seed
    known = json.loads((runs["known"] / "weights.json").read_text())["weights"][0]
    assert np.allclose(w["weights"][0], known)


# --- render ------------------------------------------------------------------------------


@pytest.mark.slow  # over a second (docs/testing.md)
def test_render_png_and_gif(runs, tmp_path, capsys):
    pytest.importorskip("stratagem.domains.ctf.render")
    code, out, err = run_cli(capsys, "render", runs["c1"] / "controller.json", "--opponent",
                             "E1", "--seed", "2", "--out", tmp_path / "a.png", "--json")
    assert code == 0, err
    res = json.loads(out)
    assert res["return"] == pytest.approx(res["return"]) and res["outcome"]["steps"] >= 1
    assert (tmp_path / "a.png").read_bytes()[:4] == b"\x89PNG"
    code, out, err = run_cli(capsys, "render", runs["sampled"] / "controller.json",
                             "--opponent", "E(u)", "--episode", "1", "--out",
                             tmp_path / "sub" / "b.gif")
    assert code == 0, err
    assert (tmp_path / "sub" / "b.gif").read_bytes()[:3] == b"GIF"
    assert "time in each stratagem" in out


# --- reproduce and plot ------------------------------------------------------------------


@pytest.mark.slow  # over a second (docs/testing.md)
def test_reproduce_quick_writes_the_report_and_plot_remakes_the_figures(tmp_path, capsys):
    run = tmp_path / "demo"
    code, out, err = run_cli(capsys, "reproduce", "--quick", "--out", run, "--json")
    assert code == 0, err
    res = json.loads(out)
    assert Path(res["report"]) == run / "report.md" and res["quick"] is True
    assert res["total"] == len(res["checks"]) >= 10
    for name in ("report.md", "table2.md", "table3.md", "table2.csv", "table3.csv",
                 "fig3_stratagems.png", "fig4_fusion.png", "config.toml", "result.json"):
        assert (run / name).is_file(), name
    rows, cols, mean, _ = parse_markdown_table((run / "table2.md").read_text())
    assert rows == ["C1", "C2", "C3", "C4", "C(w)"] and cols == ["E1", "E2", "E3", "E4", "E(u)"]
    rows, cols, mean, _ = parse_markdown_table((run / "table3.md").read_text())
    assert rows == ["C(w)", "C(w-hat)"] and len(cols) == 6 and np.all(np.isfinite(mean))
    assert "result shapes held" in (run / "report.md").read_text()
    # plot remakes Figures 3-4 and the heatmaps from the sub-runs' files
    for name in ("fig3_stratagems.png", "fig4_fusion.png", "table2_heatmap.png"):
        (run / name).unlink()
    code, out, err = run_cli(capsys, "plot", run, "--json")
    assert code == 0, err
    made = {Path(p).name for p in json.loads(out)["figures"]}
    assert {"fig3_stratagems.png", "fig4_fusion.png", "table2_heatmap.png",
            "table3_heatmap.png"} <= made
    assert (run / "fig3_stratagems.png").is_file()
    # the reproduction's unseen weights, read from its .npz by name, as evaluation columns
    code, out, err = run_cli(capsys, "evaluate-matrix", run / "fusion" / "known" / "seed0" /
                             "controller.json", "--switching-weights",
                             f"{run}/switching_weights.npz:unseen", "--episodes", "20",
                             "--out", tmp_path / "m", "--json")
    assert code == 0, err
    assert json.loads(out)["cols"] == [f"E(u{i})" for i in range(1, 7)]
    # each fusion seed is a `fuse` run directory: its controller stores the game, and
    # evaluate-matrix, given nothing but the u, gives Table 2's C(w) cell against E(u)
    chosen = json.loads((run / "fusion" / "known" / "selection.json").read_text())["chosen"]
    seed_dir = run / "fusion" / "known" / chosen
    assert json.loads((seed_dir / "result.json").read_text())["command"] == "fuse"
    code, out, err = run_cli(capsys, "evaluate-matrix", seed_dir / "controller.json",
                             "--switching-weights", f"{run}/switching_weights.npz:known",
                             "--episodes", "1000", "--out", tmp_path / "m2", "--json")
    assert code == 0, err
    cell = next(line.split(",")[2] for line in (run / "table2.csv").read_text().splitlines()
                if line.startswith("C(w),E(u),"))
    assert json.loads(out)["mean"][0][0] == pytest.approx(float(cell), abs=1e-6)
    # everything is done: --resume only remakes tables and report, with the same result
    code, out, err = run_cli(capsys, "reproduce", "--resume", run, "--json")
    assert code == 0, err
    again = json.loads(out)
    assert again["resumed"] is True and again["checks"] == res["checks"]


@pytest.mark.slow  # over a second (docs/testing.md)
def test_plot_train_and_matrix_runs(runs, tmp_path, capsys):
    code, out, err = run_cli(capsys, "plot", runs["known"], "--out", tmp_path / "figs")
    assert code == 0, err
    names = {p.name for p in (tmp_path / "figs").iterdir()}
    assert {"learning_curve.png", "controller_blue1.png", "controller_blue3.png"} <= names
    m = tmp_path / "m"
    assert cli.main(["evaluate-matrix", str(runs["c1"] / "controller.json"), "--opponents", "E1",
                     "--episodes", "20", "--out", str(m), "--quiet"]) == 0
    (m / "heatmap.png").unlink()
    code, out, err = run_cli(capsys, "plot", m)
    assert code == 0, err
    assert (m / "heatmap.png").is_file()


# --- bad input: exit code 2, one line, no traceback ---------------------------------------

BAD_CONFIGS = {
    "syntax.toml": "[ctf]\nspeed = 1.0\nnoise = = 0.1\n",
    "unknown-key.toml": "[ctf]\nspeed = 1.0\nsped = 2.0\n",
    "negative-speed.toml": "[ctf]\n# robots\nspeed = -1.0\n",
    "outside.toml": "[ctf]\nfront_x = [1.0, 3.0, 5.0, 7.0, 12.0]\n",
    "wrong-type.toml": "[ctf]\nspeed = \"fast\"\n",
    "unknown-table.toml": "[ctff]\nspeed = 1.0\n",
    "bad-tactic.toml": "[tactics.X]\n[[tactics.X.states]]\nname = \"a\"\naction = \"Fly\"\n",
    "bad-team.toml": "[team_tactics]\nE9 = [\"DL\", \"ZZ\"]\n",
    "bad-rows.toml": "[switching]\nweights = " + str([[[0.5, 0.4, 0.0, 0.0], [0, 1, 0, 0],
                                                       [0, 0, 1, 0], [0, 0, 0, 1]]] * 3) + "\n",
    "bad-prior.toml": "[switching.prior]\nconcentration = 0\n",
}


def _bad_weights(tmp_path: Path) -> dict[str, Path]:
    u = np.repeat(np.eye(4)[None], 3, axis=0)
    u[1, 2] = [0.2, 0.2, 0.2, 0.2]  # sums to 0.8
    js = tmp_path / "rows.json"
    js.write_text(json.dumps({"weights": u.tolist()}))
    npz = tmp_path / "rows.npz"
    np.savez(npz, u=u)
    two = tmp_path / "two.npz"
    np.savez(two, weights=np.repeat(np.repeat(np.eye(4)[None], 3, axis=0)[None], 2, axis=0))
    shape = tmp_path / "shape.json"
    shape.write_text(json.dumps([[1.0, 0.0], [0.0, 1.0]]))
    return {"rows_json": js, "rows_npz": npz, "two": two, "shape": shape}


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["train", "--opponent", "E9"], ["unknown opponent 'E9'", "E1", "DL"]),
        (["train", "--opponent", "E1", "--config", "{cfg}/syntax.toml"],
         ["syntax.toml:3:9: invalid TOML"]),
        (["train", "--opponent", "E1", "--config", "{cfg}/unknown-key.toml"],
         ["unknown-key.toml:3: [ctf] sped: unknown key", "speed"]),
        (["train", "--opponent", "E1", "--config", "{cfg}/negative-speed.toml"],
         ["negative-speed.toml:3: [ctf] speed: must be > 0, got -1.0"]),
        (["train", "--opponent", "E1", "--config", "{cfg}/outside.toml"],
         ["outside.toml:2: [ctf] front_x", "12.0", "outside [0, width=10.0]"]),
        (["train", "--opponent", "E1", "--config", "{cfg}/wrong-type.toml"],
         ["wrong-type.toml:2: [ctf] speed: must be a number", "'fast'"]),
        (["train", "--opponent", "E1", "--config", "{cfg}/unknown-table.toml"],
         ["unknown-table.toml:1: unknown table [ctff]"]),
        (["train", "--opponent", "E1", "--config", "{cfg}/bad-tactic.toml"],
         ["bad-tactic.toml", "tactic 'X'", "'Fly'"]),
        (["train", "--opponent", "E1", "--config", "{cfg}/bad-team.toml"],
         ["bad-team.toml", "'ZZ'"]),
        (["train", "--opponent", "E1", "--config", "{cfg}/bad-rows.toml"],
         ["bad-rows.toml:2: [switching] weights", "sums to 0.9"]),
        (["train", "--opponent", "E1", "--config", "{cfg}/bad-prior.toml"],
         ["bad-prior.toml:2: [switching.prior] concentration: must be > 0"]),
        (["train", "--opponent", "E1", "--config", "no-such-config"],
         ["no-such-config", "ctf-default"]),
        (["train", "--domain", "dectiger", "--opponent", "E1"], ["stratagem solve dectiger"]),
        (["train"], ["--opponent"]),
        (["train", "--opponent", "E1", "--address", "auto"], ["--address", "--backend ray"]),
        (["train", "--opponent", "E1", "--elites", "9", "--samples", "5"], ["--elites"]),
        (["fuse", "{c1}", "{small}", "--opponent-switching", "known"],
         ["different team sizes", "drives 3 agents", "drives 2 agents"]),
        (["fuse", "{c1}", "{c4}", "--opponent-switching", "known", "--weights", "{rows_json}"],
         ["rows.json", "switching[1, 2, :] sums to 0.8"]),
        (["fuse", "{c1}", "{c4}", "--opponent-switching", "sampled", "--weights", "{rows_npz}"],
         ["rows.npz", "sums to 0.8"]),
        (["fuse", "{c1}", "{c4}", "--opponent-switching", "known", "--weights", "{two}"],
         ["two.npz", "holds 2 sets", "known"]),
        (["fuse", "{c1}", "{c4}", "--opponent-switching", "known", "--weights", "{shape}"],
         ["shape.json", "shape (2, 2)"]),
        (["fuse", "{c1}", "--opponent-switching", "known"], ["two or more"]),
        (["fuse", "{c1}", "{c4}"], ["--opponent-switching"]),
        (["fuse", "{c1}", "{c4}", "--opponent-switching", "known", "--names", "A"], ["--names"]),
        (["render", "{small}", "--opponent", "E1", "--team-size", "3", "--out", "{tmp}/x.gif"],
         ["drives 2 agents", "ctf-3v3-E1", "--team-size"]),
        (["render", "{tiger}", "--opponent", "E1", "--out", "{tmp}/x.gif"],
         ["3 macro-actions in the controller", "29"]),
        (["render", "{c1}", "--opponent", "E1", "--out", "{tmp}/x.jpg"], [".gif or .png"]),
        (["render", "{c1}", "--opponent", "XX", "--out", "{tmp}/x.png"], ["unknown opponent"]),
        (["evaluate-matrix", "{c1}"], ["--opponents", "--unseen"]),
        (["evaluate-matrix", "{c1}", "{small}", "--opponents", "E1"], ["different team sizes"]),
        (["evaluate-matrix", "{c1}", "--opponents", "E1", "E1"], ["twice"]),
        (["reproduce", "--resume", "{c1_dir}"], ["made by 'stratagem train'"]),
        (["plot", "{tmp}/nowhere"], ["no such run directory"]),
        (["plot", "{tmp}"], ["not a run directory"]),
    ],
)
def test_bad_input_exits_2_with_one_line(argv, words, runs, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)  # a default run directory would appear here
    cfg = tmp_path / "cfg"
    cfg.mkdir()
    for name, text in BAD_CONFIGS.items():
        (cfg / name).write_text(text)
    tiger = tmp_path / "tiger"
    assert cli.main(["solve", "dectiger", "--nodes", "1", "--iterations", "1", "--samples", "2",
                     "--elites", "1", "--episodes", "2", "--final-episodes", "2",
                     "--out", str(tiger), "--quiet"]) == 0
    capsys.readouterr()
    fill = {"cfg": str(cfg), "tmp": str(tmp_path / "empty"), "c1_dir": str(runs["c1"]),
            "tiger": str(tiger / "controller.json"),
            **{k: str(runs[k] / "controller.json") for k in ("c1", "c4", "small")},
            **{k: str(v) for k, v in _bad_weights(tmp_path).items()}}
    (tmp_path / "empty").mkdir()
    argv = [a.format(**fill) for a in argv]
    code, out, err = run_cli(capsys, *argv)
    assert_usage_error(code, err, *(w.format(**fill) for w in words))
    assert out == ""
    assert not (tmp_path / "runs").exists()


# --- Ray (slow: starting a Ray runtime takes tens of seconds here) ------------------------


@pytest.mark.slow
@pytest.mark.ray
def test_train_on_ray_gives_the_local_numbers(tmp_path, capsys):
    pytest.importorskip("ray")
    local = _train(capsys, tmp_path / "local", "--opponent", "E1", "--no-compare")
    ray = _train(capsys, tmp_path / "ray", "--opponent", "E1", "--no-compare", "--backend", "ray")
    assert ray["backend"] == "ray" and ray["value_mc"] == local["value_mc"]
    import ray as ray_module

    assert not ray_module.is_initialized()  # the local runtime was shut down


@pytest.mark.slow  # over a second (docs/testing.md)
def test_reproduce_seeds_summarises_every_seed(tmp_path):
    """--seeds N: per check and per fitness threshold, the count of seeds where it held,
    as each seed's own result.json says; per fitness number, each seed's value."""
    from dataclasses import replace

    from stratagem.experiments.paper import ReproduceConfig, reproduce_seeds

    quick = ReproduceConfig.quick()
    config = replace(quick, seed=3, seeds=1, n_unseen_weights=2, n_training_weights=2,
                     eval_episodes=300)
    summary = reproduce_seeds(config, tmp_path, 2, progress=False, quick=True)
    results = [json.loads((tmp_path / f"seed{s}" / "result.json").read_text()) for s in (3, 4)]
    assert summary["seeds"] == [3, 4]
    for name, held in summary["checks_held"].items():
        assert held == sum(bool(r["checks"][name]) for r in results), name
    for name, held in summary["fit_held"].items():
        assert held == sum(bool(r["fitness"]["fit"][name]) for r in results), name
    assert set(summary["fit_held"]) == set(results[0]["fitness"]["fit"])
    for key in ("blind_gap", "informed_minus_start_only", "learned_answers_minus_start_only",
                "fusion_gap_recovered"):
        assert summary["fitness"][key] == [r["fitness"][key] for r in results], key
    for r in results:  # the learned answers never lose to the tables they start from
        tr = r["fitness"]["learned_answers_training"]
        assert tr["learned"] >= max(tr["stay"], tr["start"]) and tr["evaluations"] > 2
        f = r["fitness"]  # both shares are of the same C(w) lead over the best stratagem
        if f["fusion_gap_recovered"] is not None and f["fusion_learned_gap_recovered"] is not None:
            assert f["fusion_learned_gap_recovered"] * f["learned_answers_minus_best_stratagem"] \
                == pytest.approx(f["fusion_gap_recovered"] * f["informed_minus_best_stratagem"])
    # seeds that differ (the quick run's blind_gap is 0 in both: its second climb, over
    # the observation rows, finds nothing on so small a budget)
    key = "informed_minus_start_only"
    assert results[0]["fitness"][key] != results[1]["fitness"][key]
    for s, r in zip((3, 4), results, strict=True):  # the report says why the gap is 0
        report = (tmp_path / f"seed{s}" / "report.md").read_text()
        assert ("confirmed no move" in report) == (r["fitness"]["blind_gap"] == 0), s
        assert "learned_answers_minus_start_only (what answering a switch is worth)" in report
        assert "### Detection against a placebo" in report
    text = (tmp_path / "summary.md").read_text()
    assert "| fitness: looking is worth points: blind_gap > 5 s.e. |" in text
    assert "| seed 3 | seed 4 |" in text and "| detection_minus_placebo |" in text


@pytest.mark.slow  # over a second (docs/testing.md)
def test_train_blind_saves_a_controller_that_ignores_what_it_sees(tmp_path, capsys):
    """--blind trains on the game with every observation 0 and saves the tied tables, so the
    file plays in the full game as it played blind; a factory domain refuses it."""
    from stratagem.domains.ctf import make_domain
    from stratagem.engine import simulate

    res = _train(capsys, tmp_path / "b", "--opponent", "E2", "--blind", "--no-compare")
    c = load_controller(tmp_path / "b" / "controller.json")
    assert c.meta["blind"] is True and "blind" in res["domain"]
    np.testing.assert_array_equal(c.next, np.repeat(c.next[:, :, :1], c.next.shape[2], axis=2))
    full, blind = make_domain(opponent="E2"), make_domain(opponent="E2", blind=True)
    a, b = (simulate(d, c, 200, seed=5).returns for d in (full, blind))
    np.testing.assert_array_equal(a, b)  # what it sees changes nothing
    cfg = tomllib.loads((tmp_path / "b" / "config.toml").read_text())
    assert cfg["train"]["blind"] is True
    code, out, err = run_cli(capsys, "train", "--domain", "dectiger", "--blind", "--out",
                             tmp_path / "t")
    assert code == 2 and "--blind is an option of capture the flag" in err
