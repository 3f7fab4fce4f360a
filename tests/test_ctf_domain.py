"""Capture the flag as an engine domain: the Domain record, determinism, bounds, rendering."""

from __future__ import annotations

import functools

import numba
import numpy as np
import pytest
from PIL import Image

from stratagem.controller import ControllerDistribution
from stratagem.domains import ctf
from stratagem.domains.ctf import sim
from stratagem.engine import simulate, trace
from stratagem.errors import ConfigError


@functools.cache
def domain(opponent: str = "E1", n_blue: int = 3, n_red: int = 3, horizon: int = 100):
    return ctf.make_domain(ctf.CTFConfig(n_blue=n_blue, n_red=n_red), opponent=opponent,
                           horizon=horizon)


def random_batch(d, n=20, nodes=5, seed=0):
    dist = ControllerDistribution.uniform(d.n_agents, nodes, d.n_actions, d.n_obs)
    return dist.sample(n, np.random.default_rng(seed))


def test_domain_record():
    d = domain()
    assert d.module == ctf.MODULE == "stratagem.domains.ctf.sim"
    assert d.agent_names == ("blue1", "blue2", "blue3")
    assert d.n_actions == 29 and d.n_obs == 128 and d.horizon == 100 and d.discount == 1.0
    assert ctf.make_domain(ctf.version2()).n_obs == 64  # the touch rule: the paper's six bits
    names = d.action_names[0]
    assert names[:3] == ("Move(bF1)", "Move(bF2)", "Move(bF3)") and names[19] == "Move(rB3)"
    assert names[20:25] == tuple(f"Sentry({s})" for s in
                                 ("left", "right", "centre", "front", "back"))
    assert names[25:] == ("Pincer(rB1)", "Pincer(rB2)", "Pincer(rB3)", "Tag")
    assert d.obs_names[0][0b1010011] == "a1b1c0d0e1f0g1"
    assert d.info["config"] == ctf.CTFConfig()
    assert d.info["tactics"] == ("DL", "DR", "DC", "AS", "AA")
    assert d.info["team_tactics"] == ("E1", "E2", "E3", "E4")
    assert d.snapshot_size == sim.SNAP_HEADER + 6 * sim.SNAP_ROBOT
    pf, pi = d.params
    assert pf.dtype == np.float64 and pi.dtype == np.int64 and pf.ndim == pi.ndim == 1


def test_same_seed_same_returns_and_other_seeds_differ():
    d = domain("E3")
    batch = random_batch(d)
    a = simulate(d, batch, 50, seed=7)
    b = simulate(d, batch, 50, seed=7)
    np.testing.assert_array_equal(a.returns, b.returns)
    np.testing.assert_array_equal(a.lengths, b.lengths)
    assert not np.array_equal(a.returns, simulate(d, batch, 50, seed=8).returns)


def test_thread_count_does_not_change_results():
    d = ctf.make_domain(opponent="E4", switching=ctf.sample_switching_weights(
        3, 4, 1.0, np.random.default_rng(0)))
    batch = random_batch(d, n=16)
    before = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        one = simulate(d, batch, 64, seed=3)
        numba.set_num_threads(min(2, numba.config.NUMBA_NUM_THREADS))
        two = simulate(d, batch, 64, seed=3)
    finally:
        numba.set_num_threads(before)
    np.testing.assert_array_equal(one.returns, two.returns)


def test_trace_replays_the_simulated_episode():
    d = domain("E2")
    team = ctf.scripted_controller(d, "sweep")
    result = simulate(d, team, 5, seed=4)
    for e in range(5):
        tr = trace(d, team, seed=4, episode=e)
        assert tr.total == pytest.approx(result.returns[0, e])
        assert len(tr.rewards) == result.lengths[0, e]


@pytest.mark.parametrize("opponent", ["E1", "E2", "E3", "E4", "switching"])
def test_returns_stay_inside_the_reward_range(opponent):
    if opponent == "switching":
        d = ctf.make_domain(switching=ctf.sample_switching_weights(
            3, 4, 0.5, np.random.default_rng(1)))
    else:
        d = domain(opponent)
    lo, hi = d.reward_range
    result = simulate(d, random_batch(d, n=30, seed=2), 100, seed=5)
    scripted = [simulate(d, ctf.scripted_controller(d, k), 100, seed=5).returns
                for k in ("sweep", "middle-flag", "idle")]
    for returns in [result.returns, *scripted]:
        assert returns.min() >= lo and returns.max() <= hi


def test_reward_range_is_tight_where_it_should_be():
    cfg = ctf.CTFConfig()
    lo, hi = ctf.reward_range(cfg, 100, 1.0)
    tags = 1 + (100 - cfg.reentry_steps()) // (cfg.out_steps + cfg.reentry_steps())
    assert lo == -500 - 10 * 3 * tags - 300
    assert hi == 500 + 10 * 3 * tags - 3 * cfg.min_capture_steps()
    # home (4, -9) to red's F2 (3, 2) is hypot(1, 11) = 11.05, less the capture range 0.5:
    # 11 steps; then back from at least 2 - 0.5 = 1.5 deep to strictly past y = 0: 2 steps
    assert cfg.min_capture_steps() == 13 and cfg.reentry_steps() == 10
    # the touch rule on the version-2 field: home (3, -5) to red's F2 (3, 1), 6 steps
    v2 = ctf.version2()
    assert v2.min_capture_steps() == 6 and v2.reentry_steps() == 6
    d = domain("E1")
    idle = simulate(d, ctf.scripted_controller(d, "idle"), 5).returns
    assert idle.min() == pytest.approx(-300.0)  # the cost part of the bound is reached


@pytest.mark.parametrize("discount", [1.0, 0.95, 0.5, 0.0])
def test_reward_range_sums_the_steps_in_closed_form(discount):
    """The closed form equals the sum over the horizon, and the longest horizon is instant."""
    cfg = ctf.CTFConfig(step_cost=1.0)
    for h in (1, 3, 8, 100):
        lo, hi = ctf.reward_range(cfg, h, discount)
        t_min = min(h, cfg.min_capture_steps())
        tags = 0 if h < cfg.reentry_steps() else (
            1 + (h - cfg.reentry_steps()) // (cfg.out_steps + cfg.reentry_steps()))
        total = sum(discount**t for t in range(h))
        early = sum(discount**t for t in range(t_min))
        assert lo == pytest.approx(-500 - 10 * 3 * tags - 3 * total, rel=1e-12)
        assert hi == pytest.approx(500 + 10 * 3 * tags - 3 * early, rel=1e-12)
    d = ctf.make_domain(ctf.CTFConfig(horizon=ctf.MAX_STEPS, discount=discount))
    assert np.all(np.isfinite(d.reward_range)) and d.horizon == ctf.MAX_STEPS


def test_the_domain_gives_a_learnable_signal():
    """Against E1 a sensible team does better than a random one; a fixed tour that does not
    look is punished by defenders whose tags reach as far as bit c warns (tag_range =
    close_range), and captures when they reach less (the fitness of DESIGN.md §7)."""
    d = ctf.make_domain(ctf.version2(), opponent="E1")  # the touch rule: a tour captures
    sweep = simulate(d, ctf.scripted_controller(d, "sweep"), 300, seed=1)
    middle = simulate(d, ctf.scripted_controller(d, "middle-flag"), 300, seed=1)
    rand = simulate(d, random_batch(d, n=50, seed=9), 60, seed=1)
    short = ctf.make_domain(ctf.version2(tag_range=1.0), opponent="E1")
    short_sweep = simulate(short, ctf.scripted_controller(short, "sweep"), 300, seed=1)
    assert short_sweep.mean[0] > 50  # touring every candidate finds the flag past slow taggers
    assert sweep.mean[0] < short_sweep.mean[0] - 100  # taggers in reach of the route
    assert middle.mean[0] < sweep.mean[0] - 200
    assert rand.mean.mean() < 0 and (rand.returns > 0).mean() < 0.5
    # but they differ (a signal for G-DICE to follow), and some of their games are won
    assert rand.mean.max() - rand.mean.min() > 150 and (rand.returns > 400).any()


@pytest.mark.parametrize("n_blue, n_red", [(2, 2), (2, 3), (3, 2), (4, 3)])
def test_any_team_sizes(n_blue, n_red):
    d = domain("E4", n_blue=n_blue, n_red=n_red)
    assert d.n_agents == n_blue
    result = simulate(d, random_batch(d, n=8), 20, seed=0)
    lo, hi = d.reward_range
    assert result.returns.min() >= lo and result.returns.max() <= hi
    tr = trace(d, ctf.scripted_controller(d, "sweep"), seed=0)
    snap = ctf.decode_snapshot(d, tr.snapshots[0])
    assert snap.pos.shape == (n_blue + n_red, 2)
    assert len(snap.tactic) == n_red
    home = d.info["config"].home_positions()
    np.testing.assert_allclose(snap.pos, home)
    depth = d.info["config"].home_depth
    assert (home[:n_blue, 1] == -depth).all() and (home[n_blue:, 1] == depth).all()


def test_decoded_snapshots_hold_the_state():
    d = domain("E2")
    tr = trace(d, ctf.scripted_controller(d, "sweep"), seed=0, episode=1)
    first = ctf.decode_snapshot(d, tr.snapshots[0])
    last = ctf.decode_snapshot(d, tr.snapshots[-1])
    assert first.t == 0 and last.t == len(tr.rewards)
    assert first.action_name[:3] == ("", "", "")  # ours choose at the first step
    assert all(name.startswith(("Move(", "Sentry(")) for name in first.action_name[3:])
    assert first.tactic == ("DL", "AS", "DR") and (first.team_tactic == 1).all()
    assert last.captured.any()
    np.testing.assert_array_equal(first.flags, last.flags)
    outcome = ctf.episode_outcome(d, tr.snapshots)
    assert outcome["steps"] == len(tr.rewards)
    assert outcome["blue_captured"] + outcome["red_captured"] >= 1


def test_scripted_controllers_are_valid():
    d = domain()
    for kind in ("middle-flag", "sweep", "idle"):
        c = ctf.scripted_controller(d, kind).check(d.n_actions)
        assert c.n_agents == 3 and c.next.shape[2] == d.n_obs == 128
    assert ctf.scripted_controller(d).action[0, 0] == d.action_names[0].index("Move(rB2)")
    with pytest.raises(ConfigError, match="kind"):
        ctf.scripted_controller(d, "dance")


@pytest.mark.parametrize(
    "change, field",
    [({"noise": 0.7}, "noise"), ({"n_blue": 0}, "n_blue"), ({"speed": 0.0}, "speed"),
     ({"sentry_loops": (("F1", "F2", "Q9"),) * 5}, "sentry_loops"),
     ({"discount": 1.5}, "discount"), ({"n_red": 9}, "n_red"), ({"tag_steps": 10**6}, "tag_steps"),
     ({"out_steps": -1}, "out_steps"), ({"retreat_depth": 10.0}, "retreat_depth"),
     ({"right_flank_x": 11.0}, "right_flank_x"), ({"front_x": [1.0, "3"]}, "front_x"),
     ({"pincer_routes": (("F1", "F2"), 3, None)}, "pincer_routes"),
     ({"far_range": 1e300}, "far_range"), ({"n_blue": True}, "n_blue")],
)
def test_config_errors_name_the_field(change, field):
    with pytest.raises(ConfigError, match=field):
        ctf.CTFConfig(**change)


def test_other_numbers_need_no_recompilation():
    """Another config, opponent or u only changes params: same numba types."""
    a = domain("E1").params
    b = ctf.make_domain(ctf.CTFConfig(n_red=2, speed=0.8, noise=0.1), opponent="AA",
                        switching=np.ones((2, 1, 1))).params
    assert numba.typeof(a) == numba.typeof(b)


@pytest.mark.slow  # over a second (docs/testing.md)
def test_render_still_and_gif(tmp_path):
    from stratagem.domains.ctf.render import render_gif, render_still

    d = domain("E2", horizon=12)
    tr = trace(d, ctf.scripted_controller(d, "sweep"), seed=0, episode=1)
    png = render_still(d, tr, tmp_path / "episode.png")
    with Image.open(png) as im:
        assert im.format == "PNG" and im.size[0] > 400
    gif = render_gif(d, tr, tmp_path / "episode.gif", fps=5)
    with Image.open(gif) as im:
        assert im.format == "GIF" and im.n_frames == len(tr.snapshots)


@pytest.mark.slow  # over a second (docs/testing.md)
def test_the_gif_frames_are_the_full_redraws_of_each_step(tmp_path):
    """The GIF draws the field once and only what moves on each frame (blitting): every
    frame must still be the whole picture of its step, as ``replay_frames`` draws it."""
    from stratagem.domains.ctf.render import render_gif, replay_frames

    d = domain("E2", horizon=30)
    tr = trace(d, ctf.scripted_controller(d, "sweep"), seed=0, episode=1)
    with Image.open(render_gif(d, tr, tmp_path / "replay.gif", dpi=50)) as im:
        for i, fig in enumerate(replay_frames(d, tr, dpi=50)):
            fig.canvas.draw()
            ref = np.asarray(fig.canvas.buffer_rgba())[..., :3].astype(int)
            im.seek(i)
            got = np.asarray(im.convert("RGB")).astype(int)
            # the GIF's 256 colours move a pixel a little; a stale artist moves hundreds a lot
            assert (np.abs(got - ref).max(-1) > 60).sum() < 20, i


def test_a_stochastic_policy_runs_on_the_domain():
    from stratagem.engine import simulate_stochastic

    d = domain("E2")
    dist = ControllerDistribution.uniform(d.n_agents, 3, d.n_actions, d.n_obs)
    result = simulate_stochastic(d, dist, 200, seed=0)
    lo, hi = d.reward_range
    assert result.returns.shape == (1, 200)
    assert lo <= result.returns.min() and result.returns.max() <= hi
