"""The informed reference team, switch timing and detection delays
(stratagem.domains.ctf.measure), the blind control and the fitness / Theorem 1 checks."""

from __future__ import annotations

import numpy as np
import pytest

from stratagem.domains import ctf
from stratagem.domains.ctf import measure as M
from stratagem.domains.ctf import sim
from stratagem.engine import simulate, trace
from stratagem.errors import ConfigError
from stratagem.experiments import paper
from test_fitness import FIT  # every fitness threshold just clearing its edge

U = np.stack([
    np.array([[0.6, 0.4, 0, 0], [0, 0.7, 0.3, 0], [0, 0, 0.8, 0.2], [0.1, 0, 0, 0.9]]),
    np.array([[0.9, 0, 0, 0.1], [0.5, 0.5, 0, 0], [0, 0.3, 0.7, 0], [0, 0, 0.2, 0.8]]),
    np.array([[0.7, 0, 0.3, 0], [0, 0.6, 0, 0.4], [0.2, 0, 0.8, 0], [0, 0.1, 0, 0.9]]),
])


def _teams(d):
    return [ctf.scripted_controller(d, k) for k in ("sweep", "middle-flag", "idle", "sweep")]


def test_measure_runs_the_engines_episodes():
    d = ctf.make_domain(None, "E1", switching=U, initial_tactic=-1)
    c = ctf.scripted_controller(d, "sweep")
    m = M.measure(d, c, 300, seed=4, iteration=9)
    r = simulate(d, c, 300, seed=4, iteration=9, crn=True)
    np.testing.assert_array_equal(m.returns, r.returns[0])
    np.testing.assert_array_equal(m.lengths, r.lengths[0])
    # switch timing agrees with the traced episodes: a switch changes an opponent's own
    # tactic (a new team index alone, E1 -> E2 for R1 on DL, is not counted)
    index_only = 0
    for e in range(40):
        tr = trace(d, c, seed=4, episode=e, iteration=9)
        snaps = [ctf.decode_snapshot(d, row) for row in tr.snapshots]
        team = np.array([s.team_tactic for s in snaps])
        own = np.array([s.tactic for s in snaps])
        switched = own[1:] != own[:-1]
        index_only += int(((team[1:] != team[:-1]) & ~switched).sum())
        changed = np.flatnonzero(switched.any(axis=1))
        assert m.first_switch[e] == (changed[0] + 1 if changed.size else -1)
        assert m.n_switches[e] == int(switched.sum())
    assert index_only > 0  # the rule was exercised


def test_the_start_tactic_is_the_traced_one_and_the_same_for_every_team():
    d = ctf.make_domain(None, "E1", switching=U, initial_tactic=-1)
    teams = _teams(d)
    m = M.measure(d, teams[0], 400, seed=6, iteration=1)
    assert set(np.unique(m.start_tactic)) == {0, 1, 2, 3}  # drawn per episode
    for e in range(12):
        tr = trace(d, teams[1], seed=6, episode=e, iteration=1)
        first = ctf.decode_snapshot(d, tr.snapshots[0]).team_tactic
        assert (first == m.start_tactic[e]).all(), (e, first)
    other = M.measure_informed(d, teams, 400, seed=6, iteration=1)
    np.testing.assert_array_equal(other.start_tactic, m.start_tactic)


def test_told_only_the_start_is_the_informed_team_until_the_first_switch():
    """The start-only reference of the fitness (C_s of the starting tactic, to the end) is
    the informed team in every episode whose opponents never switch."""
    d = ctf.make_domain(None, "E1", switching=U, initial_tactic=-1)
    teams = _teams(d)
    n = 3000  # the games are long: few see no change of team index
    inf = M.measure_informed(d, teams, n, seed=3, iteration=5)
    rets = np.stack([simulate(d, c, n, seed=3, iteration=5, crn=True).returns[0]
                     for c in teams])
    start_only = rets[inf.start_tactic, np.arange(n)]
    calm = inf.index_changes == 0  # no team index changed (the informed team reads those)
    assert 50 < calm.sum() < n
    assert (inf.first_switch[calm] < 0).all()
    np.testing.assert_array_equal(inf.returns[calm], start_only[calm])
    assert (inf.returns[~calm] != start_only[~calm]).any()  # switches change the game


@pytest.mark.parametrize("s", [0, 1, 2])
def test_informed_team_against_a_stationary_tactic_plays_its_stratagem(s):
    d = ctf.make_domain(None, f"E{s + 1}")
    teams = _teams(d)
    inf = M.measure_informed(d, teams, 200, seed=2, iteration=3)
    alone = simulate(d, teams[s], 200, seed=2, iteration=3, crn=True).returns[0]
    np.testing.assert_array_equal(inf.returns, alone)
    # another matching plays another stratagem
    other = M.measure_informed(d, teams, 200, seed=2, iteration=3, match=[2, 0, 1, 3])
    mine = simulate(d, teams[[2, 0, 1, 3][s]], 200, seed=2, iteration=3, crn=True).returns[0]
    np.testing.assert_array_equal(other.returns, mine)


def test_matching_is_the_plurality_then_the_latest_entered():
    from stratagem.engine.kernel import kernels_for

    d = ctf.make_domain(None, "E1", switching=U)
    plurality = kernels_for(d.module)._plurality
    state = sim.make_state(d.params)
    ist = state[0]
    n_blue, n_red, n_s = 3, 3, 4
    last = np.full(n_s, -1, dtype=np.int64)
    ist[n_blue:, sim.I_TEAMTAC] = [2, 1, 2]
    assert plurality(d.params, state, n_red, n_s, last) == 2
    ist[n_blue:, sim.I_TEAMTAC] = [0, 1, 3]  # all different: the one entered last
    last[:] = [-1, 5, -1, 9]
    assert plurality(d.params, state, n_red, n_s, last) == 3
    last[:] = [-1, 12, -1, 9]
    assert plurality(d.params, state, n_red, n_s, last) == 1
    last[:] = -1  # no switch yet: the lowest index
    assert plurality(d.params, state, n_red, n_s, last) == 0


def test_only_a_domain_with_regimes_gets_the_regime_loop():
    from stratagem.domains import make
    from stratagem.engine.kernel import kernels_for

    assert hasattr(kernels_for(ctf.make_domain(None, "E1").module), "regime_episodes")
    tiger, _ = make("dectiger")
    assert not hasattr(kernels_for(tiger.module), "regime_episodes")
    assert hasattr(kernels_for(tiger.module), "evaluate")


def test_a_domain_with_some_regime_functions_but_not_all_is_refused(tmp_path, monkeypatch):
    from stratagem.engine.kernel import kernels_for
    from stratagem.errors import ConfigError

    (tmp_path / "half_regimes.py").write_text(
        "def make_state(params): pass\ndef reset(params, state, rng): pass\n"
        "def snapshot(params, state, out): pass\ndef step(*args): pass\n"
        "def regime_counts(params): return 1, 2\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(ConfigError, match="defines regime_counts but not opponent_regime, "
                                          "opponent_behaviour"):
        kernels_for("half_regimes")


def test_a_plain_controller_detects_switches_to_e1_at_once_and_never_others():
    d = ctf.make_domain(None, "E1", switching=U, initial_tactic=-1)
    m = M.measure(d, ctf.scripted_controller(d, "sweep"), 300, seed=1, iteration=2)
    ev = m.switch_to >= 0
    assert ev.sum() > 100
    for e, v in zip(*np.nonzero(ev), strict=True):
        expected = 0 if m.switch_to[e, v] == 0 else -1  # every node counts as C1
        assert (m.delays[e, v] == expected).all(), (e, v, m.delays[e, v])
    assert (m.delays[~ev] == -2).all()


def test_the_informed_team_answers_a_switch_at_its_next_decision_point():
    d = ctf.make_domain(None, "E1", switching=U, initial_tactic=-1)
    inf = M.measure_informed(d, _teams(d), 500, seed=1, iteration=2)
    assert inf.detected_delays().size > 100
    assert 0 < inf.censored_fraction() < 1


def test_a_blind_domain_observes_nothing():
    d = ctf.make_domain(None, "E1", blind=True)
    seeing = ctf.make_domain(None, "E1")
    team = ctf.scripted_controller(d, "sweep")
    n_seen = 0
    for e in range(10):
        tr = trace(d, team, seed=0, episode=e)
        assert (tr.obs == 0).all()
        tr2 = trace(seeing, team, seed=0, episode=e)
        np.testing.assert_array_equal(tr.snapshots, tr2.snapshots)  # the same game otherwise
        n_seen += int((tr2.obs[tr2.done] != 0).sum())
    assert n_seen > 0




@pytest.mark.parametrize("change", [
    {"median_game_steps": 19.5}, {"fastest_capture_steps": 11},
    {"own_tactic_switch_before_end_fraction": 0.59},
    {"learned_answers_minus_start_only": 34.9},  # +25 at 5 s.e. needs 25 + 5 * 2
    {"learned_answers_minus_start_only_se": 2.1}, {"blind_gap": 49.9}, {"blind_gap_se": 10.3},
    {"diagonal_positive": False}, {"all_lose": False},
    {"detection_minus_placebo": 0.099, "detection_minus_placebo_se": 0.001},  # below 0.10
    {"detection_minus_placebo_se": 0.041},  # 0.2 is not 5 s.e. of 0.041
    {"cw_minus_no_switch": 9.9}, {"cw_minus_no_switch": float("nan")},
    {"fusion_learned_gap_recovered_interval": [0.49, 0.9]},
    {"fusion_learned_gap_recovered_interval": [None, None]},
])
def test_each_fitness_threshold_fails_alone_just_past_its_edge(change):
    held = paper.fitness_holds(FIT)
    assert all(held.values()) and len(held) == 8
    worse = paper.fitness_holds({**FIT, **change})
    assert sum(not v for v in worse.values()) == 1, worse


def test_the_theorem_1_check_can_fail():
    hat = {"interval": [0.40, 0.45]}
    assert paper.theorem1_check(hat, 0.60, gap=0.25)
    assert not paper.theorem1_check(hat, 0.70, gap=0.25)


def test_paired_differences_use_the_episodes_in_pairs():
    rng = np.random.default_rng(0)
    common = rng.normal(0, 300, 5000)
    st = paper.paired(common + 5.0 + rng.normal(0, 1, 5000), common)
    assert st["interval"][0] > 4.9 and st["interval"][1] < 5.1
    assert st["se"] < 0.05


@pytest.mark.parametrize("bits", ["ab", "bd", "f"])
def test_observed_bits_keep_exactly_those_bits_of_the_same_game(bits):
    full = ctf.make_domain(None, "E2")
    part = ctf.make_domain(None, "E2", observed_bits=bits[::-1])  # any order
    mask = sum(1 << "abcdef".index(b) for b in bits)
    assert part.info.observed_bits == bits and part.name.endswith(f"-sees-{bits}")
    team = ctf.scripted_controller(full, "sweep")
    dropped = 0
    for e in range(8):
        a, b = trace(full, team, seed=3, episode=e), trace(part, team, seed=3, episode=e)
        np.testing.assert_array_equal(a.snapshots, b.snapshots)  # the game does not change
        np.testing.assert_array_equal(b.obs[b.done], a.obs[a.done] & mask)
        dropped += int(((a.obs[a.done] & ~mask) != 0).sum())
    assert dropped > 0  # the inputs do show bits being removed
    assert ctf.with_switching(part, None).info.observed_bits == bits


def test_observed_bits_are_checked():
    with pytest.raises(ConfigError, match="letters of 'abcdefg'"):
        ctf.make_domain(None, "E1", observed_bits="abz")
    with pytest.raises(ConfigError, match="blind=True keeps no observation bit"):
        ctf.make_domain(None, "E1", blind=True, observed_bits="a")
    assert ctf.make_domain(None, "E1", observed_bits="").info.blind


# --- detection delays against the engine's traced episodes -------------------------------


def traced_delays(d, controller, seed, iteration, episode, match=None):
    """The delays of one episode worked out from the engine's trace of it (the module
    docstring's rule): for each opponent's own-tactic switch at step t to team tactic s',
    per robot 0 if the node it plays during step t is in C_match[s'], else the steps until
    it plays one (1: it enters at its decisions after step t), never (-1) if the game ends
    first or that opponent switches again first."""
    tr = trace(d, controller, seed=seed, episode=episode, iteration=iteration)
    snaps = [ctf.decode_snapshot(d, s) for s in tr.snapshots]
    tactic = np.array([s.tactic for s in snaps])  # (T + 1, opponents): after each step
    team = np.array([s.team_tactic for s in snaps])
    length = len(tr.nodes)
    agents = np.arange(controller.n_agents)
    owner = controller.node_owner[agents[None], tr.nodes]  # (T, agents): during each step
    match = np.arange(4) if match is None else np.asarray(match)
    events = [(t, j, int(match[team[t, j]])) for t in range(1, length + 1)
              for j in range(tactic.shape[1]) if tactic[t, j] != tactic[t - 1, j]]
    out = []
    for i, (t, j, target) in enumerate(events):
        again = [t2 for t2, j2, _ in events[i + 1:] if j2 == j]
        stop = min([*again, length])  # it plays what it chose after step u during step u + 1
        row = []
        for k in agents:
            if owner[t - 1, k] == target:
                row.append(0)
                continue
            entered = [u for u in range(t, stop) if owner[u, k] == target]
            row.append(entered[0] - t + 1 if entered else -1)
        out.append(row)
    return out, length


@pytest.mark.parametrize("horizon, match", [(30, None), (100, [1, 0, 3, 2])])
def test_detection_delays_are_those_of_the_traced_episodes(horizon, match):
    """A fused controller of four random stratagems against switching opponents: every
    episode's delays as worked out from its trace. At horizon 30 many games end at the
    horizon, where a robot's decision after the last step comes after the game."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).parent))
    from test_ctf_detection import _fused, _stratagems

    d = ctf.make_domain(None, "E1", switching=U, initial_tactic=-1, horizon=horizon)
    strats = _stratagems(d, 3, n=4, nodes=2)
    fused = _fused(strats, [0, 1, 2], seed=4, cross=0.5)
    n = 60
    m = M.measure(d, fused, n, seed=2, iteration=3, match=match)
    kinds = set()
    for e in range(n):
        want, length = traced_delays(d, fused, 2, 3, e, match)
        assert m.lengths[e] == length
        np.testing.assert_array_equal(m.delays[e, :len(want)], np.array(want).reshape(-1, 3),
                                      err_msg=f"episode {e}")
        assert (m.delays[e, len(want):] == -2).all()
        kinds |= {("already" if x == 0 else "never" if x < 0 else "first" if x == 1
                   else "later") for row in want for x in row}
    assert kinds == {"already", "never", "first", "later"}
    assert (m.lengths == horizon).any() == (horizon == 30)


# --- the measure's arguments, checked at their edges ---------------------------------------

def test_the_measures_name_what_is_wrong_with_their_arguments():
    from stratagem.controller import Controller
    from stratagem.domains import make
    from stratagem.errors import ValidationError

    d = ctf.make_domain(None, "E1", switching=U, initial_tactic=-1)
    teams = _teams(d)
    tiger, _ = make("dectiger")
    with pytest.raises(ValidationError) as info:
        M.measure(tiger, teams[0], 5, seed=0, iteration=0)
    assert str(info.value) == ("these measurements need a capture-the-flag domain, got "
                               f"'dectiger' ({tiger.module})")
    with pytest.raises(ValidationError) as info:
        M.measure(d, teams[0], 0, seed=0, iteration=0)
    assert str(info.value) == "n_episodes must be at least 1, got 0"
    assert M.measure(d, teams[0], 1, seed=0, iteration=0).returns.shape == (1,)
    with pytest.raises(ValidationError) as info:
        M.informed_tables([])
    assert str(info.value) == "the informed team needs at least one stratagem"
    one = M.informed_tables(teams[:1])  # a single stratagem: its own tables
    np.testing.assert_array_equal(one[0], teams[0].action)
    two_agents = Controller(action=teams[1].action[:2], next=teams[1].next[:2],
                            start=teams[1].start[:2])
    fewer_obs = Controller(action=teams[1].action, next=teams[1].next[:, :, :3],
                           start=teams[1].start)
    for other in (two_agents, fewer_obs):  # each disagreement alone
        with pytest.raises(ValidationError) as info:
            M.informed_tables([teams[0], other])
        assert str(info.value) == "stratagems disagree in agents or observations"
    for match in ((0, 1, 2), (0, 1, 2, -1), (0, 1, 2, 4), (0, 1, 2, 3, 0)):
        with pytest.raises(ValidationError) as info:
            M.measure_informed(d, teams, 5, seed=0, iteration=0, match=match)
        assert str(info.value) == ("match must give a stratagem index in [0, 4) for each of "
                                   f"the 4 team tactics, got {list(match)}")
    M.measure_informed(d, teams, 5, seed=0, iteration=0, match=(3, 3, 0, 3))  # the edges


def test_an_answer_one_past_the_last_node_is_refused_by_name():
    d = ctf.make_domain(None, "E1")
    teams = _teams(d)
    table = M.start_answers(teams)
    n_nodes = table.shape[1]
    table[0, 0, 3] = n_nodes
    with pytest.raises(Exception) as info:
        M.check_answers(table, teams)
    assert str(info.value) == (f"answers[0, 0, 3] = {n_nodes}: an answer toward stratagem 3 "
                               "must be -1 or one of its nodes")


def test_traces_are_kept_only_when_asked_for():
    """Without ``trace`` the stratagem of every robot at every step is not kept (one row);
    with it, one row per episode."""
    d = ctf.make_domain(None, "E1", switching=U, initial_tactic=-1)
    teams = _teams(d)
    assert M.measure_informed(d, teams, 6, seed=1, iteration=2).owners.shape[0] == 1
    assert M.measure_informed(d, teams, 6, seed=1, iteration=2, trace=True).owners.shape[0] == 6
    assert M.measure(d, teams[0], 6, seed=1, iteration=2).owners.shape[0] == 1


def test_the_censored_share_of_no_pairs_is_nan_without_a_warning():
    import warnings

    d = ctf.make_domain(None, "E1")  # opponents that never switch: no delays at all
    m = M.measure(d, _teams(d)[0], 4, seed=0, iteration=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert np.isnan(m.censored_fraction())
