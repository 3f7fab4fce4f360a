"""What a ``stratagem.controller/1`` file holds: version, keys, limits (see the package doc)."""

from __future__ import annotations

from dataclasses import dataclass

from stratagem.controller import ControllerDistribution, Labels

FORMAT_NAME = "stratagem.controller"
VERSION = 1
FORMAT = f"{FORMAT_NAME}/{VERSION}"
KINDS = ("deterministic", "stochastic")
PROB_ATOL = 1e-6  # how far a probability row may sum from 1
MAX_FILE_BYTES = 256 * 2**20  # larger files are refused before parsing
MAX_DEPTH = 64  # deepest nesting of lists / objects accepted (meta included)
LINE_WIDTH = 100  # the writer puts a JSON value on one line when it fits

# the keys of the document, an agent block and a node: required, then optional, per kind
TOP_KEYS = ("format", "kind", "agents")
TOP_OPTIONAL = ("domain", "stratagems", "meta")
AGENT_KEYS = {"deterministic": ("name", "actions", "observations", "start", "nodes"),
              "stochastic": ("name", "actions", "observations", "p_start", "nodes")}
AGENT_OPTIONAL = {"deterministic": (), "stochastic": ("mask_start",)}
NODE_KEYS = {"deterministic": ("action", "next"), "stochastic": ("p_action", "p_next")}
NODE_OPTIONAL = {"deterministic": ("stratagem",),
                 "stochastic": ("stratagem", "mask_action", "mask_next")}


@dataclass
class StochasticController(ControllerDistribution, Labels):
    """A controller distribution used as a policy, with the names a file gives it."""
