"""The README's code blocks run as written, and so do the docs' blocks that a user copies.

The README is the front door; examples that moved from it into the docs (the Python
blocks of docs/api.md, the Ray block of docs/cli.md) are run with it. Python blocks run
in a fresh interpreter in a temporary directory (fast). The shell blocks run from the
repository root with the project's .venv on PATH; they take minutes, so they carry the
``slow`` marker. The block with ``make test`` itself is skipped (it would run this test
again), and so is ``make demo`` (the same job as the capture-the-flag block's
``reproduce --quick``).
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
# docs whose blocks of that language run as the README's do
DOCS = {"python": ["docs/api.md"], "bash": ["docs/cli.md"]}


def blocks(lang: str, text: str = README) -> list[str]:
    return re.findall(rf"```{lang}\n(.*?)```", text, flags=re.S)


def doc_blocks(lang: str) -> list[str]:
    """The README's blocks of ``lang``, then those of the docs in ``DOCS``."""
    return blocks(lang) + [b for path in DOCS[lang] for b in blocks(lang, (ROOT / path).read_text())]


def test_the_readme_has_the_two_commands_and_code_to_run():
    assert "make demo" in README and "make test" in README
    assert len(blocks("python")) >= 3
    assert len(blocks("bash")) >= 3


def test_the_docs_hold_the_blocks_that_moved_out_of_the_readme():
    assert any("MacroActionParallelEnv" in b for b in blocks("python", (ROOT / "docs/api.md").read_text()))
    assert any("--backend ray" in b for b in blocks("bash", (ROOT / "docs/cli.md").read_text()))


@pytest.mark.parametrize("code", doc_blocks("python"), ids=lambda c: c.splitlines()[0][:40])
def test_python_block_runs(code, tmp_path):
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]


SHELL = [b for b in doc_blocks("bash") if "make test" not in b and "make demo" not in b]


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
