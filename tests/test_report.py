"""The report: tables carry the metrics' numbers, figures are written, the paper stands beside us."""

import json

import numpy as np
import pytest
from PIL import Image

from bike8d.geometry import Camera, project
from bike8d.kinematics import heading, repose
from bike8d.kinematics.pose import PARAMS, pose_to_dict, sample_uniform
from bike8d.metrics import compute_metrics
from bike8d.report import Method, table_ablation, table_mae, write_report

KC = np.array([
    [0.45, -1.02, 0.21], [0.45, -1.02, -0.21], [0.62, -0.35, 0.0], [0.40, -0.90, 0.0], [0.46, -0.72, 0.0],
    [0.17, -0.28, -0.11], [-0.17, -0.28, 0.11], [0.0, -0.28, 0.0], [-0.2, -0.98, 0.0], [0.0, 0.0, 0.0],
    [-0.41, -0.35, 0.0],
])


def make_set(root, n=12, seed=0):
    """A tiny SPEC §5 set with blank RGBA images (no renderer needed) and noisy predictions."""
    rng = np.random.default_rng(seed)
    cam = Camera.default(128)
    poses = sample_uniform(rng, n)
    images, anns, preds = [], [], []
    for i, p in enumerate(poses):
        k3 = repose(KC, p)
        uv = project(k3, cam.K, cam.C)
        x0, y0 = uv.min(0)
        x1, y1 = uv.max(0)
        Image.new("RGBA", (128, 128), (200, 30, 30, 255)).save(root / f"{i}.png")
        images.append({"id": i, "file_name": f"{i}.png", "width": 128, "height": 128,
                       "camera": cam.to_json()})
        kp = np.c_[uv, np.full(11, 2.0)]
        anns.append({"id": i, "image_id": i, "category_id": 1, "bbox": [x0, y0, x1 - x0, y1 - y0],
                     "area": 1.0, "iscrowd": 0, "num_keypoints": 11, "keypoints": kp.ravel().tolist(),
                     "pose8d": pose_to_dict(p), "keypoints_3d": k3.tolist(),
                     "keypoints_3d_canonical": KC.tolist(),
                     "box3d_canonical": {"min": [-0.75, -1.1, -0.3], "max": [0.95, 0.0, 0.3]},
                     "bike_id": "test", "rider_id": None, "split": "val" if i % 2 else "train"})
        q = p + rng.normal(size=8) * np.array([20, 10, 1, 5, 1, 0.02, 0.02, 0.2])
        preds.append({"image_id": i, "bbox": anns[-1]["bbox"], "pose8d": pose_to_dict(q),
                      "keypoints_3d": repose(KC, q).tolist(), "heading": heading(KC, q).tolist()})
    gt = {"images": images, "annotations": anns,
          "categories": [{"id": 1, "name": "bicycle", "keypoints": [], "skeleton": []}]}
    (root / "annotations.json").write_text(json.dumps(gt))
    (root / "predictions.json").write_text(json.dumps(preds))
    return gt, preds


def test_report_tables_carry_the_metrics(tmp_path):
    gt, preds = make_set(tmp_path)
    m = compute_metrics(gt, preds, "val")
    path = write_report(str(tmp_path / "rep"), str(tmp_path / "annotations.json"),
                        [Method("net", str(tmp_path / "predictions.json"))],
                        ablation={"full": m, "6d": m})
    text = open(path).read()
    assert f"{m['mae']['theta_y']:.2f}" in text and f"{m['add']:.3f}" in text
    assert "*paper, its data*" in text and "30.98" in text  # the paper's row, labelled
    assert "Table 4" in text and "*paper 6d*" in text
    for fig in ("qualitative.png", "histograms.png", "error_vs.png"):
        assert (tmp_path / "rep" / fig).stat().st_size > 1000
        assert fig in text
    assert m["n"] == 6  # the val split only


def test_rigid_rows_leave_articulation_blank():
    m = {"mae": {k: 1.0 for k in PARAMS}}
    row = table_mae([("rigid", m, False)]).splitlines()[2]
    assert row.rstrip().endswith("|  |  |")
    ab = table_ablation([("6d", m | {"ar3d": {"iou25": 50.0}})]).splitlines()[2]
    assert "50.00" in ab and ab.count("✓") == 2


def test_missing_predictions_file_is_named(tmp_path):
    make_set(tmp_path, n=4)
    from bike8d.errors import Bike8dError

    with pytest.raises(Bike8dError, match="nope.json: no such file"):
        write_report(str(tmp_path / "r"), str(tmp_path / "annotations.json"),
                     [Method("x", str(tmp_path / "nope.json"))])
