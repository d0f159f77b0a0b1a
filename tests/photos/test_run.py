"""`bike8d predict` end to end on a tiny random network: outputs, their fields, errors that name the
offender while the other photos are still predicted, and batching that changes nothing."""

import json

import numpy as np
import pytest
import torch
from PIL import Image

from bike8d.cli import main
from bike8d.model.checkpoint import save_checkpoint
from bike8d.model.config import NetworkConfig, update
from bike8d.model.network import build_network
from bike8d.predictor import Predictor
from tests.model.toydata import BASE_KEYPOINTS, TINY_MODEL

FIELDS = {
    "image_id",
    "bbox",
    "pose8d",
    "keypoints_3d",
    "keypoints_2d",
    "heading",
    "file_name",
    "score",
    "box_kind",
    "heading_deg",
    "pose_camera",
}


# The default's heads (heatmaps, axial pairs, the test-time fit) on a tiny network.
MODEL = {
    **TINY_MODEL,
    "keypoint_head": "heatmap",
    "keypoint_pairs": "axial",
    "fit_articulation": ["theta_p"],
    "fit_pose": True,
}


@pytest.fixture(scope="module")
def tiny_model(tmp_path_factory):
    torch.manual_seed(0)
    kappa_mu = torch.tensor(BASE_KEYPOINTS, dtype=torch.float32)
    net = build_network(update(NetworkConfig(), MODEL, "test"), kappa_mu)
    path = tmp_path_factory.mktemp("model") / "tiny.safetensors"
    save_checkpoint(path, net, {"model": MODEL})
    return path


def photo(path, size=(160, 120), seed=0):
    a = np.random.default_rng(seed).integers(0, 255, (size[1], size[0], 3), dtype=np.uint8)
    Image.fromarray(a).save(path)


def test_folder_with_bad_photos_and_missing_names(tmp_path, tiny_model, capsys):
    d = tmp_path / "photos"
    d.mkdir()
    photo(d / "good.jpg")
    photo(d / "two.png", (90, 200), seed=1)
    (d / "bad.jpg").write_bytes(b"\xff\xd8 garbage")
    dets = [
        {"file_name": "good.jpg", "bbox": [10, 10, 100, 80], "score": 0.8, "category_id": 2},
        {"file_name": "two.png", "bbox": [5, 50, 60, 90], "category_id": 2},
        {"file_name": "two.png", "bbox": [5, 50, 0, 90], "category_id": 2},  # zero area
        {"file_name": "bad.jpg", "bbox": [1, 1, 5, 5], "category_id": 2},
        {"file_name": "gone.jpg", "bbox": [1, 1, 5, 5], "category_id": 2},
    ]
    (tmp_path / "d.json").write_text(json.dumps(dets))
    out = tmp_path / "out"
    rc = main(
        [
            "predict",
            str(d),
            "--detections",
            str(tmp_path / "d.json"),
            "--out",
            str(out),
            "--model",
            str(tiny_model),
            "--fov",
            "60",
        ]
    )
    assert rc == 2
    err = capsys.readouterr().err
    assert "3 problem(s)" in err
    run = json.loads((out / "run.json").read_text())
    assert any("gone.jpg" in e and "not among the photos" in e for e in run["errors"])
    assert any("bad.jpg" in e for e in run["errors"]) and any(
        "box 1" in e and "zero area" in e for e in run["errors"]
    )
    preds = json.loads((out / "predictions.json").read_text())
    assert [p["file_name"] for p in preds] == ["good.jpg", "two.png"]
    assert FIELDS <= set(preds[0]) and preds[0]["score"] == 0.8 and preds[1]["score"] is None
    assert all(p["box_kind"] == "cyclist" for p in preds)
    for p in preds:  # pose_camera = (R, T - C) for the SPEC camera
        T = np.array([p["pose8d"][k] for k in ("t_x", "t_y", "t_z")])
        assert np.allclose(p["pose_camera"]["t"], T - [0, -0.75, -12])
    assert {im["camera_source"] for im in run["images"]} == {"fov"}
    assert (out / "good.png").is_file() and (out / "two.png").is_file()
    assert not [f for f in out.iterdir() if f.name.startswith(".tmp")]  # nothing half-written


def test_single_photo_box_and_no_vis(tmp_path, tiny_model):
    photo(tmp_path / "p.jpg")
    out = tmp_path / "o"
    assert (
        main(
            [
                "predict",
                str(tmp_path / "p.jpg"),
                "--box",
                "10,10,100,80",
                "--box",
                "50,20,60,60",
                "--out",
                str(out),
                "--model",
                str(tiny_model),
                "--no-vis",
                "--box-kind",
                "bicycle",
            ]
        )
        == 0
    )
    preds = json.loads((out / "predictions.json").read_text())
    assert len(preds) == 2 and preds[0]["bbox"] == [10, 10, 100, 80] and preds[0]["box_kind"] == "bicycle"
    assert not list(out.glob("*.png"))


def test_box_source_errors(tmp_path, tiny_model, capsys):
    photo(tmp_path / "a.jpg")
    photo(tmp_path / "b.jpg")
    assert main(["predict", str(tmp_path), "--out", str(tmp_path / "o"), "--model", str(tiny_model)]) == 2
    assert "no boxes: give --box" in capsys.readouterr().err
    assert main(["predict", str(tmp_path), "--box", "1,1,5,5", "--out", str(tmp_path / "o")]) == 2
    assert "--box is for a single photo" in capsys.readouterr().err
    assert (
        main(
            [
                "predict",
                str(tmp_path / "a.jpg"),
                "--box",
                "1,1,5,5",
                "--out",
                str(tmp_path / "o"),
                "--model",
                str(tmp_path / "none.safetensors"),
            ]
        )
        == 2
    )
    assert "none.safetensors not found" in capsys.readouterr().err


def test_folder_detections_file_is_used_by_default(tmp_path, tiny_model):
    photo(tmp_path / "a.jpg")
    (tmp_path / "detections.json").write_text(json.dumps([{"file_name": "a.jpg", "bbox": [1, 2, 50, 40]}]))
    out = tmp_path / "o"
    assert main(["predict", str(tmp_path), "--out", str(out), "--model", str(tiny_model), "--no-vis"]) == 0
    assert json.loads((out / "predictions.json").read_text())[0]["bbox"] == [1, 2, 50, 40]


def test_the_built_detector_is_used_when_no_boxes_are_given(tmp_path, tiny_model, monkeypatch, capsys):
    from tests.photos.test_detector import export

    photo(tmp_path / "a.jpg", size=(128, 128))
    rows = np.array([[[10, 20, 50, 60, 0.8, 1]]], np.float32)  # one bicycle, input 64 px = photo / 2
    det = export(tmp_path, rows, 64)
    out = tmp_path / "o"
    args = ["predict", str(tmp_path / "a.jpg"), "--out", str(out), "--model", str(tiny_model), "--no-vis",
            "--box-kind", "bicycle"]
    monkeypatch.setattr("bike8d.photos.detector.DEFAULT_DETECTOR", str(det))  # where the script writes it
    assert main(args) == 0
    [p] = json.loads((out / "predictions.json").read_text())
    assert np.allclose(p["bbox"], [20, 40, 80, 80]) and p["score"] == pytest.approx(0.8)
    assert json.loads((out / "run.json").read_text())["box_source"] == "--detector"
    # --detector-tiles reaches the detector: on a wide photo each of its 4 tiles sees the bicycle too
    photo(tmp_path / "wide.jpg", size=(256, 96))
    wide = ["predict", str(tmp_path / "wide.jpg"), "--out", str(out), "--model", str(tiny_model), "--no-vis",
            "--box-kind", "bicycle", "--detector", str(det)]
    assert main(wide) == 0 and len(json.loads((out / "predictions.json").read_text())) == 1
    assert main([*wide, "--detector-tiles"]) == 0
    assert len(json.loads((out / "predictions.json").read_text())) > 1
    monkeypatch.setenv("BIKE8D_DETECTOR", str(tmp_path / "gone.onnx"))  # a named one must exist
    assert main(args) == 2
    assert "$BIKE8D_DETECTOR " in (err := capsys.readouterr().err) and "gone.onnx: no such file" in err


def test_a_second_model_for_the_keypoints(tmp_path, tiny_model):
    photo(tmp_path / "a.jpg")
    out = tmp_path / "o"
    base = ["predict", str(tmp_path / "a.jpg"), "--box", "10,10,100,80", "--out", str(out), "--no-vis",
            "--model", str(tiny_model)]
    assert main(base) == 0
    alone = json.loads((out / "predictions.json").read_text())[0]
    torch.manual_seed(5)
    other = tmp_path / "other.safetensors"
    save_checkpoint(other, build_network(update(NetworkConfig(), MODEL, "test"),
                                         torch.tensor(BASE_KEYPOINTS, dtype=torch.float32)), {"model": MODEL})
    assert main([*base, "--keypoint-model", str(other)]) == 0
    paired = json.loads((out / "predictions.json").read_text())[0]
    assert json.loads((out / "run.json").read_text())["keypoint_model"] == str(other)
    assert not np.allclose(alone["keypoints_2d"], paired["keypoints_2d"])


def test_a_coco_dataset_gives_its_image_ids(tmp_path, tiny_model):
    photo(tmp_path / "a.jpg")
    photo(tmp_path / "b.jpg", seed=2)
    doc = {
        "images": [
            {"id": 40, "file_name": "b.jpg", "width": 160, "height": 120},
            {"id": 7, "file_name": "a.jpg", "width": 160, "height": 120},
        ],
        "annotations": [
            {
                "id": 1,
                "image_id": 40,
                "category_id": 1,
                "bbox": [5, 5, 80, 60],
                "keypoints": [0] * 33,
                "num_keypoints": 0,
                "area": 1,
                "iscrowd": 0,
            }
        ],
        "categories": [{"id": 1, "name": "bicycle"}],
    }
    (tmp_path / "annotations.json").write_text(json.dumps(doc))
    out = tmp_path / "o"
    assert (
        main(
            [
                "predict",
                str(tmp_path),
                "--detections",
                str(tmp_path / "annotations.json"),
                "--out",
                str(out),
                "--model",
                str(tiny_model),
                "--no-vis",
            ]
        )
        == 0
    )
    [p] = json.loads((out / "predictions.json").read_text())
    assert p["image_id"] == 40 and p["file_name"] == "b.jpg"
    ids = {im["file_name"]: im["id"] for im in json.loads((out / "run.json").read_text())["images"]}
    assert ids == {"a.jpg": 7, "b.jpg": 40}


def test_batching_changes_nothing(tiny_model):
    rng = np.random.default_rng(3)
    items = [
        (rng.integers(0, 255, (120, 160, 3), dtype=np.uint8), [[10, 10, 100, 80], [30, 5, 40, 90]], None, 1),
        (
            rng.integers(0, 255, (200, 90, 3), dtype=np.uint8),
            [[5, 50, 60, 90]],
            np.array([[300.0, 0, 45], [0, 300, 100], [0, 0, 1]]),
            2,
        ),
    ]
    one = Predictor.from_checkpoint(tiny_model, batch_size=1).predict_many(items)
    many = Predictor.from_checkpoint(tiny_model, batch_size=16).predict_many(items)
    assert [len(r) for r in one] == [2, 1]
    for a, b in zip(sum(one, []), sum(many, [])):
        assert np.allclose(a["keypoints_3d"], b["keypoints_3d"], atol=1e-4)
        assert a["image_id"] == b["image_id"]


def test_flip_test_answers_a_mirrored_photo_with_the_mirrored_pose(tiny_model):
    """With the flip test both readings are used whichever way round the photo is: the photo flipped
    left-right (its box and principal point mirrored too) gets the mirror image of the answer."""
    from bike8d.kinematics.pose import mirror_pose, pose_from_dict

    rng = np.random.default_rng(5)
    image = rng.integers(0, 255, (120, 160, 3), dtype=np.uint8)
    K = np.array([[300.0, 0, 70], [0, 300, 60], [0, 0, 1]])
    Km = K.copy()
    Km[0, 2] = 160 - 70
    pred = Predictor.from_checkpoint(tiny_model, flip=True)
    [a] = pred.predict(image, [[10, 10, 100, 80]], K=K)
    [b] = pred.predict(image[:, ::-1].copy(), [[160 - 110, 10, 100, 80]], K=Km)
    pa, pb = pose_from_dict(a["pose8d"]), mirror_pose(pose_from_dict(b["pose8d"]))
    d = pa - pb
    d[[0, 3]] = (d[[0, 3]] + 180) % 360 - 180
    assert np.abs(d).max() < 0.05, d
    assert abs((a["heading_deg"] + b["heading_deg"]) % 360 - 180) < 0.05  # 180 - heading
    plain = Predictor.from_checkpoint(tiny_model).predict(image, [[10, 10, 100, 80]], K=K)[0]
    assert not np.allclose(pose_from_dict(plain["pose8d"]), pa, atol=1e-3)  # the flip test did something
