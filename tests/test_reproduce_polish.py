"""The reproduction's polish setting: what its trainings use, and how a stored run resumes.

``ReproduceConfig.polish`` is the polish after every stratagem's and the blind twin's
G-DICE; ``--quick`` keeps few restarts and node insertions. A run stored before the
setting existed resumes with the polish it ran with (schema 1: no racing).
"""

from __future__ import annotations

from dataclasses import replace

import pytest

from stratagem import training
from stratagem.errors import StratagemError
from stratagem.experiments import paper
from stratagem.experiments.config import ReproduceConfig
from stratagem.polish import PolishConfig
from stratagem.runs.reproduce import _stored_config


class _Stop(Exception):
    pass


@pytest.mark.parametrize("blind", [False, True])
def test_every_training_gets_the_configured_polish(tmp_path, monkeypatch, blind):
    seen = []

    def fake_train(domain, cfg, **kw):
        seen.append((domain.name, kw.get("polish")))
        raise _Stop

    monkeypatch.setattr(paper, "train", fake_train)  # a seed begun before the train flow
    monkeypatch.setattr(training, "train", fake_train)  # the train flow's G-DICE and polish
    polish = PolishConfig(restarts=3, insert_limit=7, z=2.5)
    config = replace(ReproduceConfig.quick(), polish=polish)
    if blind:  # the blind twin's training (reproduce trains it after the four stratagems)
        with pytest.raises(_Stop):
            paper._train_blind(config, tmp_path, False, None)
    else:
        with pytest.raises(_Stop):
            paper.reproduce(config, tmp_path, progress=False, quick=True)
    assert seen and seen[0][1] == polish
    assert ("blind" in seen[0][0]) == blind, seen


def _rebuilt(settings: dict, version: int) -> ReproduceConfig:
    return _stored_config(settings, "config.toml [experiment]", version)


def test_a_stored_polish_comes_back_whole():
    config = replace(ReproduceConfig.quick(), polish=PolishConfig(restarts=2, race=False,
                                                                  confirm_episodes=300))
    assert _rebuilt(config.to_dict(), 2) == config
    assert ReproduceConfig.quick().polish != ReproduceConfig().polish  # quick's is its own


@pytest.mark.parametrize("version, race", [(1, False), (2, True)])
def test_a_run_stored_before_the_setting_resumes_with_the_polish_of_then(version, race):
    stored = ReproduceConfig().to_dict()
    del stored["polish"]
    got = _rebuilt(stored, version).polish
    assert got == replace(PolishConfig(), race=race)


def test_a_bad_stored_polish_is_named():
    stored = ReproduceConfig().to_dict()
    stored["polish"] = {**stored["polish"], "restarts": -1}
    with pytest.raises(StratagemError, match="restarts"):
        _rebuilt(stored, 2)
    stored["polish"] = {"no_such_field": 1}
    with pytest.raises(StratagemError, match="not a reproduce configuration"):
        _rebuilt(stored, 2)
