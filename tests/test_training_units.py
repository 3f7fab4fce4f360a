"""Unit tests of training's small helpers: the checkpoint policy check, the metric-line
buffer and its truncation on resume, the checkpoint-fits check, the Monte Carlo scorer
and the black-box polish's common-random-number returns (``simulate`` replaced by a
recorder where the wiring is what is tested). Fast: no kernel runs."""

from __future__ import annotations

import json
import os
import re
import signal
import sys
import threading
import time
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

import stratagem.engine.exact as exact_module
from stratagem import gdice, gdice_loop, training
from stratagem.controller import SampleBatch
from stratagem.engine.rng import FUSION_SEED_STRIDE
from stratagem.errors import StratagemError, UserEnvironmentError


@pytest.mark.parametrize("every", [None, 1, 7, np.int64(3)])
@pytest.mark.parametrize("seconds", [None, 0, 0.0, 2.5, np.float32(1.0), np.int32(4)])
def test_good_checkpoint_policies_pass(every, seconds):
    gdice_loop._check_checkpoint_policy(every, seconds)


@pytest.mark.parametrize("every", [0, -1, True, False, 2.0, "3"])
def test_bad_checkpoint_every_is_refused(every):
    with pytest.raises(StratagemError,
                       match=rf"^checkpoint_every must be a positive integer or None, got {every!r}$"):
        gdice_loop._check_checkpoint_policy(every, None)


@pytest.mark.parametrize("seconds", [-0.5, float("nan"), float("inf"), True, "1", [1]])
def test_bad_checkpoint_seconds_is_refused(seconds):
    with pytest.raises(StratagemError) as err:
        gdice_loop._check_checkpoint_policy(None, seconds)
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
    gdice_loop._write_lines(f, [])
    assert f.writes == [] and f.flushes == 0
    pending = ["a\n", "b\n"]
    gdice_loop._write_lines(f, pending)
    assert f.writes == ["a\nb\n"] and f.flushes == 1 and pending == []


def test_write_lines_on_a_full_disk_is_an_environment_error():
    pending = ["a\n"]
    with pytest.raises(UserEnvironmentError, match="No space left on device") as err:
        gdice_loop._write_lines(Sink(fail=True), pending)
    assert "metrics.jsonl" in str(err.value) and "Errno" not in str(err.value)
    assert pending == ["a\n"]


def test_write_lines_error_without_strerror_keeps_the_message():
    class Bare(Sink):
        def write(self, text):
            raise OSError("disk gone")

    with pytest.raises(UserEnvironmentError, match="disk gone"):
        gdice_loop._write_lines(Bare(), ["a\n"])


def test_truncate_metrics_keeps_lines_up_to_the_checkpoint(tmp_path):
    path = tmp_path / "metrics.jsonl"
    gdice_loop._truncate_metrics(path, 3)  # no file: nothing happens
    assert not path.exists()
    lines = [json.dumps({"iteration": i, "v": i * 1.5}) for i in (1, 2, 3, 4, 5)]
    path.write_text("\n".join(lines[:2]) + "\n" + json.dumps({"other": 1}) + "\n{torn\n"
                    + "\n".join(lines[2:]) + "\n" + '{"iteration": 6, "v"')
    gdice_loop._truncate_metrics(path, 3)
    assert path.read_text() == "".join(x + "\n" for x in
                                       [lines[0], lines[1], json.dumps({"other": 1}), lines[2]])
    gdice_loop._truncate_metrics(path, 0)
    assert path.read_text() == json.dumps({"other": 1}) + "\n"


def test_checkpoint_that_does_not_fit_is_refused():
    config = gdice.GDiceConfig(n_nodes=3)
    state = gdice.init(config, 2, 4, 5, None, None)
    dom = SimpleNamespace(n_agents=2, n_actions=4, n_obs=5)
    gdice_loop._check_checkpoint_fits(state, dom, config, "rd")  # fits
    for changed in ({"n_agents": 3}, {"n_actions": 2}, {"n_obs": 6}):
        d = SimpleNamespace(**{**vars(dom), **changed})
        with pytest.raises(StratagemError) as err:
            gdice_loop._check_checkpoint_fits(state, d, config, "rd")
        want = (d.n_agents, 3, d.n_actions, d.n_obs)
        assert str(err.value) == (
            "rd: the checkpoint holds controllers for 2 agents, 3 nodes, 4 macro-actions and 5 "
            f"observations; this run needs {want[0]}, {want[1]}, {want[2]} and {want[3]} "
            "(is it another run's checkpoint?)")
    with pytest.raises(StratagemError, match="3 nodes.*needs 2, 4, 4 and 5"):
        gdice_loop._check_checkpoint_fits(state, dom, gdice.GDiceConfig(n_nodes=4), "rd")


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
    bar = gdice_loop._Progress("x", 10, 2, enabled=False)
    with bar as b:
        b.update({"iteration": 3, "best_ever": 1.0, "elite_mean": 0.5})
    assert bar._progress is None and (bar.label, bar.total, bar.done) == ("x", 10, 2)


def test_progress_shows_the_label_count_and_latest_scores_on_stderr(capsys, monkeypatch):
    clock = iter([100.0, 106.0, 130.0])  # entered; 1 iteration in 6 s; 5 in 30 s
    monkeypatch.setattr(gdice_loop.time, "perf_counter", lambda: next(clock))
    bar = gdice_loop._Progress("G-DICE lab", 10, 2, enabled=True)
    with bar as b:
        task = bar._progress.tasks[0]
        assert (task.description, task.total, task.completed, task.fields) == (
            "G-DICE lab", 10, 2, {"info": ""})
        b.update({"iteration": 3, "best_ever": 1.234, "elite_mean": -0.5})
        # counted from the resume's first iteration (2 were done): 6 s each, 7 to go
        assert task.completed == 3
        assert task.fields["info"] == "best 1.23  elite mean -0.50  6.00 s/it  ETA 0:42"
        b.update({"iteration": 7, "best_ever": 2.0, "elite_mean": 0.256})
    assert not bar._progress.live.is_started  # stopped on exit
    assert task.completed == 7
    err = capsys.readouterr()
    assert err.out == ""
    # the columns: label, bar, done/total, the latest scores, seconds per iteration, time left
    last = err.err.strip().splitlines()[-1]
    assert re.fullmatch(r"G-DICE lab ━+[╸ ━]* ?7/10 best 2\.00  elite mean 0\.26  6\.00 s/it  "
                        r"ETA 0:18", last), last


def test_progress_exit_passes_the_exception_on_and_does_not_swallow_it():
    bar = gdice_loop._Progress("x", 4, 0, enabled=True)
    with pytest.raises(RuntimeError, match="boom"), bar:
        raise RuntimeError("boom")
    assert not bar._progress.live.is_started
    assert gdice_loop._Progress("x", 4, 0, enabled=False).__exit__(None, None, None) is False


# --- _select: the better of the best sample and the mode, on the selection stream -----------

def state_with_best(config, same_as_mode=False, n_agents=2, n_actions=3, n_obs=2):
    """A fresh state whose best sample is (or is not) the distribution's mode."""
    state = gdice.init(config, n_agents, n_actions, n_obs)
    mode = state.dist.mode()
    best = [t[0].copy() for t in (mode.action, mode.next, mode.start)]
    if not same_as_mode:
        best[0][-1, -1] = n_actions - 1  # one entry differs (the mode's is 0)
    state.best_action, state.best_next, state.best_start = best
    state.best_value = 1.0
    return state


def is_batch(got, want):
    return all(np.array_equal(x, y) for x, y in zip(got.take(0), want.take(0), strict=True))


def fake_select_simulate(scores, calls, mode):
    """simulate for _select: ``scores[candidate][domain]``, the candidate told by its tables."""

    def fake(d, cand, n, *, seed, iteration, backend):
        which = "mode" if is_batch(cand, mode) else "best"
        calls.append((d, which, n, seed, iteration, backend))
        return SimpleNamespace(mean=np.array([scores[which][d]]))

    return fake


@pytest.mark.parametrize(("scores", "label"), [
    # the mean over the domains decides, although the first domain alone prefers the other
    ({"best": [1.0, 4.0], "mode": [3.0, 1.0]}, "best-sample"),
    ({"best": [3.0, -2.0], "mode": [1.0, 1.5]}, "distribution-mode"),
    ({"best": [2.0, 2.0], "mode": [3.0, 1.0]}, "best-sample"),  # a tie keeps the best sample
    ({"best": [-1.0, 0.0], "mode": [-0.75, 0.0]}, "distribution-mode"),
])
def test_select_keeps_the_candidate_with_the_higher_mean_over_domains(monkeypatch, scores, label):
    config = gdice.GDiceConfig(n_nodes=3, final_episodes=37, seed=11)
    state = state_with_best(config)
    calls = []
    monkeypatch.setattr(training, "simulate", fake_select_simulate(scores, calls, state.dist.mode()))
    got, chosen = training._select(state, [0, 1], config, "bk")
    assert chosen == label
    want = gdice.best_batch(state) if label == "best-sample" else state.dist.mode()
    assert is_batch(got, want)
    it = training.SELECT_ITERATION
    assert calls == [(0, "best", 37, 11, it, "bk"), (1, "best", 37, 11, it, "bk"),
                     (0, "mode", 37, 11, it, "bk"), (1, "mode", 37, 11, it, "bk")]
    assert it == int(training.Stream.SELECT) and it not in (0, training.FINAL_ITERATION)


def test_select_without_a_choice_returns_the_best_sample_unscored(monkeypatch):
    config = gdice.GDiceConfig(n_nodes=2)
    state = state_with_best(config, same_as_mode=True)
    monkeypatch.setattr(training, "simulate", lambda *a, **k: pytest.fail("scored"))
    got, chosen = training._select(state, [0], config, None)
    assert chosen == "best-sample" and is_batch(got, gdice.best_batch(state))
    # a difference in any table is a choice: the start node
    state.best_start = state.best_start.copy()
    state.best_start[1] = 1
    calls = []
    monkeypatch.setattr(training, "simulate", fake_select_simulate(
        {"best": [0.0], "mode": [1.0]}, calls, state.dist.mode()))
    assert training._select(state, [0], config, None)[1] == "distribution-mode" and len(calls) == 2



@pytest.mark.parametrize(("scores", "label"), [
    ([2.0, 2.0, 2.0], "best-sample"),  # all equal: G-DICE's own best sample
    ([1.0, 3.0, 3.0], "distribution-mode"),  # the mode and the incumbent tie: the mode
    ([1.0, 2.0, 3.0], "incumbent"),
    ([4.0, 2.0, 4.0], "best-sample"),
])
@pytest.mark.parametrize("exact", [True, False])
def test_select_with_an_incumbent_breaks_ties_toward_the_earlier_candidate(monkeypatch, scores,
                                                                          label, exact):
    """Best sample, mode, incumbent in that order; of equal scores the earlier one wins,
    scored exactly or on common episodes."""
    config = gdice.GDiceConfig(n_nodes=3, final_episodes=9, seed=2)
    state = state_with_best(config)
    best, mode = gdice.best_batch(state), state.dist.mode()
    incumbent = SampleBatch(*(t.copy() for t in (mode.action, mode.next, mode.start)))
    incumbent.start[0, 0] = 2  # differs from both
    order = [best, mode, incumbent]

    def score_of(batch):
        return next(v for c, v in zip(order, scores, strict=True) if is_batch(batch, c))

    monkeypatch.setattr(training, "_exact_polish_model",
                        lambda domains, start: "model" if exact else None)
    monkeypatch.setattr(exact_module, "exact_values",
                        lambda model, c, discount, horizon: np.array([score_of(c)]))
    monkeypatch.setattr(training, "simulate", lambda d, c, n, **kw: SimpleNamespace(
        mean=np.array([score_of(c)])))
    domains = [SimpleNamespace(discount=0.9, horizon=10)]
    got, chosen = training._select(state, domains, config, None, incumbent=incumbent)
    assert chosen == label and is_batch(got, order[["best-sample", "distribution-mode",
                                                    "incumbent"].index(label)])

# --- _polish: exact scoring where it fits, else common random numbers; the budgets ----------

class PolishSpy:
    """Stands in for ``polish.polish``: records its arguments, returns shifted tables."""

    def __init__(self):
        self.calls = []

    def __call__(self, start, space, pconfig, *, scorer=None, returns=None, reads=None,
                 features=None, blind_restarts=False, **kwargs):
        self.calls.append(SimpleNamespace(start=start, space=space, pconfig=pconfig,
                                          scorer=scorer, returns=returns, reads=reads,
                                          features=features, blind_restarts=blind_restarts))
        a, n, s = (t.copy() for t in start)
        a[0, 0] += 1
        return training.polishing.PolishResult((a, n, s), 2.5, 1.5, 7, 3, 2, True)


@pytest.fixture
def polish_spy(monkeypatch):
    spy = PolishSpy()
    monkeypatch.setattr(training.polishing, "polish", spy)
    return spy


@pytest.mark.parametrize(("max_work", "max_evaluations", "cap"), [
    (1000.0, 0, 6),  # 0: no limit, so the work cap (1000 // 162)
    (1000.0, 100, 6),
    (1000.0, 6, 6),
    (1000.0, 5, 5),
    (100.0, 0, 1),  # at least one evaluation
])
def test_polish_scores_exactly_within_the_work_cap(monkeypatch, polish_spy, max_work,
                                                  max_evaluations, cap):
    config = gdice.GDiceConfig(n_nodes=3, seed=21)
    state = state_with_best(config)
    best = gdice.best_batch(state)
    # 3 states, 2 joint observations, 2 agents of 3 nodes: one evaluation costs 3**2 * 2 * 3**2
    # = 162 (asymmetric enough that S * 2 or q * k would give another cap)
    model = SimpleNamespace(n_states=3, O=np.zeros((2, 3, 2)), n_agents=2)
    seen = []
    monkeypatch.setattr(training, "_exact_polish_model",
                        lambda domains, start: seen.append((domains, start)) or model)
    monkeypatch.setattr(exact_module, "exact_scorer",
                        lambda m, discount, horizon: ("exact", m, discount, horizon))
    domains = [SimpleNamespace(discount=0.95, horizon=12)]
    pconfig = training.polishing.PolishConfig(max_work=max_work, max_evaluations=max_evaluations,
                                              seed=3, restarts=4)
    clock = SimpleNamespace(now=50.0)

    def perf_counter():
        clock.now += 0.75
        return clock.now

    monkeypatch.setattr(training, "time", SimpleNamespace(perf_counter=perf_counter))
    got, info = training._polish(best, state, domains, config, pconfig, "bk")
    (call,) = polish_spy.calls
    assert call.scorer == ("exact", model, 0.95, 12) and call.returns is None
    assert call.pconfig == replace(pconfig, seed=21, max_evaluations=cap)
    assert call.space.mask_next is state.dist.mask_next
    assert call.space.mask_action is state.dist.mask_action
    assert call.space.mask_start is state.dist.mask_start
    assert seen[0][0] is domains
    for s, b in zip(call.start, best.take(0), strict=True):
        assert np.array_equal(s, b) and not np.shares_memory(s, b)  # a copy
    polished = call.start[0].copy()
    polished[0, 0] += 1  # what the spy returned, as a batch of one
    for g, w in zip(got.take(0), (polished, call.start[1], call.start[2]), strict=True):
        assert np.array_equal(g, w)
    assert len(got) == 1
    assert info.pop("seconds") == 0.75  # the polish's own wall time
    assert info == {"value_before": 1.5, "value_after": 2.5, "evaluations": 7, "steps": 3,
                    "climbs": 2, "from_restart": True, "streams": 0, "scored": "exact",
                    "config": call.pconfig.to_dict()}


@pytest.mark.parametrize(("n_episodes", "p_episodes", "confirm", "max_evaluations", "mc_share",
                          "ratio", "want"), [
    # want: (episodes, confirm_episodes, max_evaluations) of the polish
    (30, 20, 1000, 0, 0.25, 5, (20, 100, 15)),  # cap 0.25 * 4 iterations * 10 samples * 30 / 20
    (30, 50, 120, 7, 0.25, 5, (30, 120, 7)),  # episodes at most G-DICE's; cap 10, budget 7
    (30, 50, 120, 12, 0.25, 5, (30, 120, 10)),  # the cap wins
    (1, 20, 1000, 0, 0.25, 5, (2, 10, 5)),  # one-episode G-DICE: pairs need 2; cap 10 * 1 / 2
    (30, 20, 1000, 0, 0.001, 5, (20, 100, 1)),  # at least one evaluation
    (30, 20, 1000, 0, 0.25, 30, (20, 600, 15)),  # confirmations of 30 screenings' episodes
    (30, 20, 300, 0, 0.25, 30, (20, 300, 15)),  # ... at most confirm_episodes
])
def test_polish_by_simulation_stays_within_its_share_of_gdice(monkeypatch, polish_spy, n_episodes,
                                                            p_episodes, confirm,
                                                            max_evaluations, mc_share, ratio,
                                                            want):
    config = gdice.GDiceConfig(n_nodes=2, seed=8, iterations=4, n_samples=10, n_elites=2,
                               n_episodes=n_episodes)
    state = state_with_best(config)
    monkeypatch.setattr(training, "_exact_polish_model", lambda domains, start: None)
    monkeypatch.setattr(training, "crn_returns",
                        lambda domains, seed, backend: ("crn", tuple(domains), seed, backend))
    monkeypatch.setattr(training, "crn_reads", lambda domains, seed: ("reads", tuple(domains), seed))
    pconfig = training.polishing.PolishConfig(episodes=p_episodes, confirm_episodes=confirm,
                                              max_evaluations=max_evaluations, mc_share=mc_share,
                                              confirm_ratio=ratio)
    domains = [SimpleNamespace(runner=None, name="d0"), SimpleNamespace(runner=None, name="d1")]
    got, info = training._polish(gdice.best_batch(state), state, domains, config, pconfig, "bk")
    (call,) = polish_spy.calls
    assert call.scorer is None and call.returns == ("crn", tuple(domains), 8, "bk")
    assert call.reads == ("reads", tuple(domains), 8)  # compiled domains: reads screen
    assert call.space.mask_next is state.dist.mask_next
    episodes, confirm_episodes, budget = want
    assert call.pconfig == replace(pconfig, seed=8, episodes=episodes,
                                   confirm_episodes=confirm_episodes, max_evaluations=budget)
    assert info["scored"] == "paired-mc" and info["config"] == call.pconfig.to_dict()


def test_exact_polish_model_is_a_single_tabular_domain_that_fits(monkeypatch):
    from conftest import load_problem
    from stratagem.errors import ValidationError

    model = load_problem("dectiger")
    calls = []

    def exact_value(m, start, discount, horizon):
        calls.append((m, start, discount, horizon))
        if horizon > 50:
            raise ValidationError("too big")
        if horizon == 13:
            raise RuntimeError("a bug")
        return 0.0

    monkeypatch.setattr(exact_module, "exact_value", exact_value)

    def dom(info, horizon=9):
        return SimpleNamespace(info=info, discount=0.85, horizon=horizon)

    start = ("a", "n", "s")
    assert training._exact_polish_model([dom({"model": model})], start) is model
    assert calls == [(model, start, 0.85, 9)]
    calls.clear()
    for domains in ([dom({"model": model}), dom({"model": model})],  # several: simulation
                    [dom({"model": model}, horizon=60)],  # exact evaluation refuses it
                    [dom({})], [dom({"model": "not a model"})], [dom(None)],
                    [dom(SimpleNamespace(get=lambda key: model))]):  # info not a dict
        assert training._exact_polish_model(domains, start) is None
    assert calls == [(model, start, 0.85, 60)]  # only the one that reached exact_value
    with pytest.raises(RuntimeError, match="a bug"):  # not a size refusal: not hidden
        training._exact_polish_model([dom({"model": model}, horizon=13)], start)


def test_load_checkpoint_reads_the_state_and_checks_that_it_fits(tmp_path):
    from stratagem.checkpoint import save_state

    config = gdice.GDiceConfig(n_nodes=3, seed=2)
    state = state_with_best(config, n_agents=2, n_actions=4, n_obs=5)
    state.iteration, state.best_value = 6, 4.25
    save_state(tmp_path, state)
    dom = SimpleNamespace(n_agents=2, n_actions=4, n_obs=5)
    got = training.load_checkpoint(tmp_path, dom, config)
    assert got.iteration == 6 and got.best_value == 4.25
    assert np.array_equal(got.best_action, state.best_action)
    assert np.array_equal(got.dist.p_next, state.dist.p_next)
    with pytest.raises(StratagemError, match=rf"^{re.escape(str(tmp_path))}: the checkpoint holds "
                                             r"controllers for 2 agents, 3 nodes, 4 macro"):
        training.load_checkpoint(tmp_path, SimpleNamespace(n_agents=2, n_actions=4, n_obs=4),
                                 config)
    with pytest.raises(StratagemError, match="no checkpoint here"):
        training.load_checkpoint(tmp_path / "none", dom, config)


# --- train: the wiring of G-DICE, selection, polish and the final re-scoring ------------------

def tables_batch(shift):
    """A 2-agent, 2-node controller (3 actions, 2 observations) told apart by ``shift``."""
    action = (np.array([[0, 1], [2, 0]]) + shift) % 3
    nxt = (np.array([[[0, 1], [1, 1]], [[1, 0], [0, 0]]]) + shift) % 2
    start = np.array([shift % 2, 1])
    return SampleBatch(action[None], nxt[None], start[None])


class TrainRig:
    """``train`` with every stage replaced by a recorder; the final returns are chosen."""

    def __init__(self, monkeypatch, finals):
        self.log, self.finals, self.clock = [], finals, 100.0
        self.state = SimpleNamespace(tag="trained")
        self.selected, self.polished = tables_batch(1), tables_batch(2)
        self.polish_info = {"value_before": 1.0, "value_after": 2.0, "seconds": 9.5}
        rig = self

        class Clock:
            @staticmethod
            def perf_counter():
                return rig.clock

        def init(config, n_agents, n_actions, n_obs, mask, counts, *, prior):
            self.log.append(("init", n_agents, n_actions, n_obs, mask, counts, prior))
            return SimpleNamespace(tag="fresh")

        def run_gdice(scorer, state, config, **kw):
            self.log.append(("run_gdice", scorer, state.tag, kw))
            rig.clock += 2.5  # the optimisation's wall time
            return self.state

        def select(state, domains, config, backend, incumbent=None):
            assert incumbent is None  # train was given none
            self.log.append(("select", state.tag, list(domains), backend))
            rig.clock += 100.0  # not part of ``seconds``
            return self.selected, "distribution-mode"

        def polish(best, state, domains, config, pconfig, backend):
            self.log.append(("polish", best, state.tag, list(domains), pconfig, backend))
            return self.polished, dict(self.polish_info)

        def simulate(d, batch, n, *, seed, iteration, backend):
            self.log.append(("simulate", d, batch, n, seed, iteration, backend))
            return SimpleNamespace(returns=np.array([self.finals[d.name]]))

        monkeypatch.setattr(training, "time", Clock)
        monkeypatch.setattr(gdice, "init", init)
        monkeypatch.setattr(training, "run_gdice", run_gdice)
        monkeypatch.setattr(training, "_select", select)
        monkeypatch.setattr(training, "_polish", polish)
        monkeypatch.setattr(training, "simulate", simulate)
        monkeypatch.setattr(training, "mc_scorer",
                            lambda domain, config, backend: ("mc", domain.name, backend))
        monkeypatch.setattr(training, "load_checkpoint", lambda run_dir, domain, config: (
            self.log.append(("load", run_dir, domain.name, config))
            or SimpleNamespace(tag="loaded")))

    def calls(self, what):
        return [c[1:] for c in self.log if c[0] == what]


def fake_domain(name="dom"):
    return SimpleNamespace(
        name=name, n_agents=2, n_actions=3, n_obs=2, horizon=np.int64(7),
        discount=np.float64(0.75), agent_names=("a", "b"),
        action_names=(("x", "y", "z"), ("u", "v", "w")), obs_names=(("o", "p"), ("q", "r")),
        action_mask=lambda: "mask", obs_counts=lambda: "counts")


def test_train_wires_gdice_selection_polish_and_the_final_stream(monkeypatch):
    dom = fake_domain()
    rig = TrainRig(monkeypatch, {"dom": [1.0, 2.0, 6.0]})
    config = gdice.GDiceConfig(n_nodes=2, final_episodes=3, seed=17)
    pconfig = training.polishing.PolishConfig(restarts=2)
    result = training.train(dom, config, prior="prior", run_dir="rd", checkpoint_every=3,
                            checkpoint_seconds=4.5, progress=True, backend="bk", polish=pconfig)
    assert rig.calls("init") == [(2, 3, 2, "mask", "counts", "prior")]
    assert rig.calls("run_gdice") == [(("mc", "dom", "bk"), "fresh", {
        "run_dir": "rd", "checkpoint_every": 3, "checkpoint_seconds": 4.5, "progress": True,
        "label": "G-DICE dom", "reader": None})]  # the paper's update reads nothing
    assert rig.calls("select") == [("trained", [dom], "bk")]
    assert rig.calls("polish") == [(rig.selected, "trained", [dom], pconfig, "bk")]
    # the polished controller is re-scored on the final stream, and returned
    assert rig.calls("simulate") == [(dom, rig.polished, 3, 17, training.FINAL_ITERATION, "bk")]
    c = result.controller
    assert is_batch(c.batch(), rig.polished)
    assert (c.agent_names, c.action_names, c.obs_names) == (
        dom.agent_names, dom.action_names, dom.obs_names)
    assert result.value == 3.0 and result.stderr == pytest.approx(np.std([1, 2, 6], ddof=1) / 3**0.5)
    assert result.seconds == 2.5 and result.state is rig.state
    assert result.polish == rig.polish_info  # with its seconds
    assert c.meta == {"domain": "dom", "horizon": 7, "discount": 0.75, "value_mc": 3.0,
                      "stderr_mc": result.stderr, "final_episodes": 3,
                      "selected": "distribution-mode", "gdice": config.to_dict(),
                      "polish": {"value_before": 1.0, "value_after": 2.0}}  # no timings
    assert type(c.meta["horizon"]) is int and type(c.meta["discount"]) is float
    assert type(c.meta["value_mc"]) is float and type(result.value) is float
    assert type(c.meta["final_episodes"]) is int
    # the controller owns its tables
    assert not np.shares_memory(c.action, rig.polished.action)


def test_train_without_polish_returns_the_selected_controller_over_the_final_domains(monkeypatch):
    dom, other = fake_domain(), fake_domain("other")
    rig = TrainRig(monkeypatch, {"dom": [0.0, 1.0], "other": [5.0, 7.0, 2.0]})
    config = gdice.GDiceConfig(n_nodes=2, final_episodes=4, seed=5)
    result = training.train(dom, config, scorer="mine", label="lab", final_domains=[other, dom],
                            polish=None)
    (run,) = rig.calls("run_gdice")
    assert run[0] == "mine" and run[2] == {"run_dir": None, "checkpoint_every": None,
                                           "checkpoint_seconds": training.CHECKPOINT_SECONDS,
                                           "progress": False, "label": "lab",
                                           "reader": None}
    assert rig.calls("select") == [("trained", [other, dom], None)]
    assert rig.calls("polish") == []
    assert [c[:2] for c in rig.calls("simulate")] == [(other, rig.selected), (dom, rig.selected)]
    returns = np.array([5.0, 7.0, 2.0, 0.0, 1.0])  # concatenated over the domains
    assert result.value == pytest.approx(returns.mean())
    assert result.stderr == pytest.approx(returns.std(ddof=1) / np.sqrt(5))
    assert result.polish is None and "polish" not in result.controller.meta
    assert result.controller.meta["final_episodes"] == 5
    assert is_batch(result.controller.batch(), rig.selected)


def test_train_resumes_from_the_run_directorys_checkpoint(monkeypatch, tmp_path):
    dom = fake_domain()
    rig = TrainRig(monkeypatch, {"dom": [1.0, 3.0]})
    config = gdice.GDiceConfig(n_nodes=2)
    training.train(dom, config, run_dir=tmp_path, resume=True, polish=None)
    assert rig.calls("load") == [(tmp_path, "dom", config)] and rig.calls("init") == []
    assert rig.calls("run_gdice")[0][1] == "loaded"
    with pytest.raises(StratagemError, match="^resume needs a run directory$"):
        training.train(dom, config, resume=True)
    bad = gdice.GDiceConfig(n_nodes=0)
    with pytest.raises(gdice.ConfigError, match="n_nodes"):  # the settings are checked first
        training.train(dom, bad, run_dir=tmp_path, resume=True)
    assert len(rig.calls("load")) == 1


# --- run_gdice with a numpy scorer (no kernels): history, metrics, progress, errors, Ctrl-C ---

RUN_CONFIG = gdice.GDiceConfig(n_nodes=2, n_samples=6, n_elites=2, iterations=4, seed=3)


def table_scorer(batch, iteration):
    """A score read off the tables (plus the iteration): the best sample changes over a run."""
    return (batch.action.sum(axis=(1, 2)) * 1.5 - batch.next.sum(axis=(1, 2, 3))
            + 0.1 * iteration).astype(float)


def fresh_state(config=RUN_CONFIG):
    return gdice.init(config, 2, 3, 2)


def metric_rows(run_dir):
    return [json.loads(x) for x in (run_dir / "metrics.jsonl").read_text().splitlines()]


def test_run_gdice_keeps_the_history_writes_it_and_reports_each_state(tmp_path):
    seen = []
    state = training.run_gdice(table_scorer, fresh_state(), RUN_CONFIG, run_dir=tmp_path,
                               progress=False, extra={"k": [1, 2]},
                               on_iteration=lambda s: seen.append((s.iteration, len(s.history))))
    assert state.iteration == 4 and seen == [(1, 1), (2, 2), (3, 3), (4, 4)]
    assert [r["iteration"] for r in state.history] == [1, 2, 3, 4]
    assert metric_rows(tmp_path) == state.history  # one line per row, in order
    assert (tmp_path / "metrics.jsonl").read_text().endswith("}\n")
    # the same run without a run directory: the same state, no files
    other = tmp_path / "none"
    same = training.run_gdice(table_scorer, fresh_state(), RUN_CONFIG, progress=False)
    assert [{k: v for k, v in r.items() if k != "seconds"} for r in same.history] == [
        {k: v for k, v in r.items() if k != "seconds"} for r in state.history]
    assert not other.exists()
    # the checkpoint holds the final state and the extra
    from stratagem.checkpoint import load_state

    saved, extra = load_state(tmp_path)
    assert saved.iteration == 4 and extra == {"k": [1, 2]}
    assert saved.best_value == state.best_value
    # a run already done runs nothing, and keeps the file
    again = training.run_gdice(pytest.fail, saved, RUN_CONFIG, run_dir=tmp_path, progress=False)
    assert again.iteration == 4 and metric_rows(tmp_path) == state.history


def test_run_gdice_resumed_appends_after_the_checkpoints_lines(tmp_path):
    half = replace(RUN_CONFIG, iterations=2)
    first = training.run_gdice(table_scorer, fresh_state(), half, run_dir=tmp_path,
                               progress=False)
    with (tmp_path / "metrics.jsonl").open("a") as f:  # a line past the checkpoint (a crash)
        f.write(json.dumps({"iteration": 3, "stale": True}) + "\n")
    done = training.run_gdice(table_scorer, first, RUN_CONFIG, run_dir=tmp_path, progress=False)
    got = metric_rows(tmp_path)
    assert [r["iteration"] for r in got] == [1, 2, 3, 4] and "stale" not in got[2]
    assert got == done.history


def test_run_gdice_shows_its_progress_by_default(capsys):
    training.run_gdice(table_scorer, fresh_state(), RUN_CONFIG)
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert re.match(r"G-DICE ━+ 4/4 best -?\d+\.\d\d  elite mean -?\d+\.\d\d  \d+\.\d\d s/it  "
                    r"ETA \d+:\d\d$", last), last
    training.run_gdice(table_scorer, fresh_state(), RUN_CONFIG, label="mine", progress=True)
    assert capsys.readouterr().err.strip().splitlines()[-1].startswith("mine ━")
    training.run_gdice(table_scorer, fresh_state(), RUN_CONFIG, progress=False)
    assert capsys.readouterr().err == ""


def test_run_gdice_cannot_open_its_metrics_file(tmp_path):
    (tmp_path / "metrics.jsonl").mkdir()  # a directory where the file goes
    with pytest.raises(UserEnvironmentError) as err:
        training.run_gdice(table_scorer, fresh_state(), RUN_CONFIG, run_dir=tmp_path,
                           progress=False)
    assert err.value.path == tmp_path / "metrics.jsonl"
    assert err.value.reason == "Is a directory" and "Errno" not in str(err.value)


def test_run_gdice_saves_the_iterations_done_when_the_scorer_fails(tmp_path):
    def failing(batch, iteration):
        if iteration == 2:
            raise KeyError("lost worker")
        return table_scorer(batch, iteration)

    with pytest.raises(KeyError, match="lost worker"):
        training.run_gdice(failing, fresh_state(), RUN_CONFIG, run_dir=tmp_path,
                           checkpoint_seconds=None, progress=False, extra={"e": 1})
    from stratagem.checkpoint import load_state

    saved, extra = load_state(tmp_path)
    assert saved.iteration == 2 and extra == {"e": 1}
    assert [r["iteration"] for r in metric_rows(tmp_path)] == [1, 2]
    with pytest.raises(KeyError):  # no run directory: the error alone
        training.run_gdice(failing, fresh_state(), RUN_CONFIG, progress=False)


def test_run_gdice_failing_at_once_writes_no_checkpoint(tmp_path):
    def failing(batch, iteration):
        raise ValueError("bad domain")

    with pytest.raises(ValueError, match="bad domain"):
        training.run_gdice(failing, fresh_state(), RUN_CONFIG, run_dir=tmp_path, progress=False)
    assert not (tmp_path / "state.npz").exists()
    assert (tmp_path / "metrics.jsonl").read_text() == ""


@pytest.mark.skipif(threading.current_thread() is not threading.main_thread(),
                    reason="signal handlers need the main thread")
@pytest.mark.parametrize("with_dir", [True, False])
def test_run_gdice_ctrl_c_message(tmp_path, with_dir):
    def interrupting(batch, iteration):
        if iteration == 1:
            os.kill(os.getpid(), signal.SIGINT)  # the handler only sets a flag
        return table_scorer(batch, iteration)

    run_dir = tmp_path if with_dir else None
    before = signal.getsignal(signal.SIGINT)
    with pytest.raises(training.Interrupted) as err:
        training.run_gdice(interrupting, fresh_state(), RUN_CONFIG, run_dir=run_dir,
                           checkpoint_seconds=None, progress=False)
    if with_dir:
        assert str(err.value) == ("interrupted after iteration 2/4; checkpoint saved. Continue "
                                  f"with the same command and --resume {tmp_path}")
        assert [r["iteration"] for r in metric_rows(tmp_path)] == [1, 2]
    else:
        assert str(err.value) == "interrupted after iteration 2/4"
    assert signal.getsignal(signal.SIGINT) is before  # restored


@pytest.mark.skipif(threading.current_thread() is not threading.main_thread(),
                    reason="signal handlers need the main thread")
def test_ctrl_c_in_a_long_iteration_drops_it_keeps_the_others_and_resumes_exactly(
        tmp_path, monkeypatch):
    """An iteration still running past the grace is dropped: Interrupted, the iterations
    before it checkpointed (none due by time or count), and the resume ends as the run
    that never stopped."""
    from stratagem.engine.simulate import check_interrupts

    monkeypatch.setattr(gdice_loop, "STOP_GRACE_S", 0.0)

    def interrupting(batch, iteration):
        if iteration == 2:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.002)
            check_interrupts()  # between two chunks of a long simulation: past the grace
        return table_scorer(batch, iteration)

    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    whole = training.run_gdice(table_scorer, fresh_state(), RUN_CONFIG, run_dir=tmp_path / "a",
                               checkpoint_seconds=None, progress=False)
    with pytest.raises(training.Interrupted) as err:
        training.run_gdice(interrupting, fresh_state(), RUN_CONFIG, run_dir=tmp_path / "b",
                           checkpoint_seconds=None, progress=False)
    assert str(err.value) == (
        "interrupted during iteration 3/4, which was dropped (still running 0 s after the "
        f"Ctrl-C); 2 iterations done; checkpoint saved. Continue with the same command and "
        f"--resume {tmp_path / 'b'}")
    from stratagem.checkpoint import load_state

    state, _ = load_state(tmp_path / "b")
    assert state.iteration == 2
    assert [r["iteration"] for r in metric_rows(tmp_path / "b")] == [1, 2]
    resumed = training.run_gdice(table_scorer, state, RUN_CONFIG, run_dir=tmp_path / "b",
                                 checkpoint_seconds=None, progress=False)
    assert resumed.best_value == whole.best_value
    for key in ("p_action", "p_next", "p_start"):
        assert np.array_equal(getattr(resumed.dist, key), getattr(whole.dist, key))


@pytest.mark.skipif(threading.current_thread() is not threading.main_thread(),
                    reason="signal handlers need the main thread")
def test_ctrl_c_dropping_the_first_iteration_is_a_plain_interrupt(tmp_path, monkeypatch):
    """Nothing done, nothing kept: no checkpoint is claimed, a plain KeyboardInterrupt
    (the command line then removes the new run directory: tests/test_python_domain_ctrl_c.py)."""
    from stratagem.engine.simulate import check_interrupts

    monkeypatch.setattr(gdice_loop, "STOP_GRACE_S", 0.0)

    def interrupting(batch, iteration):
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.002)
        check_interrupts()
        return table_scorer(batch, iteration)

    with pytest.raises(KeyboardInterrupt):
        training.run_gdice(interrupting, fresh_state(), RUN_CONFIG, run_dir=tmp_path,
                           checkpoint_seconds=None, progress=False)
    assert not (tmp_path / "state.npz").exists()


@pytest.mark.skipif(threading.current_thread() is not threading.main_thread(),
                    reason="signal handlers need the main thread")
def test_ctrl_c_in_the_last_iteration_finishes_the_run(tmp_path):
    def interrupting(batch, iteration):
        if iteration == 3:
            os.kill(os.getpid(), signal.SIGINT)
        return table_scorer(batch, iteration)

    state = training.run_gdice(interrupting, fresh_state(), RUN_CONFIG, run_dir=tmp_path,
                               checkpoint_seconds=None, progress=False)
    assert state.iteration == 4


@pytest.mark.skipif(threading.current_thread() is not threading.main_thread(),
                    reason="signal handlers need the main thread")
def test_sigint_flag_second_ctrl_c_and_grace_period(monkeypatch):
    clock = SimpleNamespace(now=50.0)
    monkeypatch.setattr(gdice_loop, "time", SimpleNamespace(monotonic=lambda: clock.now))
    checks = []
    monkeypatch.setattr(gdice_loop, "interrupt_check", _recording_check(checks))
    before = signal.getsignal(signal.SIGINT)
    with gdice_loop._sigint_flag() as flag:
        assert flag == {"stop": False, "when": 0.0, "abandoned": False}
        (between,) = checks
        between()  # no Ctrl-C yet: nothing
        os.kill(os.getpid(), signal.SIGINT)
        assert flag == {"stop": True, "when": 50.0, "abandoned": False}
        clock.now = 50.0 + gdice_loop.STOP_GRACE_S
        between()  # within the grace period: the iteration may finish
        clock.now += 0.01
        with pytest.raises(KeyboardInterrupt):
            between()
        assert flag["abandoned"]
        with pytest.raises(KeyboardInterrupt):  # a second Ctrl-C stops at once
            os.kill(os.getpid(), signal.SIGINT)
    assert signal.getsignal(signal.SIGINT) is before


def _recording_check(checks):
    from contextlib import contextmanager

    @contextmanager
    def check(fn):
        checks.append(fn)
        yield

    return check


def test_sigint_flag_off_the_main_thread_is_a_plain_flag():
    out = {}

    def body():
        with gdice_loop._sigint_flag() as flag:
            out["flag"] = dict(flag)
            out["handler"] = signal.getsignal(signal.SIGINT)

    before = signal.getsignal(signal.SIGINT)
    t = threading.Thread(target=body)
    t.start()
    t.join()
    assert out == {"flag": {"stop": False, "when": 0.0, "abandoned": False}, "handler": before}


def test_run_gdice_times_each_iteration_and_checkpoints_when_the_interval_is_reached(
        monkeypatch, tmp_path):
    clock = SimpleNamespace(now=10.0)
    fake = SimpleNamespace(monotonic=lambda: clock.now, perf_counter=lambda: clock.now)
    monkeypatch.setattr(gdice_loop, "time", fake)
    saves = []
    real = gdice_loop.save_state
    monkeypatch.setattr(gdice_loop, "save_state", lambda d, st, extra=None: (
        saves.append(st.iteration), real(d, st, extra)))

    def scorer(batch, iteration):
        clock.now += 4.0  # each iteration takes 4 s
        return table_scorer(batch, iteration)

    state = training.run_gdice(scorer, fresh_state(), replace(RUN_CONFIG, iterations=5),
                               run_dir=tmp_path, checkpoint_seconds=8.0, progress=False)
    assert [r["seconds"] for r in state.history] == [4.0] * 5  # the scorer's time, per row
    assert saves == [2, 4, 5]  # 8 s since the last one (exactly: due), and the end


def test_run_gdice_metrics_file_that_cannot_be_opened_without_an_errno(monkeypatch, tmp_path):
    def no_open(*args, **kwargs):
        raise OSError("refused by a plug-in")

    monkeypatch.setattr(gdice_loop, "open", no_open, raising=False)
    with pytest.raises(UserEnvironmentError) as err:
        training.run_gdice(table_scorer, fresh_state(), RUN_CONFIG, run_dir=tmp_path,
                           progress=False)
    assert err.value.reason == "refused by a plug-in"


def test_run_gdice_stopped_mid_iteration_still_writes_the_lines_done(tmp_path):
    def stopping(batch, iteration):
        if iteration == 3:
            raise KeyboardInterrupt  # not an Exception: no checkpoint on the way out
        return table_scorer(batch, iteration)

    with pytest.raises(KeyboardInterrupt):
        training.run_gdice(stopping, fresh_state(), RUN_CONFIG, run_dir=tmp_path,
                           checkpoint_seconds=None, progress=False)
    assert not (tmp_path / "state.npz").exists()
    # the three completed rows are on disk (a resume drops them: they are past the checkpoint)
    assert [r["iteration"] for r in metric_rows(tmp_path)] == [1, 2, 3]


@pytest.mark.parametrize("race", [True, False])
def test_the_blind_first_second_climb_opens_strata_only_with_racing(polish_spy, race):
    """With racing the climb over every row gets node moves (its strata) and blind
    restarts; without, it is the earlier polish exactly (the numbers of race=False)."""
    space = training.polishing.Space.uniform(2, 3, 2, 4)
    start = space.random(np.random.default_rng(1))
    pconfig = training.polishing.PolishConfig(race=race)
    training._climbs(start, space, pconfig, True, returns="r", reads="q", features="f")
    first, second = polish_spy.calls
    assert first.pconfig == pconfig and not first.blind_restarts
    assert second.pconfig == replace(pconfig, node_moves=race)
    assert second.blind_restarts is race
    assert second.features == first.features == "f"
