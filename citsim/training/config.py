"""Training configuration files (TOML): which model, and how to train it.

    [model]
    name = "cit"            # cit, cit_v1..cit_v5, pip, cslstm
    [model.spec]            # optional overrides of the named model's NetSpec fields
    frames_per_step = 5
    [train]                 # every key optional, defaults below
    seed = 0
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field, fields
from pathlib import Path

from citsim.models.network import NetSpec
from citsim.models.specs import model_spec
from envs.tomlfile import read_toml


class ConfigError(ValueError):
    """A training config file is missing, malformed or names unknown keys."""


@dataclass(frozen=True)
class TrainSettings:
    seed: int = 0
    batch_size: int = 32  # samples (scenes) per step; each has several targets
    learning_rate: float = 1e-3
    lr_decay: float = 1.0  # each NLL epoch's learning rate is the previous one's times this
    mse_epochs: int = 2  # pre-training on the true maneuver's mean
    nll_epochs: int = 10  # then NLL of the true maneuver + maneuver cross-entropy
    grad_clip: float = 10.0
    patience: int = 3  # NLL epochs without a better validation NLL before stopping
    rough_prob: float = 0.5  # share of training plans passed through the rough 1 Hz waypoints
    threads: int = 1
    max_minutes: float = 15.0  # stop after the epoch that passes this
    branches: bool = True  # train on counterfactual branch samples too (False: factual only)
    crashed: bool = False  # train on the vehicles that crash too (highway-env's crashed vehicles are erratic)
    cut_at_crash: bool = False  # train on them up to their crash instead (data.cut_at_crashes)
    lateral_balance: float = 0.0  # lateral cross-entropy class weights: frequency ** -this (0: none, 1: balanced)
    counterfactual_weight: float = 0.0  # weight of the branch-difference loss (losses.counterfactual_loss; 0: off)


@dataclass(frozen=True)
class TrainConfig:
    model: str
    spec: NetSpec
    train: TrainSettings = field(default_factory=TrainSettings)

    def to_dict(self) -> dict:
        return {"model": self.model, "spec": self.spec.to_dict(), "train": dataclasses.asdict(self.train)}


def _settings(path: Path, table: dict) -> TrainSettings:
    known = {f.name: f for f in fields(TrainSettings)}
    unknown = sorted(set(table) - set(known))
    if unknown:
        raise ConfigError(f"{path}: unknown [train] key(s) {unknown}; valid: {', '.join(known)}")
    for key, value in table.items():
        kind = known[key].type
        expected = {"int": int, "float": (int, float), "bool": bool}[kind]
        if isinstance(value, bool) != (kind == "bool") or not isinstance(value, expected):
            raise ConfigError(f"{path}: [train] {key} must be {known[key].type}, got {value!r}")
        if kind == "float" and not (math.isfinite(value) and value >= 0):
            raise ConfigError(f"{path}: [train] {key} must be a finite number >= 0, got {value!r}")
    settings = TrainSettings(**table)
    if not (settings.learning_rate > 0 and settings.grad_clip > 0 and settings.max_minutes > 0
            and 0 <= settings.rough_prob <= 1):
        raise ConfigError(f"{path}: [train] learning_rate, grad_clip and max_minutes must be > 0 and rough_prob "
                          f"in [0, 1]")
    if settings.batch_size < 1 or settings.threads < 1 or settings.mse_epochs < 0 or settings.nll_epochs < 0:
        raise ConfigError(f"{path}: [train] batch_size and threads must be >= 1, epochs >= 0")
    if not 0.0 <= settings.lateral_balance <= 1.0:
        raise ConfigError(f"{path}: [train] lateral_balance must be in [0, 1], got {settings.lateral_balance}")
    if not 0.0 < settings.lr_decay <= 1.0:
        raise ConfigError(f"{path}: [train] lr_decay must be in (0, 1], got {settings.lr_decay}")
    if settings.crashed and settings.cut_at_crash:
        raise ConfigError(f"{path}: [train] crashed and cut_at_crash exclude each other: crashed vehicles are "
                          "trained on whole or up to their crash")
    return settings


def _check_spec_types(path: Path, table) -> None:
    """[model.spec] values must have the type of the setting they change (widths positive, numbers finite)."""
    if not isinstance(table, dict):
        raise ConfigError(f"{path}: [model.spec] must be a table")
    defaults = NetSpec().to_dict()
    for key, value in table.items():
        if key not in defaults:
            continue  # NetSpec.from_dict names unknown settings
        kind = type(defaults[key])
        ok = isinstance(value, kind) and isinstance(value, bool) == (kind is bool)
        if kind is float:
            ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) and value >= 0
        elif kind is int:
            ok = ok and value >= 1
        if not ok:
            raise ConfigError(f"{path}: [model.spec] {key} must be {'a positive ' if kind is int else 'a '}"
                              f"{kind.__name__}{' >= 0' if kind is float else ''}, got {value!r}")


def load_config(path: str | Path) -> TrainConfig:
    path = Path(path)
    doc = read_toml(path, ConfigError, "training config")
    unknown = sorted(set(doc) - {"model", "train"})
    if unknown:
        raise ConfigError(f"{path}: unknown table(s) {unknown}; valid: model, train")
    model = doc.get("model", {})
    if "name" not in model:
        raise ConfigError(f"{path}: [model] name is required")
    extra = sorted(set(model) - {"name", "spec"})
    if extra:
        raise ConfigError(f"{path}: unknown [model] key(s) {extra}; valid: name, spec")
    _check_spec_types(path, model.get("spec", {}))
    try:
        spec = NetSpec.from_dict({**model_spec(model["name"]).to_dict(), **model.get("spec", {})})
    except (TypeError, ValueError) as err:
        raise ConfigError(f"{path}: [model] {err}") from None
    return TrainConfig(model["name"], spec, _settings(path, doc.get("train", {})))
