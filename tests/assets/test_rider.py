"""Riders: roster, IK invariants on every allowed (bicycle, rider) pairing, can_ride, meshes."""

from __future__ import annotations

import importlib.util
import zlib

import numpy as np
import pytest
from scipy.spatial import Delaunay

from bike8d.assets import rider as R
from bike8d.assets.ik import circle_circle_upper, two_bone_ik
from bike8d.errors import Bike8dError
from bike8d.kinematics.articulation import articulate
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
from bike8d.kinematics.pose import NUM_PARAMS, THETA_P, THETA_S

MM = 1e-3
POSES_PER_PAIRING = 40
HAS_CATALOGUE = importlib.util.find_spec("bike8d.assets.catalogue") is not None


class StandIn:
    """A hand-made bicycle: only `.keypoints` and `.name`, as a rider needs (SPEC §1, §3 conventions).

    scale 1 is a 56 cm road bicycle (28" wheels, 170 mm cranks); the saddle height is BB -> saddle top
    along a 73 deg seat tube.
    """

    def __init__(self, name: str, scale: float = 1.0, saddle: float = 0.72, crank: float = 0.17):
        kc = np.zeros((11, 3))
        s = scale
        kc[GROUND] = 0.0
        kc[PEDAL_AXLE] = (0, -0.27 * s, 0)
        kc[REAR_WHEEL_CENTER] = (-0.41 * s, -0.34 * s, 0)
        kc[FRONT_WHEEL_CENTER] = (0.59 * s, -0.34 * s, 0)
        kc[PEDAL_RIGHT] = kc[PEDAL_AXLE] + (crank, 0, -0.11)
        kc[PEDAL_LEFT] = kc[PEDAL_AXLE] + (-crank, 0, 0.11)
        a = np.deg2rad(73.0)
        kc[SEAT] = kc[PEDAL_AXLE] + saddle * np.array([-np.cos(a), -np.sin(a), 0])
        h = np.deg2rad(72.0)
        kc[STEERING_AXIS_2] = (0.52 * s, -0.72 * s, 0)
        kc[STEERING_AXIS_1] = kc[STEERING_AXIS_2] + 0.15 * s * np.array([-np.cos(h), -np.sin(h), 0])
        kc[LEFT_HANDLE] = (0.56 * s, -0.93 * s, 0.20)
        kc[RIGHT_HANDLE] = (0.56 * s, -0.93 * s, -0.20)
        self.keypoints = kc
        self.name = name


STAND_INS = [
    StandIn("road-56", 1.0, 0.72),
    StandIn("road-50", 0.97, 0.66),
    StandIn("kids-20", 0.68, 0.46, crank=0.127),
    StandIn("big-62", 1.05, 0.82, crank=0.175),
]


def _bicycles():
    bikes = list(STAND_INS)
    if HAS_CATALOGUE:
        from bike8d.assets.catalogue import CATALOGUE, get_bicycle

        bikes += [get_bicycle(p.name) for p in CATALOGUE]
    return bikes


BICYCLES = _bicycles()
PAIRINGS = [(r, b) for b in BICYCLES for r in R.RIDERS if R.can_ride(r, b)]
PAIR_IDS = [f"{r.name}@{b.name}" for r, b in PAIRINGS]


def _poses(seed: int, n: int = POSES_PER_PAIRING) -> np.ndarray:
    """Random articulations over the SPEC domains plus the corners (theta_s = +-90, theta_p = -180 ...)."""
    rng = np.random.default_rng(seed)
    p = np.zeros((n, NUM_PARAMS))
    p[:, THETA_P] = rng.uniform(-180.0, 180.0, n)
    p[:, THETA_S] = rng.uniform(-90.0, 90.0, n)
    corners = [(tp, ts) for tp in (-180.0, -90.0, 0.0, 90.0) for ts in (-90.0, 0.0, 90.0)]
    c = np.zeros((len(corners), NUM_PARAMS))
    c[:, [THETA_P, THETA_S]] = corners
    return np.concatenate([p, c])


# --- roster -------------------------------------------------------------------------------------------
def test_roster_spans_heights_and_is_distinct():
    assert len(R.RIDERS) >= 9
    names = [r.name for r in R.RIDERS]
    assert len(set(names)) == len(names)
    assert len(set(R.RIDERS)) == len(R.RIDERS)
    heights = [r.height for r in R.RIDERS]
    assert min(heights) <= 1.2 + 1e-9 and max(heights) >= 1.95 - 1e-9
    assert {r.helmet for r in R.RIDERS} == {True, False}
    assert len({(r.leg_ratio, r.torso_ratio, r.arm_ratio) for r in R.RIDERS}) >= 5


def test_get_rider_by_index_name_and_errors():
    assert R.get_rider(0) is R.RIDERS[0]
    assert R.get_rider("3") is R.RIDERS[3]
    assert R.get_rider(R.RIDERS[5].name) is R.RIDERS[5]
    for bad in ("nobody", len(R.RIDERS), -1):
        with pytest.raises(Bike8dError) as e:
            R.get_rider(bad)
        msg = str(e.value)
        assert all(r.name in msg for r in R.RIDERS)


def test_rider_params_validate():
    with pytest.raises(Bike8dError, match="height"):
        R.RiderParams("giant", 2.3)
    with pytest.raises(Bike8dError, match="leg_ratio"):
        R.RiderParams("odd", 1.7, leg_ratio=0.7)


def test_format_riders_lists_everyone():
    text = R.format_riders()
    assert all(r.name in text for r in R.RIDERS)
    assert len(text.splitlines()) >= len(R.RIDERS) + 2


# --- IK maths -------------------------------------------------------------------------------------------
def test_two_bone_known_values():
    root, pole = np.zeros(3), np.array([0.0, 1.0, 0.0])
    s = two_bone_ik(root, np.array([np.sqrt(2.0), 0, 0]), 1.0, 1.0, pole)  # right angle at the middle joint
    np.testing.assert_allclose(s.mid, [np.sqrt(0.5), np.sqrt(0.5), 0], atol=1e-12)
    assert s.reached
    s = two_bone_ik(root, np.array([3.0, 0, 0]), 1.0, 1.0, pole)  # out of reach: straight, pointing at it
    assert not s.reached
    np.testing.assert_allclose(s.mid, [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(s.end, [2, 0, 0], atol=1e-12)
    s = two_bone_ik(root, np.array([0.1, 0, 0]), 1.0, 0.5, pole)  # closer than |a - b|: folded
    assert not s.reached
    np.testing.assert_allclose(np.linalg.norm(s.end), 0.5, atol=1e-12)
    with pytest.raises(ValueError, match="pole"):
        two_bone_ik(root, np.array([1.0, 0, 0]), 1.0, 1.0, np.array([2.0, 0, 0]))


def test_two_bone_random_reachable_targets():
    rng = np.random.default_rng(0)
    for _ in range(200):
        a, b = rng.uniform(0.2, 1.0, 2)
        d = rng.uniform(abs(a - b) + 1e-3, a + b - 1e-3)
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        root = rng.normal(size=3)
        pole = rng.normal(size=3)
        s = two_bone_ik(root, root + d * u, a, b, pole)
        assert s.reached
        np.testing.assert_allclose(np.linalg.norm(s.mid - root), a, atol=1e-9)
        np.testing.assert_allclose(np.linalg.norm(s.end - s.mid), b, atol=1e-9)
        np.testing.assert_allclose(s.end, root + d * u, atol=1e-9)
        off = s.mid - root - np.dot(s.mid - root, u) * u  # bends towards the pole
        assert np.dot(off, pole) >= -1e-9


def test_circle_circle_upper():
    p = circle_circle_upper(np.zeros(2), 1.0, np.array([1.0, 0.0]), 1.0)
    np.testing.assert_allclose(p, [0.5, -np.sqrt(0.75)], atol=1e-12)  # y down: the upper one has y < 0
    assert circle_circle_upper(np.zeros(2), 1.0, np.array([3.0, 0.0]), 1.0) is None


# --- pairings -------------------------------------------------------------------------------------------
def test_every_rider_rides_something_and_the_child_not_the_largest_frame():
    for r in R.RIDERS:
        assert any(R.can_ride(r, b) for b in BICYCLES), r.name
    child = min(R.RIDERS, key=lambda r: r.height)
    largest = max(BICYCLES, key=lambda b: b.keypoints[PEDAL_AXLE, 1] - b.keypoints[SEAT, 1])
    assert not R.can_ride(child, largest)
    assert any("too short" in p for p in R.ride_problems(child, largest))
    tallest = max(R.RIDERS, key=lambda r: r.height)
    assert not R.can_ride(tallest, STAND_INS[2])  # 1.95 m on a 20" kids' bicycle


@pytest.mark.parametrize("rider,bike", PAIRINGS, ids=PAIR_IDS)
def test_ik_on_every_allowed_pairing(rider, bike):
    F = R.fit(rider, bike)
    H = rider.height
    seat = bike.keypoints[SEAT]
    expected_hip = seat + np.array([-R.HIP_BEHIND_SADDLE_RATIO * H, -R.HIP_ABOVE_SADDLE_RATIO * H, 0.0])
    np.testing.assert_allclose(F.hip_centre, expected_hip, atol=1e-12)  # the pelvis sits on the saddle
    assert F.torso_dir[0] > 0 and F.torso_dir[1] < 0  # leaning forward, shoulders above the hips
    for pose in _poses(seed=zlib.crc32(f"{rider.name}@{bike.name}".encode())):
        k = articulate(bike.keypoints, pose)
        rp = R.solve(rider, bike, pose)
        J = rp.joints
        for side, pedal, grip, sign in (
            ("left", PEDAL_LEFT, LEFT_HANDLE, 1),
            ("right", PEDAL_RIGHT, RIGHT_HANDLE, -1),
        ):
            hip, knee, ankle = J[f"{side}_hip"], J[f"{side}_knee"], J[f"{side}_ankle"]
            # feet on the pedals (can_ride guarantees reach)
            assert rp.feet_reached[side]
            assert np.linalg.norm(J[f"{side}_foot"] - k[pedal]) < MM
            # bone lengths preserved
            np.testing.assert_allclose(np.linalg.norm(knee - hip), rider.thigh, atol=1e-9)
            np.testing.assert_allclose(np.linalg.norm(ankle - knee), rider.shin, atol=1e-9)
            # knee forward of the hip-ankle line, on its own side of the bicycle's plane
            u = (ankle - hip) / np.linalg.norm(ankle - hip)
            off = (knee - hip) - np.dot(knee - hip, u) * u
            assert off[0] > 0, (side, pose)
            assert sign * knee[2] > 0
            # hands: on the grip, or the arm straight at full reach pointing at it
            sh, el, hand = J[f"{side}_shoulder"], J[f"{side}_elbow"], J[f"{side}_hand"]
            np.testing.assert_allclose(np.linalg.norm(el - sh), rider.upper_arm, atol=1e-9)
            np.testing.assert_allclose(np.linalg.norm(hand - el), rider.forearm, atol=1e-9)
            to_grip = k[grip] - sh
            if rp.hands_reached[side]:
                assert np.linalg.norm(hand - k[grip]) < MM
            else:
                assert np.linalg.norm(to_grip) > rider.arm_length - 1e-9  # really out of reach
                np.testing.assert_allclose(np.linalg.norm(hand - sh), rider.arm_length, atol=1e-9)
                np.testing.assert_allclose(
                    (hand - sh) / rider.arm_length, to_grip / np.linalg.norm(to_grip), atol=1e-9
                )
        if pose[THETA_S] == 0.0:
            assert all(rp.hands_reached.values())
        # head above the shoulders
        assert J["head_centre"][1] < J["shoulder_centre"][1] < J["hip_centre"][1]


# --- meshes ---------------------------------------------------------------------------------------------
def _some_pairing():
    return next((r, b) for r, b in PAIRINGS if r.helmet)


def test_mount_pieces_are_rider_parts_in_the_body_frame():
    rider, bike = _some_pairing()
    pose = np.zeros(NUM_PARAMS)
    pose[THETA_P], pose[THETA_S] = 37.0, -20.0
    pieces = R.mount(rider, bike, pose)
    assert pieces and all(p.part == "rider" for p in pieces)
    assert {p.name for p in pieces} >= {
        "rider_skin",
        "rider_top",
        "rider_bottoms",
        "rider_shoes",
        "rider_helmet",
    }
    faces = sum(len(p.mesh.faces) for p in pieces)
    assert 1000 <= faces <= 10000
    V = np.concatenate([p.mesh.vertices for p in pieces])
    rp = R.solve(rider, bike, pose)
    top = V[:, 1].min()  # y down: the highest point is the helmet
    assert (
        rp.joints["head_centre"][1] - 0.6 * rider.head_ratio * rider.height
        < top
        < rp.joints["head_centre"][1]
    )
    shoes = next(p for p in pieces if p.name == "rider_shoes").mesh.vertices
    k = articulate(bike.keypoints, pose)
    boxes = [Delaunay(shoes[i : i + 8]) for i in range(0, len(shoes), 8)]  # one 8-corner box per shoe
    assert len(boxes) == 2
    up = np.array([0.0, -1.0, 0.0])
    for pedal in (PEDAL_LEFT, PEDAL_RIGHT):  # each pedal centre lies just under a shoe sole
        inside = [bool(any(bx.find_simplex(k[pedal] + h * up) >= 0 for bx in boxes)) for h in (-0.003, 0.02)]
        assert inside == [False, True], pedal


def test_mount_is_deterministic_and_accepts_dicts():
    rider, bike = _some_pairing()
    a = R.mount(rider, bike, {"theta_p": 100.0, "theta_s": 45.0})
    R._segments.cache_clear()
    R._fit_cached.cache_clear()
    pose = np.zeros(NUM_PARAMS)
    pose[THETA_P], pose[THETA_S] = 100.0, 45.0
    b = R.mount(rider.name, bike, pose)
    assert [p.name for p in a] == [p.name for p in b]
    for p, q in zip(a, b):
        np.testing.assert_array_equal(p.mesh.vertices, q.mesh.vertices)
        np.testing.assert_array_equal(p.mesh.faces, q.mesh.faces)
        assert p.material == q.material


def test_mount_follows_the_crank():
    rider, bike = _some_pairing()
    p0, p1 = np.zeros(NUM_PARAMS), np.zeros(NUM_PARAMS)
    p1[THETA_P] = 90.0
    v0 = R.mount(rider, bike, p0)[0].mesh.vertices
    v1 = R.mount(rider, bike, p1)[0].mesh.vertices
    assert not np.allclose(v0, v1)


def test_bad_inputs():
    rider, bike = _some_pairing()
    with pytest.raises(ValueError, match="pose"):
        R.mount(rider, bike, np.zeros(5))

    class Bad:
        keypoints = np.zeros((10, 3))

    with pytest.raises(ValueError, match="keypoints"):
        R.mount(rider, Bad(), np.zeros(NUM_PARAMS))
