"""The batched exact scorer's refusals and limits, each at its boundary (issue 15: mutation audit)."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import load_problem
from stratagem.controller import SampleBatch
from stratagem.engine import exact
from stratagem.engine.exact import exact_value, exact_values
from stratagem.errors import ValidationError


def tiger_batch(n=3, nodes=2, seed=0):
    rng = np.random.default_rng(seed)
    return SampleBatch(rng.integers(0, 3, (n, 2, nodes)), rng.integers(0, nodes, (n, 2, nodes, 2)),
                       rng.integers(0, nodes, (n, 2)))


def test_the_model_discount_is_the_default():
    model = load_problem("dectiger", 0.9)
    batch = tiger_batch()
    np.testing.assert_allclose(exact_values(model, batch), exact_values(model, batch, discount=0.9))
    want = [exact_value(model, batch.take(i)) for i in range(3)]
    np.testing.assert_allclose(exact_values(model, batch), want, rtol=1e-9)


@pytest.mark.parametrize("change, match", [
    (lambda b: SampleBatch(b.action, b.next[:, :, :1], b.start),
     r"^controller tables disagree in shape \(action, next, start\)$"),
    (lambda b: SampleBatch(b.action, b.next, b.start[:, :1]),
     r"^controller tables disagree in shape \(action, next, start\)$"),
    (lambda b: SampleBatch(b.action, b.next[..., :1], b.start),
     r"^controllers handle 1 observations, dectiger has up to 2$"),
    (lambda b: SampleBatch(b.action, b.next, np.where(b.start == 0, -1, b.start)),
     r"^controller node indices outside \[0, 2\)$"),
    (lambda b: SampleBatch(b.action, b.next, np.full_like(b.start, 2)),
     r"^controller node indices outside \[0, 2\)$"),
])
def test_bad_batches_are_named(change, match):
    model = load_problem("dectiger", 0.9)
    batch = tiger_batch()
    batch.start[0, 0] = 0  # one start at 0 (made -1 above)
    with pytest.raises(ValidationError, match=match):
        exact_values(model, change(batch))


def test_bad_settings_are_named():
    model = load_problem("dectiger", 0.9)
    with pytest.raises(ValidationError, match=r"^the infinite-horizon value needs a discount below 1; "
                                              r"give a horizon instead$"):
        exact_values(model, tiger_batch(), discount=1.0)
    with pytest.raises(ValidationError, match=r"^horizon must be at least 0, got -1$"):
        exact_values(model, tiger_batch(), horizon=-1)


def test_the_size_limits_at_their_boundaries(monkeypatch):
    model = load_problem("dectiger", 0.9)  # 2 states, 2 agents, 4 joint observations
    monkeypatch.setattr(exact, "MAX_PAIRS", 2 * 9)  # 3 nodes: 2 x 3^2 pairs, exactly the limit
    exact.check_exact_size(model, 3)
    monkeypatch.setattr(exact, "MAX_PAIRS", 2 * 9 - 1)
    with pytest.raises(ValidationError, match="needs 18 .state, joint node. pairs"):
        exact.check_exact_size(model, 3)
    monkeypatch.setattr(exact, "MAX_PAIRS", 10**6)
    monkeypatch.setattr(exact, "MAX_JOINT_NEXT", 9 * 4)
    exact.check_exact_size(model, 3)
    monkeypatch.setattr(exact, "MAX_JOINT_NEXT", 9 * 4 - 1)
    with pytest.raises(ValidationError, match="next-joint-node table of 36 entries"):
        exact.check_exact_size(model, 3)


def test_exact_value_takes_a_controller_or_its_tables_and_refuses_discount_one():
    from stratagem.controller import Controller

    model = load_problem("dectiger", 0.9)
    batch = tiger_batch()
    c = Controller(*(t.copy() for t in batch.take(1)))
    assert exact_value(model, c) == exact_value(model, batch.take(1))
    assert exact_value(model, c, discount=1.0, horizon=3) == pytest.approx(
        exact_values(model, batch, discount=1.0, horizon=3)[1])
    with pytest.raises(ValidationError, match=r"^the infinite-horizon value needs a discount below 1; "
                                              r"give a horizon instead$"):
        exact_value(model, c, discount=1.0)


def test_value_iteration_that_runs_out_of_sweeps_says_so(monkeypatch):
    """The infinite-horizon sweep stops at a tolerance or at ``VI_MAX_SWEEPS``; falling short
    is an error that names the sweeps, the discount and the way out, never a silent value."""
    model = load_problem("dectiger", 0.95)
    batch = tiger_batch()
    monkeypatch.setattr(exact, "VI_MAX_SWEEPS", 3)
    monkeypatch.setattr(exact, "DENSE_MAX", 0)  # small chains are solved by LU: no sweeps
    with pytest.raises(ValidationError) as info:
        exact_values(model, batch)
    assert str(info.value) == ("the infinite-horizon value iteration did not converge in 3 "
                               "sweeps (discount 0.95); give a horizon instead")
    assert exact_values(model, batch, horizon=3).shape == (3,)  # a horizon runs its sweeps
