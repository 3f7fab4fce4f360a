"""Checkpoints by wall-clock interval, buffered metrics (issue 14), in ``gdice_loop.run_gdice``.

A fake clock drives the interval, so nothing here depends on the machine's speed.
Checked: which iterations are checkpointed under each policy; that the metrics
file is never behind a checkpoint (every line up to it is written first); that
a crash between checkpoints, resumed from the last one, and a Ctrl-C give the
run that never stopped; and clear errors for a bad policy.
"""

from __future__ import annotations

import json
import os
import signal
import threading

import pytest

from conftest import load_problem
from stratagem import gdice, gdice_loop
from stratagem.checkpoint import load_state
from stratagem.engine.exact import exact_scorer
from stratagem.errors import StratagemError

ITERATIONS = 9
STEP_SECONDS = 4.0  # fake seconds each iteration takes


@pytest.fixture
def setup():
    model = load_problem("dectiger")
    domain = model.to_domain(10, 0.9)
    config = gdice.GDiceConfig(n_nodes=2, n_samples=12, n_elites=3, iterations=ITERATIONS,
                               seed=5)

    def fresh():
        return gdice.init(config, domain.n_agents, domain.n_actions, domain.n_obs,
                          domain.action_mask(), domain.obs_counts())

    return exact_scorer(model, 0.9, 10), config, fresh


class FakeClock:
    """Stands in for the ``time`` module inside ``gdice_loop``: advances only when told."""

    def __init__(self):
        self.now = 1000.0

    def monotonic(self):
        return self.now

    def perf_counter(self):
        return self.now


@pytest.fixture
def clock(monkeypatch):
    fake = FakeClock()
    monkeypatch.setattr(gdice_loop, "time", fake)
    return fake


@pytest.fixture
def saves(monkeypatch):
    """The iteration of every checkpoint written; asserts the metrics are never behind it."""
    seen = []
    real = gdice_loop.save_state

    def spy(run_dir, state, extra=None):
        lines = (run_dir / "metrics.jsonl").read_text().splitlines()
        assert [json.loads(x)["iteration"] for x in lines] == list(range(1, state.iteration + 1))
        seen.append(state.iteration)
        real(run_dir, state, extra)

    monkeypatch.setattr(gdice_loop, "save_state", spy)
    return seen


def ticking(scorer, clock, crash_at=None, sigint_at=None):
    """The scorer, with the fake clock advancing per call; optionally crashing or Ctrl-C."""

    def score(batch, iteration):
        clock.now += STEP_SECONDS
        if crash_at is not None and iteration + 1 == crash_at:
            raise RuntimeError("crash")
        if sigint_at is not None and iteration + 1 == sigint_at:
            os.kill(os.getpid(), signal.SIGINT)  # the handler only sets a flag
        return scorer(batch, iteration)

    return score


def rows(run_dir):
    out = [json.loads(x) for x in (run_dir / "metrics.jsonl").read_text().splitlines()]
    return [{k: v for k, v in r.items() if k != "seconds"} for r in out]


@pytest.mark.parametrize(("every", "seconds", "expected"), [
    (None, 10.0, [3, 6, 9]),  # 12 s > 10 s after 3 iterations of 4 s; always at the end
    (None, None, [9]),  # only at the end
    (2, None, [2, 4, 6, 8, 9]),
    (4, 10.0, [3, 4, 7, 8, 9]),  # whichever comes first
    (None, 0.0, list(range(1, 10))),  # every iteration
])
def test_which_iterations_are_checkpointed(setup, clock, saves, tmp_path, every, seconds,
                                           expected):
    scorer, config, fresh = setup
    state = gdice_loop.run_gdice(ticking(scorer, clock), fresh(), config, run_dir=tmp_path,
                               checkpoint_every=every, checkpoint_seconds=seconds,
                               progress=False)
    assert saves == expected
    assert state.iteration == ITERATIONS
    assert [r["iteration"] for r in rows(tmp_path)] == list(range(1, ITERATIONS + 1))


def test_the_default_is_ten_seconds_of_wall_time(setup, clock, saves, tmp_path):
    scorer, config, fresh = setup
    assert gdice_loop.CHECKPOINT_SECONDS == 10.0
    gdice_loop.run_gdice(ticking(scorer, clock), fresh(), config, run_dir=tmp_path, progress=False)
    assert saves == [3, 6, 9]


def test_a_crash_between_checkpoints_resumes_to_the_uninterrupted_run(setup, clock, saves,
                                                                      tmp_path):
    scorer, config, fresh = setup
    ref_dir, run_dir = tmp_path / "ref", tmp_path / "run"
    ref_dir.mkdir()
    run_dir.mkdir()
    ref = gdice_loop.run_gdice(ticking(scorer, clock), fresh(), config, run_dir=ref_dir,
                             progress=False)
    with pytest.raises(RuntimeError, match="crash"):
        gdice_loop.run_gdice(ticking(scorer, clock, crash_at=5), fresh(), config,
                           run_dir=run_dir, progress=False)
    state, _ = load_state(run_dir)
    # a scorer that raises (a Python domain's error, a lost cluster) checkpoints the last
    # completed iteration on its way out, so nothing done is lost
    assert state.iteration == 4
    assert [r["iteration"] for r in rows(run_dir)] == [1, 2, 3, 4]
    done = gdice_loop.run_gdice(ticking(scorer, clock), state, config, run_dir=run_dir,
                              progress=False)
    assert rows(run_dir) == rows(ref_dir)
    assert done.best_value == ref.best_value
    assert (done.dist.p_next == ref.dist.p_next).all()
    assert load_state(run_dir)[0].history == load_state(ref_dir)[0].history


@pytest.mark.skipif(threading.current_thread() is not threading.main_thread(),
                    reason="signal handlers need the main thread")
def test_ctrl_c_checkpoints_at_once_and_resumes_exactly(setup, clock, saves, tmp_path):
    scorer, config, fresh = setup
    ref_dir, run_dir = tmp_path / "ref", tmp_path / "run"
    ref_dir.mkdir()
    run_dir.mkdir()
    gdice_loop.run_gdice(ticking(scorer, clock), fresh(), config, run_dir=ref_dir, progress=False)
    saves.clear()
    with pytest.raises(gdice_loop.Interrupted, match="after iteration 5/9"):
        gdice_loop.run_gdice(ticking(scorer, clock, sigint_at=5), fresh(), config,
                           run_dir=run_dir, progress=False)
    assert saves == [3, 5]
    state, _ = load_state(run_dir)
    assert state.iteration == 5
    gdice_loop.run_gdice(ticking(scorer, clock), state, config, run_dir=run_dir, progress=False)
    assert rows(run_dir) == rows(ref_dir)


@pytest.mark.parametrize(("every", "seconds", "match"), [
    (0, 10.0, "checkpoint_every"), (1.5, None, "checkpoint_every"), (True, None, "checkpoint_every"),
    (None, -1.0, "checkpoint_seconds"), (None, float("nan"), "checkpoint_seconds"),
    (None, float("inf"), "checkpoint_seconds"), (None, "10", "checkpoint_seconds"),
])
def test_a_bad_policy_is_a_clear_error(setup, tmp_path, every, seconds, match):
    scorer, config, fresh = setup
    with pytest.raises(StratagemError, match=match):
        gdice_loop.run_gdice(scorer, fresh(), config, run_dir=tmp_path, checkpoint_every=every,
                           checkpoint_seconds=seconds, progress=False)
