import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from bike8d.kinematics import articulate, articulation_transforms, heading, heading_deg, repose
from bike8d.kinematics.keypoints import (
    FIXED,
    FLIP_PERMUTATION,
    FRONT_WHEEL_CENTER,
    LEFT_HANDLE,
    NUM_KEYPOINTS,
    PEDAL_AXLE,
    PEDAL_LEFT,
    PEDAL_RIGHT,
    RIGHT_HANDLE,
    STEERING_AXIS_1,
    STEERING_AXIS_2,
)
from bike8d.kinematics.pose import PARAMS, THETA_P, THETA_S, parse_pose, pose_from_dict, sample_uniform

# A plausible road bicycle in the body frame (x forward, y down, z left), metres.
KC = np.array([
    [0.45, -1.02, 0.21],    # left_handle
    [0.45, -1.02, -0.21],   # right_handle
    [0.62, -0.35, 0.0],     # front_wheel_center (ahead of the axis)
    [0.40, -0.90, 0.0],     # steering_axis_1
    [0.46, -0.72, 0.0],     # steering_axis_2
    [0.17, -0.28, -0.11],   # pedal_right  (k7 + (L, 0, -w))
    [-0.17, -0.28, 0.11],   # pedal_left   (k7 + (-L, 0, w))
    [0.0, -0.28, 0.0],      # pedal_axle
    [-0.2, -0.98, 0.0],     # seat
    [0.0, 0.0, 0.0],        # ground
    [-0.41, -0.35, 0.0],    # rear_wheel_center
])


def random_poses(n, seed=0):
    return sample_uniform(np.random.default_rng(seed), n)


def reference_repose(kc, p):
    """A naive per-point implementation with scipy, straight from SPEC §3."""
    d = dict(zip(PARAMS, p))
    k = kc.copy()
    a = (kc[3] - kc[4]) / np.linalg.norm(kc[3] - kc[4])
    Rs = Rotation.from_rotvec(a * np.deg2rad(d["theta_s"])).as_matrix()
    Rp = Rotation.from_rotvec([0, 0, np.deg2rad(d["theta_p"])]).as_matrix()
    for i in (0, 1, 2):
        k[i] = kc[3] + Rs @ (kc[i] - kc[3])
    for i in (5, 6):
        k[i] = kc[7] + Rp @ (kc[i] - kc[7])
    R = Rotation.from_euler("xyz", [d["theta_x"], d["theta_y"], d["theta_z"]], degrees=True).as_matrix()
    return k @ R.T + [d["t_x"], d["t_y"], d["t_z"]]


def test_repose_matches_naive_reference():
    for p in random_poses(50):
        np.testing.assert_allclose(repose(KC, p), reference_repose(KC, p), atol=1e-12)


def test_batched_repose_equals_loop():
    P = random_poses(7)
    batched = repose(np.broadcast_to(KC, (7, 11, 3)), P)
    np.testing.assert_allclose(batched, np.stack([repose(KC, p) for p in P]), atol=1e-12)


def test_fixed_points_never_move_under_articulation():
    for p in random_poses(30, seed=1):
        k = articulate(KC, p)
        np.testing.assert_allclose(k[list(FIXED)], KC[list(FIXED)], atol=1e-12)


def test_distances_preserved():
    for p in random_poses(30, seed=2):
        k = articulate(KC, p)
        for i, pivot in ((PEDAL_RIGHT, PEDAL_AXLE), (PEDAL_LEFT, PEDAL_AXLE)):
            assert np.linalg.norm(k[i] - k[pivot]) == pytest.approx(np.linalg.norm(KC[i] - KC[pivot]))
        for i in (LEFT_HANDLE, RIGHT_HANDLE, FRONT_WHEEL_CENTER):
            for j in (STEERING_AXIS_1, STEERING_AXIS_2):
                assert np.linalg.norm(k[i] - k[j]) == pytest.approx(np.linalg.norm(KC[i] - KC[j]))
        assert np.linalg.norm(k[LEFT_HANDLE] - k[RIGHT_HANDLE]) == pytest.approx(0.42)
        # the crank rotates in its plane: pedal z offsets stay
        assert k[PEDAL_RIGHT, 2] == pytest.approx(KC[PEDAL_RIGHT, 2])


def test_periodic_and_identity():
    p = random_poses(1, seed=3)[0]
    q = p.copy()
    q[THETA_P] += 360
    q[THETA_S] -= 360
    np.testing.assert_allclose(repose(KC, p), repose(KC, q), atol=1e-10)
    np.testing.assert_allclose(articulate(KC, np.zeros(8)), KC, atol=1e-15)


def test_positive_steering_turns_front_wheel_left():
    p = parse_pose("theta_s=20")
    k = articulate(KC, p)
    assert k[FRONT_WHEEL_CENTER, 2] > 0.0
    h = heading(KC, p)
    assert h[2] > 0 and heading_deg(h) < 0  # heading_deg = atan2(-h_z, h_x)


def test_positive_pedal_moves_front_pedal_down():
    k = articulate(KC, parse_pose("theta_p=30"))
    assert k[PEDAL_RIGHT, 1] > KC[PEDAL_RIGHT, 1]  # y down: the forward (right) pedal goes down
    assert k[PEDAL_LEFT, 1] < KC[PEDAL_LEFT, 1]


def test_heading_equals_theta_y_without_steering_and_tilt():
    for ty in (-170.0, -30.0, 0.0, 45.0, 120.0):
        h = heading(KC, pose_from_dict({"theta_y": ty}, fill_missing=True))
        assert heading_deg(h) == pytest.approx(ty)
        assert np.linalg.norm(h) == pytest.approx(1.0)


def test_transforms_move_keypoints_like_articulate():
    p = random_poses(1, seed=4)[0]
    T = articulation_transforms(KC, p)
    h = np.c_[KC, np.ones(NUM_KEYPOINTS)]
    k = articulate(KC, p)
    np.testing.assert_allclose((h @ T["steering"].T)[FRONT_WHEEL_CENTER, :3], k[FRONT_WHEEL_CENTER])
    np.testing.assert_allclose((h @ T["crank"].T)[PEDAL_LEFT, :3], k[PEDAL_LEFT])
    np.testing.assert_allclose(T["body"], np.eye(4))


def test_gradcheck_repose_float64():
    kc = torch.tensor(KC, requires_grad=True)
    pose = torch.tensor(random_poses(3, seed=5), requires_grad=True)
    assert torch.autograd.gradcheck(lambda a, b: repose(a, b), (kc, pose))
    assert torch.autograd.gradcheck(lambda a, b: heading(a, b), (kc, pose))


def test_float32_path():
    out = repose(torch.tensor(KC, dtype=torch.float32), torch.zeros(4, 8))
    assert out.dtype == torch.float32 and out.shape == (4, 11, 3)


def test_flip_permutation_swaps_left_right():
    assert FLIP_PERMUTATION[LEFT_HANDLE] == RIGHT_HANDLE and FLIP_PERMUTATION[PEDAL_LEFT] == PEDAL_RIGHT
    assert FLIP_PERMUTATION[STEERING_AXIS_2] == STEERING_AXIS_2
    assert sorted(FLIP_PERMUTATION) == list(range(NUM_KEYPOINTS))


def test_mirror_across_a_vertical_plane_is_the_reflection_of_the_posed_bicycle():
    """mirror_across: the bicycle it returns, reposed, is the reflection of the posed one across the plane
    through its ground point (renamed left for right) -- for a bicycle that is not itself symmetric and
    planes at any yaw; twice is the identity; along x it is mirror_pose about the bicycle's own T."""
    from bike8d.kinematics.articulation import mirror_across
    from bike8d.kinematics.keypoints import FLIP_PERMUTATION
    from bike8d.kinematics.pose import TRANSLATION, mirror_pose, sample_uniform

    rng = np.random.default_rng(5)
    pose = torch.as_tensor(sample_uniform(rng, 8))
    kc = torch.as_tensor(KC[None] + rng.normal(0, 0.03, (8, *KC.shape)))
    yaw = torch.as_tensor(rng.uniform(-np.pi, np.pi, 8))
    n = torch.stack([torch.cos(yaw), torch.zeros_like(yaw), torch.sin(yaw)], -1)
    kc2, pose2 = mirror_across(kc, pose, n)
    T = pose[:, None, list(TRANSLATION)]
    X = repose(kc, pose) - T
    reflected = X - 2 * (X @ n[:, :, None]) * n[:, None, :] + T
    np.testing.assert_allclose(repose(kc2, pose2), reflected[:, list(FLIP_PERMUTATION)], atol=1e-9)
    np.testing.assert_allclose(pose2[:, list(TRANSLATION)], pose[:, list(TRANSLATION)])
    kc3, pose3 = mirror_across(kc2, pose2, n)
    np.testing.assert_allclose(repose(kc3, pose3), repose(kc, pose), atol=1e-9)
    # the plane x = T_x: mirror_pose's rotation and articulation, its translation left where it was
    _, along_x = mirror_across(kc, pose, n.new_tensor([1.0, 0.0, 0.0]).expand(8, 3))
    expected = mirror_pose(pose)
    expected[:, list(TRANSLATION)] = pose[:, list(TRANSLATION)]
    kc0 = torch.as_tensor(KC)
    np.testing.assert_allclose(repose(kc0, along_x), repose(kc0, expected), atol=1e-9)
