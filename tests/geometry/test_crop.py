import cv2
import numpy as np
import torch

from bike8d.geometry import (
    box_info,
    crop_matrix,
    crop_points,
    denormalise_crop,
    mirror_box,
    normalise_crop,
    uncrop_points,
    warp_crop,
)


def test_box_corners_go_to_crop_corners_for_square_box():
    box = np.array([100.0, 50.0, 200.0, 200.0])
    corners = np.array([[100, 50], [300, 50], [100, 250], [300, 250]], float)
    np.testing.assert_allclose(crop_points(corners, box, 512), [[0, 0], [512, 0], [0, 512], [512, 512]])


def test_wide_box_is_centred_in_square_crop():
    box = np.array([10.0, 20.0, 100.0, 50.0])  # s = 100, centre (60, 45)
    corners = np.array([[10, 20], [110, 70]], float)
    np.testing.assert_allclose(crop_points(corners, box, 100), [[0, 25], [100, 75]])


def test_round_trip_and_normalisation():
    rng = np.random.default_rng(0)
    uv = rng.uniform(0, 512, size=(4, 11, 2))
    box = np.array([[30.0, 40.0, 120.0, 90.0]] * 4)
    np.testing.assert_allclose(uncrop_points(crop_points(uv, box, 256), box, 256), uv, atol=1e-9)
    assert np.allclose(normalise_crop(np.array([[0.0, 512.0]]), 512), [[-1, 1]])
    np.testing.assert_allclose(denormalise_crop(normalise_crop(uv, 512), 512), uv)


def test_matrix_equals_point_map():
    box = [33.0, 12.5, 80.0, 140.0]
    uv = np.array([[50.0, 60.0], [33.0, 12.5]])
    A = crop_matrix(box, 224)
    np.testing.assert_allclose(uv @ A[:, :2].T + A[:, 2], crop_points(uv, np.array(box), 224))


def test_image_warp_is_the_same_affine_as_the_points():
    # A single bright pixel at (i, j) = (70, 40) covers [70, 71) x [40, 41), centre (70.5, 40.5).
    img = np.zeros((128, 128), np.float32)
    img[40, 70] = 1.0
    box = [60.0, 30.0, 32.0, 32.0]  # s = 32, S = 128: a 4x upscale
    crop = warp_crop(img, box, 128)
    ys, xs = np.nonzero(crop > 0.5)
    centre = np.array([xs.mean() + 0.5, ys.mean() + 0.5])
    np.testing.assert_allclose(centre, crop_points(np.array([[70.5, 40.5]]), np.array(box), 128)[0], atol=0.6)


def test_warp_pads_with_zeros_outside():
    img = np.full((64, 64, 3), 255, np.uint8)
    crop = warp_crop(img, [-32.0, 0.0, 64.0, 64.0], 64)  # left half outside the image
    assert crop[:, :30].max() == 0 and crop[:, 34:].min() == 255


def test_box_info():
    info = box_info(torch.tensor([[192.0, 256.0, 128.0, 64.0]]), 512, 512)
    torch.testing.assert_close(info, torch.tensor([[0.0, 0.125, 0.25, 2.0]]))


def test_recrop_from_a_context_crop_is_the_direct_crop():
    from bike8d.geometry.crop import recrop, warp_crop

    rng = np.random.default_rng(0)
    small = rng.integers(0, 255, (12, 16, 3), dtype=np.uint8)
    image = cv2.resize(small, (160, 120), interpolation=cv2.INTER_LINEAR)  # smooth: resampling is gentle
    box, ctx = np.array([50.0, 30.0, 40.0, 50.0]), np.array([35.0, 15.0, 80.0, 80.0])
    moved = np.array([48.0, 35.0, 44.0, 41.0])
    context = warp_crop(image, ctx, 128)  # 1.6 px of context per crop px, as the loader keeps it
    for b in (box, moved):
        direct = warp_crop(image, b, 64).astype(float)
        again = recrop(context, ctx, b, 64).astype(float)
        assert np.abs(direct - again)[4:-4, 4:-4].mean() < 2.0  # up to the second resampling


def test_mirror_box_holds_the_mirrored_corners_and_keeps_its_input():
    box = np.array([[30.0, 40.0, 100.0, 60.0], [0.0, 5.0, 640.0, 20.0]])
    out = mirror_box(box, 640)
    corners = box[:, 0] + np.array([[0.0], [1.0]]) * box[:, 2]  # (2, B) left and right edges, u
    np.testing.assert_allclose(np.sort(640 - corners, 0), out[:, 0] + np.array([[0.0], [1.0]]) * out[:, 2])
    np.testing.assert_array_equal(out[:, 1:], box[:, 1:])
    assert box[0, 0] == 30.0  # the input is not changed
    t = torch.tensor(box)
    np.testing.assert_allclose(mirror_box(mirror_box(t, torch.tensor([640.0, 640.0])), 640).numpy(), box)
