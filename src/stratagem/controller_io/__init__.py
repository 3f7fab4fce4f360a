"""Controller files: versioned JSON, validated on load (DESIGN.md §3).

A controller file is what G-DICE and fusion export and what a robot loads. It
holds one block per agent with that agent's names, so an engineer can read it
and a robot can check the observations it is fed. Version 1 of the format::

    {
      "format": "stratagem.controller/1",
      "kind": "deterministic",                  # or "stochastic"
      "domain": "dectiger",                     # or null
      "stratagems": ["E1", "E2"],               # optional: a fused controller
      "agents": [
        {"name": "R1",
         "actions": ["listen", "open-left", "open-right"],
         "observations": ["hear-left", "hear-right"],
         "start": 0,
         "nodes": [{"action": 0, "next": [1, 0], "stratagem": 0},
                   {"action": 1, "next": [0, 0], "stratagem": 1}]},
        ...
      ],
      "meta": {"value_mc": -4.2}                # optional, any JSON object
    }

``nodes[q].action`` indexes ``actions``, ``nodes[q].next[o]`` is the node after
observation ``o`` (one entry per name in ``observations``) and ``stratagem`` is
the index into ``stratagems`` of the stratagem that node came from (present
exactly when ``stratagems`` is). A *stochastic* controller (a distribution used
as a policy) replaces ``start`` by ``"p_start": [P(q0 = q) per node]`` and each
node's entries by ``"p_action": [P(a | q) per action]`` and ``"p_next":
[[P(q' | q, o) per node] per observation]``; optional boolean masks of the same
shapes (``mask_start`` per agent, ``mask_action``, ``mask_next`` per node) mark
the entries that may be non-zero (default: all).

Every agent has the same number of nodes; agents may have different numbers of
actions and observations. In memory the tables are padded to the largest count:
padded ``next`` entries point at node 0 and padded entries are masked out, as in
``ControllerDistribution.uniform``.

Loading validates everything and raises ``ValidationError`` naming the file,
the JSON path of the bad field and what was expected, e.g.
``ctrl.json: agents[1].nodes[3].next[1] = 9 is not a node index in [0, 4)``;
no other exception escapes ``load_controller``, whatever the bytes. Nothing is
ever unpickled or evaluated. This package (like ``controller``) imports only
the standard library, numpy and ``stratagem.errors``: the on-robot executor
runs on it.

Its modules: ``schema`` (the version, the keys and the limits such as
``schema.MAX_FILE_BYTES`` and ``schema.MAX_DEPTH``, ``StochasticController``),
``write`` (``save_controller``, ``controller_to_dict``, ``dumps``), ``read``
(``load_controller``, ``parse_json``, ``controller_from_dict``, ``check_matches``)
and ``checks`` (the type and range checks whose errors name the JSON path).
"""

from stratagem.controller_io.read import (
    check_matches,
    controller_from_dict,
    load_controller,
    parse_json,
)
from stratagem.controller_io.schema import FORMAT, VERSION, StochasticController
from stratagem.controller_io.write import controller_to_dict, dumps, save_controller

__all__ = [
    "FORMAT", "VERSION", "StochasticController", "check_matches", "controller_from_dict",
    "controller_to_dict", "dumps", "load_controller", "parse_json", "save_controller",
]
