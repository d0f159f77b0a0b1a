"""scripts/ship_model.py: a checkpoint file shipped under a name, in float16; --reship: the shipped model's
test-time fit changed, its weights and training provenance kept, the change and the new measurements
recorded."""

import json
import sys

import pytest
import torch

from bike8d.errors import Bike8dError
from bike8d.model.checkpoint import read_checkpoint, save_checkpoint
from bike8d.model.config import NetworkConfig, update
from bike8d.model.network import build_network
from tests.model.toydata import BASE_KEYPOINTS, TINY_MODEL
from tests.scripts import load_script

NEW_PRIOR = [30.0, 8.0, 2.5, 8.0, 1.5, 0.05, 0.04, 0.5]


@pytest.fixture()
def shipped(tmp_path, monkeypatch):
    mod = load_script("scripts/ship_model.py")
    dest = tmp_path / "default.safetensors"
    monkeypatch.setattr(mod, "shipped_weights", lambda name: tmp_path / f"{name}.safetensors")
    torch.manual_seed(0)
    net = build_network(update(NetworkConfig(), TINY_MODEL, "test"), torch.tensor(BASE_KEYPOINTS))
    config = {"model": dict(TINY_MODEL), "train": {"epochs": 2}}
    save_checkpoint(dest, net, config)
    prov = {"commit": "a" * 40, "data_command": "bike8d synth ...", "train_command": "bike8d train ...",
            "training": {"steps": 936}, "validation": {"mae": {"theta_y": 17.0}}, "config": config}
    dest.with_suffix(".json").write_text(json.dumps(prov))
    (tmp_path / "metrics.json").write_text(json.dumps({"n": 12, "mae": {"theta_y": 16.5}, "add": 0.4}))
    (tmp_path / "real.json").write_text(json.dumps({"cyclist": {"heading_error_median": 22.0}}))
    return mod, tmp_path


def run(mod, *argv):
    old, sys.argv = sys.argv, ["ship_model.py", *argv]
    try:
        mod.main()
    finally:
        sys.argv = old


def reship(mod, tmp, *extra):
    run(mod, "--reship", "--metrics", str(tmp / "metrics.json"), "--real-benchmark", str(tmp / "real.json"),
        *extra)


def test_a_checkpoint_file_shipped_by_name_in_half_precision(shipped):
    mod, tmp = shipped
    src = tmp / "blend.safetensors"
    (tmp / "default.safetensors").rename(src)
    (tmp / "rand.json").write_text(json.dumps({"n": 5, "mae": {"theta_y": 6.0}}))
    with pytest.raises(SystemExit):  # a file has no run's metrics.json: they must be given
        run(mod, str(src), "--name", "wild", "--data-command", "bike8d synth ...", "--train-command", "...",
            "--commit", "b" * 40)
    run(mod, str(src), "--name", "wild", "--half", "--data-command", "bike8d synth ...", "--train-command",
        "bike8d train ...", "--commit", "b" * 40, "--metrics", str(tmp / "metrics.json"), "--metrics-random",
        str(tmp / "rand.json"), "--random-data-command", "bike8d synth --camera random", "--set",
        "model.fit_flip=true")
    dest = tmp / "wild.safetensors"
    from safetensors.torch import load_file

    stored, original = load_file(str(dest)), load_file(str(src))
    assert all(v.dtype == torch.float16 for k, v in stored.items() if original[k].is_floating_point())
    assert dest.stat().st_size < 0.6 * src.stat().st_size
    tensors, meta = read_checkpoint(dest)  # read back as float32, the float16 rounding of the original
    for k, v in tensors.items():
        assert v.dtype == original[k].dtype
        if v.is_floating_point():
            assert torch.equal(v, original[k].half().float())
    assert meta["config"]["model"]["fit_flip"] is True
    prov = json.loads((tmp / "wild.json").read_text())
    assert prov["weights_dtype"] == "float16" and prov["bytes"] == dest.stat().st_size
    assert prov["validation"]["mae"] == {"theta_y": 16.5}
    assert prov["validation_random_cameras"]["mae"] == {"theta_y": 6.0}
    assert prov["validation_random_cameras"]["split"] == "all" and "training" not in prov
    assert prov["validation_random_cameras"]["data_command"] == "bike8d synth --camera random"
    # a fit change later keeps the weights as they are stored
    reship(mod, tmp, "--name", "wild", "--set", "model.fit_flip=false", "--why", "speed")
    assert load_file(str(dest)).keys() == stored.keys()
    assert all(torch.equal(v, stored[k]) for k, v in load_file(str(dest)).items())
    assert read_checkpoint(dest)[1]["config"]["model"]["fit_flip"] is False
    reship(mod, tmp, "--name", "wild", "--set", "model.fit_flip=true", "--why", "back",
           "--metrics-random", str(tmp / "rand.json"))  # the random-camera set stays described
    again = json.loads((tmp / "wild.json").read_text())["validation_random_cameras"]
    assert again["split"] == "all" and again["data_command"] == "bike8d synth --camera random"


def test_reship_changes_the_fit_and_keeps_weights_and_provenance(shipped):
    mod, tmp = shipped
    before, _ = read_checkpoint(tmp / "default.safetensors")
    reship(mod, tmp, "--set", f"model.fit_pose_prior={NEW_PRIOR}", "--why", "photos' heading")
    after, meta = read_checkpoint(tmp / "default.safetensors")
    assert before.keys() == after.keys() and all(torch.equal(before[k], after[k]) for k in before)
    assert meta["config"]["model"]["fit_pose_prior"] == NEW_PRIOR
    assert meta["config"]["train"] == {"epochs": 2}
    prov = json.loads((tmp / "default.json").read_text())
    assert prov["config"] == meta["config"] and prov["bytes"] == (tmp / "default.safetensors").stat().st_size
    assert prov["commit"] == "a" * 40 and prov["training"] == {"steps": 936}  # the training is unchanged
    assert prov["validation"]["mae"] == {"theta_y": 16.5}
    assert prov["validation"]["backgrounds"] == "procedural"
    assert prov["real_photos"]["cyclist"]["heading_error_median"] == 22.0
    (change,) = prov["inference_changes"]
    assert change["set"] == [f"model.fit_pose_prior={NEW_PRIOR}"] and change["why"] == "photos' heading"


def test_reship_refuses_weight_changes_and_missing_reasons(shipped):
    mod, tmp = shipped
    with pytest.raises(Bike8dError, match="only model.fit_"):
        reship(mod, tmp, "--set", "model.conv_widths=[8,8]", "--why", "x")
    with pytest.raises(SystemExit):
        reship(mod, tmp, "--set", f"model.fit_pose_prior={NEW_PRIOR}")  # no --why
    _, meta = read_checkpoint(tmp / "default.safetensors")
    assert meta["config"]["model"] == TINY_MODEL  # nothing written
