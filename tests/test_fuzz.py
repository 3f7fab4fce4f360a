"""Fuzzing the loaders (issue 6 §4): whatever the bytes, only our own errors escape.

Hypothesis feeds random and mutated ``.dpomdp`` text to ``parse_dpomdp``,
random and mutated controller documents and texts to ``controller_from_dict``
and ``load_controller``, and random values to the capture-the-flag config and
switching-weights checks, and to ``GDiceConfig.validate``. A case passes if it
loads (and then what it loaded is valid) or raises a ``StratagemError``; any
other exception, or a case running past ``HANG_SECONDS``, is a bug.

Every test runs twice: ``quick`` (a few dozen derandomised examples, part of the
default suite, a few seconds in all) and ``long`` (marked ``fuzz`` and
``slow``: ``pytest -m fuzz``; ``STRATAGEM_FUZZ_EXAMPLES`` sets its examples per
test, default 2000, random each run).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import threading
import warnings
from collections.abc import Callable
from dataclasses import dataclass, fields

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from stratagem.controller import Controller, ControllerDistribution
from stratagem.controller_io import (
    StochasticController,
    controller_from_dict,
    controller_to_dict,
    dumps,
    load_controller,
    parse_json,
)
from stratagem.controller_io.schema import PROB_ATOL
from stratagem.domains import ctf
from stratagem.domains.ctf import configfile
from stratagem.domains.dpomdp import DATA_DIR, parse_dpomdp
from stratagem.domains.tabular import TabularModel
from stratagem.errors import ConfigError, StratagemError, ValidationError
from stratagem.gdice import GDiceConfig

HANG_SECONDS = 20.0  # one example running longer than this is a hang, whatever the machine
MEMORY_HEADROOM = 4 * 2**30  # bytes of address space one example may add (more: a memory bomb)
LONG_EXAMPLES = int(os.environ.get("STRATAGEM_FUZZ_EXAMPLES", "2000"))


# --- budgets: quick in the default suite, long under -m fuzz ------------------------------


@dataclass(frozen=True)
class Budget:
    """How hard one run of a fuzz test tries."""

    examples: int  # hypothesis max_examples
    quick: bool  # derandomised, no example database (the default suite)

    def run(self, strategy: st.SearchStrategy, check: Callable) -> None:
        """Feed ``check`` examples of ``strategy`` under this budget, each under a watchdog."""

        def inner(example):
            with watchdog(HANG_SECONDS), warnings.catch_warnings():
                warnings.simplefilter("ignore")  # --no-validate skips entries with a warning
                check(example)

        # one example database entry per test (they all share this inner function)
        test_id = os.environ.get("PYTEST_CURRENT_TEST", "").split(" ")[0]
        inner._hypothesis_internal_add_digest = test_id.encode()
        run = settings(max_examples=self.examples, deadline=None, derandomize=self.quick,
                       database=None if self.quick else settings.default.database,
                       suppress_health_check=list(HealthCheck),
                       print_blob=not self.quick)(given(strategy)(inner))
        run()


def budgets(quick: int):
    """Parametrise a test over the quick budget and the long (``fuzz``) one."""
    return pytest.mark.parametrize("budget", [
        pytest.param(Budget(quick, True), id="quick"),
        pytest.param(Budget(LONG_EXAMPLES, False), id="long",
                     marks=(pytest.mark.fuzz, pytest.mark.slow)),
    ])


class Hang(Exception):
    """One example ran past the watchdog's limit."""


@contextlib.contextmanager
def watchdog(seconds: float):
    """Raise ``Hang`` in the running code if it takes longer than ``seconds``, and make an
    allocation of more than ``MEMORY_HEADROOM`` a ``MemoryError`` instead of the OOM killer's
    business (POSIX, main thread; elsewhere it only runs the code)."""
    usable = hasattr(signal, "setitimer") and threading.current_thread() is threading.main_thread()
    if not usable:  # pragma: no cover
        yield
        return

    def alarm(signum, frame):
        raise Hang(f"an example ran longer than {seconds} s: a hang")

    old = signal.signal(signal.SIGALRM, alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    with _memory_cap(MEMORY_HEADROOM):
        try:
            yield
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, old)


@contextlib.contextmanager
def _memory_cap(headroom: int):
    """Limit the address space to its current size plus ``headroom`` (Linux), then restore it."""
    try:
        import resource

        with open("/proc/self/statm") as f:
            size = int(f.read().split()[0]) * resource.getpagesize()
        old = resource.getrlimit(resource.RLIMIT_AS)
        cap = size + headroom
        if old[1] != resource.RLIM_INFINITY:
            cap = min(cap, old[1])
        resource.setrlimit(resource.RLIMIT_AS, (cap, old[1]))
    except (ImportError, OSError, ValueError):  # pragma: no cover - not Linux
        yield
        return
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_AS, old)


def only_our_errors(call: Callable, *allowed: type[BaseException]):
    """``call()``'s result, or None if it raised one of ``allowed`` (default: StratagemError)."""
    allowed = allowed or (StratagemError,)
    try:
        return call()
    except allowed as exc:
        assert str(exc).strip(), f"{type(exc).__name__} with an empty message"
        return None


# --- .dpomdp text -------------------------------------------------------------------------

SMALL = ("dectiger", "dectiger_skewed", "broadcastChannel", "mabc", "recycling", "2generals",
         "prisoners", "relay4", "example")
SOURCES = {name: (DATA_DIR / f"{name}.dpomdp").read_text() for name in SMALL}

# pieces a mutation splices in: keys, names, numbers that are bad in every way
VOCAB = ("agents:", "discount:", "values:", "states:", "start:", "start include:",
         "start exclude:", "actions:", "observations:", "T:", "O:", "R:", ":", "*", "#", '"',
         '""', "uniform", "identity", "reward", "cost", "listen", "tiger-left", "0", "1", "2",
         "7", "-1", "0.5", "1.5", "-0.5", "nan", "NaN", "inf", "-inf", "1e999", "1e-400",
         "99999999999999999999", "65536", "65537", "1_0", "0x10", "é", "\x00", "\t", "\r",
         "\ufeff", "\n", "\n\n", "T: * :", "O: * : * :", "R: * : * : * : * : 1")


@st.composite
def mutated_dpomdp(draw, names=SMALL) -> str | bytes:
    """A shipped problem with a few line, token and byte mutations."""
    text = SOURCES[draw(st.sampled_from(names))]
    lines = text.split("\n")
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(("delete", "duplicate", "swap-lines", "replace-token",
                                   "swap-tokens", "splice", "cut")))
        i = draw(st.integers(0, len(lines) - 1))
        if op == "delete" and len(lines) > 1:
            del lines[i]
        elif op == "duplicate":
            lines.insert(draw(st.integers(0, len(lines))), lines[i])
        elif op == "swap-lines":
            j = draw(st.integers(0, len(lines) - 1))
            lines[i], lines[j] = lines[j], lines[i]
        elif op in ("replace-token", "swap-tokens"):
            toks = lines[i].split(" ")
            k = draw(st.integers(0, len(toks) - 1))
            if op == "replace-token":
                toks[k] = draw(st.one_of(st.sampled_from(VOCAB), st.text(max_size=6)))
            else:
                other = lines[draw(st.integers(0, len(lines) - 1))].split(" ")
                toks[k] = other[draw(st.integers(0, len(other) - 1))]
            lines[i] = " ".join(toks)
        elif op == "splice":
            j = draw(st.integers(0, len(lines[i])))
            lines[i] = lines[i][:j] + draw(st.sampled_from(VOCAB)) + lines[i][j:]
        else:  # cut a few characters
            j = draw(st.integers(0, len(lines[i])))
            lines[i] = lines[i][:j] + lines[i][j + draw(st.integers(1, 5)):]
    text = "\n".join(lines)
    tail = draw(st.sampled_from(("keep", "truncate", "bytes")))
    if tail == "truncate":
        return text[: draw(st.integers(0, len(text)))]
    if tail == "bytes":
        raw = text.encode()
        at = draw(st.integers(0, len(raw)))
        return raw[:at] + draw(st.binary(min_size=1, max_size=16)) + raw[at:]
    return text


@st.composite
def random_dpomdp(draw) -> str:
    """Small header-plus-entries texts built from the format's own pieces (mostly invalid)."""
    n_agents = draw(st.integers(1, 3))
    count = st.one_of(st.integers(0, 4).map(str), st.sampled_from(("x y", "a a", "1 2", "-1")))
    head = [f"agents: {draw(count)}", f"discount: {draw(st.sampled_from(('1', '0.9', '2', 'x')))}",
            f"values: {draw(st.sampled_from(('reward', 'cost', 'x')))}",
            f"states: {draw(count)}", f"start: {draw(st.sampled_from(('uniform', '0', '1 0')))}",
            "actions:", *(draw(count) for _ in range(n_agents)),
            "observations:", *(draw(count) for _ in range(n_agents))]
    head = draw(st.permutations(head)) if draw(st.booleans()) else head
    field = st.one_of(st.sampled_from(("*", "0", "1", "2", "a0", "s1", "o0")),
                      st.lists(st.sampled_from(("0", "1", "*")), min_size=2, max_size=3)
                      .map(" ".join))
    entry = st.tuples(st.sampled_from(("T", "O", "R")), st.lists(field, min_size=0, max_size=5),
                      st.lists(st.sampled_from(("0", "1", "0.5", "-1", "uniform", "identity",
                                                "nan", "2")), min_size=0, max_size=5))
    body = [f"{key}: " + "".join(f"{f} : " for f in fs) + " ".join(data)
            for key, fs, data in draw(st.lists(entry, max_size=8))]
    return "\n".join(head + body)


def check_dpomdp(text: str | bytes) -> None:
    """Both readers (validating and not) either raise our errors or give a sound model."""
    for validate in (True, False):
        model = only_our_errors(lambda v=validate: parse_dpomdp(text, "fuzz.dpomdp", validate=v))
        if model is None:
            continue
        assert isinstance(model, TabularModel)
        s, ja, jo = model.n_states, math.prod(model.n_actions), math.prod(model.n_obs)
        assert model.T.shape == (s, ja, s) and model.O.shape == (ja, s, jo)
        assert model.R.shape == (s, ja) and model.b0.shape == (s,)
        if validate:  # what loads with validation is a proper model
            for arr in (model.T, model.O, model.R, model.b0):
                assert np.all(np.isfinite(arr))
            np.testing.assert_allclose(model.T.sum(-1), 1.0, atol=1e-6)
            np.testing.assert_allclose(model.O.sum(-1), 1.0, atol=1e-6)
            assert 0.0 <= model.discount <= 1.0


@budgets(quick=60)
@pytest.mark.slow  # over a second (docs/testing.md)
def test_mutated_dpomdp_files_raise_only_our_errors(budget):
    budget.run(mutated_dpomdp(), check_dpomdp)


@budgets(quick=40)
def test_random_dpomdp_text_raises_only_our_errors(budget):
    budget.run(st.one_of(random_dpomdp(), st.text(max_size=200), st.binary(max_size=200)),
               check_dpomdp)


# --- controller documents and texts ---------------------------------------------------------


@st.composite
def controllers(draw) -> Controller | StochasticController:
    """A random valid controller: 1-3 agents with their own action / observation counts."""
    k = draw(st.integers(1, 3))
    q = draw(st.integers(1, 4))
    n_act = [draw(st.integers(1, 4)) for _ in range(k)]
    n_obs = [draw(st.integers(1, 3)) for _ in range(k)]
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    names = dict(agent_names=tuple(f"R{i}" for i in range(k)),
                 action_names=tuple(tuple(f"a{j}" for j in range(n)) for n in n_act),
                 obs_names=tuple(tuple(f"o{j}" for j in range(n)) for n in n_obs))
    fused = draw(st.booleans())
    if fused:
        names.update(node_owner=rng.integers(0, 2, (k, q)), stratagem_names=("E1", "E2"))
    if draw(st.booleans()):
        action = np.stack([rng.integers(0, n, q) for n in n_act])
        nxt = rng.integers(0, q, (k, q, max(n_obs)))
        for i, n in enumerate(n_obs):
            nxt[i, :, n:] = 0
        return Controller(action, nxt, rng.integers(0, q, k), meta={"seed": seed}, **names)
    base = ControllerDistribution.uniform(k, q, max(n_act), max(n_obs),
                                          np.array([[j < n for j in range(max(n_act))]
                                                    for n in n_act]),
                                          np.array(n_obs), learn_start=True)
    dist = ControllerDistribution(rng.random(base.p_action.shape), rng.random(base.p_next.shape),
                                  rng.random(base.p_start.shape), base.mask_action,
                                  base.mask_next, base.mask_start).normalised()
    return StochasticController(dist.p_action, dist.p_next, dist.p_start, dist.mask_action,
                                dist.mask_next, dist.mask_start, **names)


JSON_LEAF = st.one_of(
    st.none(), st.booleans(), st.integers(-3, 10), st.integers(), st.floats(),
    st.sampled_from((float("nan"), float("inf"), -float("inf"), 2**80, -0.0, 1.0 + 1e-3,
                     "stratagem.controller/1", "stratagem.controller/2", "deterministic",
                     "stochastic", "")),
    st.text(max_size=8),
)
JSON_VALUE = st.recursive(
    JSON_LEAF, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                       st.dictionaries(st.text(max_size=6), inner, max_size=4)),
    max_leaves=12,
)


def _paths(doc, max_depth: int = 8) -> list[tuple]:
    """Paths to the values inside a document, down to ``max_depth`` (the document first)."""
    out, stack = [], [(doc, ())]
    while stack:
        value, path = stack.pop()
        out.append(path)
        if len(path) < max_depth and isinstance(value, dict):
            stack.extend((item, path + (key,)) for key, item in value.items())
        elif len(path) < max_depth and isinstance(value, list):
            stack.extend((item, path + (i,)) for i, item in enumerate(value))
    return sorted(out, key=lambda p: (len(p), repr(p)))


def _nested(depth: int):
    value: list = [0]
    for _ in range(depth):
        value = [value]
    return value


@st.composite
def mutated_documents(draw) -> dict:
    """A valid controller document with a few values replaced, deleted or added."""
    doc = controller_to_dict(draw(controllers()))
    for _ in range(draw(st.integers(1, 3))):
        path = draw(st.sampled_from(_paths(doc)[1:]))
        parent = doc
        for key in path[:-1]:
            parent = parent[key]
        op = draw(st.sampled_from(("set", "set", "delete", "add-key", "grow", "deep", "nudge")))
        last = path[-1]
        if op == "set":
            parent[last] = draw(JSON_VALUE)
        elif op == "delete":
            del parent[last]
        elif op == "add-key" and isinstance(parent, dict):
            parent[draw(st.text(max_size=8))] = draw(JSON_VALUE)
        elif op == "grow" and isinstance(parent, list):
            parent.insert(draw(st.integers(0, len(parent))), parent[last])  # shared: read only
        elif op == "deep":
            parent[last] = _nested(draw(st.sampled_from((63, 64, 65, 500, 3000))))
        elif op == "nudge" and isinstance(parent[last], int | float) \
                and not isinstance(parent[last], bool):
            parent[last] = parent[last] + draw(st.sampled_from((-1, 1, 1e-3, -1e-3, 0.5)))
    return doc


def check_loaded(c) -> None:
    """What loads is a usable controller: indices in range, rows are distributions."""
    if isinstance(c, StochasticController):
        for p, m in ((c.p_action, c.mask_action), (c.p_next, c.mask_next),
                     (c.p_start, c.mask_start)):
            assert np.all(np.isfinite(p)) and np.all(p >= 0)
            assert np.all(p[~m] == 0)
            np.testing.assert_allclose(p.sum(-1), 1.0, atol=10 * PROB_ATOL)
    else:
        assert isinstance(c, Controller)
        n_act = max(len(a) for a in c.action_names)
        c.check(n_actions=n_act)
    json.dumps(c.meta, allow_nan=False)


def check_document(doc) -> None:
    c = only_our_errors(lambda: controller_from_dict(doc, where="fuzz.json"), ValidationError)
    if c is not None:
        check_loaded(c)


def check_text(data: bytes) -> None:
    c = only_our_errors(lambda: controller_from_dict(parse_json(data, "fuzz.json"), "fuzz.json"),
                        ValidationError)
    if c is not None:
        check_loaded(c)


@st.composite
def mutated_texts(draw) -> bytes:
    """The JSON text of a valid controller, truncated, with bytes flipped, cut or spliced."""
    raw = bytearray(dumps(controller_to_dict(draw(controllers()))).encode())
    for _ in range(draw(st.integers(1, 4))):
        i = draw(st.integers(0, len(raw) - 1))
        op = draw(st.sampled_from(("flip", "cut", "splice", "truncate")))
        if op == "flip":
            raw[i] = draw(st.integers(0, 255))
        elif op == "cut":
            del raw[i: i + draw(st.integers(1, 30))]
        elif op == "splice":
            raw[i:i] = draw(st.sampled_from((b"[", b"]", b"{", b"}", b",", b":", b"-", b"1e999",
                                             b"NaN", b"Infinity", b'"', b"\\", b"\x00", b"\xff",
                                             b"9" * 5000, b"[" * 100000, b'"format": 1,')))
        else:
            del raw[i:]
        if not raw:
            break
    return bytes(raw)


@budgets(quick=40)
def test_random_controllers_round_trip(budget):
    def check(c):
        back = controller_from_dict(json.loads(dumps(controller_to_dict(c))), "round-trip")
        assert type(back) is type(c)
        tables = (("action", "next", "start") if isinstance(c, Controller)
                  else ("p_action", "p_next", "p_start", "mask_action", "mask_next"))
        for name in tables:
            np.testing.assert_array_equal(getattr(back, name), getattr(c, name), err_msg=name)
        assert back.agent_names == c.agent_names and back.action_names == c.action_names

    budget.run(controllers(), check)


@budgets(quick=60)
def test_mutated_controller_documents_raise_only_validation_errors(budget):
    budget.run(mutated_documents(), check_document)


@budgets(quick=30)
def test_random_json_values_raise_only_validation_errors(budget):
    top = st.one_of(JSON_VALUE, st.dictionaries(
        st.sampled_from(("format", "kind", "agents", "domain", "meta", "stratagems", "x")),
        JSON_VALUE, max_size=6))
    budget.run(top, check_document)


@budgets(quick=60)
def test_mutated_controller_texts_raise_only_validation_errors(budget):
    budget.run(st.one_of(mutated_texts(), st.binary(max_size=100)), check_text)


def test_load_controller_on_mutated_files_raises_only_validation_errors(tmp_path):
    """The file route (stat, size limit, read, decode) on a fixed set of mutations."""
    path = tmp_path / "c.json"
    rng = np.random.default_rng(5)
    good = dumps(controller_to_dict(Controller(np.zeros((2, 2), dtype=np.int64),
                                               np.zeros((2, 2, 2), dtype=np.int64),
                                               np.zeros(2, dtype=np.int64)))).encode()
    for i in range(40):
        data = bytearray(good)
        cut = int(rng.integers(0, len(data)))
        data = data[:cut] if i % 2 else data[:cut] + bytes(rng.integers(0, 256, 8).tolist())
        path.write_bytes(bytes(data))
        only_our_errors(lambda: load_controller(path), ValidationError)
    path.write_bytes(good)
    assert isinstance(load_controller(path), Controller)


# --- capture-the-flag config and switching weights ----------------------------------------


def numbers(wild: bool) -> st.SearchStrategy:
    """Numbers in range or not; ``wild`` adds NaN, infinities and huge values."""
    finite = st.one_of(st.floats(-1e3, 1e3, allow_subnormal=False), st.integers(-5, 20),
                       st.sampled_from((0, 0.0, -0.0, 1e-12, -1e-12)))
    if not wild:
        return finite
    return st.one_of(finite, st.floats(), st.sampled_from((1e9, 10**9, 2**63, 5e-324)))


def _ctf_changes(wild: bool):
    """One to three CTFConfig fields set to numbers of their own kind (or a vantage point list)."""
    cfg = ctf.CTFConfig()
    scalar = [f.name for f in fields(cfg) if type(getattr(cfg, f.name)) in (int, float)]
    points = [f.name for f in fields(cfg) if f.name.endswith("_x")
              and isinstance(getattr(cfg, f.name), tuple)]
    ints = st.integers(-3, 12) if not wild else st.one_of(st.integers(-3, 12), st.integers())

    def value(name):
        if name in points:
            return st.lists(numbers(wild), min_size=0, max_size=6).map(tuple)
        return numbers(wild) if isinstance(getattr(cfg, name), float) else ints

    names = st.sampled_from(scalar + points)
    return st.dictionaries(names, st.none(), min_size=1, max_size=3).flatmap(
        lambda d: st.fixed_dictionaries({n: value(n) for n in d}))


@budgets(quick=60)
def test_ctf_config_values_raise_only_config_errors(budget):
    def check(changes):
        cfg = only_our_errors(lambda: ctf.CTFConfig(**changes), ConfigError)
        if cfg is None:
            return
        pts = cfg.points()  # what validates is a field the geometry can use
        assert np.all(np.isfinite(pts))
        assert np.all((pts[:, 0] >= 0) & (pts[:, 0] <= cfg.width))
        assert np.all(np.abs(pts[:, 1]) <= cfg.half_depth)
        for name in ("speed", "tag_range", "capture_range", "width", "half_depth"):
            assert math.isfinite(getattr(cfg, name)) and getattr(cfg, name) > 0, name

    budget.run(_ctf_changes(wild=not budget.quick), check)


@st.composite
def switching_weights(draw):
    """(array, opponents, tactics): rows near or far from distributions, shapes right or not."""
    k, s = draw(st.integers(1, 3)), draw(st.integers(1, 4))
    shape = draw(st.sampled_from(((k, s, s), (k, s, s), (k, s), (k, s, s + 1), (k + 1, s, s))))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    u = rng.dirichlet(np.ones(shape[-1]), size=shape[:-1]) if len(shape) > 1 else rng.random(shape)
    how = draw(st.sampled_from(("valid", "scale", "entry", "nan")))
    if how == "scale":
        u = u * draw(st.floats(0, 3))
    elif how == "entry":
        idx = tuple(draw(st.integers(0, n - 1)) for n in u.shape)
        u[idx] = draw(numbers(wild=True))
    elif how == "nan":
        u[(0,) * u.ndim] = draw(st.sampled_from((np.nan, np.inf, -np.inf)))
    return u, k, s


@budgets(quick=60)
def test_switching_weights_raise_only_validation_errors(budget):
    def check(case):
        u, k, s = case
        out = only_our_errors(lambda: ctf.validate_switching(u, k, s), ValidationError)
        if out is not None:
            assert out.shape == (k, s, s) and np.all(out >= 0)
            np.testing.assert_allclose(out.sum(-1), 1.0, atol=1e-12)

    budget.run(switching_weights(), check)


# --- G-DICE settings ------------------------------------------------------------------------

GDICE_VALUES = st.one_of(st.integers(-2, 60), st.floats(allow_nan=True, allow_infinity=True),
                         st.booleans(), st.none(), st.text(max_size=3),
                         st.sampled_from((2**70, 1.0, 0.5, 1e-300)))


@budgets(quick=60)
def test_gdice_config_values_raise_only_config_errors(budget):
    names = [f.name for f in fields(GDiceConfig)]

    def check(changes):
        cfg = only_our_errors(lambda: GDiceConfig(**changes).validate(), ConfigError)
        if cfg is None:
            return
        for name in ("n_nodes", "iterations", "n_samples", "n_elites", "n_episodes",
                     "final_episodes", "seed"):
            value = getattr(cfg, name)
            assert isinstance(value, int | np.integer) and not isinstance(value, bool), name
        assert 1 <= cfg.n_elites <= cfg.n_samples and 0 <= cfg.seed
        assert 0 < cfg.alpha <= 1 and 0 <= cfg.entropy_floor < 1
        assert isinstance(cfg.crn, bool) and isinstance(cfg.learn_start, bool)

    budget.run(st.dictionaries(st.sampled_from(names), GDICE_VALUES, max_size=4), check)


# --- checkpoints ----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def checkpoint_files(tmp_path_factory) -> dict[str, bytes]:
    """The two files of a real checkpoint after three G-DICE iterations."""
    from stratagem import gdice
    from stratagem.checkpoint import save_state

    d = tmp_path_factory.mktemp("ckpt")
    config = GDiceConfig(n_nodes=2, n_samples=6, n_elites=2)
    state = gdice.init(config, 2, 3, 2)
    for i in range(3):
        state, _ = gdice.tell(state, config, gdice.ask(state, config), np.arange(6.0) * (i + 1))
    save_state(d, state, {"note": "fuzz"})
    return {name: (d / name).read_bytes() for name in ("state.npz", "state.json")}


@st.composite
def mutated_checkpoints(draw, files):
    """A checkpoint directory's two files with one of them torn, flipped or spliced."""
    out = dict(files)
    name = draw(st.sampled_from(sorted(files)))
    raw = bytearray(out[name])
    op = draw(st.sampled_from(("truncate", "flip", "splice", "empty", "drop")))
    i = draw(st.integers(0, len(raw) - 1))
    if op == "truncate":
        del raw[i:]
    elif op == "flip":
        raw[i] ^= draw(st.integers(1, 255))
    elif op == "splice":
        raw[i:i] = draw(st.binary(min_size=1, max_size=8))
    elif op == "empty":
        raw = bytearray()
    out[name] = None if op == "drop" else bytes(raw)
    return out


def test_mutated_checkpoints_raise_only_our_errors(checkpoint_files, tmp_path):
    """A torn or corrupt checkpoint is a clear error, never a traceback (fixed budget: file I/O)."""
    from stratagem.checkpoint import load_state

    def check(files):
        for name, data in files.items():
            path = tmp_path / name
            path.unlink(missing_ok=True)
            if data is not None:
                path.write_bytes(data)
        state = only_our_errors(lambda: load_state(tmp_path))
        if state is not None:  # what loads is a usable optimiser state
            dist = state[0].dist
            for p in (dist.p_action, dist.p_next, dist.p_start):
                np.testing.assert_allclose(p.sum(-1), 1.0, atol=1e-6)

    Budget(80, True).run(mutated_checkpoints(checkpoint_files), check)


# --- domain config files (TOML) and switching-weight files -----------------------------------

CONFIG_TEXTS = {p.name: p.read_text() for p in sorted(configfile.CONFIG_DIR.glob("*.toml"))}


@st.composite
def mutated_toml(draw, wild: bool) -> str:
    """A shipped config file with lines deleted or duplicated and values replaced (``wild``:
    also huge ones)."""
    lines = CONFIG_TEXTS[draw(st.sampled_from(sorted(CONFIG_TEXTS)))].split("\n")
    values = st.sampled_from(("0", "-1", "inf", "nan", "true", '"x"', "[]", "[1, 2]", "[[1]]",
                              "{}", '{a = 1}', "0.5", "3", "-0.0", '"E9"', '["DL"]',
                              '[["always", "nowhere"]]', "2.5")
                             + (("1e9", "1000000000", "9223372036854775807") if wild else ()))
    for _ in range(draw(st.integers(1, 3))):
        i = draw(st.integers(0, len(lines) - 1))
        op = draw(st.sampled_from(("value", "value", "delete", "duplicate")))
        if op == "value" and "=" in lines[i]:
            lines[i] = lines[i].split("=")[0] + "= " + draw(values)
        elif op == "delete":
            del lines[i]
        elif op == "duplicate":
            lines.insert(i, lines[i])
    return "\n".join(lines)


def _ctf_toml_line(name: str, default, wild: bool) -> st.SearchStrategy[str]:
    """``name = value`` with a value of the field's TOML type; ``wild`` adds huge / tiny ones."""
    if isinstance(default, bool):
        return st.booleans().map(lambda v: f"{name} = {str(v).lower()}")
    if isinstance(default, int):
        ints = st.one_of(st.integers(-3, 40), st.sampled_from((10**9, 2**63 - 1))) if wild \
            else st.integers(-3, 40)
        return ints.map(lambda v: f"{name} = {v}")
    if isinstance(default, float):
        return st.floats(-1e3, 1e3, allow_subnormal=wild).map(lambda v: f"{name} = {v!r}")
    return st.just(f"{name} = {json.dumps([list(x) if isinstance(x, tuple) else x for x in default])}")


def check_config(text: str) -> None:
    spec = only_our_errors(lambda: configfile.parse_domain_config(
        configfile.parse_toml(text, "fuzz.toml"), "fuzz.toml", text))
    if spec is not None:  # what validates builds a domain
        only_our_errors(lambda: spec.opponent(spec.opponent_names()[0]))


@budgets(quick=40)
def test_mutated_config_files_raise_only_config_errors(budget):
    budget.run(mutated_toml(wild=not budget.quick), check_config)


@budgets(quick=40)
def test_ctf_config_tables_of_toml_types_raise_only_config_errors(budget):
    defaults = {f.name: f.default for f in fields(ctf.CTFConfig)}
    lines = st.lists(st.sampled_from(sorted(defaults)), min_size=1, max_size=3, unique=True)\
        .flatmap(lambda names: st.tuples(*(_ctf_toml_line(n, defaults[n], not budget.quick)
                                           for n in names)))
    budget.run(lines.map(lambda ls: "[ctf]\n" + "\n".join(ls)), check_config)
