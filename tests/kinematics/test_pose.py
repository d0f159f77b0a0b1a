import numpy as np
import pytest
import torch

from bike8d.errors import Bike8dError
from bike8d.kinematics.pose import (
    DOMAIN_HIGH,
    DOMAIN_LOW,
    denormalise,
    normalise,
    parse_pose,
    pose_from_dict,
    sample_uniform,
    wrap_deg,
)


def test_parse_pose_defaults_missing_to_zero():
    p = parse_pose("theta_s=12.5, t_z=-1")
    assert p.tolist() == [0, 12.5, 0, 0, 0, 0, 0, -1]
    assert parse_pose("").tolist() == [0.0] * 8


@pytest.mark.parametrize("text,msg", [
    ("theta_q=1", "unknown pose parameter"),
    ("theta_p", "not NAME=VALUE"),
    ("theta_p=abc", "theta_p='abc' is not a number"),
    ("t_x=1,t_x=2", "given twice"),
    ("t_x=nan", "not finite"),
])
def test_parse_pose_errors(text, msg):
    with pytest.raises(Bike8dError, match=msg):
        parse_pose(text)


def test_pose_from_dict_requires_all_unless_filling():
    with pytest.raises(Bike8dError, match="ann 3: missing pose parameter 'theta_p'"):
        pose_from_dict({"theta_s": 1.0}, where="ann 3")


def test_normalise_round_trip_and_domain_edges():
    x = torch.tensor(np.stack([DOMAIN_LOW, DOMAIN_HIGH]))
    n = normalise(x)
    torch.testing.assert_close(n, torch.tensor([[-1.0] * 8, [1.0] * 8], dtype=torch.float64))
    torch.testing.assert_close(denormalise(n), x)


def test_sampling_in_domains_and_wrap():
    s = sample_uniform(np.random.default_rng(0), 10000)
    assert (s >= DOMAIN_LOW).all() and (s < DOMAIN_HIGH).all()
    assert wrap_deg(179.0 + 2) == pytest.approx(-179.0)
    assert wrap_deg(-180.0) == -180.0 and wrap_deg(180.0) == -180.0
