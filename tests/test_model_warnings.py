"""Models that are legal but probably wrong get a warning naming file and line (issue 12)."""

from __future__ import annotations

import warnings

import pytest

from stratagem.domains.dpomdp import DATA_DIR, parse_dpomdp

HEADER = ("agents: 2\ndiscount: 1\nvalues: reward\nstates: s0 s1\nstart: uniform\n"
          "actions:\nlisten open\nlisten open\nobservations:\nhl hr\nhl hr\n")
BODY = "T: * : * : uniform\nO: * : * : uniform\n"
REWARD = "R: * : * : * : * : -1\n"


def _quiet(text: str, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        return parse_dpomdp(text, "m.dpomdp", **kw)


def test_a_valid_model_gets_no_warning():
    _quiet(HEADER + BODY + REWARD)
    _quiet((DATA_DIR / "dectiger.dpomdp").read_text())


def test_a_model_without_rewards_is_warned_about():
    with pytest.warns(UserWarning, match=r"m.dpomdp:13: the model has no 'R:' line, so every "
                                         r"reward is 0"):
        model = parse_dpomdp(HEADER + BODY, "m.dpomdp")
    assert not model.R.any()


def test_a_line_repeated_with_another_value_is_warned_about():
    text = HEADER + BODY + REWARD + "R: listen listen : s0 : * : * : 5\n" \
        + "R: listen listen : s0 : * : * : 50\n"
    with pytest.warns(UserWarning, match=r"m.dpomdp:16: 'R: listen listen : s0 : \* : \* :' "
                                         r"repeats line 15 with a different value"):
        model = parse_dpomdp(text, "m.dpomdp")
    assert model.R[0, 0] == 50  # the later line wins, as the format says
    _quiet(HEADER + BODY + REWARD + "R: listen listen : s0 : * : * : 5\n" * 2)  # same value


def test_a_row_summing_to_nearly_one_is_warned_about_without_validation():
    text = HEADER + BODY + REWARD + "T: listen listen : s0 :\n0.5 0.49\n"
    with pytest.raises(Exception, match="sums to 0.99, expected 1"):
        parse_dpomdp(text, "m.dpomdp")  # validated: an error, as before
    with pytest.warns(UserWarning, match=r"m.dpomdp: T for joint action \(listen, listen\) from "
                                         r"state s0 sums to 0.99, close to but not 1: a typo\?"):
        parse_dpomdp(text, "m.dpomdp", validate=False)
    far_off = HEADER + BODY + REWARD + "T: listen listen : s0 :\n0.5 0.3\n"
    _quiet(far_off, validate=False)  # far from one: not a typo (the CLI's own note covers it)
