import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from bike8d.geometry.box3d import CORNER_BITS, OrientedBox, box_corners, box_halfspaces, box_iou, make_box

UNIT = make_box([0, 0, 0], [1, 1, 1])


def monte_carlo_iou(a: OrientedBox, b: OrientedBox, n: int = 400_000, seed: int = 0) -> float:
    """Naive reference: sample a uniformly, count points inside b; IoU = f Va / (Va + Vb - f Va)."""
    rng = np.random.default_rng(seed)
    q = rng.uniform(a.bmin, a.bmax, size=(n, 3)) @ a.R.T + a.T  # (n, 3) world points in a
    local = (q - b.T) @ b.R  # b's frame
    inside = np.all((local >= b.bmin) & (local <= b.bmax), axis=1).mean()
    inter = inside * a.volume
    return inter / (a.volume + b.volume - inter)


@pytest.mark.parametrize("d", [0.0, 0.1, 0.25, 0.5, 0.9])
@pytest.mark.parametrize("axis", [0, 1, 2])
def test_shifted_unit_box_closed_form(d, axis):
    T = np.zeros(3)
    T[axis] = d
    assert box_iou(UNIT, make_box([0, 0, 0], [1, 1, 1], T=T)) == pytest.approx((1 - d) / (1 + d), abs=1e-9)


def test_identical_disjoint_touching():
    R = Rotation.from_euler("xyz", [10, 70, -30], degrees=True).as_matrix()
    a = make_box([-0.5, -1.1, -0.3], [1.2, 0.0, 0.3], R, [0.3, 0.1, 12.0])
    assert box_iou(a, a) == pytest.approx(1.0, abs=1e-9)
    assert box_iou(UNIT, make_box([0, 0, 0], [1, 1, 1], T=[3, 0, 0])) == 0.0
    assert box_iou(UNIT, make_box([0, 0, 0], [1, 1, 1], T=[1, 0, 0])) == 0.0  # touching face
    assert box_iou(UNIT, make_box([0, 0, 0], [1, 1, 1], T=[1, 1, 1])) == 0.0  # touching corner
    # close but apart along a rotated face: bounding spheres overlap, the boxes do not
    R45 = Rotation.from_euler("z", 45, degrees=True).as_matrix()
    assert box_iou(UNIT, make_box([0, 0, 0], [1, 1, 1], R45, [1.0 + np.sqrt(0.5) + 1e-3, 0, 0])) == 0.0


@pytest.mark.parametrize("axis", ["x", "y", "z"])
def test_cube_rotated_90_degrees_about_an_axis_is_itself(axis):
    cube = make_box([-0.5] * 3, [0.5] * 3)
    R = Rotation.from_euler(axis, 90, degrees=True).as_matrix()
    assert box_iou(cube, make_box([-0.5] * 3, [0.5] * 3, R)) == pytest.approx(1.0, abs=1e-9)
    # a 2 x 1 x 1 slab turned 90 degrees about z: intersection 1 x 1 x 1, IoU = 1 / (2 + 2 - 1)
    slab = make_box([-1, -0.5, -0.5], [1, 0.5, 0.5])
    turned = make_box([-1, -0.5, -0.5], [1, 0.5, 0.5], Rotation.from_euler("z", 90, degrees=True).as_matrix())
    assert box_iou(slab, turned) == pytest.approx(1.0 / (2 + 2 - 1), abs=1e-9)


def test_random_rotated_boxes_against_monte_carlo_and_symmetric():
    rng = np.random.default_rng(1)
    for i in range(8):
        Ra = Rotation.random(random_state=i).as_matrix()
        Rb = Rotation.from_rotvec(rng.normal(size=3) * 0.4).as_matrix() @ Ra
        a = make_box([-0.6, -1.0, -0.3], [1.0, 0.0, 0.3], Ra, rng.normal(size=3))
        b = make_box([-0.5, -1.2, -0.25], [1.1, 0.0, 0.35], Rb, a.T + rng.normal(size=3) * 0.25)
        exact = box_iou(a, b)
        assert box_iou(b, a) == pytest.approx(exact, abs=1e-9)
        assert exact == pytest.approx(monte_carlo_iou(a, b, seed=i), abs=0.01)


def test_corners_follow_the_diagram_and_halfspaces_contain_them():
    R = Rotation.from_euler("xyz", [5, 120, -3], degrees=True).as_matrix()
    box = make_box([-1, -2, -0.5], [1, 0, 0.5], R, [1, 2, 3])
    c = box_corners(box)  # (8, 3)
    assert c.shape == (8, 3)
    local = (c - box.T) @ R
    np.testing.assert_allclose(local[0], box.bmin, atol=1e-12)
    np.testing.assert_allclose(local[7], box.bmax, atol=1e-12)
    np.testing.assert_allclose(local[1], [1, -2, -0.5], atol=1e-12)  # bit 0: x at max
    assert CORNER_BITS[6].tolist() == [False, True, True]
    hs = box_halfspaces(box)
    assert np.all(c @ hs[:, :3].T + hs[:, 3] <= 1e-9)
    assert np.all(box.centre @ hs[:, :3].T + hs[:, 3] < 0)


def test_bad_boxes_raise_naming_the_field():
    with pytest.raises(ValueError, match="min < max"):
        make_box([0, 0, 0], [1, 0, 1])
    with pytest.raises(ValueError, match="R: expected shape"):
        make_box([0, 0, 0], [1, 1, 1], R=np.eye(2))
