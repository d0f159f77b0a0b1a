"""Amodal keypoint targets (train.amodal_keypoints): the parts of a bicycle the image cuts off."""

from __future__ import annotations

import numpy as np
import pytest

from bike8d.data.coco import Sample
from bike8d.data.loader import _targets, amodal_keypoints
from bike8d.geometry.camera import project
from bike8d.geometry.crop import crop_points, denormalise_crop
from bike8d.kinematics.keypoints import FLIP_PERMUTATION, NUM_KEYPOINTS

W, H, S = 640, 480, 64
K = np.array([[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]])
C = np.zeros(3)
R = np.eye(3)


def _sample(keypoints_3d, box, real: bool = False) -> Sample:
    """A sample whose annotation follows SPEC §5: keypoints outside the image are 0, 0, 0."""
    X = np.asarray(keypoints_3d, float)
    uv = project(X, K, C, R)
    inside = (X[:, 2] > 0) & (uv[:, 0] >= 0) & (uv[:, 0] < W) & (uv[:, 1] >= 0) & (uv[:, 1] < H)
    kp = np.zeros((NUM_KEYPOINTS, 3))
    kp[inside, :2], kp[inside, 2] = uv[inside], 2.0
    return Sample(image_id=1, file_name="x.png", width=W, height=H, K=K, C=C, R=R,
                  bbox=np.asarray(box, float), keypoints=kp, keypoints_3d=None if real else X)


def _points() -> np.ndarray:
    """Eleven points 5 m ahead, spread along a row; the first two left of the image's left edge."""
    n = NUM_KEYPOINTS
    X = np.stack([np.linspace(-1.0, 2.0, n), np.full(n, 0.5), np.full(n, 5.0)], 1)
    X[0, 0], X[1, 0] = -3.5, -4.5  # u = 320 + 500 * x / 5: -30 px and -130 px
    return X


def test_cut_off_keypoints_get_their_projection_inside_the_crop():
    X = _points()
    box = [0.0, 200.0, 60.0, 200.0]  # touches the left edge; its square crop spans x from -70 to 130
    s = _sample(X, box)
    assert (s.keypoints[:2, 2] == 0).all() and (s.keypoints[2:, 2] > 0).all()
    plain = _targets(s, W, H, S, flip=False)
    amodal = _targets(s, W, H, S, flip=False, amodal=True)
    # without: no target for either; with: -30 px is inside the crop, -130 px is not
    assert plain["vis"][:2].tolist() == [0.0, 0.0] and plain["kp2d"][:2].abs().sum() == 0
    assert amodal["vis"][:2].tolist() == [1.0, 0.0]
    uv = project(X, K, C, R)
    np.testing.assert_allclose(uv[0], [-30.0, 290.0], atol=1e-9)  # hand-computed
    np.testing.assert_allclose(denormalise_crop(amodal["kp2d"][0].double().numpy(), S),
                               crop_points(uv[:1], np.asarray(box), S)[0], atol=1e-4)
    assert amodal["kp2d"][1].abs().sum() == 0
    # every keypoint the image shows is untouched
    np.testing.assert_array_equal(amodal["kp2d"][2:].numpy(), plain["kp2d"][2:].numpy())
    np.testing.assert_array_equal(amodal["vis"][2:].numpy(), plain["vis"][2:].numpy())


def test_flipped_items_carry_the_cut_off_targets_with_their_names():
    X = _points()
    s = _sample(X, [0.0, 200.0, 60.0, 200.0])
    a = _targets(s, W, H, S, flip=False, amodal=True)
    f = _targets(s, W, H, S, flip=True, amodal=True)
    perm = list(FLIP_PERMUTATION)
    np.testing.assert_array_equal(f["vis"].numpy(), a["vis"].numpy()[perm])
    # a mirrored image mirrors the crop: x -> -x in normalised crop coordinates, names swapped
    expect = a["kp2d"].numpy()[perm] * np.array([-1.0, 1.0])
    np.testing.assert_allclose(f["kp2d"].numpy(), expect, atol=1e-5)


def test_real_samples_and_points_behind_the_camera_are_left_alone():
    X = _points()
    real = _sample(X, [0.0, 200.0, 60.0, 200.0], real=True)
    np.testing.assert_array_equal(_targets(real, W, H, S, False, amodal=True)["vis"].numpy(),
                                  _targets(real, W, H, S, False)["vis"].numpy())
    X[0] = [-1.0, 0.5, -2.0]  # behind the camera: not in the image, and no projection to stand for it
    s = _sample(X, [0.0, 200.0, 60.0, 200.0])
    kp = amodal_keypoints(s.keypoints, s.keypoints_3d, K, C, R)
    assert kp[0, 2] == 0 and kp[1, 2] == 1
    assert (kp[2:] == s.keypoints[2:]).all()


@pytest.mark.parametrize("perspective", [False, True])
def test_no_cut_off_keypoint_no_change(perspective):
    X = _points()
    X[:2, 0] = [0.0, 0.5]  # every keypoint inside the image
    s = _sample(X, [250.0, 250.0, 300.0, 60.0])
    a, p = _targets(s, W, H, S, False, perspective=perspective, amodal=True), _targets(s, W, H, S, False,
                                                                                        perspective=perspective)
    for k in ("kp2d", "vis"):
        np.testing.assert_array_equal(a[k].numpy(), p[k].numpy())
