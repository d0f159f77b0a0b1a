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


# The perspective crop (model.perspective_crop): P_b, the homography of a virtual camera turned to the box.
WIDE_K = np.array([[400.0, 0.0, 480.0], [0.0, 400.0, 270.0], [0.0, 0.0, 1.0]])  # 960 x 540, 100° across


def _rot(axis: str, deg: float) -> np.ndarray:
    from bike8d.geometry import axis_angle_matrix

    return np.asarray(axis_angle_matrix(np.array({"x": [1.0, 0, 0], "y": [0, 1.0, 0]}[axis]), np.array(deg)))


def test_perspective_crop_on_the_axis_is_the_affine_crop():
    from bike8d.geometry.crop import perspective_map

    for box in ([430.0, 240.0, 100.0, 60.0], [455.0, 200.0, 50.0, 140.0]):  # centred on the principal point
        A = np.vstack([crop_matrix(box, 192), [0.0, 0.0, 1.0]])
        np.testing.assert_allclose(perspective_map(np.array(box), WIDE_K, 192), A, atol=1e-9)


def test_perspective_crop_is_a_camera_looking_at_the_box_centre():
    """P_b = K_v R_v K^-1: the box centre goes to the crop's centre, R_v is a rotation turning the ray
    through the box centre onto the optical axis with no roll (the camera's x axis stays horizontal:
    R_v's (0, 1) entry is 0), the wider extent fills S, and crop_points / uncrop_points invert."""
    from bike8d.geometry.crop import crop_camera, perspective_map

    box = np.array([800.0, 60.0, 120.0, 90.0])  # 45° right of the axis and up
    K_v, R_v = crop_camera(box, WIDE_K, 192)
    np.testing.assert_allclose(R_v @ R_v.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R_v) > 0 and abs(R_v[0, 1]) < 1e-12  # its x axis has no vertical part: no roll
    centre = np.array([box[0] + box[2] / 2, box[1] + box[3] / 2, 1.0])
    ray = np.linalg.inv(WIDE_K) @ centre
    np.testing.assert_allclose(R_v @ ray / np.linalg.norm(ray), [0.0, 0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(K_v[[0, 1], [2, 2]], [96.0, 96.0])
    assert K_v[0, 0] == K_v[1, 1] and K_v[0, 1] == 0
    np.testing.assert_allclose(crop_points(centre[None, :2], box, 192, K=WIDE_K), [[96.0, 96.0]], atol=1e-9)
    mids = np.array([[box[0], centre[1]], [box[0] + box[2], centre[1]]])
    m = crop_points(mids, box, 192, K=WIDE_K)
    assert np.isclose(abs(m[1, 0] - m[0, 0]), 192.0)  # the box is wider than tall
    uv = np.random.default_rng(0).uniform([700, 0], [960, 200], (20, 2))
    np.testing.assert_allclose(uncrop_points(crop_points(uv, box, 192, K=WIDE_K), box, 192, K=WIDE_K), uv,
                               atol=1e-9)
    P = perspective_map(box, WIDE_K, 192)
    np.testing.assert_allclose(P / P[2, 2], (K_v @ R_v @ np.linalg.inv(WIDE_K)) / P[2, 2], atol=1e-12)


def test_an_object_off_the_axis_looks_in_its_perspective_crop_as_on_the_axis():
    """The same bicycle-sized rectangle seen by a camera turned 40° away from it (and 15° down) and by
    one pointed at it: its corners land within 5 % of the crop of where the second camera's crop puts them
    in the perspective crop of the first (not exactly: the box is the image's, whose centre is not the
    rectangle's), and more than four times farther off in the first's affine crop."""
    from bike8d.geometry import project

    X = np.array([[-0.8, -0.5, 0.0], [0.8, -0.5, 0.0], [0.8, 0.5, 0.0], [-0.8, 0.5, 0.0]]) + [0, 0, 10.0]
    C = np.zeros(3)

    def seen(R):
        uv = np.asarray(project(X, WIDE_K, C, R))
        lo, hi = uv.min(0), uv.max(0)
        return uv, np.array([*lo, *(hi - lo)])

    on, box_on = seen(np.eye(3))
    off, box_off = seen(_rot("y", 40.0) @ _rot("x", -15.0))  # the square 40° to the side, 15° up
    ref = crop_points(on, box_on, 192)
    persp = np.abs(crop_points(off, box_off, 192, K=WIDE_K) - ref).max()
    affine = np.abs(crop_points(off, box_off, 192) - ref).max()
    assert persp < 0.05 * 192 and affine > 4 * persp, (persp, affine)


def test_perspective_crop_pixels_follow_its_points():
    """A bright pixel off the axis lands in the warped perspective crop where crop_points(K=) puts it."""
    img = np.zeros((540, 960), np.float32)
    img[100, 850] = 1.0
    box = [800.0, 60.0, 120.0, 90.0]
    crop = warp_crop(img, box, 192, K=WIDE_K)
    ys, xs = np.nonzero(crop > 0.05 * crop.max())
    w = crop[ys, xs]
    centre = np.array([(w * (xs + 0.5)).sum() / w.sum(), (w * (ys + 0.5)).sum() / w.sum()])
    want = crop_points(np.array([[850.5, 100.5]]), np.array(box), 192, K=WIDE_K)[0]
    np.testing.assert_allclose(centre, want, atol=0.7)


def test_perspective_crop_of_the_mirrored_image_is_the_mirrored_crop():
    """Pan then tilt is mirror-symmetric: the flipped image's crop (mirrored box and camera) is the crop
    flipped, so flipped training items and the flip test stay exact."""
    from bike8d.geometry.camera import mirror_camera

    rng = np.random.default_rng(1)
    img = cv2.resize(rng.integers(0, 255, (27, 48, 3), dtype=np.uint8), (960, 540),
                     interpolation=cv2.INTER_LINEAR)
    box = np.array([760.0, 80.0, 150.0, 110.0])
    K_m, _, _ = mirror_camera(WIDE_K, np.zeros(3), np.eye(3), 960)
    a = warp_crop(img, box, 96, K=WIDE_K).astype(float)
    b = warp_crop(np.ascontiguousarray(img[:, ::-1]), mirror_box(box, 960), 96, K=K_m)[:, ::-1].astype(float)
    assert np.abs(a - b)[2:-2, 2:-2].mean() < 1.0
    uv = np.array([[800.0, 120.0], [900.0, 170.0]])
    p = crop_points(uv, box, 96, K=WIDE_K)
    q = crop_points(np.c_[960 - uv[:, 0], uv[:, 1]], mirror_box(box, 960), 96, K=K_m)
    np.testing.assert_allclose(np.c_[96 - q[:, 0], q[:, 1]], p, atol=1e-9)


def test_world_to_crop_through_the_crop_camera_is_the_perspective_crop():
    """as_crop_camera: (K_v, R_v R, [0, 0, S, S]) through the affine crop functions gives P_b's crop
    coordinates, batched, for a pitched camera; and recrop from a context crop matches the direct one."""
    from bike8d.geometry.crop import as_crop_camera, recrop, world_to_crop

    g = torch.Generator().manual_seed(0)
    K = torch.tensor(WIDE_K).expand(3, 3, 3)
    R = torch.tensor(_rot("x", 12.0)).expand(3, 3, 3)
    C = torch.tensor([0.0, -1.6, -8.0]).expand(3, 3)
    X = torch.randn(3, 11, 3, generator=g, dtype=torch.float64) + torch.tensor([2.0, 0.0, 4.0])
    box = torch.tensor([[700.0, 300.0, 200.0, 150.0], [50.0, 350.0, 120.0, 90.0], [430.0, 230.0, 90.0, 90.0]],
                       dtype=torch.float64)
    direct = world_to_crop(X, K, C, box, 192, R, perspective=True)
    Kv, Rv, unit = as_crop_camera(K, R, box, 192)
    torch.testing.assert_close(world_to_crop(X, Kv, C, unit, 192, Rv), direct, atol=1e-9, rtol=0)
    rng = np.random.default_rng(2)
    img = cv2.resize(rng.integers(0, 255, (27, 48, 3), dtype=np.uint8), (960, 540),
                     interpolation=cv2.INTER_LINEAR)
    b, ctx = np.array([760.0, 80.0, 150.0, 110.0]), np.array([715.0, 15.0, 240.0, 240.0])
    again = recrop(warp_crop(img, ctx, 154), ctx, b, 96, K=WIDE_K).astype(float)
    assert np.abs(warp_crop(img, b, 96, K=WIDE_K).astype(float) - again)[4:-4, 4:-4].mean() < 2.5


def test_the_translation_code_in_the_crop_camera():
    """geometry.viewing's code through the crop's camera (model.perspective_translation): decode inverts
    encode, and its (du, dv) place the ground point where the perspective crop puts it, in crop sides
    from the crop's centre."""
    from bike8d.geometry.crop import as_crop_camera
    from bike8d.geometry.viewing import UV_RANGE, decode_translation, encode_translation

    K = torch.tensor(WIDE_K).expand(2, 3, 3)
    R = torch.tensor(_rot("x", 10.0)).expand(2, 3, 3)
    C = torch.tensor([0.0, -1.2, -6.0]).expand(2, 3)
    T = torch.tensor([[4.0, 0.0, 3.0], [-3.0, 0.0, 8.0]], dtype=torch.float64)
    box = torch.tensor([[750.0, 250.0, 160.0, 120.0], [120.0, 260.0, 90.0, 70.0]], dtype=torch.float64)
    Kv, Rv, unit = as_crop_camera(K, R, box, 192)
    code = encode_translation(T, Kv, C, Rv, unit)
    torch.testing.assert_close(decode_translation(code, Kv, C, Rv, unit), T, atol=1e-9, rtol=0)
    from bike8d.geometry import project

    uv = crop_points(project(T[:, None], K, C, R), box, 192, K=K)[:, 0]
    torch.testing.assert_close(code[:, :2] * UV_RANGE, (uv - 96.0) / 192, atol=1e-9, rtol=0)
