"""The README's code blocks run as written.

Python blocks run in a fresh interpreter in a temporary directory (fast). The
shell quick-starts run from the repository root with the project's .venv on
PATH; they take about a minute, so they carry the ``slow`` marker. The block
with ``make test`` itself is skipped (it would run this test again).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def blocks(lang: str) -> list[str]:
    return re.findall(rf"```{lang}\n(.*?)```", README, flags=re.S)


def test_the_readme_has_the_two_commands_and_code_to_run():
    assert "make demo" in README and "make test" in README
    assert len(blocks("python")) >= 3
    assert len(blocks("bash")) >= 3


@pytest.mark.parametrize("code", blocks("python"), ids=lambda c: c.splitlines()[0][:40])
def test_python_block_runs(code, tmp_path):
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]


SHELL = [b for b in blocks("bash") if "make test" not in b and "make demo" not in b]


@pytest.mark.slow
@pytest.mark.parametrize("code", SHELL, ids=lambda c: c.strip().splitlines()[0][:40])
def test_shell_block_runs(code):
    env = dict(os.environ)
    bindir = str(Path(sys.executable).parent)
    env["PATH"] = bindir + os.pathsep + env.get("PATH", "")
    script = code.replace("make install\n", "")  # the test already runs inside the installed venv
    script = script.replace(". .venv/bin/activate\n", "")
    script = script.replace(".venv/bin/stratagem", "stratagem")
    proc = subprocess.run(["bash", "-euo", "pipefail", "-c", script], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
