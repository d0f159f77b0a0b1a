import copy
import math

import numpy as np
import pytest

from bike8d.errors import Bike8dError
from bike8d.metrics import compute_metrics, evaluate
from tests.metrics.synthetic_gt import make_gt, perfect_predictions

SPEC_KEYS = {"n", "mae", "mae_sym", "ar3d", "recall", "add", "ar2d"}


@pytest.fixture(scope="module")
def gt():
    return make_gt(12, seed=1)


def test_perfect_predictions_score_perfectly(gt):
    m = compute_metrics(gt, perfect_predictions(gt))
    assert SPEC_KEYS <= set(m)
    assert m["n"] == 12 and m["missing"] == 0
    assert all(v == pytest.approx(0.0, abs=1e-9) for v in m["mae"].values())
    assert m["mae_sym"]["theta_p"] == pytest.approx(0.0, abs=1e-9)
    assert m["add"] == pytest.approx(0.0, abs=1e-12)
    for group in ("ar3d", "recall", "ar3d_kpbox"):
        assert set(m[group].values()) == {100.0}, group
    assert set(m["ar2d"]["image"].values()) == {100.0} and set(m["ar2d"]["crop"].values()) == {100.0}
    assert set(m["ar3d"]) == {"iou10", "iou25", "iou50"}
    assert set(m["recall"]) == {"5deg5cm", "10deg10cm", "40deg20cm", "60deg30cm"}
    assert set(m["ar2d"]["image"]) == {"px5", "px10", "px20", "px30"}
    assert m["heading"]["mae_deg"] == pytest.approx(0.0, abs=1e-6)


def test_translation_shift_of_7cm_fails_5cm_and_passes_10cm(gt):
    preds = perfect_predictions(gt)
    for p in preds:
        p["pose8d"]["t_x"] += 0.07
    m = compute_metrics(gt, preds)
    assert m["mae"]["t_x"] == pytest.approx(0.07)
    assert m["recall"]["5deg5cm"] == 0.0
    assert m["recall"]["10deg10cm"] == 100.0


def test_translation_split_along_and_across_the_viewing_ray(gt):
    from bike8d.geometry import DEFAULT_C

    preds = perfect_predictions(gt)
    dists, signs = [], []
    for i, (p, a) in enumerate(zip(preds, gt["annotations"])):
        T = np.array([a["pose8d"][k] for k in ("t_x", "t_y", "t_z")])
        ray = T - DEFAULT_C
        dists.append(np.linalg.norm(ray))
        signs.append(1.0 if i % 3 else -1.0)  # two in three too far, one too near
        step = signs[-1] * 0.3 * ray / dists[-1]  # 30 cm along the ray: a pure range error
        for k, d in zip(("t_x", "t_y", "t_z"), step):
            p["pose8d"][k] += float(d)
    ray = compute_metrics(gt, preds)["translation_ray"]
    assert ray["range_m"] == pytest.approx(0.3) and ray["cross_range_m"] == pytest.approx(0.0, abs=1e-9)
    assert ray["range_rel"] == pytest.approx(np.mean(0.3 / np.array(dists)))
    assert ray["range_bias_rel"] == pytest.approx(np.mean(0.3 * np.array(signs) / np.array(dists)))
    assert len(set(signs)) == 2
    assert ray["cross_range_rel"] == pytest.approx(0.0, abs=1e-9)
    assert compute_metrics(gt, perfect_predictions(gt))["translation_ray"]["range_m"] == pytest.approx(0.0)


def test_pedal_error_of_180_degrees(gt):
    preds = perfect_predictions(gt)
    for p in preds:
        p["pose8d"]["theta_p"] = (p["pose8d"]["theta_p"] + 360.0) % 360.0 - 180.0
    m = compute_metrics(gt, preds)
    assert m["mae"]["theta_p"] == pytest.approx(180.0)
    assert m["mae_sym"]["theta_p"] == pytest.approx(0.0, abs=1e-9)


def test_yaw_wrap_around(gt):
    g = copy.deepcopy(gt)
    for a in g["annotations"]:
        a["pose8d"]["theta_y"] = 179.0
    preds = perfect_predictions(gt)
    for p in preds:
        p["pose8d"]["theta_y"] = -179.0
    assert compute_metrics(g, preds)["mae"]["theta_y"] == pytest.approx(2.0)


def test_missing_predictions_fail_every_recall(gt):
    preds = perfect_predictions(gt)[:9]
    ev = evaluate(gt, preds, split="all")
    m = ev.metrics
    assert m["n"] == 12 and m["missing"] == 3 and m["matched"] == 9
    for group in ("ar3d", "recall"):
        assert set(m[group].values()) == {75.0}
    vis = [np.array(a["keypoints"]).reshape(11, 3)[:, 2] > 0 for a in gt["annotations"]]
    expect = 100.0 * sum(v.sum() for v in vis[:9]) / sum(v.sum() for v in vis)
    assert m["ar2d"]["image"]["px5"] == pytest.approx(expect)
    assert m["mae"]["t_z"] == pytest.approx(0.0, abs=1e-12)  # means are over the matched samples
    assert any("3 of 12 samples have no prediction" in n for n in ev.notes)
    assert sum(not r["matched"] for r in ev.per_sample) == 3


def test_default_split_is_the_one_the_predictions_cover(gt):
    val = [p for p, a in zip(perfect_predictions(gt), gt["annotations"]) if a["split"] == "val"]
    m = compute_metrics(gt, val)
    assert m["n"] == 6 and m["missing"] == 0
    m = compute_metrics(gt, val, split="all")
    assert m["n"] == 12 and m["missing"] == 6
    with pytest.raises(Bike8dError, match="split 'test'"):
        compute_metrics(gt, val, split="test")


def test_several_bicycles_in_one_image_match_by_box():
    g = make_gt(2, seed=4)
    g["annotations"][1]["image_id"] = g["annotations"][0]["image_id"]
    preds = perfect_predictions(g)[::-1]
    m = compute_metrics(g, preds)
    assert m["matched"] == 2 and m["add"] == pytest.approx(0.0, abs=1e-12)


def test_keypoints_2d_get_their_own_ar(gt):
    preds = perfect_predictions(gt)
    for p, a in zip(preds, gt["annotations"]):
        p["keypoints_2d"] = (np.array(a["keypoints"]).reshape(11, 3)[:, :2] + [7.0, 0.0]).tolist()
    m = compute_metrics(gt, preds)
    assert m["ar2d"]["image"]["px5"] == 100.0  # the SPEC ar2d projects keypoints_3d
    assert m["ar2d_keypoints_2d"]["image"] == {"px5": 0.0, "px10": 100.0, "px20": 100.0, "px30": 100.0}


def test_ground_truth_without_3d_gives_only_2d_metrics_and_says_so():
    g = make_gt(4, seed=2)
    preds = perfect_predictions(g)
    g2d = make_gt(4, seed=2, with_3d=False)
    ev = evaluate(g2d, preds)
    assert ev.metrics["has_3d"] is False
    assert not {"mae", "mae_sym", "ar3d", "recall", "add"} & set(ev.metrics)
    assert ev.metrics["ar2d"]["image"]["px5"] == 100.0
    assert any("only the 2D metrics" in n for n in ev.notes)
    g["annotations"][0].pop("pose8d")
    with pytest.raises(Bike8dError, match=r"annotation id 100 lacks \['pose8d'\]"):
        compute_metrics(g, preds)


@pytest.mark.parametrize("field, value, message", [
    ("image_id", 999, r"entry 0 \(image_id 999\)\.image_id: no image with id 999"),
    ("pose8d", {"theta_p": 0.0}, r"entry 0 \(image_id 1\)\.pose8d: missing pose parameter 'theta_s'"),
    ("keypoints_3d", [[0.0, 0.0, 0.0]] * 10, r"entry 0 \(image_id 1\)\.keypoints_3d: expected shape \(11, 3"),
    ("keypoints_2d", [[0.0, math.nan]] * 11, r"entry 0 \(image_id 1\)\.keypoints_2d: contains NaN"),
    ("bbox", [1, 2, 3], r"entry 0 \(image_id 1\)\.bbox: expected shape \(4,\)"),
    ("heading", None, None),
])
def test_bad_predictions_raise_naming_entry_and_field(gt, field, value, message):
    preds = perfect_predictions(gt)
    preds[0][field] = value
    if message is None:  # an absent optional field is fine
        compute_metrics(gt, preds)
        return
    with pytest.raises(Bike8dError, match=message):
        compute_metrics(gt, preds)


def test_nan_pose_and_missing_field_raise(gt):
    preds = perfect_predictions(gt)
    preds[2]["pose8d"]["t_z"] = math.nan
    with pytest.raises(Bike8dError, match=r"entry 2 \(image_id 3\)\.pose8d: t_z=nan is not finite"):
        compute_metrics(gt, preds)
    preds = perfect_predictions(gt)
    del preds[1]["keypoints_3d"]
    with pytest.raises(Bike8dError, match="entry 1 .*missing field 'keypoints_3d'"):
        compute_metrics(gt, preds)
    with pytest.raises(Bike8dError, match="no predictions"):
        compute_metrics(gt, [])
    g = copy.deepcopy(gt)
    g["annotations"][0]["keypoints"] = g["annotations"][0]["keypoints"][:30]
    with pytest.raises(Bike8dError, match=r"annotations\[0\] \(id 100\)\.keypoints: expected shape \(33,\)"):
        compute_metrics(g, perfect_predictions(gt))
