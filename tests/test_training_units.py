"""Unit tests of training's small helpers: the checkpoint policy check, the metric-line
buffer and its truncation on resume, the checkpoint-fits check, the Monte Carlo scorer
and the black-box polish's common-random-number returns (``simulate`` replaced by a
recorder where the wiring is what is tested). Fast: no kernel runs."""

from __future__ import annotations

import json
import sys
from types import SimpleNamespace

import numpy as np
import pytest

from stratagem import gdice, training
from stratagem.controller import SampleBatch
from stratagem.engine.rng import FUSION_SEED_STRIDE
from stratagem.errors import StratagemError, UserEnvironmentError


@pytest.mark.parametrize("every", [None, 1, 7, np.int64(3)])
@pytest.mark.parametrize("seconds", [None, 0, 0.0, 2.5, np.float32(1.0), np.int32(4)])
def test_good_checkpoint_policies_pass(every, seconds):
    training._check_checkpoint_policy(every, seconds)


@pytest.mark.parametrize("every", [0, -1, True, False, 2.0, "3"])
def test_bad_checkpoint_every_is_refused(every):
    with pytest.raises(StratagemError,
                       match=rf"^checkpoint_every must be a positive integer or None, got {every!r}$"):
        training._check_checkpoint_policy(every, None)


@pytest.mark.parametrize("seconds", [-0.5, float("nan"), float("inf"), True, "1", [1]])
def test_bad_checkpoint_seconds_is_refused(seconds):
    with pytest.raises(StratagemError) as err:
        training._check_checkpoint_policy(None, seconds)
    assert str(err.value) == ("checkpoint_seconds must be a finite number of seconds >= 0 or None, "
                              f"got {seconds!r}")


class Sink:
    def __init__(self, fail=False):
        self.name, self.fail, self.writes, self.flushes = "/x/metrics.jsonl", fail, [], 0

    def write(self, text):
        if self.fail:
            raise OSError(28, "No space left on device")
        self.writes.append(text)

    def flush(self):
        self.flushes += 1


def test_write_lines_writes_once_and_empties_the_buffer():
    f = Sink()
    training._write_lines(f, [])
    assert f.writes == [] and f.flushes == 0
    pending = ["a\n", "b\n"]
    training._write_lines(f, pending)
    assert f.writes == ["a\nb\n"] and f.flushes == 1 and pending == []


def test_write_lines_on_a_full_disk_is_an_environment_error():
    pending = ["a\n"]
    with pytest.raises(UserEnvironmentError, match="No space left on device") as err:
        training._write_lines(Sink(fail=True), pending)
    assert "metrics.jsonl" in str(err.value) and "Errno" not in str(err.value)
    assert pending == ["a\n"]


def test_write_lines_error_without_strerror_keeps_the_message():
    class Bare(Sink):
        def write(self, text):
            raise OSError("disk gone")

    with pytest.raises(UserEnvironmentError, match="disk gone"):
        training._write_lines(Bare(), ["a\n"])


def test_truncate_metrics_keeps_lines_up_to_the_checkpoint(tmp_path):
    path = tmp_path / "metrics.jsonl"
    training._truncate_metrics(path, 3)  # no file: nothing happens
    assert not path.exists()
    lines = [json.dumps({"iteration": i, "v": i * 1.5}) for i in (1, 2, 3, 4, 5)]
    path.write_text("\n".join(lines[:2]) + "\n" + json.dumps({"other": 1}) + "\n{torn\n"
                    + "\n".join(lines[2:]) + "\n" + '{"iteration": 6, "v"')
    training._truncate_metrics(path, 3)
    assert path.read_text() == "".join(x + "\n" for x in
                                       [lines[0], lines[1], json.dumps({"other": 1}), lines[2]])
    training._truncate_metrics(path, 0)
    assert path.read_text() == json.dumps({"other": 1}) + "\n"


def test_checkpoint_that_does_not_fit_is_refused():
    config = gdice.GDiceConfig(n_nodes=3)
    state = gdice.init(config, 2, 4, 5, None, None)
    dom = SimpleNamespace(n_agents=2, n_actions=4, n_obs=5)
    training._check_checkpoint_fits(state, dom, config, "rd")  # fits
    for changed in ({"n_agents": 3}, {"n_actions": 2}, {"n_obs": 6}):
        d = SimpleNamespace(**{**vars(dom), **changed})
        with pytest.raises(StratagemError) as err:
            training._check_checkpoint_fits(state, d, config, "rd")
        want = (d.n_agents, 3, d.n_actions, d.n_obs)
        assert str(err.value) == (
            "rd: the checkpoint holds controllers for 2 agents, 3 nodes, 4 macro-actions and 5 "
            f"observations; this run needs {want[0]}, {want[1]}, {want[2]} and {want[3]} "
            "(is it another run's checkpoint?)")
    with pytest.raises(StratagemError, match="3 nodes.*needs 2, 4, 4 and 5"):
        training._check_checkpoint_fits(state, dom, gdice.GDiceConfig(n_nodes=4), "rd")


def test_mc_scorer_passes_its_settings_to_simulate(monkeypatch):
    calls = []

    def fake(domain, batch, n, *, seed, iteration, crn, backend):
        calls.append((domain, n, seed, iteration, crn, backend))
        return SimpleNamespace(mean=np.array([1.5, -2.0]))

    monkeypatch.setattr(training, "simulate", fake)
    config = gdice.GDiceConfig(n_episodes=17, seed=9, crn=False)
    got = training.mc_scorer("dom", config, backend="bk")("batch", 6)
    np.testing.assert_array_equal(got, [1.5, -2.0])
    assert calls == [("dom", 17, 9, 6, False, "bk")]


def batch_of(n):
    return SampleBatch(np.arange(n).reshape(n, 1, 1), np.zeros((n, 1, 1, 1), dtype=np.int64),
                       np.zeros((n, 1), dtype=np.int64))


def test_crn_returns_chunks_batches_and_concatenates_domains(monkeypatch):
    calls = []

    def fake(d, sub, n, *, seed, iteration, crn, backend):
        calls.append((d, len(sub), n, seed, iteration, crn, backend))
        ids = sub.action[:, 0, 0].astype(float)
        return SimpleNamespace(returns=ids[:, None] * 10 + d + np.arange(n)[None, :] * 0.1)

    monkeypatch.setattr(training, "simulate", fake)
    # the module (the package exports the function under the same name)
    monkeypatch.setattr(sys.modules["stratagem.engine.simulate"], "MAX_SIMULATIONS", 6)
    returns = training.crn_returns([1.0, 2.0], seed=4, backend="bk")
    got = returns(batch_of(5), 3, 2)  # chunks of 6 // 2 = 3 samples
    s0, s1 = 4, 4 + FUSION_SEED_STRIDE
    assert calls == [(1.0, 3, 2, s0, 3, True, "bk"), (2.0, 3, 2, s1, 3, True, "bk"),
                     (1.0, 2, 2, s0, 3, True, "bk"), (2.0, 2, 2, s1, 3, True, "bk")]
    ids = np.arange(5.0)[:, None] * 10
    expect = np.concatenate([ids + 1 + [0, 0.1], ids + 2 + [0, 0.1]], axis=1)
    np.testing.assert_allclose(got, expect)
    calls.clear()
    returns(batch_of(2), 0, 10)  # more episodes than the cap: one sample a chunk
    assert [c[1] for c in calls] == [1, 1, 1, 1]


def test_progress_is_silent_when_disabled():
    bar = training._Progress("x", 10, 2, enabled=False)
    with bar as b:
        b.update({"iteration": 3, "best_ever": 1.0, "elite_mean": 0.5})
    assert bar._progress is None and (bar.label, bar.total, bar.done) == ("x", 10, 2)
