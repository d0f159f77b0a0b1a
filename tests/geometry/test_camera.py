import numpy as np
import pytest
import torch

from bike8d.geometry import DEFAULT_C, DEFAULT_K, Camera, inside_image, project


def test_projection_hand_computed():
    # X = (1, 0.25, 8): Xc = (1, 1.0, 20) -> u = 800 * 1/20 + 256 = 296, v = 800 * 1/20 + 256 = 296.
    uv = project(np.array([[1.0, 0.25, 8.0], [0.0, -0.75, 0.0]]), DEFAULT_K, DEFAULT_C)
    np.testing.assert_allclose(uv, [[296.0, 296.0], [256.0, 256.0]])


def test_projection_any_K_and_C():
    K = np.array([[500.0, 0, 100], [0, 400, 50], [0, 0, 1]])
    C = np.array([1.0, 2.0, 3.0])
    uv = project(np.array([[2.0, 4.0, 7.0]]), K, C)  # Xc = (1, 2, 4)
    np.testing.assert_allclose(uv, [[500 / 4 + 100, 400 * 2 / 4 + 50]])


def test_default_camera_scales_with_size():
    cam = Camera.default(256)
    assert cam.K[0, 0] == 400 and cam.K[0, 2] == 128 and cam.width == 256
    X = np.array([[0.3, -0.2, 1.0]])
    np.testing.assert_allclose(project(X, cam.K, cam.C), project(X, DEFAULT_K, DEFAULT_C) / 2)


def test_batched_torch_gradcheck():
    X = torch.randn(2, 11, 3, dtype=torch.float64) * 0.5 + torch.tensor([0, 0, 2.0], dtype=torch.float64)
    X.requires_grad_(True)
    K = torch.tensor(DEFAULT_K, requires_grad=True)
    C = torch.tensor(DEFAULT_C)
    assert project(X, K, C).shape == (2, 11, 2)
    assert torch.autograd.gradcheck(lambda x, k: project(x, k, C), (X, K))


def test_inside_image():
    uv = np.array([[0, 0], [511.99, 100], [512, 3], [-0.01, 5]])
    assert inside_image(uv, 512, 512).tolist() == [True, True, False, False]


def test_shape_error():
    with pytest.raises(ValueError, match="X: expected shape"):
        project(np.zeros((3, 2)), DEFAULT_K, DEFAULT_C)
