import numpy as np
import pytest
import torch

from bike8d.geometry import DEFAULT_C, DEFAULT_K, Camera, inside_image, project
from bike8d.geometry.camera import spec_cameras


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


def test_projection_with_R_hand_computed():
    # A camera 1.5 m up at the origin, pitched 90 deg down: its optical axis is world +Y (down), its x axis
    # world +X and its y axis world -Z. R's rows are the camera axes in the world.
    R = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])
    C = np.array([0.0, -1.5, 0.0])
    K = np.array([[100.0, 0, 50], [0, 100.0, 40], [0, 0, 1]])
    # X = (0.3, 0, 0.6): X - C = (0.3, 1.5, 0.6) -> x_c = (0.3, -0.6, 1.5)
    #   -> u = 100 * 0.2 + 50 = 70, v = 100 * -0.4 + 40 = 0
    uv = project(np.array([[0.3, 0.0, 0.6]]), K, C, R)
    np.testing.assert_allclose(uv, [[70.0, 0.0]])
    from bike8d.geometry.camera import depth, rays

    np.testing.assert_allclose(depth(np.array([[0.3, 0.0, 0.6]]), C, R), [1.5])
    d = rays(uv, K, R)  # the pixel's ray in the world points at the point
    np.testing.assert_allclose(d[0], np.array([0.3, 1.5, 0.6]) / np.linalg.norm([0.3, 1.5, 0.6]))
    cam = Camera(K=K, C=C, R=R, width=100, height=80)
    np.testing.assert_allclose(cam.axis, [0, 1, 0])
    assert Camera.from_json(cam.to_json(), 100, 80).R.tolist() == R.tolist()
    assert "R" not in Camera.default().to_json()  # the identity is left out (SPEC §5)


def test_random_camera_rotation_conventions():
    from bike8d.geometry.camera import camera_rotation

    np.testing.assert_allclose(camera_rotation(0, 0, 0), np.eye(3))
    down = camera_rotation(0, 30, 0).T @ [0, 0, 1]  # optical axis in the world
    np.testing.assert_allclose(down, [0, np.sin(np.radians(30)), np.cos(np.radians(30))], atol=1e-12)
    left = camera_rotation(90, 0, 0).T @ [0, 0, 1]  # yaw 90: looking along +X
    np.testing.assert_allclose(left, [1, 0, 0], atol=1e-12)
    R = camera_rotation(12, -7, 4)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)


def test_spec_cameras_replace_a_batch_camera_by_the_scaled_spec_one():
    """What a fixed-camera network assumes for every image: the SPEC camera scaled to its size, whatever
    camera the batch carries (the other fields untouched)."""
    size = torch.tensor([[640.0, 426.0], [512.0, 512.0]])
    batch = {"K": torch.eye(3).expand(2, 3, 3) * 7, "C": torch.ones(2, 3), "R": -torch.eye(3).expand(2, 3, 3),
             "size": size, "box": torch.zeros(2, 4)}
    out = spec_cameras(batch)
    assert out["box"] is batch["box"] and out["size"] is size
    assert torch.allclose(out["K"][0], torch.as_tensor(Camera.default(640, 426).K, dtype=torch.float32))
    assert torch.allclose(out["K"][1], torch.as_tensor(DEFAULT_K, dtype=torch.float32))
    assert float(out["K"][0, 0, 0]) == pytest.approx(DEFAULT_K[0, 0] * 640 / 512)
    assert torch.allclose(out["C"], torch.as_tensor(DEFAULT_C, dtype=torch.float32).expand(2, 3))
    assert torch.equal(out["R"], torch.eye(3).expand(2, 3, 3))


def test_retarget_translation_hand_computed():
    """Same pixel, depth by the focal ratio: T = (1, 0.25, 8) is at Xc = (1, 1, 20), pixel (296, 296) through
    the SPEC K; through twice the focal length the same pixel at twice the depth is Xc = (1, 1, 40)."""
    from bike8d.geometry.camera import retarget_translation

    K2 = DEFAULT_K.copy()
    K2[0, 0] = K2[1, 1] = 1600.0
    T = np.array([[1.0, 0.25, 8.0]])
    np.testing.assert_allclose(retarget_translation(T, DEFAULT_K, K2, DEFAULT_C), [[1.0, 0.25, 28.0]])
    np.testing.assert_allclose(retarget_translation(T, DEFAULT_K, DEFAULT_K, DEFAULT_C), T)
    Ks = torch.tensor(np.stack([DEFAULT_K, DEFAULT_K])), torch.tensor(np.stack([K2, DEFAULT_K]))
    both = retarget_translation(torch.tensor(np.repeat(T, 2, 0)), *Ks, torch.tensor(DEFAULT_C))
    np.testing.assert_allclose(both.numpy(), [[1.0, 0.25, 28.0], [1.0, 0.25, 8.0]])
