import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from bike8d.metrics.accumulate import HitMiss, JointHitMiss, mean_or_none
from bike8d.metrics.matching import bbox_iou, match
from bike8d.metrics.pose_error import (
    add_error,
    angle_error_deg,
    box3d_iou,
    crop_keypoint_errors,
    heading_errors_deg,
    pedal_error_sym_deg,
    project_keypoints,
    ray_errors,
    rotation_error_deg,
    translation_error,
)


def test_angle_error_wraps():
    assert float(angle_error_deg(179.0, -179.0)) == pytest.approx(-2.0)
    assert float(angle_error_deg(-179.0, 179.0)) == pytest.approx(2.0)
    assert float(angle_error_deg(10.0, 10.0 + 720.0)) == pytest.approx(0.0)
    np.testing.assert_allclose(angle_error_deg([180.0, 0.0], [0.0, 90.0]), [-180.0, -90.0])


def test_pedal_error_modulo_180():
    assert float(pedal_error_sym_deg(180.0, 0.0)) == pytest.approx(0.0)
    assert float(pedal_error_sym_deg(100.0, -170.0)) == pytest.approx(90.0)
    assert float(pedal_error_sym_deg(10.0, -170.0)) == pytest.approx(0.0)
    assert float(pedal_error_sym_deg(30.0, 0.0)) == pytest.approx(30.0)


def test_rotation_and_translation_errors_bop():
    R = Rotation.random(random_state=3).as_matrix()
    dR = Rotation.from_rotvec([0, 0, np.radians(25)]).as_matrix()
    assert float(rotation_error_deg(dR @ R, R)) == pytest.approx(25.0, abs=1e-6)
    assert float(rotation_error_deg(R, R)) == pytest.approx(0.0, abs=1e-5)
    assert float(translation_error([0.07, 0, 0], [0, 0, 0])) == pytest.approx(0.07)


def test_ray_errors_split_range_and_bearing():
    C = np.array([0.0, -0.75, -12.0])
    T = np.array([[0.0, -0.75, 0.0], [9.0, -0.75, 0.0]])  # on the axis; 36.87 deg off it, 15 m away
    along, across, dist = ray_errors(T + [[0.0, 0.3, 0.5], [0.6, 0.0, 0.8]], T, [C, C])
    np.testing.assert_allclose(dist, [12.0, 15.0])
    np.testing.assert_allclose(along, [0.5, 1.0])  # (0.6, 0, 0.8) is the second ray's own direction
    far, _, _ = ray_errors(T - [[0.0, 0.0, 0.5], [0.6, 0.0, 0.8]], T, [C, C])  # towards the camera
    np.testing.assert_allclose(far, [-0.5, -1.0])  # signed: too near is negative
    np.testing.assert_allclose(across, [0.3, 0.0], atol=1e-12)
    # across the ray only: a sideways step on the axis, or one perpendicular to the off-axis ray
    a, c, _ = ray_errors(T + [[0.2, 0.0, 0.0], [-0.8, 0.0, 0.6]], T, [C, C])
    np.testing.assert_allclose(a, [0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(c, [0.2, 1.0])


def test_add_is_mean_keypoint_distance():
    k = np.zeros((11, 3))
    e = k.copy()
    e[0, 0] = 1.1
    assert float(add_error(e, k)) == pytest.approx(0.1)


def test_projection_behind_camera_is_never_a_hit():
    K, C = np.array([[800.0, 0, 256], [0, 800, 256], [0, 0, 1]]), np.array([0.0, -0.75, -12])
    X = np.zeros((11, 3))
    X[0, 2] = -13.0  # behind the camera
    uv = project_keypoints(X, K, C)
    assert np.isinf(uv[0]).all() and np.isfinite(uv[1:]).all()
    np.testing.assert_allclose(uv[1], [256.0, 256.0 + 800 * 0.75 / 12])


def test_crop_errors_scale_by_crop_size_over_box_side():
    box = np.array([100.0, 100.0, 128.0, 64.0])  # s = 128 -> crop pixels are 4 image pixels
    gt = np.full((11, 2), 150.0)
    est = gt + [3.0, 0.0]
    np.testing.assert_allclose(crop_keypoint_errors(est, gt, box), np.full(11, 12.0))


def test_box3d_iou_of_shifted_pose():
    box = {"min": [0.0, 0.0, 0.0], "max": [1.0, 1.0, 1.0]}
    I = np.eye(3)
    assert box3d_iou(box, I, [0, 0, 10], I, [0.2, 0, 10]) == pytest.approx(0.8 / 1.2)


def test_heading_errors():
    plane, angle = heading_errors_deg([np.cos(np.radians(30)), 0, -np.sin(np.radians(30))], [1.0, 0, 0])
    assert float(plane) == pytest.approx(30.0) and float(angle) == pytest.approx(30.0)


def test_accumulators_count_misses_and_strict_thresholds():
    acc = HitMiss({"a": 5.0}, below=True)
    acc.add([4.999, 5.0, np.inf, np.nan])
    acc.add_misses(4)
    assert acc.percent() == {"a": 12.5}
    up = HitMiss({"iou25": 0.25}, below=False)
    up.add([0.25, 0.2500001])
    assert up.percent() == {"iou25": 50.0}
    j = JointHitMiss({"5deg5cm": (5.0, 0.05)})
    j.add([1.0, 1.0, 6.0], [0.01, 0.07, 0.01])
    assert j.percent()["5deg5cm"] == pytest.approx(100 / 3)
    assert HitMiss({"a": 1.0}).percent() == {"a": None}
    assert mean_or_none([]) is None


def test_matching_by_image_and_box_iou():
    gt_ids, gt_boxes = [1, 2, 2], [[0, 0, 10, 10], [0, 0, 10, 10], [50, 50, 10, 10]]
    pr_ids, pr_boxes = [2, 2, 1, 3], [[51, 51, 10, 10], [1, 1, 10, 10], [300, 300, 5, 5], [0, 0, 1, 1]]
    pairs, unmatched = match(gt_ids, gt_boxes, pr_ids, pr_boxes)
    assert pairs == {0: 2, 1: 1, 2: 0}  # single pair on image 1 matches whatever its box
    assert unmatched == [3]
    assert bbox_iou([[0, 0, 10, 10]], [[5, 0, 10, 10]])[0, 0] == pytest.approx(50 / 150)
