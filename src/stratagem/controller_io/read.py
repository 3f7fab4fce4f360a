"""Reading controller files: strict JSON, every field checked, then the in-memory tables."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from stratagem.controller import Controller
from stratagem.controller_io.checks import Reader, check_depth, json_type, show
from stratagem.controller_io.schema import (
    AGENT_KEYS,
    AGENT_OPTIONAL,
    FORMAT,
    FORMAT_NAME,
    KINDS,
    MAX_DEPTH,
    MAX_FILE_BYTES,
    NODE_KEYS,
    NODE_OPTIONAL,
    TOP_KEYS,
    TOP_OPTIONAL,
    VERSION,
    StochasticController,
)
from stratagem.errors import ValidationError


def load_controller(path: str | os.PathLike) -> Controller | StochasticController:
    """Read and validate a controller file; raise ``ValidationError`` on anything wrong."""
    where = os.fspath(path) if isinstance(path, (str, os.PathLike)) else repr(path)
    from stratagem.inputfile import read_bytes

    try:
        data = read_bytes(where, "controller file", limit=MAX_FILE_BYTES, error=ValidationError)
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
    check_depth(d, where)
    r = Reader(where)
    r.obj(d, "", TOP_KEYS, TOP_OPTIONAL)
    fmt = d["format"]
    if fmt != FORMAT:
        prefix = FORMAT_NAME + "/"
        if isinstance(fmt, str) and fmt.startswith(prefix):
            r.fail("format", f" = {show(fmt)}: version {show(fmt[len(prefix):])} is not "
                             f"supported (this stratagem reads version {VERSION}); "
                             f"upgrade stratagem")
        r.fail("format", f" = {show(fmt)}: not a stratagem controller file "
                         f"(expected {show(FORMAT)})")
    kind = d["kind"]
    if kind not in KINDS:
        r.fail("kind", f" = {show(kind)}, expected one of {show(list(KINDS))}")
    domain = d.get("domain")
    if domain is not None and not isinstance(domain, str):
        r.fail("domain", f" = {show(domain)} is {json_type(domain)}, expected a string or null")
    fused = "stratagems" in d
    strat_names = r.names(d["stratagems"], "stratagems") if fused else ()
    meta = d.get("meta", {})
    if not isinstance(meta, dict):
        r.fail("meta", f" is {json_type(meta)}, expected an object")
    _check_meta(r, meta)
    r.list(d["agents"], "agents", min_len=1, what="one block per agent")
    n_nodes = None
    parsed = []
    seen: dict[str, int] = {}
    for k, block in enumerate(d["agents"]):
        path = f"agents[{k}]"
        r.obj(block, path, AGENT_KEYS[kind], AGENT_OPTIONAL[kind])
        name = r.string(block["name"], f"{path}.name")
        if name in seen:
            r.fail(f"{path}.name", f" = {show(name)} repeats the name of agents[{seen[name]}]; "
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
            r.obj(node, npath, NODE_KEYS[kind], NODE_OPTIONAL[kind])
            s = node.get("stratagem")
            if fused:
                if s is None:
                    r.fail(f"{npath}.stratagem", " is missing: a fused controller (with "
                                                 "'stratagems') names each node's stratagem")
                owner[k, q] = r.index(s, f"{npath}.stratagem", len(strat_names),
                                      "a stratagem index", " (one of the list 'stratagems')")
            elif s is not None:
                r.fail(f"{npath}.stratagem", f" = {show(s)}, but the file has no 'stratagems' "
                                             f"list (use null, or add the list)")
    names = dict(agent_names=tuple(seen), action_names=tuple(p[2] for p in parsed),
                 obs_names=tuple(p[3] for p in parsed), node_owner=owner,
                 stratagem_names=strat_names,
                 meta=dict(meta) | ({"domain": domain} if domain is not None else {}))
    if kind == "deterministic":
        return _deterministic(r, parsed, n_nodes, width_o, names)
    return _stochastic(r, parsed, n_nodes, width_a, width_o, names)


# The meta fields the commands read back, and what each must be (a bad
# one used to be replaced silently by a default).
_META_INT = {"horizon": "primitive steps per episode", "team_size": "robots per team",
             "final_episodes": "episodes of the reported value"}
_META_STR = ("problem", "name", "opponent")


def _check_meta(r: Reader, meta: dict) -> None:
    """The known ``meta`` fields have the right type and range; others are free."""
    for key, what in _META_INT.items():
        if key not in meta:
            continue
        v = meta[key]
        if isinstance(v, bool) or not isinstance(v, int):
            r.fail(f"meta.{key}", f" = {show(v)} is {json_type(v)}, expected a positive integer "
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
            r.fail("meta.discount", f" = {show(v)} is {json_type(v)}, expected a number in [0, 1]")
        if not (math.isfinite(v) and 0.0 <= v <= 1.0):
            r.fail("meta.discount", f" = {show(v)} is outside [0, 1]")
    for key in _META_STR:
        if key in meta and not isinstance(meta[key], str):
            r.fail(f"meta.{key}", f" = {show(meta[key])} is {json_type(meta[key])}, expected a "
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


def _deterministic(r: Reader, parsed, n_nodes: int, width_o: int, names: dict) -> Controller:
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


def _stochastic(r: Reader, parsed, n_nodes: int, width_a: int, width_o: int,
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
