"""A capture-the-flag domain's extras are one typed, frozen record (``CTFInfo``)."""

from __future__ import annotations

from dataclasses import FrozenInstanceError

import pytest

from stratagem.domains import ctf


def test_the_domain_extras_are_a_typed_record():
    d = ctf.make_domain(opponent="E2")
    assert isinstance(d.info, ctf.CTFInfo)
    assert d.info.opponent == "E2" and d.info.config == ctf.CTFConfig()
    assert d.info["team_tactics"] == d.info.team_tactics  # the old access still reads the same
    with pytest.raises(KeyError):
        d.info["no_such_extra"]
    with pytest.raises(FrozenInstanceError):
        d.info.opponent = "E3"


def test_with_switching_keeps_the_record():
    import numpy as np

    d = ctf.make_domain(opponent="E1")
    u = ctf.sample_switching_weights(d.info.config.n_red, len(d.info.team_tactics), 1.0,
                                     np.random.default_rng(0))
    swapped = ctf.with_switching(d, u)
    assert isinstance(swapped.info, ctf.CTFInfo)
    assert swapped.info.tactic_library == d.info.tactic_library
    assert np.allclose(swapped.info.switching, u)  # (renormalised on validation)
