"""The training loop: MSE pre-training, then NLL + maneuver cross-entropy, early stopping, resumable.

Output folder layout::

    OUT/model.safetensors, OUT/config.json   best model so far (by validation NLL)
    OUT/train_log.jsonl                      one JSON line per finished epoch
    OUT/last/                                the last finished epoch: model, optimizer, state.json

Randomness (shuffling, which plans are rough candidates) comes from a generator
seeded with (seed, epoch), and the network's initial weights from the
seed, so a resumed run continues exactly as an uninterrupted one would.

An epoch is committed by renaming a complete new ``last/`` into place (the
old one is first moved to ``.last.old``, which a resume takes back if the
kill fell between the two renames). ``state.json`` holds the log too, and
``train_log.jsonl`` is rewritten from it after each commit and on resume,
so a kill at any instant resumes to the same weights, log and state as an
uninterrupted run. One process trains into OUT at a time (a lock).
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch
import safetensors.torch
from tqdm import tqdm

from citsim.open_loop_metrics import evaluate
from citsim.models.checkpoint import CheckpointError, load_model, read_tensors, save_model
from citsim.models.network import ConditionalNet
from citsim.provenance import sha256_bytes
from citsim.training.config import TrainConfig, TrainSettings
from citsim.training.data import grouped_order, lateral_prior, load_samples, make_batch, state_keys
from citsim.training.losses import counterfactual_loss, lateral_weights, mse_loss, nll_loss
from envs import fileio
from envs.dataset import DatasetReader

class TrainingDiverged(ValueError):
    """The loss became NaN or infinite."""


LAST = "last"
STATE_FILE = "state.json"
OPTIMIZER_FILE = "optimizer.safetensors"
LOG_FILE = "train_log.jsonl"
OLD_LAST = ".last.old"


def _optimizer_tensors(opt: torch.optim.Optimizer) -> tuple[dict[str, torch.Tensor], list]:
    state = opt.state_dict()
    tensors = {f"{i}.{k}": v.detach().clone().contiguous() for i, s in state["state"].items() for k, v in s.items()}
    return tensors, state["param_groups"]


def _restore_optimizer(opt: torch.optim.Optimizer, path: Path, param_groups: list, sha256: str) -> None:
    flat = read_tensors(path, sha256)
    state: dict[int, dict] = {}
    for key, value in flat.items():
        index, name = key.split(".", 1)
        state.setdefault(int(index), {})[name] = value
    opt.load_state_dict({"state": state, "param_groups": param_groups})


def save_last(out: Path, cfg: TrainConfig, net: ConditionalNet, opt: torch.optim.Optimizer, state: dict) -> None:
    """Commit ``state`` (with the weights and optimizer) as OUT/last in one rename."""
    folder, old = out / LAST, out / OLD_LAST
    tmp = fileio.temporary_name(folder)
    fileio.remove_tree(tmp)
    save_model(tmp, cfg.model, net)
    tensors, groups = _optimizer_tensors(opt)
    data = safetensors.torch.save(tensors)
    fileio.write_file(tmp / OPTIMIZER_FILE, data)
    doc = {**state, "config": cfg.to_dict(), "param_groups": groups, "optimizer_sha256": sha256_bytes(data)}
    fileio.write_file(tmp / STATE_FILE, json.dumps(doc, indent=2, sort_keys=True))
    fileio.fsync_dir(tmp)
    if folder.exists():
        fileio.replace(folder, old)
    fileio.replace(tmp, folder)
    fileio.remove_tree(old)


def write_log(out: Path, records: list[dict]) -> None:
    fileio.write_atomic(out / LOG_FILE, "".join(json.dumps(r) + "\n" for r in records))


def recover_last(out: Path) -> None:
    """Finish or undo a commit a kill interrupted (the lock already removed unfinished temporary files)."""
    if not (out / LAST).exists() and (out / OLD_LAST).exists():
        fileio.replace(out / OLD_LAST, out / LAST)
    fileio.remove_tree(out / OLD_LAST)


def resume(out: Path, cfg: TrainConfig, net: ConditionalNet, opt: torch.optim.Optimizer) -> dict | None:
    """The saved loop state (and restored weights and optimizer) if OUT holds a run of this config."""
    recover_last(out)
    path = out / LAST / STATE_FILE
    if not path.is_file():
        return None
    try:
        state = json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise CheckpointError(f"{path}: not valid JSON ({err}); remove {out / LAST} to start over") from None
    if state.get("config") != cfg.to_dict():
        raise CheckpointError(f"{out}: holds a run of another config; use a new --out folder")
    if "log" not in state or "optimizer_sha256" not in state:
        raise CheckpointError(f"{path}: written by an older citsim without the epoch log; "
                              f"use a new --out folder")
    name, saved, _ = load_model(out / LAST)
    if name != cfg.model:
        raise CheckpointError(f"{out / LAST}: holds model {name!r}, not {cfg.model!r}")
    net.load_state_dict(saved.state_dict())
    _restore_optimizer(opt, out / LAST / OPTIMIZER_FILE, state.pop("param_groups"), state.pop("optimizer_sha256"))
    state.pop("config")
    return state


def epoch_learning_rate(s: TrainSettings, epoch: int) -> float:
    """The learning rate of 0-based ``epoch``: constant through MSE pre-training, then decaying per NLL epoch."""
    return s.learning_rate * s.lr_decay ** max(0, epoch - s.mse_epochs)


def train_epoch(net, opt, arrays, cfg: TrainConfig, epoch: int, phase: str, progress: bool) -> float:
    s = cfg.train
    rng = np.random.default_rng([s.seed, epoch])
    n = len(arrays["origin"])
    order = grouped_order(arrays, rng) if s.counterfactual_weight else rng.permutation(n)
    rough = rng.random(n) < s.rough_prob
    weight = lateral_weights(lateral_prior(arrays), s.lateral_balance) if s.lateral_balance else None

    def loss_fn(out, truth, idx, inp):
        loss = mse_loss(out, truth) if phase == "mse" else nll_loss(out, truth, weight)
        if s.counterfactual_weight:
            loss = loss + s.counterfactual_weight * counterfactual_loss(out, truth, state_keys(arrays, idx, inp))
        return loss
    net.train()
    total, steps = 0.0, 0
    bar = tqdm(range(0, n, s.batch_size), desc=f"epoch {epoch + 1} {phase}", unit="batch", file=sys.stderr,
               disable=not progress)
    for start in bar:
        idx = order[start:start + s.batch_size]
        inp, truth = make_batch(arrays, idx, rough[idx])
        if len(inp.target_scene) == 0:
            continue
        loss = loss_fn(net(inp), truth, idx, inp)
        if not torch.isfinite(loss):
            raise TrainingDiverged(f"epoch {epoch + 1}: the {phase} loss became {loss.item()} (training diverged); "
                                   f"lower [train] learning_rate or grad_clip and use a new --out folder")
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(net.parameters(), s.grad_clip)
        opt.step()
        total, steps = total + loss.item(), steps + 1
        bar.set_postfix(loss=f"{total / steps:.3f}")
    return total / max(steps, 1)


def data_record(paths) -> list[dict]:
    """Where the data came from (file, sample count, collection metadata with the seeds)."""
    paths = [paths] if isinstance(paths, (str, os.PathLike)) else list(paths)
    return [{"path": str(p), "n_samples": len(r), "metadata": r.metadata} for p, r in
            ((p, DatasetReader(p)) for p in paths)]


def train(cfg: TrainConfig, data, val, out: str | os.PathLike,
          progress: bool = True, log=sys.stderr) -> dict:
    """Train per ``cfg`` on ``data`` (one or more files), early-stopping on ``val``; returns a summary."""
    s = cfg.train
    out = Path(out)
    torch.set_num_threads(s.threads)
    train_arrays = load_samples(data, branches=s.branches, crashed=s.crashed, cut_at_crash=s.cut_at_crash)
    val_arrays = load_samples(val)
    torch.manual_seed(s.seed)
    net = ConditionalNet(cfg.spec)
    opt = torch.optim.Adam(net.parameters(), lr=s.learning_rate)
    extra = {"train": cfg.to_dict()["train"], "data": {"train": data_record(data), "val": data_record(val)}}
    fileio.ensure_folder(out, "training output folder")
    with fileio.output_lock(out, "train"):
        return _epochs(out, cfg, net, opt, (train_arrays, val_arrays), extra, progress, log)


def _epochs(out: Path, cfg: TrainConfig, net, opt, arrays: tuple[dict, dict], extra: dict, progress, log) -> dict:
    """Resume or start the run in OUT (locked) and train until it stops."""
    s = cfg.train
    train_arrays, val_arrays = arrays
    state = resume(out, cfg, net, opt) or {"epochs_done": 0, "best_val_nll": math.inf, "best_epoch": None,
                                           "bad_epochs": 0, "elapsed_s": 0.0, "stopped": None, "log": []}
    if state["epochs_done"]:
        print(f"resuming {out} after epoch {state['epochs_done']}", file=log)
    write_log(out, state["log"])
    total_epochs = s.mse_epochs + s.nll_epochs
    while state["stopped"] is None and state["epochs_done"] < total_epochs:
        epoch = state["epochs_done"]
        phase = "mse" if epoch < s.mse_epochs else "nll"
        started = time.perf_counter()
        for group in opt.param_groups:
            group["lr"] = epoch_learning_rate(s, epoch)
        train_loss = train_epoch(net, opt, train_arrays, cfg, epoch, phase, progress)
        net.eval()
        metrics = evaluate(net, val_arrays, rough=True)
        val_nll = float(np.mean(metrics["nll"]))
        if not math.isfinite(val_nll):
            raise TrainingDiverged(f"epoch {epoch + 1}: the validation NLL is {val_nll} (the network's output is not "
                                   f"finite); lower [train] learning_rate or grad_clip and use a new --out folder")
        state["elapsed_s"] += time.perf_counter() - started
        state["epochs_done"] = epoch + 1
        improved = phase == "nll" and val_nll < state["best_val_nll"]
        if improved:
            state.update(best_val_nll=val_nll, best_epoch=epoch + 1, bad_epochs=0)
            save_model(out, cfg.model, net, {**extra, "epoch": epoch + 1, "val": metrics})
        elif phase == "nll":
            state["bad_epochs"] += 1
        if state["bad_epochs"] >= s.patience:
            state["stopped"] = "early stopping"
        elif state["elapsed_s"] > 60 * s.max_minutes:
            state["stopped"] = "time budget"
        state["log"].append({"epoch": epoch + 1, "phase": phase, "train_loss": train_loss, "val_nll": val_nll,
                             "val_rmse_m": metrics["rmse_m"], "val_min_ade_m": metrics["min_ade_m"],
                             "val_maneuver_accuracy": metrics["maneuver_accuracy"], "improved": improved,
                             "elapsed_s": round(state["elapsed_s"], 1)})
        save_last(out, cfg, net, opt, state)
        write_log(out, state["log"])
        print(f"epoch {epoch + 1}/{total_epochs} {phase}: train {train_loss:.3f}, val NLL {val_nll:.3f}, "
              f"val RMSE@5s {metrics['rmse_m'][-1]:.2f} m", file=log)
    if state["best_epoch"] is None:  # no NLL epoch ran: keep the last weights as the result
        save_model(out, cfg.model, net, {**extra, "epoch": state["epochs_done"]})
    return {"out": str(out), **{k: state[k] for k in ("epochs_done", "best_val_nll", "best_epoch", "elapsed_s",
                                                       "stopped")}}
