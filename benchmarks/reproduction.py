"""A ``reproduce`` run directory as the probes read it: its configuration, the known-u
domain E(u), the chosen fused controller C(w) and the chosen stratagems C1..C4."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from stratagem.controller import Controller
from stratagem.controller_io import load_controller
from stratagem.experiments.paper import _domains
from stratagem.runs.reproduce import _stored_config
from stratagem.runs.schema import version_of
from stratagem.tomlfile import read_toml


def chosen(folder: Path) -> Path:
    """The seed folder a selection chose (``selection.json``)."""
    return folder / json.loads((folder / "selection.json").read_text())["chosen"]


@dataclass(frozen=True)
class Reproduction:
    config: object  # ReproduceConfig as the run stored it
    known: object  # the known-u domain E(u)
    cw_dir: Path
    cw: Controller
    stratagems: list[Controller]  # C1..C4, each the chosen seed


def load(run_dir: Path) -> Reproduction:
    doc = read_toml(run_dir / "config.toml")
    config = _stored_config(doc["experiment"], str(run_dir / "config.toml"),
                            version_of(doc, "config.toml"))
    _, known, _, _, _ = _domains(config)
    cw_dir = chosen(run_dir / "fusion" / "known")
    stratagems = [load_controller(chosen(run_dir / "stratagems" / f"C{j}") / "controller.json")
                  for j in range(1, 5)]
    return Reproduction(config, known, cw_dir, load_controller(cw_dir / "controller.json"),
                        stratagems)
