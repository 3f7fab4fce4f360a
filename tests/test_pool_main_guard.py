"""A pool started from a script's top level without the ``__main__`` guard: one clear error.

Spawned workers re-run the top level of the main script; the snippet of
docs/domains.md pasted into a script as it is would make every worker start
workers of its own. The error must say so, before any worker starts.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from stratagem.domains.python_pool import _guarded_lines

SNIPPET = '''\
import random

import stratagem
from stratagem.domains.python import python_domain
from stratagem.domains.python_pool import PythonPool


class Coin:
    def reset(self, seed):
        self.rng = random.Random(seed)
        self.coin = self.rng.randrange(2)

    def step(self, actions):
        reward = sum(1.0 if a == self.coin else -1.0 for a in actions.values())
        hints = {k: self.coin if self.rng.random() < 0.8 else 1 - self.coin for k in actions}
        return hints, reward, False, 1


domain = python_domain("coin", Coin, agent_names=("r1", "r2"),
                       action_names=(("heads", "tails"),) * 2,
                       obs_names=(("hint-heads", "hint-tails"),) * 2, horizon=4)
config = stratagem.GDiceConfig(n_nodes=2, iterations=1, n_samples=8, n_elites=2, n_episodes=4)
'''

RUN = '''\
with PythonPool(workers=2) as pool:
    result = stratagem.train(domain, config, backend=pool)
print("value", result.value)
'''


def _run(script: Path, how: str = "file") -> subprocess.CompletedProcess:
    """Run ``script`` as a file, fed on stdin (``python -``) or as ``python -c``."""
    src = str(Path(__file__).resolve().parents[1] / "src")
    env = {**os.environ, "PYTHONPATH": src + os.pathsep + os.environ.get("PYTHONPATH", "")}
    args = {"file": [str(script)], "stdin": ["-"], "c": ["-c", script.read_text()]}[how]
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, timeout=600,
                          env=env, cwd=script.parent,
                          input=script.read_text() if how == "stdin" else None)


@pytest.mark.slow  # over a second (docs/testing.md)
def test_a_pasted_pool_snippet_without_the_guard_gets_one_clear_error(tmp_path):
    script = tmp_path / "paste.py"
    script.write_text(SNIPPET + RUN)
    proc = _run(script)
    assert proc.returncode != 0, proc.stdout
    err = proc.stderr
    line = SNIPPET.count("\n") + 2  # the train(...) call inside the with block
    assert f"{script}:{line}:" in err, err[-3000:]
    assert 'if __name__ == "__main__":' in err and "PoolStartError" in err
    assert err.count("Traceback") == 1, err[-3000:]
    assert len(err.splitlines()) < 60, err[-3000:]  # not a traceback per worker
    assert "bootstrapping" not in err and "BrokenProcessPool" not in err


@pytest.mark.parametrize("how, says", [
    ("stdin", "the main module is <stdin>, not a file"),
    ("c", "uses code defined in this interactive session")])
@pytest.mark.slow  # over a second (docs/testing.md)
def test_a_main_module_workers_cannot_import_gets_one_clear_error(tmp_path, how, says):
    script = tmp_path / "paste.py"
    script.write_text(SNIPPET + 'if __name__ == "__main__":\n' + textwrap.indent(RUN, "    "))
    proc = _run(script, how)
    assert proc.returncode != 0, proc.stdout
    err = proc.stderr
    assert says in err and "PoolStartError" in err and "workers=1" in err, err[-3000:]
    assert err.count("Traceback") == 1 and len(err.splitlines()) < 60, err[-3000:]


@pytest.mark.slow  # over a second (docs/testing.md)
def test_the_same_snippet_under_the_guard_runs(tmp_path):
    script = tmp_path / "guarded.py"
    script.write_text(SNIPPET + 'if __name__ == "__main__":\n' + textwrap.indent(RUN, "    "))
    proc = _run(script)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "value" in proc.stdout


@pytest.mark.parametrize("source, lines", [
    ('x = 1\nif __name__ == "__main__":\n    f()\n    g()\n', [(3, 4)]),
    ("if '__main__' == __name__:\n    f()\n", [(2, 2)]),
    ('if __name__ != "__main__":\n    pass\nelse:\n    f()\n', [(4, 4)]),
    ('if __name__ == "main":\n    f()\n', []),
    ("f()\n", []),
])
def test_guarded_lines(source, lines):
    assert _guarded_lines(source) == lines
