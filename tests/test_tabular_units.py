"""TabularModel's checks, warnings and simulator view, each against a value worked out by hand.

Three agents with 2, 3 and 2 actions (so that the joint index multipliers differ from agent
to agent), every refusal of ``validate`` with its full message, and the near-one rows that
``row_warnings`` reports (issue 15: mutation audit).
"""

from __future__ import annotations

import numpy as np
import pytest

from stratagem.domains.tabular import MODULE, TabularModel
from stratagem.errors import ValidationError


def model(n_actions=(2, 3), discount=0.9, source=None, **tables):
    """A valid model: states s0 s1 s2, one observation per agent but agent 0 has two."""
    agents = tuple(f"r{k}" for k in range(len(n_actions)))
    actions = tuple(tuple(f"a{k}{i}" for i in range(n)) for k, n in enumerate(n_actions))
    obs = (("o0", "o1"),) + (("p",),) * (len(n_actions) - 1)
    ja = int(np.prod(n_actions))
    rng = np.random.default_rng(len(n_actions))
    parts = dict(T=rng.dirichlet(np.ones(3), (3, ja)), O=rng.dirichlet(np.ones(2), (ja, 3)),
                 R=rng.normal(size=(3, ja)), b0=np.array([0.2, 0.5, 0.3]))
    parts.update(tables)
    return TabularModel(agents, ("s0", "s1", "s2"), actions, obs, parts["T"], parts["O"], parts["R"],
                        parts["b0"], discount=discount, name="toy", source=source)


def test_a_valid_model_passes_at_the_edges_of_the_discount():
    for d in (0.0, 1.0):
        m = model(discount=d)
        assert m.validate() is m


@pytest.mark.parametrize("change, match", [
    (dict(T=np.ones((3, 5, 3)) / 3), r"^toy\.dpomdp: T has shape \(3, 5, 3\), expected \(3, 6, 3\)$"),
    (dict(R=np.full((3, 6), np.inf)), r"^toy\.dpomdp: R holds NaN or infinite entries$"),
    (dict(b0=np.array([0.0, 1.1, -0.1])), r"^toy\.dpomdp: b0\[2\] is negative \(-0\.1\)$"),
    (dict(b0=np.array([0.2, 0.5, 0.2])), r"^toy\.dpomdp: start distribution b0 sums to 0\.9, expected 1 "
                                         r"\(load with --no-validate to use it anyway\)$"),
    (dict(discount=1.5), r"^toy\.dpomdp: discount 1\.5 is outside \[0, 1\]$"),
    (dict(discount=-0.5), r"^toy\.dpomdp: discount -0\.5 is outside \[0, 1\]$"),
])
def test_validate_names_what_is_wrong(change, match):
    discount = change.pop("discount", 0.9)
    with pytest.raises(ValidationError, match=match):
        model(discount=discount, source="toy.dpomdp", **change).validate()


def test_validate_names_the_row_of_t_and_of_o():
    m = model()
    T = m.T.copy()
    T[1, 4] = [0.5, 0.2, 0.2]  # from state s1 under joint action 4 = (a01, a11)
    with pytest.raises(ValidationError, match=r"^toy: T for joint action \(a01, a11\) from state s1 "
                                              r"sums to 0\.9, expected 1 \(load with"):
        model(T=T).validate()
    O = m.O.copy()
    O[2, 0] = [0.7, 0.4]  # end state s0 under joint action 2 = (a00, a12)
    with pytest.raises(ValidationError, match=r"^toy: O for joint action \(a00, a12\) in end state s0 "
                                              r"sums to 1\.1, expected 1"):
        model(O=O).validate()
    T = m.T.copy()
    T[2, 5] = [1.2, -0.2, 0.0]
    with pytest.raises(ValidationError, match=r"^toy: T\[2, 5, 1\] is negative \(-0\.2\)$"):
        model(T=T).validate()


def test_validate_tolerates_up_to_atol():
    b0 = np.array([0.2, 0.5, 0.3 + 1e-7])
    model(b0=b0).validate()
    with pytest.raises(ValidationError):
        model(b0=b0).validate(atol=1e-8)
    negative = np.array([0.2 + 1e-7, 0.8, -1e-7])
    model(b0=negative).validate()
    # exactly atol off (values exact in binary): still accepted
    model(b0=np.array([0.25, 0.5, 0.5])).validate(atol=0.25)
    model(b0=np.array([0.5, 0.75, -0.25])).validate(atol=0.25)
    # the first entry beyond -atol is named, not one exactly at it
    with pytest.raises(ValidationError, match=r"b0\[2\] is negative \(-0\.5\)"):
        model(b0=np.array([-0.25, 1.75, -0.5])).validate(atol=0.25)


def test_row_warnings_name_every_near_one_table():
    m = model()
    T, O = m.T.copy(), m.O.copy()
    T[2, 3] = [0.3, 0.3, 0.39]  # 0.99: a typo
    O[5, 1] = [0.5, 0.51]  # 1.01
    b0 = np.array([0.2, 0.5, 0.31])
    warns = model(T=T, O=O, b0=b0, source="f.dpomdp").row_warnings()
    assert warns == [
        "f.dpomdp: start distribution b0 sums to 1.01, close to but not 1: a typo?",
        "f.dpomdp: T for joint action (a01, a10) from state s2 sums to 0.99, close to but not 1: a typo?",
        "f.dpomdp: O for joint action (a01, a12) in end state s1 sums to 1.01, close to but not 1: a typo?",
    ]
    # off by exactly near (0.25, exact in binary): reported; by exactly atol: not
    quarter = model(b0=np.array([0.25, 0.5, 0.5]))
    assert len(quarter.row_warnings(near=0.25)) == 1
    assert quarter.row_warnings(atol=0.25, near=0.5) == []
    assert model(b0=np.array([0.2, 0.5, 0.5])).row_warnings() == []
    assert m.row_warnings() == []


def test_joint_action_and_the_domain_multipliers_with_three_agents():
    m = model(n_actions=(2, 3, 2))
    acts = np.array([[[1, 2, 1], [0, 1, 0]], [[1, 0, 1], [0, 2, 1]]])  # (2, 2, agents)
    np.testing.assert_array_equal(m.joint_action(acts), [[11, 2], [7, 5]])  # 6 a + 2 b + c
    d = m.to_domain(horizon=4)
    mult = d.params[5]
    assert mult.dtype == np.int64
    np.testing.assert_array_equal(mult, [6, 2, 1])
    np.testing.assert_array_equal(d.params[4], [[0, 0, 0], [1, 0, 0]])  # joint obs -> agents
    assert d.params[2].dtype == np.float64


def test_the_domain_record():
    m = model(R=np.arange(18).reshape(3, 6) - 5)  # integer rewards
    d = m.to_domain(horizon=3)
    assert (d.name, d.module, d.horizon, d.discount, d.snapshot_size) == ("toy", MODULE, 3, 0.9, 1)
    assert d.info["model"] is m
    assert d.params[2].dtype == np.float64 and d.params[2][2, 5] == 12.0
    steps = 1 + 0.9 + 0.81
    assert d.reward_range == pytest.approx((-5 * steps, 12 * steps))
    np.testing.assert_allclose(d.params[3], [0.2, 0.7, 1.0])
    np.testing.assert_allclose(d.params[0][1, 2], np.cumsum(m.T[1, 2]))
    np.testing.assert_allclose(d.params[1][4, 0], np.cumsum(m.O[4, 0]))
    undiscounted = m.to_domain(horizon=3, discount=1.0)
    assert undiscounted.discount == 1.0 and undiscounted.reward_range == (-15.0, 36.0)
    assert m.with_discount(0.5).discount == 0.5 and m.with_discount(0.5).T is m.T
