"""Controller files: round trips, padding, and a clear error for every malformed file."""

from __future__ import annotations

import copy
import json
import random
import re

import numpy as np
import pytest

from stratagem.controller import Controller, ControllerDistribution
from stratagem.controller_io import (
    FORMAT,
    StochasticController,
    controller_from_dict,
    controller_to_dict,
    load_controller,
    save_controller,
)
from stratagem.errors import ValidationError

NAMES = dict(
    agent_names=("R1", "R2"),
    action_names=(("listen", "open-left", "open-right"), ("listen", "open-left", "open-right")),
    obs_names=(("hear-left", "hear-right"), ("hear-left", "hear-right")),
)
TABLES = ("p_action", "p_next", "p_start", "mask_action", "mask_next", "mask_start")


def deterministic(n_nodes=3, seed=0, **extra) -> Controller:
    rng = np.random.default_rng(seed)
    return Controller(
        rng.integers(0, 3, (2, n_nodes)), rng.integers(0, n_nodes, (2, n_nodes, 2)),
        rng.integers(0, n_nodes, 2), **(NAMES | extra),
    )


def stochastic(n_nodes=3, seed=0) -> StochasticController:
    rng = np.random.default_rng(seed)
    base = ControllerDistribution.uniform(2, n_nodes, 3, 2, learn_start=True)
    return StochasticController(
        rng.dirichlet(np.ones(3), (2, n_nodes)), rng.dirichlet(np.ones(n_nodes), (2, n_nodes, 2)),
        rng.dirichlet(np.ones(n_nodes), 2), base.mask_action, base.mask_next, base.mask_start,
        **NAMES,
    )


def assert_same_controller(a: Controller, b: Controller) -> None:
    for key in ("action", "next", "start"):
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key))
    assert (a.agent_names, a.action_names, a.obs_names) == (b.agent_names, b.action_names,
                                                            b.obs_names)
    assert a.stratagem_names == b.stratagem_names and a.meta == b.meta
    if a.node_owner is None:
        assert b.node_owner is None
    else:
        np.testing.assert_array_equal(a.node_owner, b.node_owner)


# --- round trips --------------------------------------------------------------------------


def test_deterministic_round_trip(tmp_path):
    c = deterministic(meta={"domain": "dectiger", "value": np.float64(-3.25), "iters": 50})
    path = tmp_path / "ctrl.json"
    save_controller(path, c)
    doc = json.loads(path.read_text())
    assert doc["format"] == FORMAT and doc["kind"] == "deterministic"
    assert doc["domain"] == "dectiger" and doc["meta"] == {"value": -3.25, "iters": 50}
    assert doc["agents"][1]["name"] == "R2"
    assert doc["agents"][0]["nodes"][2] == {"action": int(c.action[0, 2]),
                                            "next": [int(x) for x in c.next[0, 2]]}
    back = load_controller(path)
    assert isinstance(back, Controller)
    assert_same_controller(c, back)
    assert not list(tmp_path.glob("*.tmp")), "the atomic write left its temp file behind"


def test_stochastic_round_trip_is_exact(tmp_path):
    c = stochastic()
    save_controller(tmp_path / "s.json", c)
    back = load_controller(tmp_path / "s.json")
    assert isinstance(back, StochasticController) and isinstance(back, ControllerDistribution)
    for key in TABLES:
        np.testing.assert_array_equal(getattr(c, key), getattr(back, key))
    assert back.action_names == NAMES["action_names"] and back.agent_names == ("R1", "R2")


def test_masks_round_trip_and_default_to_all_true(tmp_path):
    dist = ControllerDistribution.uniform(2, 2, 3, 2)  # start fixed at node 0
    dist.mask_action[1, :, 2] = False
    dist = dist.normalised()
    save_controller(tmp_path / "m.json", dist)
    doc = json.loads((tmp_path / "m.json").read_text())
    assert doc["agents"][0]["mask_start"] == [True, False]
    assert "mask_action" not in doc["agents"][0]["nodes"][0]
    assert doc["agents"][1]["nodes"][0]["mask_action"] == [True, True, False]
    back = load_controller(tmp_path / "m.json")
    for key in TABLES:
        np.testing.assert_array_equal(getattr(dist, key), getattr(back, key))


@pytest.mark.parametrize("kind", ["deterministic", "stochastic"])
def test_fused_controller_round_trip(tmp_path, kind):
    owner = np.array([[0, 0, 1, 1], [0, 0, 1, 1]])
    if kind == "deterministic":
        c = deterministic(4, node_owner=owner, stratagem_names=("vs-E1", "vs-E2"))
    else:
        c = stochastic(4)
        c.node_owner, c.stratagem_names = owner, ("vs-E1", "vs-E2")
    save_controller(tmp_path / "f.json", c)
    doc = json.loads((tmp_path / "f.json").read_text())
    assert doc["stratagems"] == ["vs-E1", "vs-E2"]
    assert [n["stratagem"] for n in doc["agents"][1]["nodes"]] == [0, 0, 1, 1]
    back = load_controller(tmp_path / "f.json")
    np.testing.assert_array_equal(back.node_owner, owner)
    assert back.stratagem_names == ("vs-E1", "vs-E2")


def test_names_come_from_the_domain_or_are_made_up(tmp_path):
    from types import SimpleNamespace

    bare = Controller(np.array([[0, 2]]), np.array([[[1, 0], [0, 1]]]), np.array([0]))
    doc = controller_to_dict(bare)
    assert doc["agents"][0]["name"] == "agent0"
    assert doc["agents"][0]["actions"] == ["a0", "a1", "a2"]
    assert doc["agents"][0]["observations"] == ["o0", "o1"]
    dom = SimpleNamespace(name="toy", agent_names=("solo",), action_names=(("x", "y", "z"),),
                          obs_names=(("lo", "hi"),))
    doc = controller_to_dict(bare, dom)
    assert doc["domain"] == "toy" and doc["agents"][0]["actions"] == ["x", "y", "z"]


def test_agents_with_different_counts_are_padded(tmp_path):
    doc = {
        "format": FORMAT, "kind": "deterministic", "domain": None,
        "agents": [
            {"name": "big", "actions": ["a", "b", "c"], "observations": ["x", "y"], "start": 1,
             "nodes": [{"action": 2, "next": [1, 0]}, {"action": 0, "next": [1, 1]}]},
            {"name": "small", "actions": ["a", "b"], "observations": ["x", "y", "z"], "start": 0,
             "nodes": [{"action": 1, "next": [0, 1, 1]}, {"action": 0, "next": [1, 0, 0]}]},
        ],
    }
    c = controller_from_dict(doc)
    assert c.action.shape == (2, 2) and c.next.shape == (2, 2, 3)
    np.testing.assert_array_equal(c.next[0, :, 2], [0, 0])  # padded column points at node 0
    assert c.action_names == (("a", "b", "c"), ("a", "b"))
    assert controller_to_dict(c)["agents"] == doc["agents"]  # padding never reaches the file

    sdoc = {
        "format": FORMAT, "kind": "stochastic",
        "agents": [
            {"name": "big", "actions": ["a", "b", "c"], "observations": ["x"],
             "p_start": [1, 0],
             "nodes": [{"p_action": [0.2, 0.3, 0.5], "p_next": [[0.5, 0.5]]}] * 2},
            {"name": "small", "actions": ["a", "b"], "observations": ["x", "y"],
             "p_start": [0.5, 0.5],
             "nodes": [{"p_action": [0.5, 0.5], "p_next": [[1, 0], [0.25, 0.75]]}] * 2},
        ],
    }
    s = controller_from_dict(sdoc)
    assert s.p_action.shape == (2, 2, 3) and s.p_next.shape == (2, 2, 2, 2)
    assert not s.mask_action[1, :, 2].any() and s.p_action[1, 0, 2] == 0
    np.testing.assert_array_equal(s.p_next[0, :, 1], [[1, 0], [1, 0]])  # padded obs -> node 0
    np.testing.assert_array_equal(s.mask_next[0, :, 1], [[True, False], [True, False]])
    again = controller_from_dict(controller_to_dict(s))
    for key in TABLES:
        np.testing.assert_array_equal(getattr(s, key), getattr(again, key))


def test_writer_refuses_what_the_file_cannot_hold(tmp_path):
    c = deterministic()
    c.next[0, 0, 0] = 7
    with pytest.raises(ValidationError, match=r"agents\[0\]\.nodes\[0\]\.next\[0\] = 7"):
        save_controller(tmp_path / "bad.json", c)
    assert not list(tmp_path.iterdir())
    with pytest.raises(ValidationError, match="NaN"):
        controller_to_dict(deterministic(meta={"value": float("nan")}))


# --- malformed files ------------------------------------------------------------------------


def base_doc(kind="deterministic"):
    c = deterministic() if kind == "deterministic" else stochastic()
    return controller_to_dict(c)


def _set(path, value):
    def mutate(doc):
        *head, last = path
        node = doc
        for key in head:
            node = node[key]
        if value is _DELETE:
            del node[last]
        else:
            node[last] = value
    return mutate


_DELETE = object()
A0N0 = ["agents", 0, "nodes", 0]

# (kind, mutation of the parsed document, text expected in the message)
MALFORMED_DOCS = [
    ("deterministic", _set(["format"], _DELETE), "missing the key 'format'"),
    ("deterministic", _set(["format"], "stratagem.controller/2"),
     'version "2" is not supported'),
    ("deterministic", _set(["format"], "tiger.fsc/1"), "not a stratagem controller file"),
    ("deterministic", _set(["kind"], "probabilistic"), 'kind = "probabilistic", expected one of'),
    ("deterministic", _set(["agents", 1, "nodes", 1, "next", 0], 9),
     "agents[1].nodes[1].next[0] = 9 is not a node index in [0, 3)"),
    ("deterministic", _set(A0N0 + ["action"], True),
     "agents[0].nodes[0].action = true is a boolean, expected an integer"),
    ("deterministic", _set(A0N0 + ["action"], 1.0), "agents[0].nodes[0].action = 1.0 is a number"),
    ("deterministic", _set(A0N0 + ["action"], 3), "agents[0].nodes[0].action = 3 is not an action"),
    ("deterministic", _set(["agents", 0, "nodes", 2, "next"], [0]),
     "agents[0].nodes[2].next has length 1, expected 2 node indices"),
    ("deterministic", _set(["agents", 1, "nodes", 2], _DELETE),
     "agents[1].nodes has 2 nodes, expected 3"),
    ("deterministic", _set(["agents", 0, "start"], -1), "agents[0].start = -1 is not a node index"),
    ("deterministic", _set(["agents", 0, "start"], "0"), 'agents[0].start = "0" is a string'),
    ("deterministic", _set(A0N0 + ["nxt"], [0, 0]), "agents[0].nodes[0].nxt: unknown key"),
    ("deterministic", _set(A0N0 + ["stratagem"], 0),
     "agents[0].nodes[0].stratagem = 0, but the file has no 'stratagems'"),
    ("deterministic", _set(["stratagems"], ["E1"]),
     "agents[0].nodes[0].stratagem is missing"),
    ("deterministic", _set(["agents", 1, "actions", 2], "listen"),
     "agents[1].actions[2] = \"listen\" repeats agents[1].actions[0]"),
    ("deterministic", _set(["agents", 1, "name"], "R1"), "agents[1].name = \"R1\" repeats"),
    ("deterministic", _set(["agents", 0, "observations"], ["hear-left"]),
     "next has length 2, expected 1"),
    ("deterministic", _set(["agents"], []), "agents is an empty list"),
    ("deterministic", _set(["agents", 0], "R1"), "agents[0] is a string, expected an object"),
    ("deterministic", _set(["agents", 0, "nodes"], {}), "agents[0].nodes = {} is an object"),
    ("deterministic", _set(["domain"], 7), "domain = 7 is an integer, expected a string or null"),
    ("deterministic", _set(["meta"], [1]), "meta is a list, expected an object"),
    ("stochastic", _set(A0N0 + ["p_action"], [0.5, 0.3, 0.1]),
     "agents[0].nodes[0].p_action sums to 0.9, expected 1"),
    ("stochastic", _set(A0N0 + ["p_next", 1], [-0.1, 0.6, 0.5]),
     "agents[0].nodes[0].p_next[1][0] = -0.1 is not a probability"),
    ("stochastic", _set(A0N0 + ["p_next", 1], [0.5, 0.5]),
     "agents[0].nodes[0].p_next[1] has length 2, expected 3"),
    ("stochastic", _set(A0N0 + ["p_action", 1], None),
     "agents[0].nodes[0].p_action[1] = null is null, expected a probability"),
    ("stochastic", _set(A0N0 + ["mask_action"], [True, False, True]),
     "but agents[0].nodes[0].mask_action[1] is false"),
    ("stochastic", _set(A0N0 + ["mask_action"], [1, 1, 1]),
     "agents[0].nodes[0].mask_action[0] = 1 is an integer, expected true or false"),
    ("stochastic", _set(["agents", 1, "p_start"], [1.0]),
     "agents[1].p_start has length 1, expected 3"),
    ("stochastic", _set(A0N0 + ["action"], 0), "agents[0].nodes[0].action: unknown key"),
]


@pytest.mark.parametrize("kind,mutate,expected", MALFORMED_DOCS)
def test_malformed_document_names_the_field(tmp_path, kind, mutate, expected):
    doc = copy.deepcopy(base_doc(kind))
    mutate(doc)
    path = tmp_path / "ctrl.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(ValidationError) as info:
        load_controller(path)
    message = str(info.value)
    assert message.startswith(f"{path}: "), message
    assert expected in message, message


def _valid_text():
    return json.dumps(base_doc(), indent=1)


MALFORMED_TEXTS = [
    ("truncated", lambda: _valid_text()[:-40], "not valid JSON"),
    ("empty", lambda: "", ":1:1: not valid JSON: Expecting value (the file ends early"),
    ("nan", lambda: re.sub(r'"start": \d+', '"start": NaN', _valid_text(), count=1),
     "NaN is not a JSON number"),
    ("huge number", lambda: re.sub(r'"start": \d+', '"start": 1e999', _valid_text(), count=1),
     "agents[0].start = inf is not a finite number"),
    ("duplicate key", lambda: _valid_text().replace('"kind"', '"kind": "x", "kind"', 1),
     "key 'kind' appears twice"),
    ("deep nesting", lambda: "[" * 100_000 + "]" * 100_000, "nested too deeply"),
    ("deep meta", lambda: _valid_text()[:-2] + ', "meta": ' + "[" * 200 + "]" * 200 + "}",
     "meta" + "[0]" * 63 + " is nested deeper than 64 levels"),
    ("top-level list", lambda: "[1, 2]", "the document is a list, expected an object"),
    ("trailing garbage", lambda: _valid_text() + "x", "Extra data"),
    ("python literal", lambda: _valid_text().replace("null", "None", 1), "not valid JSON"),
]


@pytest.mark.parametrize("label,text,expected", MALFORMED_TEXTS,
                         ids=[m[0] for m in MALFORMED_TEXTS])
def test_malformed_text_is_a_validation_error(tmp_path, label, text, expected):
    path = tmp_path / "ctrl.json"
    path.write_text(text())
    with pytest.raises(ValidationError) as info:
        load_controller(path)
    assert expected in str(info.value) and str(path) in str(info.value), str(info.value)


def test_binary_and_missing_files(tmp_path):
    path = tmp_path / "ctrl.json"
    path.write_bytes(b"\x80\x03}q\x00(X\x06\x00\x00\x00formatq\x01")  # a pickle, say
    with pytest.raises(ValidationError, match="not UTF-8 text"):
        load_controller(path)
    with pytest.raises(ValidationError, match="cannot read the controller file"):
        load_controller(tmp_path / "absent.json")
    with pytest.raises(ValidationError, match="cannot read"):
        load_controller(tmp_path)  # a directory


# --- only ValidationError escapes, whatever the input ---------------------------------------

_JUNK = [None, True, False, -1, 0, 2, 2**70, 0.5, -0.0, 1e308, "", "x", [], [0], {}, {"a": 1},
         [[0.5, 0.5]], "stratagem.controller/1"]


def _paths(value, prefix=()):
    """Every (path) to a value inside a parsed document."""
    yield prefix
    if isinstance(value, dict):
        for k, v in value.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            yield from _paths(v, prefix + (i,))


@pytest.mark.parametrize("kind", ["deterministic", "stochastic"])
def test_random_mutations_raise_only_validation_errors(kind):
    rng = random.Random(1234)
    base = base_doc(kind)
    paths = [p for p in _paths(base) if p]
    for _ in range(400):
        doc = copy.deepcopy(base)
        for _ in range(rng.randint(1, 3)):
            path = rng.choice(paths)
            node = doc
            try:
                for key in path[:-1]:
                    node = node[key]
                if rng.random() < 0.2 and isinstance(node, (dict, list)):
                    del node[path[-1]]
                else:
                    node[path[-1]] = copy.deepcopy(rng.choice(_JUNK))
            except (KeyError, IndexError, TypeError):
                pass
        try:
            controller_from_dict(doc, where="fuzz")
        except ValidationError:
            pass


def test_random_bytes_raise_only_validation_errors(tmp_path):
    rng = random.Random(99)
    good = _valid_text().encode()
    path = tmp_path / "c.json"
    for _ in range(300):
        data = bytearray(good)
        for _ in range(rng.randint(1, 4)):
            i = rng.randrange(len(data))
            op = rng.random()
            if op < 0.4:
                data[i] = rng.randrange(256)
            elif op < 0.7:
                del data[i: i + rng.randint(1, 20)]
            else:
                data[i:i] = rng.choice([b"[", b"]", b"{", b",", b"-", b"1e9", b'"', b"\x00"])
        path.write_bytes(bytes(data))
        try:
            load_controller(path)
        except ValidationError:
            pass
