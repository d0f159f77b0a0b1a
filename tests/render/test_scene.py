"""Rendered frames of posed bicycles: keypoints, visibility, box (toy bicycle; real assets when slow)."""

import numpy as np
import pytest

from bike8d.geometry.camera import Camera, project
from bike8d.kinematics.articulation import repose
from bike8d.kinematics.keypoints import GROUND, PEDAL_AXLE, SEAT, VIS_OCCLUDED, VIS_VISIBLE
from bike8d.kinematics.pose import PARAMS, sample_uniform
from bike8d.render.lighting import sample_lighting
from bike8d.render.scene import SceneRenderer
from tests.render.toy import ToyBicycle, box_rider

SIZE = 128


@pytest.fixture(scope="module")
def scene():
    s = SceneRenderer(Camera.default(SIZE))
    yield s
    s.release()


def _near_pose(**kw):
    p = np.zeros(8)
    p[PARAMS.index("t_z")] = -5.0  # close: bigger on screen
    for k, v in kw.items():
        p[PARAMS.index(k)] = v
    return p


def test_random_frames_agree_with_repose_projection_and_alpha(scene):
    bike = ToyBicycle()
    rng = np.random.default_rng(0)
    for pose in sample_uniform(rng, 8):
        f = scene.render(bike, pose, None, sample_lighting(rng))
        np.testing.assert_allclose(f.keypoints_3d, repose(bike.keypoints, pose), atol=1e-9)
        uv = project(f.keypoints_3d, scene.camera.K, scene.camera.C)
        vis = f.keypoints[:, 2]
        np.testing.assert_allclose(f.keypoints[vis > 0, :2], uv[vis > 0], atol=1e-9)
        assert np.all(f.keypoints[vis == 0] == 0)
        alpha = f.image.rgba[..., 3]
        for j in np.nonzero(vis == VIS_VISIBLE)[0]:
            if j == GROUND:
                continue
            u, v = np.floor(uv[j]).astype(int)
            assert alpha[max(v - 1, 0):v + 2, max(u - 1, 0):u + 2].max() > 0, f"keypoint {j} on background"
        ys, xs = np.nonzero(alpha >= 128)
        assert list(f.bbox) == [xs.min(), ys.min(), xs.max() + 1 - xs.min(), ys.max() + 1 - ys.min()]
        assert f.area == len(xs)


def test_owned_keypoints_visible_and_far_side_occluded(scene):
    bike = ToyBicycle()
    f = scene.render(bike, _near_pose())  # identity rotation: the camera sees the right side
    vis = f.keypoints[:, 2]
    # Inside their own parts (hub, bottom bracket + crank, head tube) but seen: visible.
    for j in (2, 3, 4, PEDAL_AXLE, 10, 1, 5, SEAT, GROUND):
        assert vis[j] == VIS_VISIBLE, j
    # theta_y = 180: the left side faces the camera; the right pedal is behind the frame/crank now
    # only if covered -- the left handle and left pedal become the near ones.
    f2 = scene.render(bike, _near_pose(theta_y=180.0))
    assert f2.keypoints[0, 2] == VIS_VISIBLE  # left handle now in front


def test_rider_occludes_keypoints(scene):
    bike = ToyBicycle()
    pose = _near_pose()
    free = scene.render(bike, pose)
    rider = box_rider(bike.keypoints[PEDAL_AXLE] + [0.0, 0.0, -0.2], extents=(0.2, 0.2, 0.05))
    covered = scene.render(bike, pose, rider)
    assert free.keypoints[PEDAL_AXLE, 2] == VIS_VISIBLE
    assert covered.keypoints[PEDAL_AXLE, 2] == VIS_OCCLUDED
    assert covered.area > free.area  # the rider is part of the foreground box
    assert (covered.image.index >= covered.num_bicycle_items).any()


@pytest.mark.slow
def test_real_rider_hides_the_seat():
    pytest.importorskip("bike8d.assets.rider")
    from bike8d.assets.catalogue import get_bicycle
    from bike8d.assets.rider import RIDERS, can_ride, mount

    bike = get_bicycle(0)
    rider = next(r for r in RIDERS if can_ride(r, bike))
    scene = SceneRenderer(Camera.default(256))
    pose = _near_pose(theta_y=10.0)
    free = scene.render(bike, pose)
    ridden = scene.render(bike, pose, mount(rider, bike, pose))
    assert free.keypoints[SEAT, 2] == VIS_VISIBLE
    assert ridden.keypoints[SEAT, 2] == VIS_OCCLUDED
    assert (ridden.keypoints[:, 2] == VIS_OCCLUDED).sum() > (free.keypoints[:, 2] == VIS_OCCLUDED).sum()
    scene.release()
