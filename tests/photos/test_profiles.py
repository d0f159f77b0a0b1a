"""`bike8d predict --fit-profile`: named test-time fit settings for photographs (photos.profiles)."""

import json

import numpy as np
import pytest
import torch

from bike8d.cli import PROFILE_CHOICES, build_parser, main
from bike8d.errors import Bike8dError
from bike8d.geometry.camera import DEFAULT_K
from bike8d.kinematics.fit import refine_pose
from bike8d.kinematics.pose import T_X, T_Y
from bike8d.model.config import NetworkConfig
from bike8d.photos.images import fov_intrinsics
from bike8d.photos.profiles import (
    AUTO,
    CHOICES,
    PROFILES,
    SPEC_FOV_DEG,
    fit_profile,
    resolve_profile,
    with_profile,
)
from tests.kinematics.test_fit import _scene
from tests.photos.test_cameras import aware_model, fixed_model  # noqa: F401 (fixtures)
from tests.photos.test_run import photo


def test_the_spec_field_of_view_gives_the_spec_intrinsics():
    assert SPEC_FOV_DEG == pytest.approx(35.489, abs=1e-3)
    np.testing.assert_allclose(fov_intrinsics(SPEC_FOV_DEG, 512, 512), DEFAULT_K)


def test_profiles_override_only_fit_fields_and_leave_the_config_alone():
    cfg = NetworkConfig()
    photo_cfg = with_profile(cfg, fit_profile("photo"))
    assert (photo_cfg.fit_camera, photo_cfg.fit_depth) == ("photo", "keypoints")
    assert photo_cfg.fit_pose_prior[1:5] == [0.5] * 4  # the network's rotation and steering kept
    assert (cfg.fit_camera, cfg.fit_depth) == ("network", "network")  # a new config, not changed in place
    assert with_profile(cfg, fit_profile("model")) == cfg
    assert all(k.startswith("fit_") for p in PROFILES.values() for k in p.overrides)
    with pytest.raises(Bike8dError, match="unknown profile 'fast'"):
        fit_profile("fast")


@pytest.mark.parametrize("command", ["predict", "evaluate", "serve"])
def test_the_command_line_offers_every_profile(command):
    """predict and serve read photos: `auto` by default (resolve_profile); evaluate reads renders with
    the checkpoint's own fit unless told otherwise."""
    action = next(a for a in build_parser()._subparsers._group_actions[0].choices[command]._actions
                  if a.dest == "fit_profile")
    if command == "evaluate":
        assert sorted(action.choices) == sorted(PROFILES) and action.default == "model"
    else:
        assert tuple(action.choices) == CHOICES == PROFILE_CHOICES and action.default == AUTO


def test_auto_is_the_photo_fit_for_a_fixed_camera_model_and_the_checkpoints_for_a_camera_aware_one():
    assert resolve_profile(AUTO, NetworkConfig()) == "photo"
    assert resolve_profile(AUTO, NetworkConfig(camera_aware=True)) == "model"
    assert resolve_profile("model", NetworkConfig()) == "model"  # a name given is kept
    assert resolve_profile("photo", NetworkConfig(camera_aware=True)) == "photo"
    with pytest.raises(Bike8dError, match="unknown profile 'fast'"):
        resolve_profile("fast", NetworkConfig())


def test_predict_reads_photos_with_the_photo_fit_by_default(tmp_path, fixed_model, aware_model):  # noqa: F811
    """No --fit-profile: a fixed-camera model gets the photo profile (square pixels of the SPEC field of
    view, the same answer as --fit-profile photo), a camera-aware one its checkpoint's fit."""
    photo(tmp_path / "a.jpg", (200, 100))
    runs = {}
    cases = (("default", fixed_model, []), ("photo", fixed_model, ["--fit-profile", "photo"]),
             ("aware", aware_model, []))
    for name, model, extra in cases:
        out = tmp_path / name
        assert main(["predict", str(tmp_path / "a.jpg"), "--box", "10,10,100,80", "--out", str(out),
                     "--model", str(model), "--no-vis", *extra]) == 0
        runs[name] = json.loads((out / "run.json").read_text())
        runs[name]["pred"] = json.loads((out / "predictions.json").read_text())[0]
    assert runs["default"]["fit_profile"] == "photo" and runs["aware"]["fit_profile"] == "model"
    assert runs["default"]["images"][0]["camera_source"] == "profile"
    assert runs["aware"]["images"][0]["camera_source"] == "default"
    assert runs["default"]["pred"]["pose8d"] == runs["photo"]["pred"]["pose8d"]


def test_predict_with_the_photo_profile(tmp_path, fixed_model):  # noqa: F811
    photo(tmp_path / "a.jpg", (200, 100))
    runs = {}
    for name in ("model", "photo"):
        out = tmp_path / name
        assert main(["predict", str(tmp_path / "a.jpg"), "--box", "10,10,100,80", "--out", str(out),
                     "--model", str(fixed_model), "--fit-profile", name, "--no-vis"]) == 0
        runs[name] = json.loads((out / "run.json").read_text())
        runs[name]["pred"] = json.loads((out / "predictions.json").read_text())[0]
    [m], [p] = runs["model"]["images"], runs["photo"]["images"]
    assert runs["photo"]["fit_profile"] == "photo" and m["camera_source"] == "default"
    # no EXIF: square pixels of the SPEC field of view (fx = 800 * 200 / 512 both ways), not SPEC-scaled
    assert p["camera_source"] == "profile"
    np.testing.assert_allclose(np.asarray(p["camera"]["K"])[[0, 1], [0, 1]], [312.5, 312.5])
    np.testing.assert_allclose(np.asarray(m["camera"]["K"])[[0, 1], [0, 1]], [312.5, 156.25])
    a, b = runs["model"]["pred"]["pose8d"], runs["photo"]["pred"]["pose8d"]
    assert a["t_z"] != pytest.approx(b["t_z"], abs=1e-3)  # the photo fit gives another answer


def test_the_photo_profiles_lateral_prior_lets_the_keypoints_place_the_bicycle():
    """A pose the network put 0.3 m to the side and 0.2 m up, its rotation right, keypoints as unsure as a
    photo's heatmaps make them (sigma 0.1 crop units: fit_sigma 0.03 scaled by spreads of 0.1-0.3 against
    fit_sigma_spread 0.08): with the photo profile's priors the fit (kinematics.refine_pose) puts it back
    within 2 cm; with the renders' lateral sigmas it had before (0.05 / 0.04 m) it stays 5 cm or more off."""
    sc = _scene(24, seed=11)
    start = sc["pose"].clone()
    start[:, T_X] += 0.3
    start[:, T_Y] -= 0.2
    photo_sig = with_profile(NetworkConfig(), fit_profile("photo")).fit_pose_prior
    assert photo_sig[5:7] == [0.15, 0.15]

    def lateral_error(sig):
        out = refine_pose(sc["kc"], start, sc["kp"], sc["K"], sc["C"], sc["box"],
                          torch.tensor(sig, dtype=torch.float64), sigma=0.1)
        return (out[:, [T_X, T_Y]] - sc["pose"][:, [T_X, T_Y]]).norm(dim=1).median()

    before = float(np.hypot(0.3, 0.2))
    now, narrow = lateral_error(photo_sig), lateral_error(photo_sig[:5] + [0.05, 0.04] + photo_sig[7:])
    assert now < 0.02 < 0.05 < narrow < before
