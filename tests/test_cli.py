"""The `bike8d` command line: bikes, keypoints, show (issue 2)."""

import json

import numpy as np
import pytest

from bike8d.assets.catalogue import CATALOGUE, get_bicycle
from bike8d.cli import main
from bike8d.kinematics.articulation import heading, repose


def run(capsys, *argv):
    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def test_bikes_lists_catalogue(capsys):
    rc, out, _ = run(capsys, "bikes")
    assert rc == 0
    assert len([line for line in out.splitlines() if line[:2].strip().isdigit()]) == len(CATALOGUE)
    assert "road-1" in out and "folding-2" in out


@pytest.mark.parametrize("bike", ["0", "mountain-3", "22"])
def test_keypoints_json_equals_repose(capsys, bike):
    pose = "theta_p=123.5,theta_s=-40,theta_x=2,theta_y=-170,theta_z=-4,t_x=0.5,t_y=-0.2,t_z=-3"
    rc, out, err = run(capsys, "keypoints", "--bike", bike, "--pose", pose)
    assert rc == 0, err
    d = json.loads(out)
    p = np.array([123.5, -40, 2, -170, -4, 0.5, -0.2, -3])
    kc = np.array(d["canonical"])
    np.testing.assert_allclose(kc, get_bicycle(bike).keypoints, atol=1e-12)
    np.testing.assert_allclose(d["posed"], repose(kc, p), atol=1e-9)
    np.testing.assert_allclose(d["heading"], heading(kc, p), atol=1e-9)
    assert np.array(d["posed"]).shape == (11, 3) and len(d["box3d_canonical"]["min"]) == 3


def test_keypoints_missing_parameters_default_to_zero(capsys):
    rc, out, _ = run(capsys, "keypoints", "--bike", "1")
    d = json.loads(out)
    np.testing.assert_allclose(d["posed"], d["canonical"], atol=1e-12)
    np.testing.assert_allclose(d["heading"], [1, 0, 0], atol=1e-12)


@pytest.mark.parametrize("argv, needle", [
    (["keypoints", "--bike", "99"], "road-1"),
    (["keypoints", "--bike", "unicycle"], "expected an index"),
    (["keypoints", "--bike", "0", "--pose", "theta_q=1"], "theta_q"),
    (["keypoints", "--bike", "0", "--pose", "theta_p"], "NAME=VALUE"),
    (["keypoints", "--bike", "0", "--pose", "theta_p=abc"], "not a number"),
    (["keypoints", "--bike", "0", "--pose", "t_z=nan"], "not finite"),
    (["show", "--bike", "nope", "--out", "x.png"], "unknown bicycle"),
    (["show", "--bike", "0", "--out", "x.obj"], ".glb or .png"),
])
def test_bad_input_one_line_error(capsys, argv, needle):
    rc, out, err = run(capsys, *argv)
    assert rc == 2 and out == ""
    assert needle in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_show_writes_png(capsys, tmp_path):
    out = tmp_path / "b.png"
    rc, text, err = run(capsys, "show", "--bike", "cruiser-1", "--pose", "theta_p=30,theta_y=20",
                        "--out", str(out))
    assert rc == 0, err
    assert out.exists() and out.stat().st_size > 10_000 and str(out) in text
