"""The catalogue: >= 23 distinct, reproducible, plausible bicycles; lookup errors; reports."""

import numpy as np
import pytest

from bike8d.assets.catalogue import (
    CATALOGUE,
    format_catalogue,
    get_bicycle,
    keypoints_report,
    random_bicycle,
    sample_params,
)
from bike8d.errors import Bike8dError
from bike8d.kinematics.articulation import heading, repose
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

REQUIRED_TYPES = {"road", "mountain", "city", "hybrid", "bmx", "kids", "cruiser", "folding"}


def check_plausible(b):
    """SPEC §1/§3 plausibility of canonical keypoints (same conditions as the conformance check)."""
    k = b.keypoints
    assert np.abs(k[GROUND]).max() == 0
    assert k[FRONT_WHEEL_CENTER, 0] > 0 > k[REAR_WHEEL_CENTER, 0]
    assert k[FRONT_WHEEL_CENTER, 1] < 0 and k[REAR_WHEEL_CENTER, 1] < 0
    assert k[SEAT, 1] < k[PEDAL_AXLE, 1]
    assert k[LEFT_HANDLE, 2] > 0 > k[RIGHT_HANDLE, 2]
    assert k[PEDAL_RIGHT, 2] < 0 < k[PEDAL_LEFT, 2]
    assert k[PEDAL_RIGHT, 0] > k[PEDAL_AXLE, 0] > k[PEDAL_LEFT, 0]
    assert abs(k[PEDAL_RIGHT, 1] - k[PEDAL_AXLE, 1]) < 1e-9
    assert k[STEERING_AXIS_1, 1] < k[STEERING_AXIS_2, 1] and k[STEERING_AXIS_1, 0] < k[STEERING_AXIS_2, 0]
    assert abs(b.box3d_canonical["max"][1]) < 0.02
    assert 0.6 < np.linalg.norm(k[FRONT_WHEEL_CENTER] - k[REAR_WHEEL_CENTER]) < 1.4
    # seat and handles above the wheels; handles ahead of the seat
    assert k[SEAT, 1] < k[FRONT_WHEEL_CENTER, 1] and k[LEFT_HANDLE, 1] < k[FRONT_WHEEL_CENTER, 1]
    assert k[LEFT_HANDLE, 0] > k[SEAT, 0]


def test_catalogue_size_names_and_types():
    assert len(CATALOGUE) >= 23
    names = [p.name for p in CATALOGUE]
    assert len(set(names)) == len(names)
    assert REQUIRED_TYPES <= {p.kind for p in CATALOGUE}
    assert {p.bar_shape for p in CATALOGUE} == {"drop", "flat", "riser", "cruiser", "bmx"}
    wheels = {p.wheel_in for p in CATALOGUE}
    assert min(wheels) == 16 and max(wheels) == 29


@pytest.mark.parametrize("i", range(len(CATALOGUE)))
def test_every_catalogue_bicycle_plausible(i):
    check_plausible(get_bicycle(i))


def test_distinct_and_deterministic():
    kps = [get_bicycle(i).keypoints for i in range(len(CATALOGUE))]
    d = min(np.abs(a - b).max() for i, a in enumerate(kps) for b in kps[i + 1:])
    assert d > 5e-3
    for name, kind, seed in (("road-1", "road", 101), ("bmx-2", "bmx", 502)):
        a = sample_params(kind, seed, name)
        assert a == sample_params(kind, seed, name)
        assert a != sample_params(kind, seed + 1, name)


def test_types_differ_in_geometry():
    by = {p.kind: p for p in CATALOGUE}
    assert by["road"].bar_shape == "drop" and by["bmx"].wheel_in == 20
    assert by["mountain"].head_angle < by["road"].head_angle
    tyre = lambda kind: [p.tyre_width for p in CATALOGUE if p.kind == kind]  # noqa: E731
    assert min(tyre("mountain")) > 1.5 * max(tyre("road"))
    assert get_bicycle("kids-1").keypoints[SEAT, 1] > get_bicycle("road-1").keypoints[SEAT, 1]  # lower
    assert by["mountain"].suspension and not by["road"].suspension


def test_lookup_by_index_name_and_cache():
    assert get_bicycle(0) is get_bicycle("0") is get_bicycle("road-1")
    assert get_bicycle(22).name == CATALOGUE[22].name
    r = random_bicycle(7)
    assert r.name == "random-7" and get_bicycle("random-7") is r
    np.testing.assert_array_equal(random_bicycle(7).keypoints, r.keypoints)


@pytest.mark.parametrize("bad", [23, -1, "nope", "road-99", "", True])
def test_unknown_bicycle_lists_ids(bad):
    with pytest.raises(Bike8dError, match="road-1.*folding-2"):
        get_bicycle(bad)


@pytest.mark.parametrize("seed", range(12))
def test_random_bicycles_plausible(seed):
    check_plausible(random_bicycle(seed))


def test_keypoints_report_matches_repose():
    p = np.array([40.0, -25, 2, 70, -3, 0.3, 0.1, -2.5])
    out = keypoints_report("mountain-2", p)
    assert set(out) == {"canonical", "posed", "heading", "box3d_canonical"}
    kc = np.array(out["canonical"])
    np.testing.assert_allclose(kc, get_bicycle("mountain-2").keypoints)
    np.testing.assert_allclose(out["posed"], repose(kc, p), atol=1e-12)
    np.testing.assert_allclose(out["heading"], heading(kc, p), atol=1e-12)
    d = keypoints_report("mountain-2", dict(zip(PARAMS, p)))
    assert d == out


def test_format_catalogue_lists_all():
    text = format_catalogue()
    for p in CATALOGUE:
        assert p.name in text
    assert "wbase" in text and "crank" in text
