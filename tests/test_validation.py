"""Every row of docs/validation.md is a test: the bad input gets the error and the message shown.

The table is read from the doc, so the two cannot drift: each row names a case
(its ``id``), the error type or exit code expected, and a phrase the message
must contain. A row whose input is a ``stratagem ...`` command line runs that
command (in-process, ``{tmp}`` and friends filled in from ``FILES``) with G-DICE
training replaced by a trap, so a pass also shows the error came before any
work started. Every other row runs the function of the same id in ``CASES``.
Every case must have a row and every row a case.
"""

from __future__ import annotations

import io
import json
import math
import os
import re
import shlex
from pathlib import Path

import numpy as np
import pytest

from stratagem import cli, errors, gdice
from stratagem.checkpoint import load_state, save_state
from stratagem.controller_io import controller_to_dict, dumps, load_controller
from stratagem.domains import dpomdp
from stratagem.domains.dpomdp import DATA_DIR, load_dpomdp, parse_dpomdp

DOC = Path(__file__).resolve().parents[1] / "docs" / "validation.md"
DECTIGER = (DATA_DIR / "dectiger.dpomdp").read_text()
HEADER = ("agents: 2\ndiscount: 1\nvalues: reward\nstates: s0 s1\nstart: uniform\n"
          "actions:\nlisten open\nlisten open\nobservations:\nhl hr\nhl hr\n")
VALID_BODY = "T: * : * : uniform\nO: * : * : uniform\nR: * : * : * : * : -1\n"


# --- the table --------------------------------------------------------------------------


def doc_rows() -> list[dict[str, str]]:
    """The rows of every table in docs/validation.md that has an ``id`` column."""
    rows, columns = [], None
    for line in DOC.read_text().splitlines():
        if not line.startswith("|"):
            columns = None
            continue
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if columns is None:
            columns = [c.lower() for c in cells] if "id" in [c.lower() for c in cells] else []
        elif columns and not set(line) <= set("|-: "):
            rows.append(dict(zip(columns, cells, strict=True)))
    return [r for r in rows if r.get("id")]


def _code(cell: str) -> str:
    """The text of the first `...` span of a cell (backslash-escaped pipes restored)."""
    m = re.search(r"`(.+?)`(?!`)", cell)
    assert m, f"no `code` in {cell!r}"
    return m.group(1).replace("\\|", "|")


ROWS = doc_rows()
ELSEWHERE = re.compile(r"tests/(test_\w+)\.py::(test_\w+)\Z")  # a row whose test needs processes


def row_phrase(row_id: str) -> str:
    """The *message contains* text of row ``row_id`` (for the tests named by such rows);
    "" for a row whose message is nothing at all."""
    cell = next(r["message contains"] for r in ROWS if r["id"] == row_id)
    return _code(cell) if "`" in cell else ""


# --- files the command-line rows use ------------------------------------------------------

FILES = {
    "rows.dpomdp": HEADER + VALID_BODY + "T: listen listen : s0 :\n0.5 0.4\n",
    "nan-reward.dpomdp": HEADER + VALID_BODY + "R: * : s1 : * : * : nan\n",
    "inf-reward.dpomdp": HEADER + VALID_BODY + "R: * : s1 : * : * : 1e999\n",
    "neg-range.toml": "[ctf]\ntag_range = -1.0\n",
    "outside.toml": "[ctf]\nback_x = [1.0, 5.0, 11.0]\n",
    "bad-rows.toml": "[switching]\nweights = [[[0.5, 0.4, 0.0, 0.0], [0, 1, 0, 0], "
                     "[0, 0, 1, 0], [0, 0, 0, 1]]"
                     + ", [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]" * 2 + "]\n",
    "bad-tactic.toml": '[team_tactics]\nE9 = ["DL", "ZZ"]\n',
    # user simulator code (--domain FILE.py:FACTORY)
    "sim/guess.py": "from stratagem.domains.python import python_domain\n"
                    "class Env:\n    def reset(self, seed): pass\n"
                    "    def step(self, actions): return {}, 0.0, True, 1\n"
                    "def make(horizon=4, agents=('a', 'b'), bias=0.5):\n"
                    "    return python_domain('guess', Env, agents, (('t', 'h'),) * len(agents),\n"
                    "                         (('st', 'sh'),) * len(agents), horizon=horizon)\n",
    "sim/twins.py": "from stratagem.domains.python import python_domain\n"
                    "def make():\n    return python_domain('guess', dict, ('a', 'a'),\n"
                    "                         (('t',),) * 2, (('st',),) * 2, horizon=4)\n",
    "sim/syntax_error.py": "x = 1\ndef make(:\n    pass\n",
    "sim/latin1.py": b"x = 1\n# caf\xe9\ndef make(): pass\n",
    "sim/raises.py": "import os\n\nraise RuntimeError('no licence server')\n",
    "sim/exits_import.py": "import sys\nsys.exit(0)\n",
    "sim/exits_factory.py": "import sys\ndef make():\n    sys.exit(0)\n",
    "sim.py": "from stratagem.domains.python import python_domain\n\n"
              "class Still:\n"
              "    def reset(self, seed):\n        pass\n\n"
              "    def step(self, actions):\n        return {'a': 0}, 1.0, True, 1\n\n"
              "def make():\n"
              "    return python_domain('still', Still, ('a',), (('stay',),), (('here',),), "
              "horizon=3)\n",
    "huge-reward.dpomdp": HEADER + VALID_BODY + "R: * : s1 : * : * : 1e307\n",
    "binary-config/config.toml": b"\x80\x03}q\x00(X\x06\x00\x00\x00" + bytes(range(256)),
    "binary-config/state.npz": b"a checkpoint that is never read",
    "edited-discount/config.toml": '[run]\ncommand = "solve"\n\n[solve]\nbackend = "local"\n'
                                   '\n[problem]\nfile = "dectiger"\ndiscount = 5.0\n',
    "edited-discount/state.npz": b"a checkpoint that is never read",
    "edited-backend/config.toml": '[run]\ncommand = "solve"\n\n[solve]\nbackend = "gpu"\n'
                                  '\n[problem]\nfile = "dectiger"\ndiscount = 1.0\n',
    "edited-backend/state.npz": b"a checkpoint that is never read",
}


def _fill(tmp: Path) -> dict[str, str]:
    for name, text in {**FILES, **_cli_files()}.items():
        (tmp / name).parent.mkdir(parents=True, exist_ok=True)
        if isinstance(text, bytes):
            (tmp / name).write_bytes(text)
        else:
            (tmp / name).write_text(text)
    readonly = tmp / "readonly"
    readonly.mkdir()
    readonly.chmod(0o500)
    if os.access(readonly, os.W_OK):  # root writes anywhere: use a directory it cannot
        readonly = Path("/proc/self")
    return {"tmp": str(tmp), "readonly": str(readonly), "notutf8": os.fsdecode(b"\xff")}


def _metrics(value: str) -> str:
    """A metrics.jsonl whose second row's elite_mean is ``value`` (JSON text)."""
    rows = [json.dumps({"iteration": i, "elite_mean": -40.0 + i}) for i in (1, 2, 3)]
    rows[1] = rows[1].replace("-38.0", value)
    return "\n".join(rows) + "\n"


def _cli_files() -> dict[str, str]:
    """Controller and run files of the command-line rows (made from the helpers below)."""
    tiger = _controller_doc()
    names = load_dpomdp(DATA_DIR / "dectiger.dpomdp")
    for k, agent in enumerate(tiger["agents"]):
        agent.update(actions=list(names.action_names[k]), observations=list(names.obs_names[k]))
    other = json.loads(json.dumps(tiger))
    other["domain"] = "recycling"
    huge = json.loads(json.dumps(tiger))
    huge["meta"] = {"horizon": 10**9}
    return {"huge-horizon.json": dumps(huge), "other-problem.json": dumps(other),
            "metrics-word/metrics.jsonl": _metrics('"high"'),
            "metrics-huge/metrics.jsonl": _metrics("1e308"),
            "metrics-nan/metrics.jsonl": _metrics("NaN")}


# --- the cases of rows that are not command lines -----------------------------------------


def _dectiger(extra: str) -> str:
    return DECTIGER.rstrip("\n") + "\n" + extra + "\n"


def _controller_doc(**changes) -> dict:
    from stratagem.controller import Controller

    c = Controller(np.array([[0, 1, 2], [0, 0, 1]]), np.array([[[1, 2], [0, 0], [2, 1]]] * 2),
                   np.array([0, 0]), agent_names=("R1", "R2"),
                   action_names=(("listen", "open-left", "open-right"),) * 2,
                   obs_names=(("hear-left", "hear-right"),) * 2)
    return controller_to_dict(c)


def _stochastic_doc() -> dict:
    from stratagem.controller import ControllerDistribution

    return controller_to_dict(ControllerDistribution.uniform(2, 2, 3, 2, learn_start=True))


def _load_text(tmp: Path, text: str | bytes):
    path = tmp / "c.json"
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    return load_controller(path)


def _load_doc(tmp: Path, edit) -> object:
    doc = _controller_doc()
    edit(doc)
    return _load_text(tmp, json.dumps(doc))


def _node(doc, agent=0, node=0):
    return doc["agents"][agent]["nodes"][node]


def _checkpoint(tmp: Path, edit=None):
    config = gdice.GDiceConfig(n_nodes=2, n_samples=6, n_elites=2)
    state = gdice.init(config, 2, 3, 2)
    state, _ = gdice.tell(state, config, gdice.ask(state, config), np.arange(6.0))
    save_state(tmp, state)
    if edit is not None:
        arrays = dict(np.load(tmp / "state.npz"))
        meta = json.loads(str(arrays["meta"]))
        edit(arrays, meta)
        arrays["meta"] = np.array(json.dumps(meta))
        np.savez(tmp / "state.npz", **arrays)
    return load_state(tmp)


def _corrupt_header(data: bytes, after: bytes = b"") -> bytes:
    """``data`` with the first .npy array header after ``after`` made unparsable."""
    raw = bytearray(data)
    raw[raw.index(b"{'descr'", raw.index(after))] = ord("z")
    return bytes(raw)


def _checkpoint_header(tmp: Path):
    """A checkpoint whose p_next has a corrupt header; the table is larger than zipfile reads
    ahead, so numpy parses the header before zipfile checks the CRC."""
    save_state(tmp, gdice.init(gdice.GDiceConfig(n_nodes=5), 3, 29, 64))
    path = tmp / "state.npz"
    path.write_bytes(_corrupt_header(path.read_bytes(), b"p_next.npy"))
    return load_state(tmp)


def _set(arrays, name, value):
    arrays[name] = value


def _gdice(**changes):
    return gdice.GDiceConfig(**changes).validate()


def _tell_once(values, **changes):
    """One ``tell`` of two sampled controllers scored ``values`` (1 agent, 2 actions, 2 obs)."""
    config = gdice.GDiceConfig(n_samples=2, n_elites=1, **changes)
    state = gdice.init(config, 1, 2, 2)
    return gdice.tell(state, config, gdice.ask(state, config), np.array(values))


def _read_own_scorer():
    from conftest import load_problem
    from stratagem.training import train

    domain = load_problem("dectiger").to_domain(horizon=5)
    return train(domain, gdice.GDiceConfig(n_nodes=2, iterations=1, n_samples=2, n_elites=1,
                                           update="read"),
                 scorer=lambda batch, iteration: np.zeros(len(batch)), polish=None)


def _ctf():
    from stratagem.domains import ctf

    return ctf


def _configfile():
    from stratagem.domains.ctf import configfile

    return configfile


def _toml(text: str):
    cf = _configfile()
    return cf.parse_domain_config(cf.parse_toml(text, "game.toml"), "game.toml", text)


def _weights_json(tmp: Path, doc) -> object:
    path = tmp / "u.json"
    path.write_text(json.dumps(doc))
    return _configfile().load_weights(path, 3, ("E1", "E2", "E3", "E4"))


def _npz(**arrays) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def _npy(array) -> bytes:
    buf = io.BytesIO()
    np.save(buf, array)
    return buf.getvalue()


def _weights_bytes(tmp: Path, name: str, data: bytes) -> object:
    path = tmp / name
    path.write_bytes(data)
    return _configfile().load_weights(path, 3, ("E1", "E2", "E3", "E4"))


def _resume_other_run(tmp: Path):
    """``train(resume=True)`` on a checkpoint of 2-node controllers for a 3-node run."""
    from conftest import load_problem
    from stratagem.training import train

    _checkpoint(tmp)
    domain = load_problem("dectiger").to_domain(10)
    return train(domain, gdice.GDiceConfig(n_nodes=3, iterations=2, n_samples=6, n_elites=2),
                 run_dir=tmp, resume=True)


U_OK = np.full((3, 4, 4), 0.25)

def _load_meta(tmp: Path, **meta):
    return _load_doc(tmp, lambda d: d.update(meta=meta))


def _matches(tmp: Path, edit):
    from stratagem.controller_io import check_matches

    c = _load_doc(tmp, edit)
    return check_matches(c, load_dpomdp(DATA_DIR / "dectiger.dpomdp"), str(tmp / "c.json"))


def _dectiger_controller():
    from stratagem.controller import Controller

    return Controller(np.zeros((2, 1), dtype=np.int64), np.zeros((2, 1, 2), dtype=np.int64),
                      np.zeros(2, dtype=np.int64))


def _huge_steps():
    from stratagem.engine import simulate

    os.environ["STRATAGEM_MAX_HORIZON"] = "2000000000"
    try:
        domain = load_dpomdp(DATA_DIR / "dectiger.dpomdp").to_domain(10**9)
        simulate(domain, _dectiger_controller(), 1000)
    finally:
        del os.environ["STRATAGEM_MAX_HORIZON"]


def _prior():
    from stratagem.adversary import SwitchingPrior

    return SwitchingPrior(2, 4)


def _fuse_many():
    from stratagem.fusion import fuse

    d = load_dpomdp(DATA_DIR / "dectiger.dpomdp").to_domain(10)
    fuse([_dectiger_controller()], [d] * 10_001, gdice.GDiceConfig(n_nodes=1))


def _trace_episode(episode: int):
    from stratagem.engine import trace

    trace(load_dpomdp(DATA_DIR / "dectiger.dpomdp").to_domain(10), _dectiger_controller(),
          episode=episode)


def _env_limit(name: str, value: str):
    from stratagem import limits

    os.environ[name] = value
    try:
        limits.limit(name.removeprefix("STRATAGEM_"))
    finally:
        del os.environ[name]


def _hang_in_reset():
    import time

    from stratagem.controller import ControllerDistribution
    from stratagem.domains.python import python_domain
    from stratagem.engine import simulate

    class HangsInReset:
        def reset(self, seed):
            time.sleep(30)

        def step(self, actions):  # pragma: no cover - never reached
            return {"a": 0}, 1.0, True, 1

    domain = python_domain("hangs", HangsInReset, ("a",), (("stay", "go"),), (("x", "y"),),
                           horizon=3, time_limit=0.5)
    dist = ControllerDistribution.uniform(domain.n_agents, 2, domain.n_actions, domain.n_obs,
                                          domain.action_mask(), domain.obs_counts())
    simulate(domain, dist.sample(1, np.random.default_rng(0)), 1, seed=0)


def _workers_env(value: str):
    from stratagem.domains.python_pool import default_workers

    before = os.environ.get("STRATAGEM_WORKERS")
    os.environ["STRATAGEM_WORKERS"] = value
    try:
        default_workers()
    finally:
        os.environ.pop("STRATAGEM_WORKERS")
        if before is not None:
            os.environ["STRATAGEM_WORKERS"] = before


def _second_writer(tmp: Path):
    import subprocess
    import sys

    from stratagem.runs import rundir

    src = str(Path(__file__).resolve().parents[1] / "src")
    env = {**os.environ, "PYTHONPATH": src + os.pathsep + os.environ.get("PYTHONPATH", "")}
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys; from stratagem.runs import rundir; "
         "r = rundir.RunDir(rundir.Path(sys.argv[1]), 'solve').ensure(); print('ok', flush=True);"
         " sys.stdin.readline()", str(tmp / "run")],
        env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "ok"
        rundir.RunDir(tmp / "run", "solve").ensure()
    finally:
        holder.communicate("\n", timeout=60)


def _write_through_link(tmp: Path):
    from stratagem.atomic import atomic_write_text

    (tmp / "target").write_text("keep")
    (tmp / "out.gif").symlink_to(tmp / "target")
    atomic_write_text(tmp / "out.gif", "x")


CASES = {
    # .dpomdp files
    "dpomdp-not-a-number": lambda tmp: parse_dpomdp(_dectiger("T: * : * : * : banana"),
                                                    "dectiger.dpomdp"),
    "dpomdp-nan-reward": lambda tmp: parse_dpomdp(_dectiger("R: * : * : * : * : nan"),
                                                  "dectiger.dpomdp"),
    "dpomdp-inf-reward": lambda tmp: parse_dpomdp(_dectiger("R: * : * : * : * : 1e999"),
                                                  "dectiger.dpomdp"),
    "dpomdp-negative-probability": lambda tmp: parse_dpomdp(_dectiger("O: * : * : * : -0.5"),
                                                            "dectiger.dpomdp"),
    "dpomdp-row-sum": lambda tmp: parse_dpomdp(HEADER + VALID_BODY
                                               + "T: listen listen : s0 :\n0.5 0.4\n", "m.dpomdp"),
    "dpomdp-start-sum": lambda tmp: parse_dpomdp(
        HEADER.replace("start: uniform", "start: 0.5 0.4") + VALID_BODY, "m.dpomdp"),
    "dpomdp-discount-range": lambda tmp: parse_dpomdp(
        HEADER.replace("discount: 1", "discount: 1.5") + VALID_BODY, "m.dpomdp"),
    "dpomdp-unknown-state": lambda tmp: parse_dpomdp(_dectiger("T: * : tiger-middle : * : 0.5"),
                                                     "dectiger.dpomdp"),
    "dpomdp-unknown-action": lambda tmp: parse_dpomdp(_dectiger("O: listen jump : * : * : 0.5"),
                                                      "dectiger.dpomdp"),
    "dpomdp-index-range": lambda tmp: parse_dpomdp(_dectiger("R: * : 2 : * : * : 1"),
                                                   "dectiger.dpomdp"),
    "dpomdp-vector-length": lambda tmp: parse_dpomdp(_dectiger("T: * : tiger-left :\n0.5 0.25 0.25"),
                                                     "dectiger.dpomdp"),
    "dpomdp-missing-header": lambda tmp: parse_dpomdp(
        HEADER.replace("discount: 1\n", "") + VALID_BODY, "m.dpomdp"),
    "dpomdp-repeated-header": lambda tmp: parse_dpomdp(
        HEADER.replace("values: reward", "states: 3") + VALID_BODY, "m.dpomdp"),
    "dpomdp-zero-states": lambda tmp: parse_dpomdp(
        HEADER.replace("states: s0 s1", "states: 0").replace("start: uniform", "start: 0")
        + VALID_BODY, "m.dpomdp"),
    "dpomdp-empty": lambda tmp: parse_dpomdp("# nothing here\n", "m.dpomdp"),
    "dpomdp-binary": lambda tmp: parse_dpomdp(b"agents: 2\n\x00\x01garbage", "m.dpomdp"),
    "dpomdp-too-large": lambda tmp: parse_dpomdp(
        "agents: 2\ndiscount: 1\nvalues: reward\nstates: 60000\nstart: 0\n"
        "actions:\n1000\n1000\nobservations:\n1\n1\n", "m.dpomdp"),
    "dpomdp-missing-file": lambda tmp: load_dpomdp(tmp / "missing.dpomdp"),
    "dpomdp-reward-overflow": lambda tmp: parse_dpomdp(_dectiger("R: * : * : * : * : 1e307"),
                                                       "dectiger.dpomdp"),
    # controller files
    "controller-truncated": lambda tmp: _load_text(tmp, dumps(_controller_doc())[:200]),
    "controller-binary": lambda tmp: _load_text(tmp, b"\x80\x03}q\x00(X\x06\x00\x00"),
    "controller-nan": lambda tmp: _load_text(
        tmp, dumps(_controller_doc()).replace('"start": 0', '"start": NaN', 1)),
    "controller-duplicate-key": lambda tmp: _load_text(
        tmp, dumps(_controller_doc()).replace('"start": 0', '"start": 0, "start": 1', 1)),
    "controller-deep": lambda tmp: _load_doc(tmp, lambda d: d.update(meta={"x": json.loads(
        "[" * 100 + "]" * 100)})),
    "controller-missing-key": lambda tmp: _load_doc(tmp, lambda d: d.pop("format")),
    "controller-version": lambda tmp: _load_doc(
        tmp, lambda d: d.update(format="stratagem.controller/2")),
    "controller-kind": lambda tmp: _load_doc(tmp, lambda d: d.update(kind="probabilistic")),
    "controller-node-index": lambda tmp: _load_doc(
        tmp, lambda d: _node(d, 1, 1)["next"].__setitem__(0, 9)),
    "controller-action-index": lambda tmp: _load_doc(tmp, lambda d: _node(d).update(action=3)),
    "controller-negative-start": lambda tmp: _load_doc(
        tmp, lambda d: d["agents"][0].update(start=-1)),
    "controller-wrong-type": lambda tmp: _load_doc(tmp, lambda d: _node(d).update(action=True)),
    "controller-unknown-key": lambda tmp: _load_doc(tmp, lambda d: _node(d).update(nxt=[0, 0])),
    "controller-node-counts": lambda tmp: _load_doc(tmp, lambda d: d["agents"][1]["nodes"].pop()),
    "controller-probability-sum": lambda tmp: _load_text(tmp, json.dumps(
        _edit(_stochastic_doc(), lambda d: _node(d).update(p_action=[0.5, 0.3, 0.1])))),
    "controller-probability-range": lambda tmp: _load_text(tmp, json.dumps(
        _edit(_stochastic_doc(), lambda d: _node(d).update(p_action=[1.5, -0.5, 0.0])))),
    "controller-masked-mass": lambda tmp: _load_text(tmp, json.dumps(
        _edit(_stochastic_doc(), lambda d: _node(d).update(mask_action=[True, False, True])))),
    "controller-missing-file": lambda tmp: load_controller(tmp / "none.json"),
    "controller-meta-discount-range": lambda tmp: _load_meta(tmp, discount=1.5),
    "controller-meta-discount-negative": lambda tmp: _load_meta(tmp, discount=-0.3),
    "controller-meta-discount-string": lambda tmp: _load_meta(tmp, discount="0.9"),
    "controller-meta-horizon-negative": lambda tmp: _load_meta(tmp, horizon=-5),
    "controller-meta-horizon-zero": lambda tmp: _load_meta(tmp, horizon=0),
    "controller-meta-horizon-string": lambda tmp: _load_meta(tmp, horizon="100"),
    "controller-meta-horizon-huge": lambda tmp: _load_meta(tmp, horizon=10**9),
    "controller-other-problem": lambda tmp: _matches(tmp, lambda d: d.update(domain="recycling")),
    "controller-other-names": lambda tmp: _matches(tmp, lambda d: [
        a.update(actions=["a0", "a1", "a2"]) for a in d["agents"]]),
    # sizes, run directories, output files
    "limit-horizon": lambda tmp: dpomdp.load_dpomdp(DATA_DIR / "dectiger.dpomdp").to_domain(10**9),
    "limit-steps": lambda tmp: _huge_steps(),
    "limit-weights-samples": lambda tmp: _prior().draw_many(100_000, np.random.default_rng(0)),
    "limit-unseen": lambda tmp: _prior().draw_many(10_000_000, np.random.default_rng(0)),
    "limit-matrix": lambda tmp: __import__("stratagem.evaluation").evaluation.check_matrix_size(
        1000, 5000, 1000),
    "limit-fusion-opponents": lambda tmp: _fuse_many(),
    "limit-episode-index": lambda tmp: _trace_episode(10**20),
    "limit-env-not-a-number": lambda tmp: _env_limit("STRATAGEM_MAX_HORIZON", "lots"),
    "limit-workers-env": lambda tmp: _workers_env("10000"),
    "simulator-hang-in-reset": lambda tmp: _hang_in_reset(),
    "run-locked": lambda tmp: _second_writer(tmp),
    "output-symlink": lambda tmp: _write_through_link(tmp),
    "output-not-utf8": lambda tmp: __import__("stratagem.atomic").atomic.atomic_write_text(
        Path(os.fsdecode(bytes(tmp) + b"/no-such-\xff/out.png")), "x"),
    # checkpoints
    "checkpoint-missing": lambda tmp: load_state(tmp),
    "checkpoint-torn": lambda tmp: (_checkpoint(tmp), (tmp / "state.npz").write_bytes(
        (tmp / "state.npz").read_bytes()[:300]), load_state(tmp)),
    "checkpoint-array-header": _checkpoint_header,
    "checkpoint-format": lambda tmp: _checkpoint(tmp, lambda a, m: m.update(format="other/1")),
    "checkpoint-iteration": lambda tmp: _checkpoint(tmp, lambda a, m: m.update(iteration=-1)),
    "checkpoint-threshold": lambda tmp: _checkpoint(tmp, lambda a, m: m.update(threshold="x")),
    "checkpoint-rows": lambda tmp: _checkpoint(
        tmp, lambda a, m: _set(a, "p_action", a["p_action"] * 0.5)),
    "checkpoint-shapes": lambda tmp: _checkpoint(
        tmp, lambda a, m: _set(a, "p_action", a["p_action"][:, :1])),
    "checkpoint-best-index": lambda tmp: _checkpoint(
        tmp, lambda a, m: _set(a, "best_action", a["best_action"] + 7)),
    "checkpoint-other-run": _resume_other_run,
    # G-DICE settings
    "gdice-negative-count": lambda tmp: _gdice(n_samples=-5),
    "gdice-boolean-count": lambda tmp: _gdice(n_nodes=True),
    "gdice-elites": lambda tmp: _gdice(n_elites=6, n_samples=5),
    "gdice-alpha-zero": lambda tmp: _gdice(alpha=0.0),
    "gdice-alpha-nan": lambda tmp: _gdice(alpha=math.nan),
    "gdice-entropy-floor": lambda tmp: _gdice(entropy_floor=1.0),
    "gdice-seed": lambda tmp: _gdice(seed=1.5),
    "gdice-crn": lambda tmp: _gdice(crn=None),
    "gdice-too-many-simulations": lambda tmp: _gdice(n_samples=1000, n_episodes=10**6),
    "gdice-too-many-nodes": lambda tmp: gdice.init(gdice.GDiceConfig(n_nodes=100_000), 2, 3, 2),
    "gdice-nan-score": lambda tmp: _tell_once([0.0, math.nan]),
    "gdice-update": lambda tmp: _gdice(update="visited"),
    "gdice-read-no-reader": lambda tmp: _tell_once([0.0, 1.0], update="read"),
    "gdice-read-own-scorer": lambda tmp: _read_own_scorer(),
    "gdice-tied": lambda tmp: _gdice(tied_iterations=-1),
    # capture the flag
    "ctf-vantage-outside": lambda tmp: _ctf().CTFConfig(front_x=(1.0, 3.0, 5.0, 7.0, 12.0)),
    "ctf-depth-outside": lambda tmp: _ctf().CTFConfig(back_depth=10.0),
    "ctf-range-zero": lambda tmp: _ctf().CTFConfig(tag_range=0.0),
    "ctf-speed-negative": lambda tmp: _ctf().CTFConfig(speed=-1.0),
    "ctf-noise": lambda tmp: _ctf().CTFConfig(noise=0.7),
    "ctf-team-size": lambda tmp: _ctf().CTFConfig(n_blue=0),
    "ctf-sentry-label": lambda tmp: _ctf().CTFConfig(sentry_loops=(("F1", "F2", "Z9"),) * 5),
    "ctf-width-inf": lambda tmp: _ctf().CTFConfig(width=math.inf),
    "ctf-width-as-string": lambda tmp: _ctf().CTFConfig(width="10"),
    "ctf-flank-nan": lambda tmp: _ctf().CTFConfig(left_flank_x=math.nan),
    "ctf-flanks-crossed": lambda tmp: _ctf().CTFConfig(left_flank_x=8.0, right_flank_x=2.0),
    "ctf-n-blue-fraction": lambda tmp: _ctf().CTFConfig(n_blue=1.5),
    "ctf-team-size-huge": lambda tmp: _ctf().CTFConfig(n_blue=10**9),
    "ctf-reward-nan": lambda tmp: _ctf().CTFConfig(capture_reward=math.nan),
    "ctf-horizon-huge": lambda tmp: _ctf().CTFConfig(horizon=10**9),
    "ctf-domain-horizon-huge": lambda tmp: _ctf().make_domain(horizon=10**9),
    "ctf-speed-subnormal": lambda tmp: _ctf().CTFConfig(speed=2.2e-311),
    "ctf-negative-cost": lambda tmp: _ctf().CTFConfig(step_cost=-3.0),
    "ctf-unknown-opponent": lambda tmp: _ctf().make_domain(opponent="E9"),
    "ctf-unknown-tactic": lambda tmp: _ctf().make_domain(
        opponent="E5", team_tactics={"E5": ("DL", "ZZ", "DR")}),
    "switching-shape": lambda tmp: _ctf().validate_switching(np.full((3, 4), 0.25), 3, 4),
    "switching-negative": lambda tmp: _ctf().validate_switching(
        U_OK + np.eye(4)[None] * 0.5 - np.eye(4)[[1]][None] * 0.75, 3, 4),
    "switching-row-sum": lambda tmp: _ctf().validate_switching(U_OK * 0.9, 3, 4),
    "switching-nan": lambda tmp: _ctf().validate_switching(U_OK * np.nan, 3, 4),
    "weights-file-rows": lambda tmp: _weights_json(tmp, {"weights": (U_OK * 0.9).tolist()}),
    "weights-file-shape": lambda tmp: _weights_json(tmp, {"weights": [[0.5, 0.5]]}),
    "weights-team-tactics-not-a-list": lambda tmp: _weights_bytes(
        tmp, "w.json", b'{"team_tactics": 5, "weights": []}'),
    "weights-torn-npz": lambda tmp: _weights_bytes(tmp, "w.npz", _npz(weights=U_OK)[:100]),
    "weights-npy-named-npz": lambda tmp: _weights_bytes(tmp, "w.npz", _npy(U_OK)),
    "weights-array-header": lambda tmp: _weights_bytes(
        tmp, "w.npz", _corrupt_header(_npz(weights=np.full((3, 4, 4, 40), 0.25)))),
    # domain config files
    "config-syntax": lambda tmp: _toml("[ctf]\nnoise = = 0.1\n"),
    "config-unknown-key": lambda tmp: _toml("[ctf]\nsped = 2.0\n"),
    "config-wrong-type": lambda tmp: _toml('[ctf]\nspeed = "fast"\n'),
    "config-not-finite": lambda tmp: _toml("[ctf]\nspeed = inf\n"),
    "config-range": lambda tmp: _toml("[ctf]\nfar_range = 0.0\n"),
    "config-huge-integer": lambda tmp: _toml("[ctf]\nwidth = 1" + "0" * 400 + "\n"),
    "config-integer-too-long": lambda tmp: _toml("[ctf]\nn_blue = " + "1" * 5000 + "\n"),
    "config-huge-horizon": lambda tmp: _toml("[ctf]\nhorizon = 1000000000\n"),
    "config-huge-team": lambda tmp: _toml("[ctf]\nn_blue = 9223372036854775807\n"),
    "config-initial-tactic": lambda tmp: _toml('[switching]\ninitial_tactic = "E9"\n'),
}


def _edit(doc, fn):
    fn(doc)
    return doc


# --- the tests --------------------------------------------------------------------------


def test_every_case_has_a_row_and_every_row_a_case():
    ids = [r["id"] for r in ROWS]
    assert len(ids) == len(set(ids)), "an id appears twice in docs/validation.md"
    commands = {r["id"] for r in ROWS if _code(r["input"]).startswith("stratagem ")}
    elsewhere = {r["id"]: ELSEWHERE.match(_code(r["input"])) for r in ROWS}
    elsewhere = {k: m for k, m in elsewhere.items() if m}
    assert set(CASES) == set(ids) - commands - set(elsewhere), (
        f"no row for {sorted(set(CASES) - set(ids))}; no case for "
        f"{sorted(set(ids) - commands - set(elsewhere) - set(CASES))}")
    assert not commands & set(CASES), "a command-line row also has a case function"
    for row_id, m in elsewhere.items():  # the named test exists and reads this row's text
        source = (DOC.parents[1] / "tests" / f"{m.group(1)}.py").read_text()
        body = source.split(f"def {m.group(2)}(", 1)
        assert len(body) == 2, f"{row_id}: no test {m.group(0)}"
        assert f'row_phrase("{row_id}")' in body[1].split("\ndef ", 1)[0], (
            f"{m.group(0)} does not check the message of row {row_id}")
    for r in ROWS:  # every row states its expectation in the form the test reads
        assert re.fullmatch(r"exit \d+|`?\w+`?", r["expected"]), r


@pytest.mark.parametrize("row", ROWS, ids=[r["id"] for r in ROWS])
def test_bad_input_gets_the_error_and_message_of_its_row(row, tmp_path, capsys, monkeypatch):
    command = _code(row["input"])
    if ELSEWHERE.match(command):
        pytest.skip(f"checked with real processes by {command}")
    phrase = _code(row["message contains"])
    expected = row["expected"].strip("`")
    if command.startswith("stratagem "):
        assert expected == "exit 2", row
        _check_command(command, phrase, tmp_path, capsys, monkeypatch)
        return
    error = getattr(errors, expected, None) or getattr(dpomdp, expected, None)
    assert isinstance(error, type) and issubclass(error, errors.StratagemError), expected
    with pytest.raises(error) as info:
        CASES[row["id"]](tmp_path)
    assert phrase in str(info.value), (phrase, str(info.value))


def _check_command(command: str, phrase: str, tmp_path, capsys, monkeypatch) -> None:
    """Exit 2 with one line naming ``phrase``, before any G-DICE iteration, writing nothing."""
    import stratagem.training

    def trap(*args, **kwargs):  # pragma: no cover - reaching it is the failure
        raise AssertionError("work started before the bad input was refused")

    monkeypatch.setattr(stratagem.training, "run_gdice", trap)
    monkeypatch.chdir(tmp_path)
    fill = _fill(tmp_path)
    argv = [a.format(**fill) for a in shlex.split(command)[1:]]
    before = sorted(tmp_path.rglob("*"))
    code = cli.main(argv)
    out, err = capsys.readouterr()
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == cli.EXIT_USAGE, err
    assert len(lines) == 1 and lines[0].startswith("stratagem: error: "), err
    assert "Traceback" not in err and out == ""
    assert phrase.format(**fill) in lines[0], (phrase, lines[0])
    assert sorted(tmp_path.rglob("*")) == before, "a refused command left files behind"
