"""``CTFInfo``: what a capture-the-flag ``Domain`` carries besides its kernel parameters
(its ``Domain.info``): the game, the opponents, and the names renderers and reports use."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from stratagem.domains.ctf.config import CTFConfig


@dataclass(frozen=True)
class CTFInfo:
    """The extras of one capture-the-flag game (``make_domain`` fills them in)."""

    config: CTFConfig  # the game's numbers
    opponent: str  # the opponent's name: a team tactic, a tactic, or E(u)
    switching: np.ndarray | None  # (opponents, S, S) switching weights u; None: stationary
    initial_tactic: np.ndarray  # (opponents,) team tactic index each opponent starts in (-1 any)
    start_weights: np.ndarray  # (S,) start distribution of the team tactic E_s (part of u)
    blind: bool  # our robots' observations removed (the blind control of reproduce's fitness)
    observed_bits: str  # the observation letters our robots keep ("abcdef": all; "": blind)
    tactics: tuple[str, ...]  # the individual tactics compiled, in table order
    tactic_states: tuple[tuple[str, ...], ...]  # per tactic: its state names
    team_tactics: tuple[str, ...]  # the S team tactics, in order
    team_members: tuple[tuple[str, ...], ...]  # per team tactic: each opponent's tactic
    tactic_library: Mapping[str, Any]  # name -> Tactic: what the tactics were compiled from
    robots: tuple[str, ...]  # every robot, ours first
    teams: tuple[str, ...]  # team names, ours first
    point_names: tuple[str, ...]  # named points of the field
    points: np.ndarray  # (P, 2) their coordinates
    red_action_names: tuple[str, ...]  # the opponents' macro-actions (absolute names)
    relative_action_names: tuple[str, ...]  # macro-actions as tactics name them
    obs_bits: tuple[str, ...]  # bit j of a macro-observation is obs_bits[j]
    obs_bit_meanings: tuple[str, ...]  # what each bit says

    def __getitem__(self, key: str) -> Any:
        """``info["config"]``: the old string-keyed access, kept for existing code."""
        if key not in self.keys():
            raise KeyError(key)
        return getattr(self, key)

    def keys(self) -> tuple[str, ...]:
        """The field names (so that old ``key in info`` code keeps working)."""
        return tuple(f.name for f in fields(self))

    def __contains__(self, key: object) -> bool:
        return key in self.keys()
