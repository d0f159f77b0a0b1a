"""The models shipped in the package: they load with no training and no download, their provenance is
complete, and they predict frames they never saw (rendered here with a seed the training data did not
use): the default on the paper's camera, the camera-aware `wild` through random cameras."""

import json

import numpy as np
import pytest

from bike8d.cli import main
from bike8d.data.coco import load_dataset
from bike8d.data.composite import alpha_blend, procedural_background
from bike8d.geometry.camera import Camera, project
from bike8d.kinematics.pose import T_X, T_Z, THETA_Y, wrap_deg
from bike8d.model.checkpoint import default_weights, read_checkpoint, shipped_weights
from bike8d.predictor import Predictor
from tests.scripts import load_script

HELD_OUT_SEED = 90210  # the shipped model trained on seed 11 (default.json: data_command)
FRAMES = 12
RANDOM_FRAMES = 16


def test_weights_and_provenance():
    path = default_weights()
    assert path.is_file(), f"{path} missing"
    assert path.stat().st_size < 20e6
    prov = json.loads(path.with_suffix(".json").read_text())
    _, meta = read_checkpoint(path)
    assert prov["config"] == meta["config"]  # the provenance describes this very file
    assert prov["bytes"] == path.stat().st_size
    assert len(prov["commit"]) == 40 and "bike8d synth" in prov["data_command"]
    assert "--seed 11" in prov["data_command"] and "bike8d train" in prov["train_command"]
    assert not any(k.startswith("optim.") for k in read_checkpoint(path)[0])  # weights only


@pytest.fixture(scope="module")
def held_out(tmp_path_factory):
    out = tmp_path_factory.mktemp("held_out")
    assert (
        main(
            [
                "synth",
                "--out",
                str(out),
                "--num",
                str(FRAMES),
                "--seed",
                str(HELD_OUT_SEED),
                "--rider-fraction",
                "0.3",
            ]
        )
        == 0
    )
    return load_dataset(str(out))


def test_predicts_held_out_renders(held_out):
    pred = Predictor.from_pretrained()
    rng = np.random.default_rng(0)
    items, samples = [], held_out.samples
    for s in samples:
        from PIL import Image

        rgba = np.asarray(Image.open(s.file_name).convert("RGBA"))
        rgb = alpha_blend(rgba, procedural_background(rng, s.width, s.height))
        items.append((rgb, [s.bbox], s.K, s.image_id))
    preds = [r[0] for r in pred.predict_many(items)]
    yaw = [abs(float(wrap_deg(p["pose8d"]["theta_y"] - s.pose8d[THETA_Y]))) for p, s in zip(preds, samples)]
    tz = [abs(p["pose8d"]["t_z"] - s.pose8d[T_Z]) for p, s in zip(preds, samples)]
    tx = [abs(p["pose8d"]["t_x"] - s.pose8d[T_X]) for p, s in zip(preds, samples)]
    kp = []
    for p, s in zip(preds, samples):
        uv = project(np.asarray(p["keypoints_3d"]), s.K, s.C)
        m = s.keypoints[:, 2] > 0
        kp += list(np.linalg.norm(uv - s.keypoints[:, :2], axis=1)[m] / max(s.bbox[2:]))
    # Shipped model when made (12 frames, this seed): medians 1.4 deg, 0.27 m, 0.022 m, 0.016 box sides.
    # Trivial predictor (domain centres): yaw ~90 deg, t_z ~1.7 m, t_x ~0.5 m.
    assert np.median(yaw) < 10, yaw
    assert np.median(tz) < 0.5, tz
    assert np.median(tx) < 0.06, tx
    assert np.median(kp) < 0.04, np.median(kp)


@pytest.fixture(scope="module")
def held_out_random(tmp_path_factory):
    """Frames through random cameras (docs/data.md), a seed no training or validation set used."""
    out = tmp_path_factory.mktemp("held_out_random")
    argv = ["synth", "--out", str(out), "--num", str(RANDOM_FRAMES), "--seed", str(HELD_OUT_SEED + 1),
            "--camera", "random", "--rider-fraction", "0.3"]
    assert main(argv) == 0
    return load_dataset(str(out))


def _errors_through_each_camera(pred, samples):
    """Median |yaw error| (deg) and median |t_z error| / distance of `pred` on samples, each image read
    with its own camera {K, C, R}."""
    from PIL import Image

    rng = np.random.default_rng(0)
    items = []
    for s in samples:
        rgba = np.asarray(Image.open(s.file_name).convert("RGBA"))
        rgb = alpha_blend(rgba, procedural_background(rng, s.width, s.height))
        items.append((rgb, [s.bbox], Camera(K=s.K, C=s.C, R=s.R, width=s.width, height=s.height), s.image_id))
    preds = [r[0] for r in pred.predict_many(items)]
    yaw = [abs(float(wrap_deg(p["pose8d"]["theta_y"] - s.pose8d[THETA_Y]))) for p, s in zip(preds, samples)]
    tz = [abs(p["pose8d"]["t_z"] - s.pose8d[T_Z]) / np.linalg.norm(s.pose8d[T_X:T_Z + 1] - s.C)
          for p, s in zip(preds, samples)]
    return float(np.median(yaw)), float(np.median(tz))


def test_the_camera_aware_model_is_shipped_and_reads_any_camera(held_out_random):
    path = shipped_weights("wild")
    assert path.is_file() and path.stat().st_size < 10e6  # float16
    prov = json.loads(path.with_suffix(".json").read_text())
    _, meta = read_checkpoint(path)
    assert prov["config"] == meta["config"] and prov["bytes"] == path.stat().st_size
    assert prov["weights_dtype"] == "float16" and len(prov["commit"]) == 40
    assert "--camera random" in prov["data_command"] and "--camera random" in prov[
        "validation_random_cameras"]["data_command"]
    assert meta["config"]["model"]["camera_aware"] and meta["config"]["model"]["fit_flip"]
    wild, default = Predictor.from_pretrained(name="wild"), Predictor.from_pretrained()
    yaw, tz = _errors_through_each_camera(wild, held_out_random.samples)
    yaw0, tz0 = _errors_through_each_camera(default, held_out_random.samples)
    # When shipped (these frames): wild medians 2.6 deg, 2.2 % of the distance; the fixed-camera default
    # 22 deg, 26 %. Trivial predictor (domain centres): yaw ~90 deg.
    assert yaw < 8 and tz < 0.06, (yaw, tz)
    assert yaw < yaw0 / 2 and tz < tz0 / 2, (yaw, yaw0, tz, tz0)


def test_an_unknown_shipped_name_is_refused_with_the_known_ones():
    from bike8d.errors import Bike8dError

    with pytest.raises(Bike8dError, match=r"nope.safetensors is missing \(shipped: default, keypoints, wild"):
        Predictor.from_pretrained(name="nope")


def test_the_two_models_picture(held_out_random, tmp_path):
    """scripts/camera_models.py (docs/camera-models.jpg): one row a frame, the two models side by side."""
    from PIL import Image

    mod = load_script("scripts/camera_models.py")
    root, out = held_out_random.root, tmp_path / "pic.jpg"
    mod.main(["--data", root, "--out", str(out), "--rows", "2", "--elevation", "-90", "--min-width", "10"])
    w, h = Image.open(out).size
    assert (w, h) in ((2 * mod.HEIGHT, 2 * mod.HEIGHT), (2 * mod.HEIGHT, mod.HEIGHT))
    with pytest.raises(SystemExit, match="no frame"):
        mod.main(["--data", root, "--out", str(tmp_path / "none.jpg"), "--elevation", "89"])


def fake_detector_features(path, size=192):
    """An ONNX file shaped as scripts/get_detector.py --features writes it (maps of 128, 192 and 256
    channels at strides 4, 8, 16 of a size x size input, the metadata's input scaling) with made-up
    weights: enough to load and run the shipped `keypoints` model, not to judge it."""
    import onnx
    import torch

    class Maps(torch.nn.Module):
        def __init__(self):
            super().__init__()
            torch.manual_seed(0)
            self.c = torch.nn.ModuleList(torch.nn.Conv2d(3, c, 1) for c in (128, 192, 256))

        def forward(self, x):
            return tuple(torch.relu(conv(torch.nn.functional.avg_pool2d(x, s)))
                         for conv, s in zip(self.c, (4, 8, 16)))

    torch.onnx.export(Maps(), torch.zeros(1, 3, size, size), str(path), input_names=["images"],
                      output_names=["s4", "s8", "s16"], dynamo=False)
    model = onnx.load(str(path))
    onnx.helper.set_model_props(model, {"bike8d.input_mean": "0", "bike8d.input_std": "255"})
    onnx.save(model, str(path))
    return path


def test_the_keypoint_model_needs_the_detector_maps_then_changes_the_answer(tmp_path, monkeypatch):
    from bike8d.errors import Bike8dError

    pytest.importorskip("onnxruntime")
    monkeypatch.setenv("HOME", str(tmp_path))  # no ~/.cache/bike8d/detector/centernet-features.onnx here
    monkeypatch.delenv("BIKE8D_ISNET_MODEL", raising=False)
    prov = json.loads(shipped_weights("keypoints").with_suffix(".json").read_text())
    assert prov["config"]["model"]["isnet_model"] == "~/.cache/bike8d/detector/centernet-features.onnx"
    assert prov["weights_dtype"] == "float16" and len(prov["commit"]) == 40
    missing = r"centernet-features.onnx.*no such file.*get_detector.py --features"
    with pytest.raises(Bike8dError, match=missing):
        Predictor.from_pretrained(keypoint_model="keypoints")
    monkeypatch.setenv("BIKE8D_ISNET_MODEL", str(fake_detector_features(tmp_path / "maps.onnx")))
    paired, alone = Predictor.from_pretrained(keypoint_model="keypoints"), Predictor.from_pretrained()
    assert paired.meta["keypoint_model"].endswith("keypoints.safetensors")
    rgb = np.random.default_rng(0).integers(0, 255, (240, 320, 3), dtype=np.uint8)
    a, b = (p.predict(rgb, [[40, 40, 200, 150]])[0] for p in (alone, paired))
    assert not np.allclose(a["keypoints_2d"], b["keypoints_2d"])  # the second model's keypoints
