"""Model weights on disk: ``model.safetensors`` plus ``config.json`` in one folder, never pickle.

``config.json`` names the model and its full ``NetSpec``; loading builds the
network from the config and refuses weights that do not match it (missing,
unexpected or mis-shaped tensors are named), and files that are truncated
or not safetensors at all.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from citsim.models.network import ConditionalNet, NetSpec

WEIGHTS_FILE = "model.safetensors"
CONFIG_FILE = "config.json"
CONFIG_FORMAT = "citsim-model/1"


class CheckpointError(ValueError):
    """A checkpoint folder is missing, unreadable or does not match its config."""


def save_model(folder: str | os.PathLike, name: str, net: ConditionalNet, extra: dict | None = None) -> None:
    """Write weights then config (each via a temporary file and rename)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    tensors = {k: v.detach().contiguous() for k, v in net.state_dict().items()}
    save_file(tensors, str(folder / (WEIGHTS_FILE + ".tmp")))
    os.replace(folder / (WEIGHTS_FILE + ".tmp"), folder / WEIGHTS_FILE)
    config = {"format": CONFIG_FORMAT, "model": name, "spec": net.spec.to_dict(), **(extra or {})}
    (folder / (CONFIG_FILE + ".tmp")).write_text(json.dumps(config, indent=2, sort_keys=True) + "\n")
    os.replace(folder / (CONFIG_FILE + ".tmp"), folder / CONFIG_FILE)


def read_config(folder: str | os.PathLike) -> dict:
    path = Path(folder) / CONFIG_FILE
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint config")
    try:
        config = json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise CheckpointError(f"{path}: not valid JSON ({err})") from None
    if not isinstance(config, dict) or config.get("format") != CONFIG_FORMAT:
        raise CheckpointError(f"{path}: format is {config.get('format') if isinstance(config, dict) else None!r}, "
                              f"expected {CONFIG_FORMAT!r}")
    for key in ("model", "spec"):
        if key not in config:
            raise CheckpointError(f"{path}: missing key {key!r}")
    return config


def read_tensors(path: Path) -> dict[str, torch.Tensor]:
    if not path.is_file():
        raise CheckpointError(f"{path}: no such weights file")
    try:
        return load_file(str(path))
    except (SafetensorError, OSError, ValueError) as err:
        raise CheckpointError(f"{path}: unreadable or truncated safetensors file ({err})") from None


def check_tensors(path: Path, expected: dict[str, torch.Tensor], found: dict[str, torch.Tensor]) -> None:
    """Raise naming the first mismatches between a network's state and a file's tensors."""
    missing = sorted(set(expected) - set(found))
    unexpected = sorted(set(found) - set(expected))
    shapes = [f"{k}: file {tuple(found[k].shape)}, model {tuple(v.shape)}"
              for k, v in expected.items() if k in found and found[k].shape != v.shape]
    problems = []
    if missing:
        problems.append(f"missing tensors {missing[:5]}")
    if unexpected:
        problems.append(f"unexpected tensors {unexpected[:5]}")
    if shapes:
        problems.append(f"shape mismatch {shapes[:5]}")
    if problems:
        raise CheckpointError(f"{path}: weights do not match the config's model: {'; '.join(problems)}")


def load_model(folder: str | os.PathLike) -> tuple[str, ConditionalNet, dict]:
    """(model name, network in eval mode, config) from a checkpoint folder."""
    folder = Path(folder)
    config = read_config(folder)
    try:
        net = ConditionalNet(NetSpec.from_dict(config["spec"]))
    except (TypeError, ValueError) as err:
        raise CheckpointError(f"{folder / CONFIG_FILE}: bad model spec ({err})") from None
    path = folder / WEIGHTS_FILE
    tensors = read_tensors(path)
    check_tensors(path, net.state_dict(), tensors)
    net.load_state_dict(tensors)
    return config["model"], net.eval(), config
