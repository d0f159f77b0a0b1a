import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from bike8d.baseline import fit_rigid_pnp, run_baseline
from bike8d.geometry import DEFAULT_C, DEFAULT_K, euler_xyz_to_matrix, project
from bike8d.geometry.rotation import euler_xyz_from_matrix
from bike8d.kinematics import repose
from tests.metrics.synthetic_gt import BASE_KEYPOINTS, make_gt


def test_euler_from_matrix_keeps_small_roll_and_pitch():
    rng = np.random.default_rng(0)
    for _ in range(50):
        a = np.array([rng.uniform(-5, 5), rng.uniform(-180, 180), rng.uniform(-5, 5)])
        np.testing.assert_allclose(euler_xyz_from_matrix(euler_xyz_to_matrix(a)), a, atol=1e-9)
    R = Rotation.random(random_state=1).as_matrix()
    np.testing.assert_allclose(euler_xyz_to_matrix(euler_xyz_from_matrix(R)), R, atol=1e-12)


def test_pnp_recovers_exact_pose_of_rigid_bicycle():
    pose = np.array([0, 0, 3.0, 140.0, -2.0, 0.4, -0.2, -1.5])
    uv = project(repose(BASE_KEYPOINTS, pose), DEFAULT_K, DEFAULT_C)
    fit = fit_rigid_pnp(BASE_KEYPOINTS, uv, np.ones(11, bool), DEFAULT_K, DEFAULT_C)
    np.testing.assert_allclose(fit, pose, atol=1e-6)
    assert fit_rigid_pnp(BASE_KEYPOINTS, uv, np.arange(11) < 3, DEFAULT_K, DEFAULT_C) is None


def _baseline(tmp_path, name, articulated, sigma=0.0):
    data = tmp_path / name
    data.mkdir()
    (data / "annotations.json").write_text(json.dumps(make_gt(16, seed=2, articulated=articulated,
                                                              vary_bikes=False)))
    run_baseline(str(data), str(tmp_path / f"out-{name}"), sigma=sigma, seed=0)
    return json.loads((tmp_path / f"out-{name}" / "gt_noise" / "metrics.json").read_text())


def test_baseline_exact_on_rigid_bicycles_and_worse_with_articulation(tmp_path):
    rigid = _baseline(tmp_path, "rigid", articulated=False)
    assert rigid["n"] == 8 and rigid["missing"] == 0  # the val split
    assert rigid["add"] == pytest.approx(0.0, abs=1e-5)
    assert rigid["recall"]["5deg5cm"] == 100.0 and rigid["ar3d"]["iou50"] == 100.0
    assert rigid["heading"]["mae_deg"] == pytest.approx(0.0, abs=1e-4)
    assert rigid["baseline"]["sigma_px"] == 0.0
    art = _baseline(tmp_path, "articulated", articulated=True)
    assert art["add"] > 0.05
    assert art["mae"]["theta_s"] > 10 and art["heading"]["mae_deg"] > 5
    assert art["kpbox_iou_mean"] < rigid["kpbox_iou_mean"] - 0.1
    noisy = _baseline(tmp_path, "noisy", articulated=False, sigma=3.0)
    assert 0 < noisy["add"] < art["add"]


def test_baseline_from_network_keypoints(tmp_path):
    data = tmp_path / "d"
    data.mkdir()
    gt = make_gt(8, seed=3, articulated=False, vary_bikes=False)
    (data / "annotations.json").write_text(json.dumps(gt))
    preds = [{"image_id": a["image_id"], "bbox": a["bbox"],
              "keypoints_3d": a["keypoints_3d"],
              "keypoints_2d": np.array(a["keypoints"]).reshape(11, 3)[:, :2].tolist()}
             for a in gt["annotations"] if a["split"] == "val"][:3]
    (tmp_path / "p.json").write_text(json.dumps(preds))
    lines = run_baseline(str(data), str(tmp_path / "o"), sigma=1.0, keypoints_from=str(tmp_path / "p.json"))
    assert len(lines) == 2
    m = json.loads((tmp_path / "o" / "network_kp" / "metrics.json").read_text())
    assert m["n"] == 4 and m["missing"] == 1 and m["add"] == pytest.approx(0.0, abs=1e-5)
