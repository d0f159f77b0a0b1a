"""The report: tables carry the metrics' numbers, figures are written, the paper stands beside us."""

import json

import numpy as np
import pytest

from bike8d.kinematics import heading, repose
from bike8d.kinematics.pose import PARAMS, pose_to_dict
from bike8d.metrics import compute_metrics
from bike8d.report import Method, table_ablation, table_mae, write_report
from tests.model.toydata import make_synthetic_set


def make_set(root, n=12, seed=0):
    """A tiny SPEC §5 set (tests.model.toydata, no renderer) and noisy predictions for it."""
    make_synthetic_set(root, n=n, seed=seed)
    gt = json.loads((root / "annotations.json").read_text())
    rng = np.random.default_rng(seed)
    preds = []
    for a in gt["annotations"]:
        kc = np.array(a["keypoints_3d_canonical"])
        p = np.array([a["pose8d"][k] for k in PARAMS])
        q = p + rng.normal(size=8) * np.array([20, 10, 1, 5, 1, 0.02, 0.02, 0.2])
        preds.append({"image_id": a["image_id"], "bbox": a["bbox"], "pose8d": pose_to_dict(q),
                      "keypoints_3d": repose(kc, q).tolist(), "heading": heading(kc, q).tolist()})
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
    assert m["n"] == sum(a["split"] == "val" for a in gt["annotations"]) > 0  # the val split only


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
