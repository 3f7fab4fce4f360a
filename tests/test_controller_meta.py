"""Controller meta: the API records horizon and discount; another problem's controller is refused."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import load_problem
from stratagem import gdice
from stratagem.controller import Controller
from stratagem.controller_io import check_matches, load_controller, save_controller
from stratagem.errors import ValidationError
from stratagem.training import train


def test_a_controller_trained_and_saved_from_the_api_records_horizon_and_discount(tmp_path):
    model = load_problem("dectiger")
    domain = model.to_domain(7, 0.9)
    result = train(domain, gdice.GDiceConfig(n_nodes=2, n_samples=8, n_elites=2, iterations=2,
                                             n_episodes=5, final_episodes=10))
    save_controller(tmp_path / "c.json", result.controller)
    meta = load_controller(tmp_path / "c.json").meta
    assert meta["horizon"] == 7 and meta["discount"] == 0.9


def test_save_with_a_domain_fills_in_horizon_and_discount_unless_known(tmp_path):
    domain = load_problem("dectiger").to_domain(12, 0.95)
    c = Controller(np.zeros((2, 1), dtype=np.int64), np.zeros((2, 1, 2), dtype=np.int64),
                   np.zeros(2, dtype=np.int64))
    save_controller(tmp_path / "a.json", c, domain)
    assert load_controller(tmp_path / "a.json").meta == {"domain": "dectiger", "horizon": 12,
                                                         "discount": 0.95}
    c.meta = {"horizon": 30}
    save_controller(tmp_path / "b.json", c, domain)
    assert load_controller(tmp_path / "b.json").meta["horizon"] == 30


def test_another_problems_controller_is_refused_unless_by_index():
    model = load_problem("dectiger")
    c = Controller(np.zeros((2, 1), dtype=np.int64), np.zeros((2, 1, 2), dtype=np.int64),
                   np.zeros(2, dtype=np.int64), meta={"domain": "recycling"})
    with pytest.raises(ValidationError, match="made for 'recycling', not 'dectiger'.*--by-index"):
        check_matches(c, model, "c.json")
    notes = check_matches(c, model, "c.json", by_index=True)
    assert notes == ["c.json: the controller was made for 'recycling', not 'dectiger'; "
                     "evaluating by index"]
    c.meta = {"problem": "/some/where/dectiger.dpomdp"}
    assert check_matches(c, model, "c.json") == []  # a path naming the same problem
    c.agent_names = model.agent_names
    c.action_names, c.obs_names = model.action_names, model.obs_names
    assert check_matches(c, model, "c.json") == []
