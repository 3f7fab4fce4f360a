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
ever unpickled or evaluated. This module (like ``controller``) imports only
the standard library, numpy and ``stratagem.errors``: the on-robot executor
runs on it.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from stratagem.atomic import atomic_write_text
from stratagem.controller import Controller, ControllerDistribution, Labels
from stratagem.errors import ValidationError

FORMAT_NAME = "stratagem.controller"
VERSION = 1
FORMAT = f"{FORMAT_NAME}/{VERSION}"
KINDS = ("deterministic", "stochastic")
PROB_ATOL = 1e-6  # how far a probability row may sum from 1
MAX_FILE_BYTES = 256 * 2**20  # larger files are refused before parsing
MAX_DEPTH = 64  # deepest nesting of lists / objects accepted (meta included)
LINE_WIDTH = 100  # the writer puts a JSON value on one line when it fits

_TOP_KEYS = ("format", "kind", "agents")
_TOP_OPTIONAL = ("domain", "stratagems", "meta")
_AGENT_KEYS = {"deterministic": ("name", "actions", "observations", "start", "nodes"),
               "stochastic": ("name", "actions", "observations", "p_start", "nodes")}
_AGENT_OPTIONAL = {"deterministic": (), "stochastic": ("mask_start",)}
_NODE_KEYS = {"deterministic": ("action", "next"), "stochastic": ("p_action", "p_next")}
_NODE_OPTIONAL = {"deterministic": ("stratagem",),
                  "stochastic": ("stratagem", "mask_action", "mask_next")}


@dataclass
class StochasticController(ControllerDistribution, Labels):
    """A controller distribution used as a policy, with the names a file gives it."""


# --- writing ----------------------------------------------------------------------------


def save_controller(path: str | os.PathLike, controller: Controller | ControllerDistribution,
                    domain: Any = None) -> None:
    """Write ``controller`` to ``path`` atomically (temp file, fsync, rename).

    Names come from the controller, else from ``domain`` (anything with
    ``agent_names``, ``action_names``, ``obs_names`` and ``name``, e.g. a
    ``Domain``), else they are made up (``agent0``, ``a0``, ``o0``...). The
    domain's ``horizon`` and ``discount`` go into ``meta`` unless it has them
    (``train`` records them too), so ``stratagem evaluate`` uses the same ones.
    """
    text = dumps(controller_to_dict(controller, domain))
    atomic_write_text(Path(path), text)


def _known_meta(controller, domain) -> dict:
    """``meta`` plus the horizon and discount of ``domain`` where meta lacks them."""
    meta = dict(getattr(controller, "meta", {}) or {})
    for key in ("horizon", "discount"):
        value = getattr(domain, key, None) if domain is not None else None
        if key not in meta and isinstance(value, int | float) and not isinstance(value, bool):
            meta[key] = int(value) if key == "horizon" else float(value)
    return meta


def controller_to_dict(controller: Controller | ControllerDistribution,
                       domain: Any = None) -> dict:
    """The JSON document of a controller (see the module docstring).

    Raises ``ValidationError`` if the controller does not fit its names, or if
    its tables hold what the file cannot (mass on padded actions, bad indices).
    """
    stochastic = isinstance(controller, ControllerDistribution)
    agents, actions, observations = _names_for(controller, domain, stochastic)
    owner = getattr(controller, "node_owner", None)
    strat_names = tuple(getattr(controller, "stratagem_names", ()) or ())
    if owner is not None and not strat_names:
        strat_names = tuple(f"stratagem{i}" for i in range(int(np.max(owner)) + 1))
    meta = _known_meta(controller, domain)
    domain_name = meta.pop("domain", None)
    if domain_name is None and domain is not None:
        domain_name = getattr(domain, "name", None)
    doc: dict[str, Any] = {
        "format": FORMAT,
        "kind": "stochastic" if stochastic else "deterministic",
        "domain": domain_name,
    }
    if owner is not None:
        doc["stratagems"] = list(strat_names)
    blocks = []
    for k in range(len(agents)):
        block: dict[str, Any] = {"name": agents[k], "actions": list(actions[k]),
                                 "observations": list(observations[k])}
        n_act, n_obs = len(actions[k]), len(observations[k])
        if stochastic:
            block.update(_stochastic_agent(controller, k, n_act, n_obs))
        else:
            block["start"] = int(controller.start[k])
            block["nodes"] = [{"action": int(controller.action[k, q]),
                               "next": [int(x) for x in controller.next[k, q, :n_obs]]}
                              for q in range(controller.n_nodes)]
        if owner is not None:
            for q, node in enumerate(block["nodes"]):
                node["stratagem"] = int(owner[k, q])
        blocks.append(block)
    doc["agents"] = blocks
    if meta:
        doc["meta"] = _jsonable(meta, "meta")
    controller_from_dict(doc, where="the controller to save")  # write only what loads
    return doc


def _names_for(c, domain, stochastic: bool):
    """Agent, action and observation names: the controller's, the domain's, or made up."""
    n_agents = c.n_agents
    src = c if getattr(c, "action_names", ()) else domain
    if src is not None and getattr(src, "action_names", ()):
        agents = tuple(getattr(src, "agent_names", ()) or (f"agent{k}" for k in range(n_agents)))
        actions, observations = tuple(src.action_names), tuple(src.obs_names)
    else:
        if stochastic:
            n_act, n_obs = c.p_action.shape[2], c.p_next.shape[2]
        else:
            n_act, n_obs = int(c.action.max(initial=0)) + 1, c.next.shape[2]
        agents = tuple(f"agent{k}" for k in range(n_agents))
        actions = ((tuple(f"a{i}" for i in range(n_act)),) * n_agents)
        observations = ((tuple(f"o{i}" for i in range(n_obs)),) * n_agents)
    if not (len(agents) == len(actions) == len(observations) == n_agents):
        raise ValidationError(
            f"controller has {n_agents} agents but names for {len(agents)} agents, "
            f"{len(actions)} action lists and {len(observations)} observation lists"
        )
    width_a = c.p_action.shape[2] if stochastic else None
    width_o = c.p_next.shape[2] if stochastic else c.next.shape[2]
    for k in range(n_agents):
        if width_a is not None and len(actions[k]) > width_a:
            raise ValidationError(f"agent {agents[k]!r} has {len(actions[k])} action names, "
                                  f"but the tables hold only {width_a} actions")
        if len(observations[k]) > width_o:
            raise ValidationError(f"agent {agents[k]!r} has {len(observations[k])} observation "
                                  f"names, but the tables hold only {width_o} observations")
    return agents, actions, observations


def _stochastic_agent(d: ControllerDistribution, k: int, n_act: int, n_obs: int) -> dict:
    """Agent k's probability tables (and masks where they are not all-true)."""
    if np.any(d.p_action[k, :, n_act:] != 0):
        raise ValidationError(f"agent {k} puts probability on padded actions (index >= {n_act})")
    block: dict[str, Any] = {"p_start": [float(x) for x in d.p_start[k]]}
    if not np.all(d.mask_start[k]):
        block["mask_start"] = [bool(x) for x in d.mask_start[k]]
    nodes = []
    for q in range(d.n_nodes):
        node: dict[str, Any] = {
            "p_action": [float(x) for x in d.p_action[k, q, :n_act]],
            "p_next": [[float(x) for x in row] for row in d.p_next[k, q, :n_obs]],
        }
        if not np.all(d.mask_action[k, q, :n_act]):
            node["mask_action"] = [bool(x) for x in d.mask_action[k, q, :n_act]]
        if not np.all(d.mask_next[k, q, :n_obs]):
            node["mask_next"] = [[bool(x) for x in row] for row in d.mask_next[k, q, :n_obs]]
        nodes.append(node)
    block["nodes"] = nodes
    return block


def _jsonable(value: Any, path: str, depth: int = 0) -> Any:
    """``value`` with numpy scalars and arrays turned into JSON types; refuse the rest."""
    if depth > MAX_DEPTH:
        raise ValidationError(f"{path} is nested deeper than {MAX_DEPTH} levels")
    if isinstance(value, np.ndarray):
        value = value.tolist()
    elif isinstance(value, np.generic):
        value = value.item()
    if value is None or isinstance(value, (bool, int, str)):
        return value
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValidationError(f"{path} = {value} cannot be stored: JSON has no NaN or infinity")
        return value
    if isinstance(value, dict):
        out = {}
        for key, item in value.items():
            if not isinstance(key, str):
                raise ValidationError(f"{path} has key {key!r}; JSON object keys are strings")
            out[key] = _jsonable(item, f"{path}.{key}", depth + 1)
        return out
    if isinstance(value, (list, tuple)):
        return [_jsonable(item, f"{path}[{i}]", depth + 1) for i, item in enumerate(value)]
    raise ValidationError(f"{path} is a {type(value).__name__}, which JSON cannot hold")


def dumps(doc: dict) -> str:
    """JSON text with every value that fits on one line kept on one line."""
    return _format(doc, 0) + "\n"


def _format(value: Any, indent: int) -> str:
    if not isinstance(value, (list, dict)):
        return json.dumps(value, allow_nan=False)
    scalars = isinstance(value, list) and not any(isinstance(v, (list, dict)) for v in value)
    if scalars or _fits(value, LINE_WIDTH - indent):
        flat = json.dumps(value, allow_nan=False)
        if scalars or indent + len(flat) <= LINE_WIDTH:
            return flat
    pad = " " * (indent + 2)
    if isinstance(value, list):
        items = [pad + _format(v, indent + 2) for v in value]
        return "[\n" + ",\n".join(items) + "\n" + " " * indent + "]"
    items = [f"{pad}{json.dumps(k)}: {_format(v, indent + 2)}" for k, v in value.items()]
    return "{\n" + ",\n".join(items) + "\n" + " " * indent + "}"


def _fits(value: Any, width: int) -> bool:
    """False when ``value`` surely needs more than ``width`` characters (cheap, early exit)."""
    stack = [value]
    while stack:
        item = stack.pop()
        width -= 2
        if isinstance(item, dict):
            width -= sum(len(k) + 4 for k in item)
            stack.extend(item.values())
        elif isinstance(item, list):
            stack.extend(item)
        elif isinstance(item, str):
            width -= len(item)
        else:
            width -= 1
        if width < 0:
            return False
    return True


# --- reading ----------------------------------------------------------------------------


def load_controller(path: str | os.PathLike) -> Controller | StochasticController:
    """Read and validate a controller file; raise ``ValidationError`` on anything wrong."""
    where = os.fspath(path) if isinstance(path, (str, os.PathLike)) else repr(path)
    try:
        size = os.stat(where).st_size
        if size > MAX_FILE_BYTES:
            raise ValidationError(f"{where}: file is {size} bytes; a controller file is at most "
                                  f"{MAX_FILE_BYTES} bytes")
        with open(where, "rb") as f:
            data = f.read(MAX_FILE_BYTES + 1)
    except OSError as e:
        raise ValidationError(f"{where}: cannot read the controller file: "
                              f"{e.strerror or e}") from None
    except ValueError as e:  # e.g. an embedded NUL in the path
        raise ValidationError(f"{where}: not a usable file path ({e})") from None
    return controller_from_dict(parse_json(data, where), where=where)


def parse_json(data: bytes, where: str) -> Any:
    """Strict JSON from bytes (no NaN, no duplicate keys); errors say line and column."""
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise ValidationError(f"{where}: byte {e.start} is not UTF-8 text; a controller file "
                              f"is JSON (is this a binary file?)") from None
    try:
        return json.loads(text, object_pairs_hook=_unique_keys, parse_constant=_no_constants)
    except json.JSONDecodeError as e:
        hint = " (the file ends early: truncated?)" if e.pos >= len(text.rstrip()) else ""
        raise ValidationError(f"{where}:{e.lineno}:{e.colno}: not valid JSON: {e.msg}{hint}") \
            from None
    except _JsonContentError as e:
        raise ValidationError(f"{where}: not valid JSON: {e}") from None
    except RecursionError:
        raise ValidationError(f"{where}: JSON nested too deeply (at most {MAX_DEPTH} levels "
                              f"are accepted)") from None
    except ValueError as e:  # e.g. an integer with too many digits
        raise ValidationError(f"{where}: not valid JSON: {e}") from None


class _JsonContentError(ValueError):
    """Raised from the JSON hooks; turned into a ValidationError."""


def _unique_keys(pairs: list[tuple[str, Any]]) -> dict:
    out: dict = {}
    for key, value in pairs:
        if key in out:
            raise _JsonContentError(f"key {key!r} appears twice in one object")
        out[key] = value
    return out


def _no_constants(name: str) -> None:
    raise _JsonContentError(f"{name} is not a JSON number")


def controller_from_dict(d: Any, where: str = "controller") -> Controller | StochasticController:
    """Validate a parsed controller document and build the in-memory tables."""
    _check_depth(d, where)
    r = _Reader(where)
    r.obj(d, "", _TOP_KEYS, _TOP_OPTIONAL)
    fmt = d["format"]
    if fmt != FORMAT:
        prefix = FORMAT_NAME + "/"
        if isinstance(fmt, str) and fmt.startswith(prefix):
            r.fail("format", f" = {_show(fmt)}: version {_show(fmt[len(prefix):])} is not "
                             f"supported (this stratagem reads version {VERSION}); "
                             f"upgrade stratagem")
        r.fail("format", f" = {_show(fmt)}: not a stratagem controller file "
                         f"(expected {_show(FORMAT)})")
    kind = d["kind"]
    if kind not in KINDS:
        r.fail("kind", f" = {_show(kind)}, expected one of {_show(list(KINDS))}")
    domain = d.get("domain")
    if domain is not None and not isinstance(domain, str):
        r.fail("domain", f" = {_show(domain)} is {_type(domain)}, expected a string or null")
    fused = "stratagems" in d
    strat_names = r.names(d["stratagems"], "stratagems") if fused else ()
    meta = d.get("meta", {})
    if not isinstance(meta, dict):
        r.fail("meta", f" is {_type(meta)}, expected an object")
    _check_meta(r, meta)
    r.list(d["agents"], "agents", min_len=1, what="one block per agent")
    n_nodes = None
    parsed = []
    seen: dict[str, int] = {}
    for k, block in enumerate(d["agents"]):
        path = f"agents[{k}]"
        r.obj(block, path, _AGENT_KEYS[kind], _AGENT_OPTIONAL[kind])
        name = r.string(block["name"], f"{path}.name")
        if name in seen:
            r.fail(f"{path}.name", f" = {_show(name)} repeats the name of agents[{seen[name]}]; "
                                   f"agent names must be distinct")
        seen[name] = k
        actions = r.names(block["actions"], f"{path}.actions")
        observations = r.names(block["observations"], f"{path}.observations")
        nodes = block["nodes"]
        r.list(nodes, f"{path}.nodes", min_len=1, what="one object per node")
        if n_nodes is None:
            n_nodes = len(nodes)
        elif len(nodes) != n_nodes:
            r.fail(f"{path}.nodes", f" has {len(nodes)} nodes, expected {n_nodes} like agents[0] "
                                    f"(every agent has the same number of nodes)")
        parsed.append((path, block, actions, observations))
    width_a = max(len(p[2]) for p in parsed)
    width_o = max(len(p[3]) for p in parsed)
    owner = np.zeros((len(parsed), n_nodes), dtype=np.int64) if fused else None
    for k, (path, block, _, _) in enumerate(parsed):
        for q, node in enumerate(block["nodes"]):
            npath = f"{path}.nodes[{q}]"
            r.obj(node, npath, _NODE_KEYS[kind], _NODE_OPTIONAL[kind])
            s = node.get("stratagem")
            if fused:
                if s is None:
                    r.fail(f"{npath}.stratagem", " is missing: a fused controller (with "
                                                 "'stratagems') names each node's stratagem")
                owner[k, q] = r.index(s, f"{npath}.stratagem", len(strat_names),
                                      "a stratagem index", " (one of the list 'stratagems')")
            elif s is not None:
                r.fail(f"{npath}.stratagem", f" = {_show(s)}, but the file has no 'stratagems' "
                                             f"list (use null, or add the list)")
    names = dict(agent_names=tuple(seen), action_names=tuple(p[2] for p in parsed),
                 obs_names=tuple(p[3] for p in parsed), node_owner=owner,
                 stratagem_names=strat_names,
                 meta=dict(meta) | ({"domain": domain} if domain is not None else {}))
    if kind == "deterministic":
        return _deterministic(r, parsed, n_nodes, width_o, names)
    return _stochastic(r, parsed, n_nodes, width_a, width_o, names)


# The meta fields the commands read back, and what each must be (issue 12: a bad
# one used to be replaced silently by a default).
_META_INT = {"horizon": "primitive steps per episode", "team_size": "robots per team",
             "final_episodes": "episodes of the reported value"}
_META_STR = ("problem", "name", "opponent")


def _check_meta(r: _Reader, meta: dict) -> None:
    """The known ``meta`` fields have the right type and range; others are free."""
    for key, what in _META_INT.items():
        if key not in meta:
            continue
        v = meta[key]
        if isinstance(v, bool) or not isinstance(v, int):
            r.fail(f"meta.{key}", f" = {_show(v)} is {_type(v)}, expected a positive integer "
                                  f"({what})")
        if v < 1:
            r.fail(f"meta.{key}", f" = {v} is not a positive integer ({what})")
    if "horizon" in meta:
        from stratagem import limits

        cap = limits.limit("MAX_HORIZON")
        if meta["horizon"] > cap:
            r.fail("meta.horizon", f" = {meta['horizon']} is more than the limit {cap}; "
                                   f"{limits.how_to_raise('MAX_HORIZON')}, or override it "
                                   f"with --horizon")
    if "discount" in meta:
        v = meta["discount"]
        if isinstance(v, bool) or not isinstance(v, int | float):
            r.fail("meta.discount", f" = {_show(v)} is {_type(v)}, expected a number in [0, 1]")
        if not (math.isfinite(v) and 0.0 <= v <= 1.0):
            r.fail("meta.discount", f" = {_show(v)} is outside [0, 1]")
    for key in _META_STR:
        if key in meta and not isinstance(meta[key], str):
            r.fail(f"meta.{key}", f" = {_show(meta[key])} is {_type(meta[key])}, expected a "
                                  f"string")


def check_matches(controller: Any, model: Any, where: str = "controller",
                  by_index: bool = False) -> list[str]:
    """Refuse a controller made for another problem, unless ``by_index``; return notes.

    ``model`` is anything with ``name``, ``agent_names``, ``action_names`` and
    ``obs_names`` (a ``TabularModel`` or a ``Domain``). A controller whose
    action or observation names, or whose recorded problem (``meta.problem`` /
    ``domain``), differ from the model's is a ``ValidationError`` naming the
    first difference, since the same sizes do not make it the same problem;
    with ``by_index=True`` it is evaluated index by index and each difference
    becomes a note (a line to show the user). Sizes are not checked here.
    """
    notes: list[str] = []
    meta = dict(getattr(controller, "meta", {}) or {})
    model_name = getattr(model, "name", None)
    recorded = meta.get("domain") or meta.get("problem")
    if isinstance(recorded, str) and model_name and not _same_problem(recorded, model_name):
        notes.append(f"{where}: the controller was made for {recorded!r}, not {model_name!r}")
    actions = tuple(getattr(controller, "action_names", ()) or ())
    observations = tuple(getattr(controller, "obs_names", ()) or ())
    m_agents = tuple(getattr(model, "agent_names", ()) or ())
    for k in range(min(len(actions), len(getattr(model, "action_names", ())))):
        agent = m_agents[k] if k < len(m_agents) else f"agent {k}"
        if tuple(actions[k]) != tuple(model.action_names[k]):
            notes.append(f"{where}: agent {k} ({agent}) has the actions "
                         f"{', '.join(actions[k])} in the controller, "
                         f"{', '.join(model.action_names[k])} in {model_name}")
        if k < len(observations) and tuple(observations[k]) != tuple(model.obs_names[k]):
            notes.append(f"{where}: agent {k} ({agent}) has the observations "
                         f"{', '.join(observations[k])} in the controller, "
                         f"{', '.join(model.obs_names[k])} in {model_name}")
    if notes and not by_index:
        raise ValidationError(f"{notes[0]}; it was made for another problem (pass --by-index "
                              f"to evaluate it index by index anyway)")
    return [n + "; evaluating by index" for n in notes]


def _same_problem(recorded: str, name: str) -> bool:
    """A recorded problem (a name or a path) names the model ``name``."""
    stem = Path(recorded).name
    for suffix in (".dpomdp", ".toml"):
        stem = stem.removesuffix(suffix)
    return stem.lower() == name.lower() or recorded.lower() == name.lower()


def _deterministic(r: _Reader, parsed, n_nodes: int, width_o: int, names: dict) -> Controller:
    k_count = len(parsed)
    action = np.zeros((k_count, n_nodes), dtype=np.int64)
    nxt = np.zeros((k_count, n_nodes, width_o), dtype=np.int64)  # padding points at node 0
    start = np.zeros(k_count, dtype=np.int64)
    for k, (path, block, actions, observations) in enumerate(parsed):
        start[k] = r.index(block["start"], f"{path}.start", n_nodes, "a node index")
        for q, node in enumerate(block["nodes"]):
            npath = f"{path}.nodes[{q}]"
            action[k, q] = r.index(node["action"], f"{npath}.action", len(actions),
                                   "an action index", f" (one of {path}.actions)")
            row = node["next"]
            r.list(row, f"{npath}.next", length=len(observations),
                   what=f"node indices (one per name in {path}.observations)")
            for o, x in enumerate(row):
                nxt[k, q, o] = r.index(x, f"{npath}.next[{o}]", n_nodes, "a node index")
    return Controller(action, nxt, start, **names)


def _stochastic(r: _Reader, parsed, n_nodes: int, width_a: int, width_o: int,
                names: dict) -> StochasticController:
    k_count = len(parsed)
    p_action = np.zeros((k_count, n_nodes, width_a))
    p_next = np.zeros((k_count, n_nodes, width_o, n_nodes))
    p_next[:, :, :, 0] = 1.0  # padded observations never occur; they point at node 0
    p_start = np.zeros((k_count, n_nodes))
    mask_action = np.zeros((k_count, n_nodes, width_a), dtype=bool)
    mask_next = np.zeros((k_count, n_nodes, width_o, n_nodes), dtype=bool)
    mask_next[:, :, :, 0] = True
    mask_start = np.zeros((k_count, n_nodes), dtype=bool)
    for k, (path, block, actions, observations) in enumerate(parsed):
        n_act, n_obs = len(actions), len(observations)
        p_start[k], mask_start[k] = r.prob_row(block, "p_start", "mask_start", path, n_nodes,
                                               "probabilities (one per node)")
        for q, node in enumerate(block["nodes"]):
            npath = f"{path}.nodes[{q}]"
            p_action[k, q, :n_act], mask_action[k, q, :n_act] = r.prob_row(
                node, "p_action", "mask_action", npath, n_act,
                f"probabilities (one per name in {path}.actions)")
            rows = node["p_next"]
            r.list(rows, f"{npath}.p_next", length=n_obs,
                   what=f"rows (one per name in {path}.observations)")
            masks = node.get("mask_next")
            if masks is not None:
                r.list(masks, f"{npath}.mask_next", length=n_obs,
                       what=f"rows (one per name in {path}.observations)")
            for o in range(n_obs):
                sub = {"p_next": rows[o]}
                if masks is not None:
                    sub["mask_next"] = masks[o]
                p_next[k, q, o], mask_next[k, q, o] = r.prob_row(
                    sub, "p_next", "mask_next", npath, n_nodes, "probabilities (one per node)",
                    index=o)
    return StochasticController(p_action, p_next, p_start, mask_action, mask_next, mask_start,
                                **names)


def _check_depth(doc: Any, where: str) -> None:
    """Refuse documents nested deeper than MAX_DEPTH, or holding non-finite numbers."""
    stack = [(doc, 0)]
    while stack:
        value, depth = stack.pop()
        if isinstance(value, float) and not math.isfinite(value):
            raise ValidationError(f"{where}: {_locate(doc, value)} = {value} is not a finite "
                                  f"number (too large?)")
        if isinstance(value, (list, dict)):
            if depth >= MAX_DEPTH:
                raise ValidationError(f"{where}: {_locate(doc, value)} is nested deeper than "
                                      f"{MAX_DEPTH} levels")
            items = value.values() if isinstance(value, dict) else value
            stack.extend((v, depth + 1) for v in items)


def _locate(doc: Any, target: Any) -> str:
    """The JSON path of the object ``target`` inside ``doc`` (for error messages)."""
    stack = [(doc, "")]
    while stack:
        value, path = stack.pop()
        if value is target:
            return path or "the document"
        if isinstance(value, dict):
            stack.extend((v, _join(path, k)) for k, v in value.items())
        elif isinstance(value, list):
            stack.extend((v, f"{path}[{i}]") for i, v in enumerate(value))
    return "a value"


class _Reader:
    """Type and range checks whose errors name the file and the JSON path."""

    def __init__(self, where: str):
        self.where = where

    def fail(self, path: str, message: str):
        where = f"{self.where}: {path}" if path else f"{self.where}:"
        raise ValidationError(f"{where}{message}")

    def obj(self, value: Any, path: str, required: tuple, optional: tuple) -> None:
        """``value`` is an object with all ``required`` keys and no unknown ones."""
        label = path or "the document"
        allowed = ", ".join(required + optional)
        if not isinstance(value, dict):
            raise ValidationError(f"{self.where}: {label} is {_type(value)}, expected an object")
        for key in required:
            if key not in value:
                raise ValidationError(f"{self.where}: {label} is missing the key {key!r} "
                                      f"(expected keys: {allowed})")
        for key in value:
            if key not in required and key not in optional:
                self.fail(_join(path, key), f": unknown key (allowed here: {allowed})")

    def list(self, value: Any, path: str, length: int | None = None, min_len: int = 0,
             what: str = "entries") -> None:
        """``value`` is a list of exactly ``length`` (or at least ``min_len``) items."""
        if not isinstance(value, list):
            self.fail(path, f" = {_show(value)} is {_type(value)}, expected a list of {what}")
        if length is not None and len(value) != length:
            self.fail(path, f" has length {len(value)}, expected {length} {what}")
        if len(value) < min_len:
            self.fail(path, f" is an empty list, expected {what}")

    def string(self, value: Any, path: str) -> str:
        if not isinstance(value, str) or not value:
            self.fail(path, f" = {_show(value)} is {_type(value)}, expected a non-empty string")
        return value

    def names(self, value: Any, path: str) -> tuple[str, ...]:
        """A non-empty list of distinct non-empty names."""
        self.list(value, path, min_len=1, what="distinct names")
        seen: dict[str, int] = {}
        for i, name in enumerate(value):
            self.string(name, f"{path}[{i}]")
            if name in seen:
                self.fail(f"{path}[{i}]", f" = {_show(name)} repeats {path}[{seen[name]}]; "
                                          f"names must be distinct")
            seen[name] = i
        return tuple(value)

    def index(self, value: Any, path: str, n: int, what: str, hint: str = "") -> int:
        """An integer (not a bool) in [0, n); ``what`` has its article ("a node index")."""
        if type(value) is not int:
            self.fail(path, f" = {_show(value)} is {_type(value)}, expected an integer "
                            f"({what} in [0, {n})){hint}")
        if not 0 <= value < n:
            self.fail(path, f" = {value} is not {what} in [0, {n}){hint}")
        return value

    def prob_row(self, holder: dict, key: str, mask_key: str, path: str, n: int, what: str,
                 index: int | None = None) -> tuple[list[float], list[bool]]:
        """``holder[key]``: n probabilities summing to 1, zero where the mask is false."""
        sub = "" if index is None else f"[{index}]"
        ppath, mpath = f"{path}.{key}{sub}", f"{path}.{mask_key}{sub}"
        row = holder[key]
        self.list(row, ppath, length=n, what=what)
        probs = []
        for j, x in enumerate(row):
            if type(x) not in (int, float):
                self.fail(f"{ppath}[{j}]", f" = {_show(x)} is {_type(x)}, expected a probability")
            if not 0.0 <= x <= 1.0 + PROB_ATOL:
                self.fail(f"{ppath}[{j}]", f" = {_show(x)} is not a probability in [0, 1]")
            probs.append(float(x))
        total = math.fsum(probs)
        if abs(total - 1.0) > PROB_ATOL:
            self.fail(ppath, f" sums to {total:.10g}, expected 1 (within {PROB_ATOL:g})")
        mask = [True] * n
        if mask_key in holder:
            raw = holder[mask_key]
            self.list(raw, mpath, length=n, what=what)
            for j, m in enumerate(raw):
                if type(m) is not bool:
                    self.fail(f"{mpath}[{j}]", f" = {_show(m)} is {_type(m)}, expected true or "
                                               f"false")
                if not m and probs[j] != 0.0:
                    self.fail(f"{ppath}[{j}]", f" = {_show(row[j])}, but {mpath}[{j}] is false "
                                               f"(a masked-out entry has probability 0)")
            mask = list(raw)
        return probs, mask


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def _type(value: Any) -> str:
    """The JSON type of a parsed value, with an article."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, int):
        return "an integer"
    if isinstance(value, float):
        return "a number"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, list):
        return "a list"
    if isinstance(value, dict):
        return "an object"
    return f"a {type(value).__name__}"


def _show(value: Any, width: int = 60) -> str:
    """A short JSON rendering of a value for error messages."""
    try:
        text = json.dumps(value)
    except (TypeError, ValueError, RecursionError):
        text = repr(value)
    return text if len(text) <= width else text[: width - 3] + "..."
