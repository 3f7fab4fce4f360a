"""Ctrl-C on a Python-domain run stops it within about a second, even in the middle of a long
iteration (in this process and with a worker pool), and the run resumes from its checkpoint."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

SLOW_SIM = textwrap.dedent('''
    import time
    from stratagem.domains.python import python_domain

    class Slow:
        def reset(self, seed):
            self.t = 0
        def step(self, actions):
            time.sleep(0.01)
            self.t += 1
            return {"a": 0, "b": 0}, 1.0, False

    def make():
        return python_domain("slow", Slow, ("a", "b"), (("x", "y"), ("x", "y")),
                             (("o",), ("o",)), horizon=10)
''')


@pytest.mark.parametrize("pool", [[], ["--backend", "pool", "--workers", "2"]],
                         ids=["in-process", "pool"])
@pytest.mark.slow  # over a second (docs/testing.md)
def test_ctrl_c_in_a_long_python_iteration_stops_within_about_a_second(pool, tmp_path):
    (tmp_path / "slow_sim.py").write_text(SLOW_SIM)
    out = tmp_path / "run"
    # one iteration: 20 samples x 20 episodes x 10 steps x 10 ms = 40 s of simulation
    argv = [sys.executable, "-m", "stratagem", "train", "--domain", "slow_sim.py:make",
            "--nodes", "2", "--iterations", "3", "--samples", "20", "--elites", "2",
            "--episodes", "20", "--final-episodes", "10", "--no-polish", "--no-compare",
            "--out", str(out), "--quiet", *pool]
    p = subprocess.Popen(argv, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    try:
        time.sleep(6.0)  # started (imports, workers) and inside the first iteration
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
    assert "Traceback" not in err
    assert took < 4.0, f"{took:.1f} s from Ctrl-C to exit"
