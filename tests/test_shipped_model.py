"""The model shipped in the package: it loads with no training and no download, its provenance is
complete, and it predicts frames it never saw (rendered here with a seed the training data did not use)."""

import json

import numpy as np
import pytest

from bike8d.cli import main
from bike8d.data.coco import load_dataset
from bike8d.data.composite import alpha_blend, procedural_background
from bike8d.geometry.camera import project
from bike8d.kinematics.pose import T_X, T_Z, THETA_Y, wrap_deg
from bike8d.model.checkpoint import default_weights, read_checkpoint
from bike8d.predictor import Predictor

HELD_OUT_SEED = 90210  # the shipped model trained on seed 11 (default.json: data_command)
FRAMES = 12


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
