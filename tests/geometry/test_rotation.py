import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from bike8d.geometry import axis_angle_matrix, euler_xyz_to_matrix, rotation_angle_deg


def test_euler_matches_scipy_oracle():
    rng = np.random.default_rng(0)
    angles = rng.uniform(-180, 180, size=(64, 3))
    ref = Rotation.from_euler("xyz", angles, degrees=True).as_matrix()
    np.testing.assert_allclose(euler_xyz_to_matrix(angles), ref, atol=1e-12)


def test_euler_is_extrinsic_x_then_y_then_z():
    # Rz(90) Ry(0) Rx(90): x-axis first maps y -> z, then z-rotation leaves z. So e_y -> e_z.
    R = euler_xyz_to_matrix(np.array([90.0, 0.0, 90.0]))
    np.testing.assert_allclose(R @ [0, 1, 0], [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(R @ [1, 0, 0], [0, 1, 0], atol=1e-12)


def test_axis_angle_matches_scipy_rotvec():
    rng = np.random.default_rng(1)
    axis = rng.normal(size=(32, 3))
    ang = rng.uniform(-400, 400, size=32)
    unit = axis / np.linalg.norm(axis, axis=1, keepdims=True)
    ref = Rotation.from_rotvec(unit * np.deg2rad(ang)[:, None]).as_matrix()
    np.testing.assert_allclose(axis_angle_matrix(axis, ang), ref, atol=1e-12)


def test_float32_torch_batched_and_differentiable():
    a = torch.zeros(5, 7, 3, requires_grad=True)
    R = euler_xyz_to_matrix(a)
    assert R.shape == (5, 7, 3, 3) and R.dtype == torch.float32
    R.sum().backward()
    assert a.grad is not None


def test_rotation_angle():
    Ra = euler_xyz_to_matrix(np.array([0.0, 30.0, 0.0]))
    Rb = euler_xyz_to_matrix(np.array([0.0, -15.0, 0.0]))
    assert rotation_angle_deg(Ra, Rb) == pytest.approx(45.0)
    assert rotation_angle_deg(Ra, Ra) == pytest.approx(0.0, abs=1e-5)


def test_shape_errors_name_the_expected_shape():
    with pytest.raises(ValueError, match=r"angles_deg: expected shape \(\.\.\., 3\)"):
        euler_xyz_to_matrix(np.zeros((4, 2)))
