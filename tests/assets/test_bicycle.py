"""Procedural bicycles: keypoints come from the geometry, posed meshes follow posed keypoints."""

import dataclasses

import numpy as np
import pytest

from bike8d.assets.bicycle import PARTS, BicycleParams, build_bicycle, outer_wheel_radius
from bike8d.assets.catalogue import CATALOGUE, get_bicycle
from bike8d.kinematics.articulation import repose
from bike8d.kinematics.keypoints import (
    FRONT_WHEEL_CENTER,
    GROUND,
    LEFT_HANDLE,
    PEDAL_AXLE,
    PEDAL_LEFT,
    PEDAL_RIGHT,
    REAR_WHEEL_CENTER,
    RIGHT_HANDLE,
    SEAT,
    STEERING_AXIS_1,
    STEERING_AXIS_2,
)
from bike8d.kinematics.pose import PARAMS

BIKES = [0, 5, 9, 14, 16, 19, 21]  # road, mountain, city, bmx, kids, cruiser, folding


def pose(**kw):
    return np.array([kw.get(k, 0.0) for k in PARAMS])


def posed_centroid(bike, name, p):
    pc, M = next((pc, M) for pc, M in bike.posed_pieces(p) if pc.name == name)
    c = pc.mesh.bounds.mean(0)  # centre of the piece's box (symmetric pieces: their centre)
    return M[:3, :3] @ c + M[:3, 3]


@pytest.mark.parametrize("i", BIKES)
def test_wheel_centres_from_wheel_placement(i):
    b = get_bicycle(i)
    R = outer_wheel_radius(b.params.wheel_in, b.params.tyre_width)
    for kp, tyre in ((FRONT_WHEEL_CENTER, "front_tyre"), (REAR_WHEEL_CENTER, "rear_tyre")):
        assert b.keypoints[kp][1] == pytest.approx(-R)
        lo, hi = b.piece(tyre).mesh.bounds
        np.testing.assert_allclose((lo + hi) / 2, b.keypoints[kp], atol=1e-9)
        assert lo[1] == pytest.approx(-2 * R) and hi[1] == pytest.approx(0.0, abs=1e-9)  # touches y = 0
    wb = np.linalg.norm(b.keypoints[FRONT_WHEEL_CENTER] - b.keypoints[REAR_WHEEL_CENTER])
    assert wb == pytest.approx(b.params.wheelbase)


@pytest.mark.parametrize("i", BIKES)
def test_crank_and_pedals_from_crank_length(i):
    b = get_bicycle(i)
    p, k = b.params, b.keypoints
    L, w = p.crank_length, p.pedal_spacing
    np.testing.assert_allclose(k[PEDAL_RIGHT], k[PEDAL_AXLE] + [L, 0, -w], atol=1e-12)
    np.testing.assert_allclose(k[PEDAL_LEFT], k[PEDAL_AXLE] + [-L, 0, w], atol=1e-12)
    assert np.linalg.norm((k[PEDAL_RIGHT] - k[PEDAL_AXLE])[:2]) == pytest.approx(L)
    for name, kp in (("pedal_right", PEDAL_RIGHT), ("pedal_left", PEDAL_LEFT)):
        np.testing.assert_allclose(b.piece(name).mesh.bounds.mean(0), k[kp], atol=1e-9)
    # bottom bracket height = wheel radius - BB drop; ground keypoint under it
    assert -k[PEDAL_AXLE][1] == pytest.approx(p.wheel_radius - p.bb_drop)
    np.testing.assert_array_equal(k[GROUND], 0.0)


@pytest.mark.parametrize("i", BIKES)
def test_seat_steering_and_grips_from_geometry(i):
    b = get_bicycle(i)
    p, k = b.params, b.keypoints
    lo, hi = b.piece("saddle").mesh.bounds
    assert k[SEAT][1] == pytest.approx(lo[1])  # top of the saddle (y down)
    assert k[SEAT][0] == pytest.approx((lo[0] + hi[0]) / 2)
    assert np.linalg.norm(k[SEAT] - k[PEDAL_AXLE]) == pytest.approx(p.saddle_height)  # along the seat tube
    a = k[STEERING_AXIS_1] - k[STEERING_AXIS_2]
    assert np.degrees(np.arctan2(-a[1], -a[0])) == pytest.approx(p.head_angle)
    assert k[STEERING_AXIS_1][1] < k[STEERING_AXIS_2][1] and k[STEERING_AXIS_1][0] < k[STEERING_AXIS_2][0]
    # front axle is fork_offset ahead of the steering axis
    d = k[FRONT_WHEEL_CENTER] - k[STEERING_AXIS_2]
    assert abs(np.cross(a / np.linalg.norm(a), d)[2]) == pytest.approx(p.fork_offset)
    for kp, name in ((LEFT_HANDLE, "grip_left"), (RIGHT_HANDLE, "grip_right")):
        np.testing.assert_allclose(b.piece(name).mesh.bounds.mean(0), k[kp], atol=2e-3)
    assert k[LEFT_HANDLE][2] > 0 > k[RIGHT_HANDLE][2]
    if p.bar_shape in ("flat", "riser", "bmx"):  # grip axis across the bicycle
        assert k[LEFT_HANDLE][2] - k[RIGHT_HANDLE][2] == pytest.approx(p.bar_width - 0.12, abs=0.03)


@pytest.mark.parametrize("i", [0, 14, 21])
@pytest.mark.parametrize("p", [pose(theta_s=35, theta_p=70), pose(theta_s=-60, theta_p=-130, theta_y=50,
                                                                   theta_x=3, t_x=0.4, t_z=-2)])
def test_posed_meshes_follow_posed_keypoints(i, p):
    b = get_bicycle(i)
    kp = repose(np.asarray(b.keypoints, float), p)
    np.testing.assert_allclose(posed_centroid(b, "front_hub", p), kp[FRONT_WHEEL_CENTER], atol=1e-9)
    np.testing.assert_allclose(posed_centroid(b, "rear_hub", p), kp[REAR_WHEEL_CENTER], atol=1e-9)
    np.testing.assert_allclose(posed_centroid(b, "pedal_right", p), kp[PEDAL_RIGHT], atol=1e-9)
    np.testing.assert_allclose(posed_centroid(b, "pedal_left", p), kp[PEDAL_LEFT], atol=1e-9)
    np.testing.assert_allclose(posed_centroid(b, "grip_left", p), kp[LEFT_HANDLE], atol=2e-3)


def test_positive_steering_turns_front_wheel_left():
    b = get_bicycle(0)
    p = pose(theta_s=30)
    pc, M = next((pc, M) for pc, M in b.posed_pieces(p) if pc.name == "front_tyre")
    v = pc.mesh.vertices @ M[:3, :3].T + M[:3, 3]
    front = v[np.argmax(v[:, 0])]
    assert front[2] > 0.05  # leading edge of the tyre moved to the bicycle's left (+z)


@pytest.mark.parametrize("i", range(len(CATALOGUE)))
def test_pieces_parts_box_and_budget(i):
    b = get_bicycle(i)
    names = [pc.name for pc in b.pieces]
    assert len(set(names)) == len(names)
    assert {pc.part for pc in b.pieces} == set(PARTS)
    parts = {pc.name: pc.part for pc in b.pieces}
    assert parts["frame"] == parts["rear_tyre"] == parts["saddle"] == "body"
    assert parts["fork"] == parts["front_tyre"] == parts["handlebar"] == "steering"
    assert parts["crank_right"] == parts["pedal_left"] == parts["chainring"] == "crank"
    assert 5_000 <= b.num_triangles <= 30_000
    lo, hi = np.array(b.box3d_canonical["min"]), np.array(b.box3d_canonical["max"])
    assert hi[1] == pytest.approx(0.0, abs=1e-6)  # the ground
    assert np.all(b.keypoints >= lo - 1e-9) and np.all(b.keypoints <= hi + 1e-9)
    assert all(np.isfinite(pc.mesh.vertices).all() for pc in b.pieces)


def test_params_validation_names_field():
    p = CATALOGUE[0]
    with pytest.raises(ValueError, match="bar_shape"):
        dataclasses.replace(p, bar_shape="aero")
    with pytest.raises(ValueError, match="wheel_in"):
        dataclasses.replace(p, wheel_in=12.0)
    with pytest.raises(ValueError, match="front wheel"):
        build_bicycle(dataclasses.replace(p, wheelbase=0.7))


def test_build_is_deterministic():
    a, b = build_bicycle(CATALOGUE[3]), build_bicycle(CATALOGUE[3])
    np.testing.assert_array_equal(a.keypoints, b.keypoints)
    for pa, pb in zip(a.pieces, b.pieces):
        np.testing.assert_array_equal(pa.mesh.vertices, pb.mesh.vertices)
    assert isinstance(a.params, BicycleParams)
