"""Every predictor by name, and where the shipped weights live.

``cv`` needs no weights. The neural models load from ``--checkpoint`` or,
by default, from the weights shipped in ``citsim/weights/<name>/``.
"""

from __future__ import annotations

import os
from pathlib import Path

from citsim.models.checkpoint import CheckpointError, load_model
from citsim.models.specs import MODEL_SPECS
from citsim.predictors.base import ConstantVelocity, Predictor
from citsim.predictors.neural import NeuralPredictor

PREDICTORS = ("cv", *MODEL_SPECS)
WEIGHTS_DIR = Path(__file__).resolve().parent.parent / "weights"


def check_predictor(name: str) -> str:
    if name not in PREDICTORS:
        raise ValueError(f"unknown predictor {name!r}; valid: {', '.join(PREDICTORS)}")
    return name


def checkpoint_folder(name: str, checkpoint: str | os.PathLike | None = None) -> Path:
    """The folder to load ``name`` from: ``checkpoint`` if given, else the shipped weights."""
    folder = Path(checkpoint) if checkpoint is not None else WEIGHTS_DIR / name
    if not folder.is_dir():
        hint = "" if checkpoint is not None else " (no shipped weights; train with `citsim train` and pass --checkpoint)"
        raise CheckpointError(f"{folder}: no checkpoint folder for {name!r}{hint}")
    return folder


def load_predictor(name: str, checkpoint: str | os.PathLike | None = None) -> Predictor:
    check_predictor(name)
    if name == "cv":
        return ConstantVelocity()
    folder = checkpoint_folder(name, checkpoint)
    found, net, _ = load_model(folder)
    if found != name:
        raise CheckpointError(f"{folder}: holds model {found!r}, not {name!r}")
    return NeuralPredictor(name, net)
