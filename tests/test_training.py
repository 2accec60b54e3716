"""Training: config files, a tiny run that learns, resuming, and checkpoints that refuse bad files."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from citsim.models.checkpoint import CheckpointError, load_model, save_model
from citsim.models.network import ConditionalNet
from citsim.models.specs import model_spec
from citsim.predictors.registry import load_predictor
from citsim.training import loop
from citsim.training.config import ConfigError, TrainSettings, load_config
from citsim.training.data import sample_scene
from citsim.training.losses import lateral_weights
from citsim.training.synthetic import synthetic_samples
from envs.dataset import DatasetWriter, sample_fields

SMALL_SPEC = """
[model.spec]
conv_dim = 8
enc_dim = 16
grid_embed = 8
grid_dim = 4
attn_dim = 8
trans_dim = 4
intention_dim = 16
dec_hidden = 16
"""


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    folder = tmp_path_factory.mktemp("data")
    for name, n, seed in (("train", 64, 0), ("val", 16, 1)):
        with DatasetWriter(folder / f"{name}.citsim", sample_fields(8), {"seeds": [seed]}) as w:
            w.append(synthetic_samples(n, seed))
    return folder


def write_config(path, model="cit", **train):
    lines = [f'[model]\nname = "{model}"', SMALL_SPEC, "[train]"]
    lines += [f"{k} = {json.dumps(v)}" for k, v in {"batch_size": 16, "mse_epochs": 1, "nll_epochs": 2,
                                                    **train}.items()]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_tiny_training_run_lowers_the_loss(data, tmp_path):
    cfg = load_config(write_config(tmp_path / "c.toml", "cit", mse_epochs=0, nll_epochs=4, patience=10,
                                   learning_rate=0.003))
    summary = loop.train(cfg, data / "train.citsim", data / "val.citsim", tmp_path / "run", progress=False)
    log = [json.loads(line) for line in (tmp_path / "run" / loop.LOG_FILE).read_text().splitlines()]
    assert [r["epoch"] for r in log] == [1, 2, 3, 4]
    assert log[-1]["train_loss"] < log[0]["train_loss"]
    assert log[-1]["val_nll"] < log[0]["val_nll"]
    assert summary["best_epoch"] is not None
    name, net, config = load_model(tmp_path / "run")
    assert name == "cit" and config["data"]["train"][0]["metadata"] == {"seeds": [0]}


def test_resumed_run_ends_where_an_uninterrupted_one_does(data, tmp_path, monkeypatch):
    cfg = load_config(write_config(tmp_path / "c.toml", "cit_v2", patience=10))
    loop.train(cfg, data / "train.citsim", data / "val.citsim", tmp_path / "full", progress=False)

    real_epoch, calls = loop.train_epoch, []

    def interrupted(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real_epoch(*args, **kwargs)

    monkeypatch.setattr(loop, "train_epoch", interrupted)
    with pytest.raises(KeyboardInterrupt):
        loop.train(cfg, data / "train.citsim", data / "val.citsim", tmp_path / "resumed", progress=False)
    monkeypatch.setattr(loop, "train_epoch", real_epoch)
    loop.train(cfg, data / "train.citsim", data / "val.citsim", tmp_path / "resumed", progress=False)
    a, b = load_model(tmp_path / "full" / "last")[1], load_model(tmp_path / "resumed" / "last")[1]
    for (key, x), y in zip(a.state_dict().items(), b.state_dict().values()):
        torch.testing.assert_close(x, y, msg=key)


def test_a_run_folder_of_another_config_is_refused(data, tmp_path):
    out = tmp_path / "run"
    loop.train(load_config(write_config(tmp_path / "a.toml", "cslstm", nll_epochs=1)), data / "train.citsim",
               data / "val.citsim", out, progress=False)
    other = load_config(write_config(tmp_path / "b.toml", "cslstm", nll_epochs=1, learning_rate=0.01))
    with pytest.raises(CheckpointError, match="another config"):
        loop.train(other, data / "train.citsim", data / "val.citsim", out, progress=False)


def test_learning_rate_holds_through_mse_then_decays_per_nll_epoch(tmp_path):
    s = TrainSettings(learning_rate=1e-3, lr_decay=0.5, mse_epochs=2)
    assert [loop.epoch_learning_rate(s, e) for e in range(5)] == pytest.approx([1e-3, 1e-3, 1e-3, 5e-4, 2.5e-4])
    with pytest.raises(ConfigError, match=r"lr_decay must be in \(0, 1\]"):
        load_config(write_config(tmp_path / "c.toml", "cit", lr_decay=1.5))


def test_crashed_vehicles_are_trained_on_whole_or_cut_at_their_crash_not_both(tmp_path):
    assert load_config(write_config(tmp_path / "a.toml", "cit", cut_at_crash=True)).train.cut_at_crash
    with pytest.raises(ConfigError, match="crashed and cut_at_crash exclude each other"):
        load_config(write_config(tmp_path / "b.toml", "cit", crashed=True, cut_at_crash=True))


def test_config_errors_name_the_key(tmp_path):
    bad = write_config(tmp_path / "c.toml", "cit", epochs=3)
    with pytest.raises(ConfigError, match=r"unknown \[train\] key\(s\) \['epochs'\]"):
        load_config(bad)
    (tmp_path / "d.toml").write_text('[model]\nname = "citt"\n')
    with pytest.raises(ConfigError, match="valid: cit, cit_v1"):
        load_config(tmp_path / "d.toml")
    (tmp_path / "e.toml").write_text('[model]\nname = "cit"\n[train]\nbatch_size = "big"\n')
    with pytest.raises(ConfigError, match="batch_size must be int"):
        load_config(tmp_path / "e.toml")


def _saved(tmp_path, name="pip"):
    torch.manual_seed(0)
    save_model(tmp_path / "ckpt", name, ConditionalNet(model_spec(name)))
    return tmp_path / "ckpt"


def test_checkpoint_round_trip_through_the_registry(tmp_path):
    folder = _saved(tmp_path)
    predictor = load_predictor("pip", folder)
    assert predictor.name == "pip" and predictor.conditional
    with pytest.raises(CheckpointError, match="holds model 'pip', not 'cit'"):
        load_predictor("cit", folder)
    with pytest.raises(ValueError, match="unknown predictor 'cits'; valid: cv, cit"):
        load_predictor("cits")


def test_checkpoint_whose_config_does_not_match_the_weights_is_refused(tmp_path):
    folder = _saved(tmp_path)
    config = json.loads((folder / "config.json").read_text())
    config["spec"]["dec_hidden"] = 64
    (folder / "config.json").write_text(json.dumps(config))
    with pytest.raises(CheckpointError, match=r"shape mismatch \['decoder"):
        load_model(folder)
    config["spec"]["use_future"] = False
    config["spec"]["interaction"] = "none"
    config["spec"]["dec_hidden"] = 128
    (folder / "config.json").write_text(json.dumps(config))
    with pytest.raises(CheckpointError, match="the spec is not a pip network .use_future is False"):
        load_model(folder)
    config["model"], config["spec"] = "cslstm", model_spec("cslstm").to_dict()  # PiP's weights labelled cslstm
    (folder / "config.json").write_text(json.dumps(config))
    with pytest.raises(CheckpointError, match=r"unexpected tensors \[.fusion"):
        load_model(folder)


def test_truncated_or_foreign_weights_are_refused(tmp_path):
    folder = _saved(tmp_path)
    weights = folder / "model.safetensors"
    raw = weights.read_bytes()
    weights.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(CheckpointError, match="truncated"):
        load_model(folder)
    weights.write_bytes(b"\x80\x04pickle, not safetensors")
    with pytest.raises(CheckpointError, match="unreadable"):
        load_model(folder)


def test_predictions_are_deterministic(tmp_path):
    folder = _saved(tmp_path, "cit")
    d = synthetic_samples(1, seed=5)
    scene = sample_scene(d, 0)
    plans = np.zeros((2, 5, 2)) + np.arange(1, 6)[None, :, None] * [[20.0, 0.0]]
    a = load_predictor("cit", folder).predict(scene, plans)
    b = load_predictor("cit", folder).predict(scene, plans)
    np.testing.assert_array_equal(a.mean, b.mean)


@pytest.mark.parametrize("name", ["cit", "cit_v5", "pip", "cslstm"])
def test_shipped_weights_load_and_predict(name):
    d = synthetic_samples(1, seed=2)
    scene = sample_scene(d, 0)
    plans = np.arange(1, 6)[None, :, None] * np.array([[[25.0, 0.0]], [[20.0, 0.8]]])
    pred = load_predictor(name).predict(scene, plans)
    assert pred.mean.shape == (2, scene.num_agents - 1, 6, 25, 2)
    assert np.all(np.isfinite(pred.mean)) and np.all(pred.sigma > 0)
    np.testing.assert_allclose(pred.mode_prob.sum(-1), 1.0, rtol=1e-5)


@pytest.mark.parametrize("line, message", [
    ("learning_rate = nan", "learning_rate must be a finite number >= 0, got nan"),
    ("learning_rate = 0", "learning_rate, grad_clip and max_minutes must be > 0"),
    ("rough_prob = 1.5", "rough_prob in \\[0, 1\\]"),
])
def test_training_numbers_must_be_finite_and_in_range(tmp_path, line, message):
    (tmp_path / "c.toml").write_text(f'[model]\nname = "cit"\n[train]\n{line}\n')
    with pytest.raises(ConfigError, match=message):
        load_config(tmp_path / "c.toml")


@pytest.mark.parametrize("line, message", [
    ('conv_dim = "big"', r"\[model.spec\] conv_dim must be a positive int, got 'big'"),
    ("conv_dim = 0", "conv_dim must be a positive int"),
    ("use_iie = 1", "use_iie must be a bool"),
    ("sigma_floor_growth = inf", "sigma_floor_growth must be a float >= 0"),
])
def test_spec_overrides_must_have_the_settings_type(tmp_path, line, message):
    (tmp_path / "c.toml").write_text(f'[model]\nname = "cit"\n[model.spec]\n{line}\n')
    with pytest.raises(ConfigError, match=message):
        load_config(tmp_path / "c.toml")


def test_a_non_finite_validation_nll_stops_training_with_a_clear_error(data, tmp_path, monkeypatch):
    cfg = load_config(write_config(tmp_path / "c.toml", "cslstm", mse_epochs=0, nll_epochs=1))
    monkeypatch.setattr(loop, "evaluate", lambda *args, **kwargs: {"nll": [float("nan")]})
    with pytest.raises(loop.TrainingDiverged, match="epoch 1: the validation NLL is nan"):
        loop.train(cfg, data / "train.citsim", data / "val.citsim", tmp_path / "run", progress=False)
    assert not (tmp_path / "run" / "model.safetensors").exists()


def test_lateral_weights_balance_the_rare_classes():
    prior = np.array([0.9, 0.06, 0.04])
    balanced = lateral_weights(prior, 1.0).numpy()
    np.testing.assert_allclose(balanced * prior, [1 / 3] * 3, rtol=1e-6)  # every class weighs the same in all
    np.testing.assert_allclose(lateral_weights(prior, 0.0).numpy(), [1.0] * 3)  # PiP's unweighted loss
    half = lateral_weights(np.array([0.95, 0.05, 0.0]), 0.5).numpy()
    assert half[2] == 0.0 and (half * [0.95, 0.05, 0.0]).sum() == pytest.approx(1.0)


def _truth(future, lateral):
    from citsim.training.data import Truth

    n = len(future)
    return Truth(future=future, future_mask=torch.ones(n, 25, dtype=torch.bool), lateral=lateral,
                 longitudinal=torch.zeros(n, dtype=torch.long))


def test_counterfactual_loss_scores_the_change_between_branches_not_the_shared_error():
    from citsim.training.data import Truth
    from citsim.training.losses import counterfactual_loss, mse_loss

    gen = torch.Generator().manual_seed(0)
    keys = torch.tensor([0, 1, 0, 2, 1, 0])  # vehicle-in-state keys: rows 0, 2, 5 one vehicle in three branches
    future = torch.randn(6, 25, 2, generator=gen) * 5
    shared_error = torch.randn(3, 25, 2, generator=gen) * 3  # what the history alone gets wrong, per key
    mean = torch.randn(1, 6, 6, 25, 2, generator=gen)
    lateral = torch.tensor([0, 1, 2, 0, 1, 0])
    truth = _truth(future, lateral)
    picked = future + shared_error[keys]  # the true maneuver's mode: right change, shared error
    mean[0, torch.arange(6), lateral * 2] = picked
    out = {"mean": mean, "sigma": torch.ones(1, 6, 6, 25, 2), "rho": torch.zeros(1, 6, 6, 25)}
    assert counterfactual_loss(out, truth, keys).item() == pytest.approx(0.0, abs=1e-9)
    assert mse_loss(out, truth).item() > 1.0
    mean[0, 2, lateral[2] * 2] += 1.0  # row 2's change against rows 0 and 5: each pair (0, 2), (2, 5) is off by (1, 1)
    expected = (2 * 2.0) / 3  # 3 pairs (0, 2), (2, 5), (1, 4); squared error 2 m^2 per frame in two of them
    assert counterfactual_loss(out, truth, keys).item() == pytest.approx(expected, rel=1e-6)
    assert counterfactual_loss(out, truth, torch.arange(6)).item() == 0.0  # no pair, no loss
    cut = Truth(truth.future, truth.future_mask.clone(), truth.lateral, truth.longitudinal)
    cut.future_mask[2, 10:] = False  # row 2's truth ends at a crash after 2 s
    mean[0, 2, lateral[2] * 2, 10:] += 50.0  # what it predicts beyond the crash is not scored
    known = 2 * 2.0 * 10 + 0.0  # the pairs with row 2 count its first 10 frames only
    assert counterfactual_loss(out, cut, keys).item() == pytest.approx(known / (10 + 10 + 25), rel=1e-6)


def test_grouped_order_keeps_each_branching_state_together():
    from citsim.training.data import grouped_order, state_keys

    arrays = {"source": np.array([0, 0, 0, 1, 1, 0, 1]), "group": np.array([5, 7, 5, 5, 5, 7, 9]),
              "agent_id": np.array([[0, 3], [0, 3], [0, 3], [0, 3], [0, 4], [0, 3], [0, 3]])}
    order = grouped_order(arrays, np.random.default_rng(1))
    assert sorted(order) == list(range(7))
    states = [(arrays["source"][i], arrays["group"][i]) for i in order]
    runs = [s for i, s in enumerate(states) if i == 0 or s != states[i - 1]]
    assert len(runs) == len(set(runs)) == 4  # every state's samples sit next to each other
    batch = SimpleNamespace(target_scene=torch.arange(7), target_agent=torch.ones(7, dtype=torch.long))
    keys = state_keys(arrays, np.arange(7), batch).numpy()
    assert keys[0] == keys[2] and keys[1] == keys[5]  # same vehicle, same state (file 0, group 5 / 7)
    assert len({keys[0], keys[3], keys[4], keys[1], keys[6]}) == 5  # another file, vehicle or state


def test_training_with_the_counterfactual_loss_runs_and_records_it(data, tmp_path):
    cfg = load_config(write_config(tmp_path / "c.toml", "cit", mse_epochs=1, nll_epochs=1,
                                   counterfactual_weight=0.25))
    assert cfg.train.counterfactual_weight == 0.25
    summary = loop.train(cfg, data / "train.citsim", data / "val.citsim", tmp_path / "run", progress=False)
    assert summary["epochs_done"] == 2
    _, _, config = load_model(tmp_path / "run")
    assert config["train"]["counterfactual_weight"] == 0.25
