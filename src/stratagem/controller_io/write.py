"""Writing controller files: the JSON document of a controller, laid out to be read."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from stratagem.atomic import atomic_write_text
from stratagem.controller import Controller, ControllerDistribution
from stratagem.controller_io.read import controller_from_dict
from stratagem.controller_io.schema import FORMAT, LINE_WIDTH, MAX_DEPTH
from stratagem.errors import ValidationError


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
