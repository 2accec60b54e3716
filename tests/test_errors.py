"""Every expected failure is one line, `citsim CMD: error: FILE OR OPTION: what is wrong ...`, and a non-zero exit.

One test per defect class of issue 13, through the command line as a user meets it.
"""

from __future__ import annotations

import errno
import json
import re

import numpy as np
import pytest
import safetensors.torch
import torch

from citsim.app.bench.results import REJECTED_NAME, RESULTS_NAME, ResultsFile, encode
from citsim.app.cli import main
from citsim.models.checkpoint import save_model
from citsim.models.network import ConditionalNet
from citsim.models.specs import model_spec
from citsim.training.synthetic import synthetic_samples
from envs import dataset, fileio
from envs.dataset import DatasetWriter, sample_fields

TINY_CONFIG = """[model]
name = "cslstm"
[model.spec]
conv_dim = 4
enc_dim = 8
grid_embed = 4
grid_dim = 2
dec_hidden = 8
[train]
batch_size = 8
mse_epochs = 0
nll_epochs = 1
"""


def citsim(argv: list[str], capsys) -> tuple[int, str]:
    """(exit code, stderr) of ``citsim ARGV``; argparse's own exits included."""
    try:
        code = main(argv)
    except SystemExit as exit_:
        code = exit_.code
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return code, err


def error_line(argv: list[str], capsys, subject: str, message: str) -> str:
    """Run a failing command; its last stderr line must be the error, naming ``subject`` and matching ``message``."""
    code, err = citsim(argv, capsys)
    line = err.strip().splitlines()[-1]
    assert code != 0, err
    assert line.startswith(f"citsim {argv[0]}: error: "), line
    assert subject in line and re.search(message, line), line
    return line


def samples(path, n=8, seed=0, **changes):
    data = synthetic_samples(n, seed)
    for name, change in changes.items():
        change(data[name])
    with DatasetWriter(path, sample_fields(8)) as w:
        w.append(data)
    return path


@pytest.fixture
def files(tmp_path):
    (tmp_path / "c.toml").write_text(TINY_CONFIG)
    samples(tmp_path / "train.citsim")
    samples(tmp_path / "val.citsim", seed=1)
    samples(tmp_path / "nan.citsim", history=lambda a: a.__setitem__((5, 2, 3, 1), np.nan))
    return tmp_path


def test_debug_shows_the_traceback_instead(capsys):
    with pytest.raises(ValueError, match="unknown scenario 'nowhere'"):
        main(["--debug", "collect", "--scenario", "nowhere", "--episodes", "1", "--out", "unused.citsim"])
    error_line(["collect", "--scenario", "nowhere", "--episodes", "1", "--out", "x"], capsys, "'nowhere'",
               "built-ins: merge")


# 2: one writer per output
@pytest.mark.parametrize("command", ["collect", "train", "run", "bench"])
def test_a_second_writer_of_an_output_is_refused(files, capsys, command):
    out = files / ("out.citsim" if command == "collect" else "out")
    if command != "collect":
        out.mkdir()
    argv = {
        "collect": ["collect", "--scenario", "merge", "--episodes", "1", "--out", str(out)],
        "train": ["train", "--config", str(files / "c.toml"), "--data", str(files / "train.citsim"), "--val",
                  str(files / "val.citsim"), "--out", str(out)],
        "run": ["run", "--planner", "idm", "--no-record", "--out", str(out)],
        "bench": ["bench", "--scenarios", "merge", "--planners", "idm", "--episodes", "1", "--out", str(out)],
    }[command]
    with fileio.output_lock(out, command):
        error_line(argv, capsys, str(out), "another `citsim .*` is writing it")
    assert sorted(p.name for p in files.iterdir() if p.name.startswith(".")) == []


# 3: NaN and inf samples
@pytest.mark.parametrize("which", ["eval", "train", "val"])
def test_nan_samples_are_refused_naming_field_and_sample(files, capsys, which):
    nan = str(files / "nan.citsim")
    argv = {
        "eval": ["eval", "--model", "cv", "--data", nan],
        "train": ["train", "--config", str(files / "c.toml"), "--data", nan, "--val", str(files / "val.citsim"),
                  "--out", str(files / "run")],
        "val": ["train", "--config", str(files / "c.toml"), "--data", str(files / "train.citsim"), "--val", nan,
                "--out", str(files / "run")],
    }[which]
    error_line(argv, capsys, nan, "field 'history' has NaN or infinite values in 1 sample.s., the first is sample 5")


# 4: schema and labels
@pytest.mark.parametrize("label, value", [("lateral_maneuver", 7), ("longitudinal_maneuver", -1)])
def test_out_of_range_labels_are_refused(files, capsys, label, value):
    path = samples(files / "bad.citsim", **{label: lambda a: a.__setitem__((2, 0), value)})
    error_line(["eval", "--model", "cv", "--data", str(path)], capsys, str(path),
               f"field '{label}' has labels outside .* sample 2")


def test_a_file_without_a_field_is_refused(files, capsys):
    fields = {k: v for k, v in sample_fields(8).items() if k != "future_mask"}
    data = synthetic_samples(4, 0)
    with DatasetWriter(files / "partial.citsim", fields) as w:
        w.append({k: data[k] for k in fields})
    error_line(["eval", "--model", "cv", "--data", str(files / "partial.citsim")], capsys,
               str(files / "partial.citsim"), r"fields missing \['future_mask'\]")


# 5: checkpoints
def checkpoint(folder, name="pip", change=None):
    torch.manual_seed(0)
    save_model(folder, name, ConditionalNet(model_spec(name)))
    if change:
        change(folder)
    return folder


def retype(folder, dtype):
    tensors = safetensors.torch.load((folder / "model.safetensors").read_bytes())
    (folder / "model.safetensors").write_bytes(safetensors.torch.save({k: v.to(dtype) for k, v in tensors.items()}))
    drop_checksum(folder)


def drop_checksum(folder):
    """A format-1 config (no checksum): the other checks must still hold."""
    config = json.loads((folder / "config.json").read_text())
    config.pop("weights_sha256")
    config["format"] = "citsim-model/1"
    (folder / "config.json").write_text(json.dumps(config))


def poison(folder):
    tensors = safetensors.torch.load((folder / "model.safetensors").read_bytes())
    first = sorted(tensors)[0]
    tensors[first].view(-1)[0] = float("nan")
    (folder / "model.safetensors").write_bytes(safetensors.torch.save(tensors))
    drop_checksum(folder)


def flip_data_byte(folder):
    raw = bytearray((folder / "model.safetensors").read_bytes())
    raw[-100] ^= 0x01
    (folder / "model.safetensors").write_bytes(bytes(raw))


def mislabel(folder):
    config = json.loads((folder / "config.json").read_text())
    config["model"] = "cit"
    (folder / "config.json").write_text(json.dumps(config))


@pytest.mark.parametrize("change, model, message", [
    (lambda f: retype(f, torch.float16), "pip", r"dtype mismatch \[.*file torch.float16, model torch.float32"),
    (lambda f: retype(f, torch.int64), "pip", "dtype mismatch"),
    (poison, "pip", "NaN or infinite values in tensor"),
    (flip_data_byte, "pip", "fail the checksum"),
    (mislabel, "cit", "the spec is not a cit network"),
])
def test_bad_checkpoints_are_refused(files, capsys, change, model, message):
    folder = checkpoint(files / "ckpt", change=change)
    error_line(["eval", "--model", model, "--checkpoint", str(folder), "--data", str(files / "val.citsim")], capsys,
               str(folder), message)


# 6: I/O errors
def test_a_full_disk_during_collect_is_one_line_and_leaves_no_file(tmp_path, capsys, monkeypatch):
    def full(self, n):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(dataset.DatasetWriter, "_write_chunk", full)
    out = tmp_path / "d.citsim"
    error_line(["collect", "--scenario", "merge", "--episodes", "1", "--out", str(out)], capsys, str(out),
               "the disk is full; free space and run the same command again")
    assert list(tmp_path.iterdir()) == []


def test_a_full_disk_keeps_the_previous_report_whole(tmp_path, capsys, monkeypatch):
    argv = ["bench", "--scenarios", "merge", "--planners", "idm", "--episodes", "1", "--workers", "1",
            "--no-recordings", "--out", str(tmp_path)]
    assert citsim(argv, capsys)[0] == 0
    before = (tmp_path / "report.html").read_bytes()
    real = fileio.write_file

    def full(path, data):
        if "report" in str(path):
            real(path, data[:8192])
            raise OSError(errno.ENOSPC, "No space left on device", str(path))
        real(path, data)

    monkeypatch.setattr(fileio, "write_file", full)
    error_line(argv, capsys, "report", "the disk is full")
    assert (tmp_path / "report.html").read_bytes() == before
    assert not [p for p in tmp_path.iterdir() if fileio.is_temporary(p)]


@pytest.mark.parametrize("command", ["run", "train", "bench"])
def test_an_out_folder_that_is_a_file_is_named(files, capsys, command):
    out = files / "taken"
    out.write_text("")
    argv = {
        "run": ["run", "--planner", "idm", "--no-record", "--out", str(out)],
        "train": ["train", "--config", str(files / "c.toml"), "--data", str(files / "train.citsim"), "--val",
                  str(files / "val.citsim"), "--out", str(out)],
        "bench": ["bench", "--scenarios", "merge", "--planners", "idm", "--episodes", "1", "--out", str(out)],
    }[command]
    error_line(argv, capsys, str(out), "is a file, not a folder")


def test_a_dataset_path_that_is_a_folder_is_named(tmp_path, capsys):
    error_line(["collect", "--scenario", "merge", "--episodes", "1", "--out", str(tmp_path)], capsys, str(tmp_path),
               "is a folder where a file was expected")


# 8: scenario files through the command line
def test_a_bad_scenario_value_names_file_and_key(tmp_path, capsys):
    path = tmp_path / "s.toml"
    path.write_text('base = "merge"\ntraffic_speed_mps = [20, inf]\n')
    error_line(["run", "--scenario", str(path), "--planner", "idm", "--out", str(tmp_path / "o")], capsys, str(path),
               "traffic_speed_mps must be")
    assert not (tmp_path / "o").exists()


# 9: results.jsonl
def test_bad_rows_are_set_aside_once_and_the_bench_starts(tmp_path):
    good = {"key": "a", "planner": "idm", "scenario": "merge", "scenario_digest": "d", "traffic": "reactive",
            "seed": 0, "score": 0.5, "schema_version": 1, "provenance": {}}
    text = (encode(good) + json.dumps({**good, "key": ["a", "list"]}) + "\n"
            + encode(good).replace("0.5", "NaN").replace('"a"', '"n"') + encode({**good, "key": "t"})[:25])
    (tmp_path / RESULTS_NAME).write_text(text)
    for _ in range(2):
        with ResultsFile(tmp_path) as results:
            found = results.open()
    assert list(found.rows) == ["a"] and not found.rejected  # the second start finds a clean file
    rejected = [json.loads(line) for line in (tmp_path / REJECTED_NAME).read_text().splitlines()]
    assert [r["line"] for r in rejected] == [2, 3, 4]
    assert "wrong type" in rejected[0]["reason"] and "NaN" in rejected[1]["reason"]


# 10: arguments
@pytest.mark.parametrize("argv, option, message", [
    (["run", "--seed", "-1"], "--seed", r"must be in \[0, 2\*\*32 - 1\], got -1"),
    (["run", "--seed", str(2 ** 32)], "--seed", "must be in"),
    (["run", "--seed", str(2 ** 32 - 1), "--episodes", "2"], "--seed", "pass 2..32 - 1"),
    (["bench", "--seed", str(2 ** 63)], "--seed", "must be in"),
    (["collect", "--scenario", "merge", "--episodes", "1", "--out", "x", "--area-m", "-5"], "--area-m", "finite number"),
    (["collect", "--scenario", "merge", "--episodes", "1", "--out", "x", "--area-m", "nan"], "--area-m", "finite number"),
    (["collect", "--scenario", "merge", "--episodes", "1", "--out", "x", "--max-agents", "1"], "--max-agents",
     "at least 2"),
    (["eval", "--model", "cv", "--data", "x", "--threads", "0"], "--threads", "at least 1"),
    (["eval", "--model", "cv", "--data", "x", "--batch-size", "0"], "--batch-size", "at least 1"),
])
def test_bad_arguments_name_the_option_and_write_nothing(tmp_path, capsys, monkeypatch, argv, option, message):
    monkeypatch.chdir(tmp_path)
    error_line(argv, capsys, option, message)
    assert list(tmp_path.iterdir()) == []


def test_run_with_nan_weights_is_refused_not_labelled_cit(files, capsys):
    folder = checkpoint(files / "ckpt", "cit", change=poison)
    error_line(["run", "--planner", "cit", "--checkpoint", str(folder), "--no-record", "--out", str(files / "o")],
               capsys, str(folder), "NaN or infinite values in tensor")
    assert not (files / "o").exists()


def test_help_of_the_tool_and_of_every_command_prints(capsys):
    from citsim.app.cli import COMMANDS
    for argv in [["--help"]] + [[name, "--help"] for name in COMMANDS]:
        with pytest.raises(SystemExit) as stop:
            main(argv)
        assert stop.value.code == 0, argv
        out = capsys.readouterr().out
        assert "usage: citsim" in out and "%%" not in out, argv  # a "%" in a docstring prints as itself
