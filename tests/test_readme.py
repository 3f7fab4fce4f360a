"""Every fenced code block of README.md and docs/*.md runs as written.

What runs is said by the fence's language. A document's ``python`` blocks are pasted,
in order, into one script (``python SCRIPT``), so a later block may use what an earlier
one defined, as when a reader pastes them one after another; its ``bash``, ``sh``,
``shell`` and ``console`` blocks are pasted, in order, into one shell script
(``bash -euo pipefail SCRIPT``). Blocks fenced ``text`` (listings, output, layouts,
commands not meant to be pasted as a whole) and ``toml`` (config file examples) are not
code and do not run. A fence of any other language, or of none, fails
``test_every_fence_says_whether_it_runs``, so no block is skipped silently.

Where: the repository root as a reader has it, except that nothing in the repository is
written. Each script runs in a fresh temporary directory holding a symbolic link to
every top-level entry of the repository except ``.git`` and ``runs/`` (so ``examples/``,
``src/``, ``.venv`` read as from the root, and ``runs/`` starts empty); what the blocks
write by a relative path (``vs-E1.json``, ``patrol.json``, ``runs/...``) lands there and
goes with it. The project's ``.venv/bin`` (this interpreter's folder) comes first on
PATH. A script fails on a non-zero exit status or a "Traceback" anywhere in its output;
the test's id and message name the document.

Shell blocks: the README's one with ``make test`` is left out (it would run this test
again), and so is its ``make demo`` (the same job as the capture-the-flag block's
``reproduce --quick``); ``make install`` and ``. .venv/bin/activate`` are dropped (the
test already runs inside the installed venv). No other block is left out
(``test_only_the_install_block_is_left_out``).

Times on the 2-core development machine, nearly idle (and beside a long experiment,
which makes them up to ten times longer): the Python scripts of docs/api.md 1 s and of
the README 7 s (the default suite runs them); docs/ctf.md's 21 s (it renders a GIF)
and docs/domains.md's 11 s (it trains small models and starts a worker pool, whose
workers re-run the script's top level) are ``slow``. Every shell script is ``slow``:
the README's takes several minutes (the capture-the-flag quick start alone ~3 min),
docs/cli.md's (a Ray run) 46 s and docs/domains.md's (the MPE example's commands) 63 s.
"""

from __future__ import annotations

import contextlib
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import ray_turn

ROOT = Path(__file__).resolve().parents[1]
DOCUMENTS = ["README.md", *sorted(str(p.relative_to(ROOT)) for p in (ROOT / "docs").glob("*.md"))]
PYTHON = {"python"}
SHELL = {"bash", "sh", "shell", "console"}
NOT_CODE = {"text", "toml"}
# documents whose script of that kind is slow (the rest run in the default suite)
SLOW_PYTHON = {"docs/ctf.md", "docs/domains.md"}
LEFT_OUT = ("make test", "make demo")  # shell blocks holding these are not run (docstring)


def fences(doc: str) -> list[tuple[int, str, str]]:
    """Every fenced block of ``doc``: (line of its opening fence, language, code)."""
    found, lang, start, code = [], None, 0, []
    for n, line in enumerate((ROOT / doc).read_text().splitlines(), start=1):
        if lang is None and line.lstrip().startswith("```"):
            lang, start, code = line.strip()[3:].strip(), n, []
        elif lang is not None and line.strip() == "```":
            found.append((start, lang, "\n".join(code) + "\n"))
            lang = None
        elif lang is not None:
            code.append(line)
    assert lang is None, f"{doc}:{start}: a fence that is never closed"
    return found


def blocks(doc: str, langs: set[str]) -> list[str]:
    return [code for _, lang, code in fences(doc) if lang in langs]


def python_script(doc: str) -> tuple[str, list[int]]:
    """``doc``'s Python blocks as one script, and the document's line of each script line."""
    parts, lines = [], []
    for start, lang, code in fences(doc):
        if lang in PYTHON:
            parts.append(code + "\n")
            lines += [start + 1 + k for k in range(code.count("\n"))] + [start + code.count("\n") + 1]
    return "".join(parts), lines


def shell_blocks(doc: str) -> list[str]:
    """The shell blocks of ``doc`` that run (all but the README's install block)."""
    return [b for b in blocks(doc, SHELL) if not any(cmd in b for cmd in LEFT_OUT)]


def shell_script(doc: str) -> str:
    script = "\n".join(shell_blocks(doc))
    script = script.replace("make install\n", "")  # the test already runs inside the installed venv
    script = script.replace(". .venv/bin/activate\n", "")
    return script.replace(".venv/bin/stratagem", "stratagem")


def run_from_root(tmp_path: Path, name: str, script: str, command: list[str], timeout: int):
    """Run ``script`` (saved as ``name``) from a linked copy of the root; (status, output)."""
    root = tmp_path / "root"
    root.mkdir()
    for entry in ROOT.iterdir():
        if entry.name not in (".git", "runs"):
            (root / entry.name).symlink_to(entry)
    (root / name).write_text(script)
    env = dict(os.environ)
    env["PATH"] = str(Path(sys.executable).parent) + os.pathsep + env.get("PATH", "")
    proc = subprocess.run([*command, name], cwd=root, env=env, stdout=subprocess.PIPE,
                          stderr=subprocess.STDOUT, text=True, timeout=timeout)
    return proc.returncode, proc.stdout


def check(doc: str, kind: str, status: int, output: str, lines: list[int] | None = None) -> None:
    """Fail, naming ``doc`` (and the document's lines a traceback points at), on a bad run."""
    if status == 0 and "Traceback" not in output:
        return
    where = ""
    if lines:
        hits = [int(n) for n in re.findall(r'doc_blocks\.py", line (\d+)', output)]
        where = "".join(f"\n  doc_blocks.py line {n} is {doc}:{lines[n - 1]}"
                        for n in hits if 0 < n <= len(lines))
    pytest.fail(f"{doc}: its {kind} blocks, pasted in order, "
                f"{'exited ' + str(status) if status else 'printed a Traceback'}:"
                f"\n{output[-6000:]}{where}", pytrace=False)


def test_every_fence_says_whether_it_runs():
    for doc in DOCUMENTS:
        for line, lang, _ in fences(doc):
            assert lang in PYTHON | SHELL | NOT_CODE, (
                f"{doc}:{line}: a block fenced {lang or 'without a language'!r}; fence code "
                f"as one of {sorted(PYTHON | SHELL)} (it runs) or a listing as "
                f"{sorted(NOT_CODE)} (it does not)")


def test_only_the_install_block_is_left_out():
    left_out = [(doc, b.splitlines()[0]) for doc in DOCUMENTS for b in blocks(doc, SHELL)
                if b not in shell_blocks(doc)]
    assert left_out == [("README.md", "make install   # creates .venv, installs stratagem with "
                                      "all its extras (editable), compiles its kernels")]


def test_the_readme_has_the_two_commands_and_code_to_run():
    readme = (ROOT / "README.md").read_text()
    assert "make demo" in readme and "make test" in readme
    assert len(blocks("README.md", PYTHON)) >= 3
    assert len(blocks("README.md", SHELL)) >= 3


def test_the_docs_hold_the_blocks_that_moved_out_of_the_readme():
    assert any("MacroActionParallelEnv" in b for b in blocks("docs/api.md", PYTHON))
    assert any("--backend ray" in b for b in blocks("docs/cli.md", SHELL))


def _marked(docs: list[str], slow: set[str]) -> list:
    return [pytest.param(d, marks=pytest.mark.slow) if d in slow else d for d in docs]


@pytest.mark.parametrize("doc", _marked([d for d in DOCUMENTS if blocks(d, PYTHON)], SLOW_PYTHON))
@pytest.mark.slow  # over a second (docs/testing.md)
def test_python_blocks_run(doc, tmp_path):
    script, lines = python_script(doc)
    status, output = run_from_root(tmp_path, "doc_blocks.py", script, [sys.executable], 900)
    check(doc, "python", status, output, lines)


@pytest.mark.slow
@pytest.mark.parametrize("doc", [d for d in DOCUMENTS if shell_blocks(d)])
def test_shell_blocks_run(doc, tmp_path):
    script = shell_script(doc)
    with ray_turn() if "--backend ray" in script else contextlib.nullcontext():
        status, output = run_from_root(tmp_path, "doc_blocks.sh", script,
                                       ["bash", "-euo", "pipefail"], 2400)
    check(doc, "shell", status, output)
