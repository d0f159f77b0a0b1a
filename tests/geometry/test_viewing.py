"""The camera-aware encodings (geometry.viewing): round trips and the invariances they exist for."""

import numpy as np
import pytest
import torch

from bike8d.geometry.camera import camera_rotation, fov_intrinsics, project
from bike8d.geometry.viewing import decode_translation, encode_translation, ray_yaw, view_info


def _camera():
    return fov_intrinsics(70.0, 960, 540), np.array([0.4, -1.6, -9.0]), camera_rotation(8.0, 12.0, -3.0)


def test_translation_code_round_trip():
    K, C, R = _camera()
    T = np.array([[0.5, 0.1, 1.5], [-0.8, -0.3, -4.0]])
    uv = project(T[:, None], K, C, R)[:, 0]
    box = np.concatenate([uv - [40, 90], [[80, 100], [60, 70]]], 1)  # boxes around the ground points
    code = encode_translation(T, K, C, R, box)
    assert np.all(np.abs(code) < 1)
    np.testing.assert_allclose(decode_translation(code, K, C, R, box), T, atol=1e-9)


def test_same_view_through_another_focal_length_same_numbers():
    # The photo scaled by 2 with K scaled by 2 is the same view: the view numbers, the translation code
    # and the ray yaw do not change, so a camera-aware network sees the same inputs and gives the same pose.
    K, C, R = _camera()
    K2 = K.copy()
    K2[:2] *= 2
    box = np.array([[300.0, 200.0, 90.0, 120.0]])
    T = np.array([[0.2, 0.05, 0.5]])
    np.testing.assert_allclose(view_info(box, K, R, np.array([960.0, 540.0])),
                               view_info(box * 2, K2, R, np.array([1920.0, 1080.0])), atol=1e-12)
    np.testing.assert_allclose(encode_translation(T, K, C, R, box), encode_translation(T, K2, C, R, box * 2),
                               atol=1e-12)
    np.testing.assert_allclose(ray_yaw(box, K, R), ray_yaw(box * 2, K2, R), atol=1e-12)


def test_ray_yaw_is_the_bearing_of_the_box():
    K = fov_intrinsics(60.0, 512, 512)
    centred = np.array([[236.0, 236.0, 40.0, 40.0]])
    assert ray_yaw(centred, K, np.eye(3))[0] == pytest.approx(0.0, abs=1e-9)
    right = np.array([[492.0, 236.0, 40.0, 40.0]])  # centre on the right edge: half the field of view
    assert ray_yaw(right, K, np.eye(3))[0] == pytest.approx(30.0, abs=1e-9)
    assert ray_yaw(centred, K, camera_rotation(25.0, 10.0, 0.0))[0] == pytest.approx(25.0, abs=1e-9)


def test_allocentric_egocentric_round_trip():
    # The network's yaw is allocentric: world = allocentric + psi, and back.
    from bike8d.model.network import _turn

    rng = np.random.default_rng(0)
    allo = torch.tensor(rng.uniform(-180, 180, 64))
    psi = torch.tensor(rng.uniform(-60, 60, 64))
    v = torch.stack([torch.cos(torch.deg2rad(allo)), torch.sin(torch.deg2rad(allo))], -1)
    world = torch.rad2deg(torch.atan2(*_turn(v, psi).unbind(-1)[::-1]))
    np.testing.assert_allclose(((world - allo - psi + 180) % 360 - 180).numpy(), 0, atol=1e-9)
    back = torch.rad2deg(torch.atan2(*_turn(_turn(v, psi), -psi).unbind(-1)[::-1]))
    np.testing.assert_allclose(((back - allo + 180) % 360 - 180).numpy(), 0, atol=1e-9)


def test_view_info_reads_roll_and_elevation():
    K = fov_intrinsics(60.0, 512, 512)
    box = np.array([236.0, 236.0, 40.0, 40.0])
    v = view_info(box, K, camera_rotation(0.0, 20.0, 0.0), np.array([512.0, 512.0]))
    assert v[4] == pytest.approx(np.radians(-20.0), abs=1e-6)  # the ray through the centre: 20 deg down
    assert v[5] == pytest.approx(0.0, abs=1e-9) and v[6] == 0.0
    v = view_info(box, K, camera_rotation(0.0, 0.0, 4.0), np.array([512.0, 512.0]))
    assert v[5] == pytest.approx(np.radians(4.0), abs=1e-9)  # gravity turned by the roll in the image
    assert view_info(np.array([0.0, 100.0, 50.0, 50.0]), K, np.eye(3), np.array([512.0, 512.0]))[6] == 1.0
