"""Flip test (model.fit_flip): the mirror of a pose and a camera, and the combined reading's symmetry."""

import numpy as np
import pytest
import torch

from bike8d.geometry.camera import Camera, camera_rotation, mirror_camera, project
from bike8d.kinematics.articulation import mirror_canonical, repose
from bike8d.kinematics.keypoints import FLIP_PERMUTATION
from bike8d.kinematics.pose import T_X, THETA_Y, mirror_pose, sample_uniform
from bike8d.model.flip import AGREE_DEG, combine, flip_forward, flip_inputs
from bike8d.model.network import build_network
from tests.kinematics.test_articulation import KC
from tests.model.test_network import KMU, inputs, tiny

W, H = 640, 480


def _camera():
    K = np.array([[700.0, 0.0, 300.0], [0.0, 690.0, 250.0], [0.0, 0.0, 1.0]])
    return Camera(K=K, C=np.array([0.4, -1.6, -9.0]), width=W, height=H, R=camera_rotation(8.0, -11.0, 3.0))


def test_mirror_pose_is_the_mirror_image_through_the_mirrored_camera():
    """The mirror image's pose and canonical keypoints, seen by the mirrored camera, fall where the image
    flipped left-right has the original keypoints (u -> W - u), left and right parts renamed -- for a
    bicycle that is not itself symmetric, so that no wrong mirror can hide behind the symmetry."""
    rng = np.random.default_rng(3)
    pose = sample_uniform(rng, 6)
    kc = KC[None] + rng.normal(0, 0.03, (6, *KC.shape))
    cam = _camera()
    uv = project(repose(kc, pose), cam.K, cam.C, cam.R)
    K, C, R = mirror_camera(cam.K, cam.C, cam.R, W)
    uv_m = project(repose(mirror_canonical(kc), mirror_pose(pose)), K, C, R)
    flipped = uv[:, list(FLIP_PERMUTATION)] * [-1, 1] + [W, 0]
    np.testing.assert_allclose(uv_m, flipped, atol=1e-6)
    np.testing.assert_allclose(mirror_canonical(mirror_canonical(kc)), kc, atol=1e-12)
    np.testing.assert_allclose(mirror_canonical(KC), KC, atol=1e-12)  # a symmetric bicycle is its mirror


def test_mirror_pose_by_hand_and_its_inverse():
    p = np.array([30.0, 20.0, 2.0, 10.0, -1.0, 0.3, 0.1, -2.0])
    np.testing.assert_allclose(mirror_pose(p), [-150.0, -20.0, -2.0, 170.0, 1.0, -0.3, 0.1, -2.0])
    t = torch.as_tensor(sample_uniform(np.random.default_rng(0), 20))
    back = mirror_pose(mirror_pose(t))
    d = back - t
    d[:, [0, THETA_Y]] = (d[:, [0, THETA_Y]] + 180) % 360 - 180  # periodic angles
    assert d.abs().max() < 1e-9


def test_mirror_camera_keeps_the_inputs_and_is_an_involution():
    cam = _camera()
    K, C, R = mirror_camera(cam.K, cam.C, cam.R, W)
    assert K[0, 2] == W - 300.0 and C[0] == -0.4 and cam.C[0] == 0.4  # the input is not changed
    np.testing.assert_allclose(R, np.diag([-1, 1, 1]) @ cam.R @ np.diag([-1, 1, 1]))
    np.testing.assert_allclose(np.linalg.det(R), 1.0)
    back = mirror_camera(K, C, R, W)
    for a, b in zip(back, (cam.K, cam.C, cam.R)):
        np.testing.assert_allclose(a, b)


def _batch(cfg, b=4, seed=0):
    crop, image, info = inputs(b, cfg, seed)
    cam = _camera()
    g = torch.Generator().manual_seed(seed)
    xy = torch.rand(b, 2, generator=g) * torch.tensor([W - 200.0, H - 150.0])
    box = torch.cat([xy, torch.tensor([[180.0, 120.0]]).expand(b, 2)], 1)
    camera = {"K": torch.tensor(cam.K).float().expand(b, 3, 3), "C": torch.tensor(cam.C).float().expand(b, 3),
              "R": torch.tensor(cam.R).float().expand(b, 3, 3), "box": box,
              "size": torch.tensor([[float(W), float(H)]]).expand(b, 2)}
    return crop, image, info, camera


@pytest.mark.parametrize("pairs", ["axial", "named"])
@pytest.mark.parametrize("aware", [False, True])
def test_flipping_the_input_flips_the_combined_reading(pairs, aware):
    """The combination is symmetric in the two readings: on the flipped input it is the mirror of the
    combination on the input (keypoints mirrored in the crop, the pose by mirror_pose)."""
    torch.manual_seed(0)
    cfg = tiny(keypoint_head="heatmap" if pairs == "axial" else "tokens", keypoint_pairs=pairs,
               camera_aware=aware)
    net = build_network(cfg, KMU).eval()
    crop, image, info, camera = _batch(cfg)
    with torch.no_grad():
        a = flip_forward(net, crop, image, info, camera)
        fc, fi, fb, fcam = flip_inputs(crop, image, info, camera)
        b = flip_forward(net, fc, fi, fb, fcam)
    kb = b["kp2d"] * torch.tensor([-1.0, 1.0])
    if pairs == "named":
        kb = kb[:, list(FLIP_PERMUTATION)]
        torch.testing.assert_close(kb, a["kp2d"], atol=1e-5, rtol=0)
    else:  # identity-free pairs: the same two points a pair, in either slot
        for i, j in ((0, 1), (5, 6)):
            same = (kb[:, [i, j]] - a["kp2d"][:, [i, j]]).abs().amax((1, 2))
            swapped = (kb[:, [j, i]] - a["kp2d"][:, [i, j]]).abs().amax((1, 2))
            assert torch.minimum(same, swapped).max() < 1e-5
    d = mirror_pose(b["pose"].double()) - a["pose"].double()
    d[:, [0, THETA_Y]] = (d[:, [0, THETA_Y]] + 180) % 360 - 180
    assert d.abs().max() < 1e-3, d


def test_readings_that_agree_are_averaged_and_opposite_headings_are_not_mixed():
    torch.manual_seed(0)
    cfg = tiny(keypoint_head="heatmap", keypoint_pairs="axial")
    net = build_network(cfg, KMU).eval()
    crop, image, info, camera = _batch(cfg, b=2)
    with torch.no_grad():
        a = net(crop, image, info, camera=camera)
        b = {k: v.clone() for k, v in a.items()}
    # b: the mirror of a, yaw turned by 30 deg (first sample: agrees) or by 170 deg (second: opposite)
    pose = a["pose"].clone()
    pose[:, THETA_Y] += torch.tensor([30.0, 170.0])
    b["pose"] = mirror_pose(pose)
    b["canonical"] = mirror_canonical(a["canonical"])
    b["kp2d"] = a["kp2d"] * torch.tensor([-1.0, 1.0])
    out = combine(net, a, b, camera)
    yaw = out["pose"][:, THETA_Y]
    assert 30 < AGREE_DEG < 170
    assert abs(float(yaw[0] - a["pose"][0, THETA_Y]) - 15.0) < 1e-3  # the middle
    d1 = float((yaw[1] - a["pose"][1, THETA_Y] + 180) % 360 - 180)
    assert min(abs(d1), abs(d1 - 170.0)) < 1e-3  # one reading or the other, whole
    torch.testing.assert_close(out["kp2d"], a["kp2d"])
    torch.testing.assert_close(out["pose"][0, T_X], a["pose"][0, T_X])
