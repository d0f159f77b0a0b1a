"""The second look at cyclist boxes (bike8d.predictor, docs/predict.md "The second look"): the bicycle's
own box from a reading, keypoints carried between two crops, and the fit explaining keypoints read
elsewhere."""

import numpy as np
import pytest
import torch
from PIL import Image

from bike8d.cli import main
from bike8d.data.coco import load_dataset
from bike8d.data.composite import alpha_blend, procedural_background
from bike8d.errors import Bike8dError
from bike8d.geometry.camera import Camera
from bike8d.geometry.crop import carry_points, crop_points, normalise_crop
from bike8d.geometry.rotation import euler_xyz_to_matrix
from bike8d.kinematics.articulation import articulate, wheel_rims
from bike8d.kinematics.keypoints import FRONT_WHEEL_CENTER, REAR_WHEEL_CENTER
from bike8d.kinematics.pose import PARAMS, ROTATION, pose_to_dict
from bike8d.model.checkpoint import default_weights, load_model
from bike8d.photos.profiles import fit_profile, with_profile
from bike8d.predictor import Predictor, bicycle_box, prepare_inputs

SEED = 90213  # a seed no training or validation set used


@pytest.fixture(scope="module")
def frames(tmp_path_factory):
    out = tmp_path_factory.mktemp("second_look")
    assert main(["synth", "--out", str(out), "--num", "8", "--seed", str(SEED), "--rider-fraction", "1"]) == 0
    return load_dataset(str(out)).samples


def _canonical(frames):
    return np.asarray(frames[0].keypoints_3d_canonical, float)


def test_wheel_rims_are_circles_about_the_hubs_touching_the_ground(frames):
    kc = _canonical(frames)
    pose = np.array([35.0, 20.0, 3.0, 50.0, -4.0, 0.5, 1.2, 9.0])
    rims = wheel_rims(kc, pose, n=24)
    assert rims.shape == (48, 3)
    hubs = np.asarray(articulate(kc, pose))[[REAR_WHEEL_CENTER, FRONT_WHEEL_CENTER]]
    R = np.asarray(euler_xyz_to_matrix(torch.tensor(pose[list(ROTATION)])))
    T = pose[[PARAMS.index(p) for p in ("t_x", "t_y", "t_z")]]
    body = (rims - T) @ R  # back in the body frame
    for w, hub in enumerate(hubs):
        ring = body[24 * w : 24 * (w + 1)]
        radius = -hub[1]
        assert radius > 0.2
        np.testing.assert_allclose(np.linalg.norm(ring - hub, axis=1), radius, atol=1e-9)
        np.testing.assert_allclose(ring[:, 2], hub[2], atol=1e-9)  # in the bicycle's plane
        assert ring[:, 1].max() == pytest.approx(0.0, abs=0.01)  # touching the ground plane y = 0


def test_the_bicycles_box_from_its_true_pose_frames_the_bicycle(frames):
    """From the ground-truth pose, the crop the second look cuts (a square on the box's longer side) sits
    on the render's own bicycle box (SPEC §5 bbox_bicycle, rider not counted)."""
    for s in frames:
        pred = {"pose8d": pose_to_dict(s.pose8d), "keypoints_3d": s.keypoints_3d.tolist(),
                "keypoints_3d_canonical": s.keypoints_3d_canonical.tolist()}
        box = bicycle_box(pred, Camera(K=s.K, C=s.C, width=s.width, height=s.height))
        true = np.asarray(s.bbox_bicycle, float)
        side = max(true[2:])
        centre = lambda b: b[:2] + b[2:] / 2
        assert np.linalg.norm(centre(box) - centre(true)) < 0.1 * side, (box, true)
        assert 0.85 < max(box[2:]) / side < 1.1, (box, true)


def test_a_box_behind_the_camera_gives_none(frames):
    s = frames[0]
    pred = {"pose8d": pose_to_dict(s.pose8d), "keypoints_3d": s.keypoints_3d.tolist(),
            "keypoints_3d_canonical": s.keypoints_3d_canonical.tolist()}
    behind = Camera(K=s.K, C=np.array([0.0, -0.75, 40.0]), width=s.width, height=s.height)
    assert bicycle_box(pred, behind) is None


def test_points_carried_between_crops_are_the_same_image_points():
    rng = np.random.default_rng(0)
    uv = rng.uniform(0, 400, (5, 11, 2))
    a = np.array([[10.0, 20.0, 200.0, 150.0]] * 5)
    b = np.array([[60.0, 40.0, 90.0, 120.0]] * 5)
    S = 192
    in_a, in_b = (normalise_crop(crop_points(uv, box, S), S) for box in (a, b))
    np.testing.assert_allclose(carry_points(in_a, a, b, S), in_b, atol=1e-9)
    # by hand: the centre of a box's crop is, in the crop of a box shifted half a side right, its left edge
    box, shifted = np.array([[0.0, 0, 100, 100]]), np.array([[50.0, 0, 100, 100]])
    centre = carry_points(np.zeros((1, 1, 2)), box, shifted)
    np.testing.assert_allclose(centre, [[[-1.0, 0.0]]])


def _photo(s, seed=0):
    rgba = np.asarray(Image.open(s.file_name).convert("RGBA"))
    return alpha_blend(rgba, procedural_background(np.random.default_rng(seed), s.width, s.height))


def test_read_explains_keypoints_given_in_place_of_its_own(frames):
    """The fit with the forward's own keypoints given is the fit without them; other keypoints move the
    answer; unknown fields are refused by name."""
    model, _ = load_model(default_weights())
    s = frames[0]
    x = prepare_inputs(_photo(s), np.asarray([s.bbox]), model.cfg.crop_size, model.cfg.image_size)
    cam = Camera.spec_scaled(s.width, s.height)
    t = lambda a: torch.as_tensor(np.array(a), dtype=torch.float32)
    camera = {"K": t([cam.K]), "C": t([cam.C]), "R": t([cam.R]), "box": t([s.bbox]),
              "size": t([[s.width, s.height]])}
    with torch.inference_mode():
        out, plain = model.read(x["crop"], x["image"], x["box_info"], camera, camera["box"])
        own = {"kp2d": out["kp2d"], "pair_near": out["pair_near"],
               "kp_spread": model.dec_2dk.spread(out["heatmap"], model.cfg.keypoint_pairs == "axial")}
        _, same = model.read(x["crop"], x["image"], x["box_info"], camera, camera["box"], keypoints=own)
        moved = {**own, "kp2d": own["kp2d"] + 0.05}
        _, other = model.read(x["crop"], x["image"], x["box_info"], camera, camera["box"], keypoints=moved)
        with pytest.raises(Bike8dError, match="heatmap"):
            model.read(x["crop"], x["image"], x["box_info"], camera, camera["box"],
                       keypoints={**own, "heatmap": out["heatmap"]})
        # one look answered twice (the predictor's second look reuses the batch's forward): the reading
        # is left as it was, and each answer is read's
        _, reading = model.look(x["crop"], x["image"], x["box_info"], camera)
        kept = {k: v.clone() for k, v in reading.items()}
        again = model.answer(reading, camera, camera["box"], keypoints=moved)
        first = model.answer(reading, camera, camera["box"])
    torch.testing.assert_close(same["pose"], plain["pose"])
    assert not torch.allclose(other["pose"], plain["pose"])
    torch.testing.assert_close(again["pose"], other["pose"])
    torch.testing.assert_close(first["pose"], plain["pose"])
    for k, v in kept.items():
        torch.testing.assert_close(reading[k], v, rtol=0, atol=0)


def test_the_second_look_reads_cyclist_boxes_only_and_keeps_the_rotation(frames):
    pred = Predictor.from_pretrained(second_look=True)
    pred.model.cfg = with_profile(pred.model.cfg, fit_profile("photo"))
    first = Predictor.from_pretrained()
    first.model.cfg = pred.model.cfg
    items = [(_photo(s, i), [s.bbox], s.K, s.image_id) for i, s in enumerate(frames)]
    once = [r[0] for r in first.predict_many(items)]
    bikes = [r[0] for r in pred.predict_many(items, kinds=[["bicycle"]] * len(items))]
    looked = [r[0] for r in pred.predict_many(items, kinds=[["cyclist"]] * len(items))]
    for a, b, c, s in zip(once, bikes, looked, frames):
        assert b == a  # a bicycle box is read once
        assert "bicycle_box" in c and not np.allclose(c["keypoints_2d"], a["keypoints_2d"])
        for k in ("theta_x", "theta_y", "theta_z", "theta_s"):  # the photo profile keeps the first reading's
            assert abs(c["pose8d"][k] - a["pose8d"][k]) < 1.5, (k, c["pose8d"][k], a["pose8d"][k])
        box, true = np.asarray(c["bicycle_box"]), np.asarray(s.bbox_bicycle, float)
        assert np.linalg.norm(box[:2] + box[2:] / 2 - true[:2] - true[2:] / 2) < 0.25 * max(true[2:])
    with pytest.raises(Bike8dError, match="kinds: item 0"):
        pred.predict_many(items[:1], kinds=[["rider"]])


def test_predict_second_look_on_the_command_line(frames, tmp_path):
    import json

    s = frames[1]
    photo = tmp_path / "frame.png"
    Image.fromarray(_photo(s)).save(photo)
    box = ",".join(str(v) for v in s.bbox)
    argv = ["predict", str(photo), "--box", box, "--no-vis", "--rider-pose", "none"]
    assert main([*argv, "--out", str(tmp_path / "a")]) == 0
    assert main([*argv, "--second-look", "--out", str(tmp_path / "b")]) == 0
    assert main([*argv, "--second-look", "--box-kind", "bicycle", "--out", str(tmp_path / "c")]) == 0
    a, b, c = (json.loads((tmp_path / d / "predictions.json").read_text())[0] for d in "abc")
    assert "bicycle_box" not in a and "bicycle_box" in b and "bicycle_box" not in c
    assert b["keypoints_2d"] != a["keypoints_2d"]
