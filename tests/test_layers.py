"""The import direction of the layers: the engine owns its interfaces and imports nothing
from the domains (the domains implement them); the run layer never imports the CLI."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "stratagem"


def _imports(path: Path) -> set[str]:
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module:
            out.add(node.module)
            out.update(f"{node.module}.{a.name}" for a in node.names)
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
    return out


@pytest.mark.parametrize(("layer", "forbidden"), [("engine", "stratagem.domains"),
                                                 ("runs", "stratagem.cli")])
def test_a_layer_does_not_import_the_one_above(layer, forbidden):
    bad = {f"{p.relative_to(SRC)}: {m}" for p in (SRC / layer).rglob("*.py")
           for m in _imports(p) if m == forbidden or m.startswith(forbidden + ".")}
    assert not bad, sorted(bad)
