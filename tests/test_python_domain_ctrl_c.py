"""Ctrl-C on a Python-domain run stops it within about a second, even in the middle of a long
iteration: in this process, with a worker pool, and on the MPE example."""

from __future__ import annotations

import io
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

SLOW_SIM = textwrap.dedent('''
    import os
    import time
    from stratagem.domains.python import python_domain

    LOG = open(os.environ["SLOW_SIM_LOG"] + str(os.getpid()), "w")  # a simulator's own log

    class Slow:
        def reset(self, seed):
            self.t = 0
        def step(self, actions):
            time.sleep(0.01)
            self.t += 1
            LOG.write("step\\n")  # buffered: on disk only when flushed
            return {"a": 0, "b": 0}, 1.0, False

    def make():
        return python_domain("slow", Slow, ("a", "b"), (("x", "y"), ("x", "y")),
                             (("o",), ("o",)), horizon=10)
''')


ROOT = Path(__file__).resolve().parents[1]
SLOW = ["--domain", "slow_sim.py:make", "--nodes", "2", "--iterations", "3", "--samples", "20",
        "--elites", "2", "--episodes", "20", "--final-episodes", "10", "--no-polish",
        "--no-compare"]
CASES = {
    # one iteration: 20 samples x 20 episodes x 10 steps x 10 ms = 40 s of simulation
    "in-process": SLOW,
    "pool": [*SLOW, "--backend", "pool", "--workers", "2"],
    # the docs' MPE command at its default budgets: an iteration takes about a minute
    "mpe": ["--domain", f"{ROOT / 'examples' / 'mpe_tag.py'}:tag_domain", "--domain-arg",
            "tactic=flee"],
}


@pytest.mark.parametrize("case", sorted(CASES))
@pytest.mark.slow  # over a second (docs/testing.md)
def test_ctrl_c_in_a_long_python_iteration_stops_within_about_a_second(case, tmp_path):
    """Exit 130 within a generous bound (4 s; benchmarks/bench_ctrl_c.py prints the
    distribution over 10 tries)."""
    if case == "mpe":
        pytest.importorskip("mpe2", reason="the mpe extra is not installed (pip install "
                                           "'stratagem[mpe]'; make install installs it)")
    (tmp_path / "slow_sim.py").write_text(SLOW_SIM)
    out = tmp_path / "run"
    argv = [sys.executable, "-m", "stratagem", "train", *CASES[case], "--out", str(out),
            "--quiet"]
    log = tmp_path / "sim.log."
    p = subprocess.Popen(argv, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True, env={**os.environ, "PYTHONUNBUFFERED": "1",
                                         "SLOW_SIM_LOG": str(log)})
    try:
        deadline = time.monotonic() + 120
        while not (out / "config.toml").exists():  # started: inside the first iteration
            assert p.poll() is None and time.monotonic() < deadline, p.communicate()
            time.sleep(0.05)
        time.sleep(1.0)
        assert p.poll() is None, p.communicate()
        sent = time.monotonic()
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=60)
        took = time.monotonic() - sent
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()
    assert p.returncode == 130, err
    assert "Traceback" not in err and "interrupted" in err, err
    assert took < 4.0, f"{took:.1f} s from Ctrl-C to exit"
    assert not out.exists(), "the first iteration was dropped: nothing to keep, nothing left"
    if case == "in-process":  # the process's open files are flushed on the way out
        (own,) = [f for f in tmp_path.glob("sim.log.*") if f.name.endswith(str(p.pid))]
        text = own.read_text()  # less than one buffer: without the flush it would be empty
        # (how many steps ran before the signal depends on the machine's load: any will do)
        assert text.count("step\n") >= 1 and len(text) < io.DEFAULT_BUFFER_SIZE, len(text)
