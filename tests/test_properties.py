"""Numerical invariants as property tests (issue 6 §5).

- Every distribution row stays a probability vector (non-negative, sums to one,
  zero where masked) after any number of G-DICE ``tell`` updates with any
  finite scores, and every number G-DICE keeps stays finite.
- ``tell`` refuses NaN and infinite scores with ``ConfigError``.
- Exact and Monte Carlo values agree (3 standard errors) on random small
  tabular models; the models come from fixed numpy seeds, so the check cannot
  flake: the engine gives the same numbers for the same seed on any machine.
- The ``.dpomdp`` reader reads back exactly what a writer of any of the
  format's forms wrote, for random models.
- Splitting a G-DICE run at any iteration through a checkpoint (save, load,
  continue) gives exactly the state of the run that never stopped.

Hypothesis budgets are small and derandomised, so the default suite stays fast
and repeatable.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from stratagem import gdice
from stratagem.checkpoint import load_state, save_state
from stratagem.controller import ControllerDistribution
from stratagem.domains.dpomdp import parse_dpomdp
from stratagem.domains.tabular import TabularModel
from stratagem.engine import simulate
from stratagem.engine.exact import exact_value
from stratagem.errors import ConfigError

QUICK = settings(max_examples=40, deadline=None, derandomize=True, database=None,
                 suppress_health_check=list(HealthCheck))


# --- G-DICE updates keep distributions ----------------------------------------------------


@st.composite
def gdice_setups(draw):
    """A G-DICE config and a start distribution with random masks (every row keeps an entry)."""
    k, q = draw(st.integers(1, 3)), draw(st.integers(1, 4))
    n_act, n_obs = draw(st.integers(1, 4)), draw(st.integers(1, 3))
    samples = draw(st.integers(1, 12))
    config = gdice.GDiceConfig(
        n_nodes=q, n_samples=samples, n_elites=draw(st.integers(1, samples)),
        alpha=draw(st.one_of(st.floats(1e-6, 1.0), st.just(1.0))),
        entropy_floor=draw(st.one_of(st.just(0.0), st.floats(0.0, 0.999))),
        learn_start=draw(st.booleans()), seed=draw(st.integers(0, 2**32)))
    rng = np.random.default_rng(draw(st.integers(0, 2**32)))
    action_mask = rng.random((k, n_act)) < 0.7
    action_mask[np.arange(k), rng.integers(0, n_act, k)] = True  # one action each, at least
    obs_counts = rng.integers(1, n_obs + 1, k)
    state = gdice.init(config, k, n_act, n_obs, action_mask, obs_counts)
    return config, state


SCORES = st.floats(-1e150, 1e150, allow_nan=False, allow_infinity=False)  # sums cannot overflow


def assert_probability_rows(dist: ControllerDistribution) -> None:
    for name in ("action", "next", "start"):
        p, m = getattr(dist, f"p_{name}"), getattr(dist, f"mask_{name}")
        assert np.all(np.isfinite(p)), name
        assert np.all(p >= 0), name
        assert np.all(p[~m] == 0), f"mass on masked entries of p_{name}"
        np.testing.assert_allclose(p.sum(-1), 1.0, atol=1e-9, err_msg=name)


@QUICK
@given(gdice_setups(), st.data())
def test_rows_stay_probability_vectors_after_any_updates(setup, data):
    config, state = setup
    seen = -math.inf
    for _ in range(data.draw(st.integers(1, 8), label="iterations")):
        batch = gdice.ask(state, config)
        for name in ("action", "next", "start"):  # samples only use allowed entries
            table, mask = getattr(batch, name), getattr(state.dist, f"mask_{name}")
            assert np.all(np.take_along_axis(mask[None], table[..., None], -1))
        values = np.array(data.draw(st.one_of(
            st.lists(SCORES, min_size=config.n_samples, max_size=config.n_samples),
            st.lists(st.sampled_from((0.0, 1.0, -1.0)), min_size=config.n_samples,
                     max_size=config.n_samples)),  # ties
            label="scores"))
        old = state
        state, row = gdice.tell(state, config, batch, values)
        assert_probability_rows(state.dist)
        assert state.iteration == old.iteration + 1
        assert row["restarted"] or state.threshold >= old.threshold  # the level set only rises
        seen = max(seen, float(values.max()))
        assert state.best_value == seen and math.isfinite(state.best_value)
        assert all(math.isfinite(v) for v in row.values()), row


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_tell_refuses_non_finite_scores(bad):
    config = gdice.GDiceConfig(n_nodes=2, n_samples=4, n_elites=2)
    state = gdice.init(config, 2, 3, 2)
    batch = gdice.ask(state, config)
    with pytest.raises(ConfigError, match="finite"):
        gdice.tell(state, config, batch, np.array([0.0, bad, 1.0, 2.0]))
    with pytest.raises(ConfigError, match="expected 4 values"):
        gdice.tell(state, config, batch, np.zeros(3))


# --- exact and Monte Carlo values agree -------------------------------------------------------


def random_model(seed: int) -> TabularModel:
    """A small random Dec-POMDP: sparse rows, 1-3 agents with their own counts."""
    rng = np.random.default_rng(seed)
    k = int(rng.integers(1, 4))
    s = int(rng.integers(1, 5))
    n_act = tuple(int(x) for x in rng.integers(1, 4, k))
    n_obs = tuple(int(x) for x in rng.integers(1, 4, k))
    ja, jo = math.prod(n_act), math.prod(n_obs)

    def rows(shape):
        p = rng.random(shape) * (rng.random(shape) < 0.6)  # some zeros
        p[..., 0] += (p.sum(-1) == 0)  # no empty row
        return p / p.sum(-1, keepdims=True)

    return TabularModel(
        agent_names=tuple(f"agent{i}" for i in range(k)),
        state_names=tuple(f"s{i}" for i in range(s)),
        action_names=tuple(tuple(f"a{j}" for j in range(n)) for n in n_act),
        obs_names=tuple(tuple(f"o{j}" for j in range(n)) for n in n_obs),
        T=rows((s, ja, s)), O=rows((ja, s, jo)), R=rng.normal(0, 5, (s, ja)).round(3),
        b0=rows((s,)), discount=float(rng.choice([0.5, 0.9, 1.0])), name=f"random{seed}",
    ).validate()


@pytest.mark.parametrize("seed", range(12))
def test_exact_and_monte_carlo_values_agree_on_random_models(seed):
    model = random_model(seed)
    horizon = 12
    domain = model.to_domain(horizon)
    dist = ControllerDistribution.uniform(model.n_agents, 2, domain.n_actions, domain.n_obs,
                                          domain.action_mask(), domain.obs_counts(),
                                          learn_start=True)
    batch = dist.sample(3, np.random.default_rng(seed))
    sim = simulate(domain, batch, 3000, seed=seed)
    for i in range(len(batch)):
        exact = exact_value(model, batch.take(i), horizon=horizon)
        se = float(sim.stderr[i])
        assert abs(sim.mean[i] - exact) <= 3 * se + 1e-9 * (1 + abs(exact)), (
            seed, i, float(sim.mean[i]), exact, se)


# --- the .dpomdp reader reads what a writer wrote -----------------------------------------


def to_dpomdp(model: TabularModel, rng: np.random.Generator) -> str:
    """``model`` as .dpomdp text, each block in a form drawn at random (names or indices,
    joint or per-agent actions, one entry per number, row vectors or matrices)."""
    def num(x: float) -> str:
        return repr(float(x))

    def joint(j: int, counts, names) -> str:
        if rng.random() < 0.4:
            return str(j)
        parts = np.unravel_index(j, counts)
        return " ".join(names[a][int(i)] if rng.random() < 0.5 else str(int(i))
                        for a, i in enumerate(parts))

    def state(i: int) -> str:
        return model.state_names[i] if rng.random() < 0.5 else str(i)

    named = rng.random() < 0.5
    lines = [f"agents: {' '.join(model.agent_names) if named else model.n_agents}",
             f"discount: {num(model.discount)}", "values: reward",
             f"states: {' '.join(model.state_names)}", "start:",
             " ".join(num(p) for p in model.b0), "actions:",
             *(" ".join(a) for a in model.action_names), "observations:",
             *(" ".join(o) for o in model.obs_names)]
    n_act, n_obs = model.n_actions, model.n_obs
    s = model.n_states
    for j in range(math.prod(n_act)):
        a = joint(j, n_act, model.action_names)
        form = rng.integers(3)
        if form == 0:  # the whole matrix
            lines += [f"T: {a} :"] + [" ".join(num(p) for p in model.T[i, j]) for i in range(s)]
        elif form == 1:  # one row per start state
            lines += [f"T: {a} : {state(i)} : " + " ".join(num(p) for p in model.T[i, j])
                      for i in range(s)]
        else:  # one entry per probability
            lines += [f"T: {a} : {state(i)} : {state(t)} : {num(model.T[i, j, t])}"
                      for i in range(s) for t in range(s)]
        if rng.random() < 0.5:
            lines += [f"O: {a} :"] + [" ".join(num(p) for p in model.O[j, t]) for t in range(s)]
        else:
            lines += [f"O: {a} : {state(t)} : {joint(o, n_obs, model.obs_names)} : "
                      f"{num(model.O[j, t, o])}"
                      for t in range(s) for o in range(math.prod(n_obs))]
        lines += [f"R: {a} : {state(i)} : * : * : {num(model.R[i, j])}" for i in range(s)]
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize("seed", range(20))
def test_the_reader_reads_back_what_was_written(seed):
    model = random_model(seed)
    text = to_dpomdp(model, np.random.default_rng(seed))
    back = parse_dpomdp(text, f"random{seed}.dpomdp")
    for key in ("T", "O", "R", "b0"):
        np.testing.assert_array_equal(getattr(back, key), getattr(model, key), err_msg=key)
    assert back.discount == model.discount
    assert (back.state_names, back.action_names, back.obs_names) == (
        model.state_names, model.action_names, model.obs_names)


# --- a run split by a checkpoint is the run that never stopped --------------------------------


def _noisy_scores(batch, iteration: int) -> np.ndarray:
    """A deterministic stand-in scorer: depends on the samples and the iteration only."""
    rng = np.random.default_rng([7, iteration])
    weights = rng.normal(size=batch.action.shape[1:])
    return (batch.action * weights).sum(axis=(1, 2)) + rng.normal(size=len(batch))


@settings(max_examples=15, deadline=None, derandomize=True, database=None,
          suppress_health_check=list(HealthCheck))
@given(st.integers(1, 7), st.integers(0, 2**16))
def test_a_run_split_by_a_checkpoint_equals_the_run_that_never_stopped(split, seed):
    import tempfile

    from stratagem.training import run_gdice

    config = gdice.GDiceConfig(n_nodes=3, iterations=8, n_samples=10, n_elites=3, alpha=0.4,
                               entropy_floor=0.01, seed=seed)
    fresh = gdice.init(config, 2, 3, 2)
    straight = run_gdice(_noisy_scores, fresh, config, progress=False)
    with tempfile.TemporaryDirectory() as tmp:
        first = run_gdice(_noisy_scores, fresh, gdice.GDiceConfig(
            **{**config.to_dict(), "iterations": split}), progress=False)
        save_state(tmp, first)
        resumed, _ = load_state(tmp)
    resumed = run_gdice(_noisy_scores, resumed, config, progress=False)
    for name in ("p_action", "p_next", "p_start"):
        np.testing.assert_array_equal(getattr(resumed.dist, name), getattr(straight.dist, name))
    for name in ("best_action", "best_next", "best_start"):
        np.testing.assert_array_equal(getattr(resumed, name), getattr(straight, name))
    assert (resumed.best_value, resumed.threshold, resumed.iteration) == (
        straight.best_value, straight.threshold, straight.iteration)
    def timeless(history):
        return [{k: v for k, v in row.items() if k != "seconds"} for row in history]

    assert timeless(resumed.history) == timeless(straight.history)
