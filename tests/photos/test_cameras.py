"""Cameras through prediction (SPEC §1 "Any camera"): camera files, each image's own camera, the world
frame of the answer, and the camera-aware network's invariance to the lens."""

import json

import cv2
import numpy as np
import pytest
import torch

from bike8d.cli import main
from bike8d.errors import Bike8dError
from bike8d.geometry.camera import Camera, camera_rotation, project
from bike8d.model.checkpoint import save_checkpoint
from bike8d.model.config import NetworkConfig, update
from bike8d.model.network import build_network
from bike8d.photos.images import read_camera_file
from bike8d.predictor import Predictor
from tests.model.toydata import BASE_KEYPOINTS
from tests.photos.test_run import MODEL, photo


def _model(tmp_path_factory, **extra):
    torch.manual_seed(0)
    cfg = {**MODEL, **extra}
    kappa_mu = torch.tensor(BASE_KEYPOINTS, dtype=torch.float32)
    net = build_network(update(NetworkConfig(), cfg, "test"), kappa_mu)
    path = tmp_path_factory.mktemp("model") / "tiny.safetensors"
    save_checkpoint(path, net, {"model": cfg})
    return path


@pytest.fixture(scope="module")
def fixed_model(tmp_path_factory):
    return _model(tmp_path_factory)


@pytest.fixture(scope="module")
def aware_model(tmp_path_factory):
    return _model(tmp_path_factory, camera_aware=True, fit_pose=False, fit_articulation=[])


def _image(seed=1, size=(200, 150)):
    rng = np.random.default_rng(seed)
    small = rng.integers(0, 255, (size[1] // 10, size[0] // 10, 3), dtype=np.uint8)
    return cv2.resize(small, size, interpolation=cv2.INTER_LINEAR)  # smooth: resampling changes little


def _rt(p):
    return np.asarray(p["pose_camera"]["R"]), np.asarray(p["pose_camera"]["t"])


def test_the_answer_is_in_the_given_cameras_world(fixed_model):
    """A fixed-camera network sees the same pixels whatever C and R: its camera-frame pose is the same,
    and the world pose is that pose carried by C, R (SPEC §1: X = C + R^T x_c)."""
    img, box = _image(), [[40, 30, 110, 90]]
    K = np.array([[220.0, 0, 100], [0, 220, 75], [0, 0, 1]])
    pred = Predictor.from_checkpoint(fixed_model)
    [a] = pred.predict(img, box, K)
    R = camera_rotation(5.0, 15.0, -2.0)
    cam = Camera(K=K, C=np.array([1.0, -1.6, 3.0]), R=R, width=200, height=150)
    [b] = pred.predict(img, box, cam)
    Ra, ta = _rt(a)
    Rb, tb = _rt(b)
    np.testing.assert_allclose(Ra, Rb, atol=1e-6)
    np.testing.assert_allclose(ta, tb, atol=1e-6)
    kp_cam = (np.asarray(b["keypoints_3d"]) - cam.C) @ R.T  # world -> camera
    kp_default = np.asarray(a["keypoints_3d"]) - np.asarray(Camera.default().C)
    np.testing.assert_allclose(kp_cam, kp_default, atol=1e-6)
    T = np.array([b["pose8d"][k] for k in ("t_x", "t_y", "t_z")])
    np.testing.assert_allclose(T, cam.C + R.T @ tb, atol=1e-6)
    # the world rotation's Euler angles (SPEC §2) give back R_c^T R_cam
    from bike8d.geometry.rotation import euler_xyz_to_matrix

    angles = [b["pose8d"][k] for k in ("theta_x", "theta_y", "theta_z")]
    np.testing.assert_allclose(euler_xyz_to_matrix(np.array(angles)), R.T @ Rb, atol=1e-9)


def test_camera_aware_same_view_through_another_focal_length(aware_model):
    """The photo at twice the resolution with twice the focal length is the same view: the camera-aware
    network answers with the same world pose (up to resampling the crop)."""
    img = _image(size=(320, 240))
    K = np.array([[260.0, 0, 160], [0, 260, 120], [0, 0, 1]])
    R, C = camera_rotation(0.0, 12.0, 3.0), np.array([0.0, -1.4, -8.0])
    cam1 = Camera(K=K, C=C, R=R, width=320, height=240)
    K2 = K.copy()
    K2[:2] *= 2
    cam2 = Camera(K=K2, C=C, R=R, width=640, height=480)
    img2 = cv2.resize(img, (640, 480), interpolation=cv2.INTER_LINEAR)
    pred = Predictor.from_checkpoint(aware_model)
    [a] = pred.predict(img, [[100, 60, 120, 100]], cam1)
    [b] = pred.predict(img2, [[200, 120, 240, 200]], cam2)
    for k in a["pose8d"]:
        tol = 1.0 if k.startswith("theta") else 0.05
        assert a["pose8d"][k] == pytest.approx(b["pose8d"][k], abs=tol), k


def test_camera_files(tmp_path):
    f = tmp_path / "cam.json"
    f.write_text(json.dumps({"K": [[500, 0, 320], [0, 500, 240], [0, 0, 1]], "height": 1.6, "pitch": 10}))
    c = read_camera_file(f)
    np.testing.assert_allclose(c["C"], [0, -1.6, 0])
    np.testing.assert_allclose(c["R"], camera_rotation(0, 10, 0))
    f.write_text(json.dumps({"C": [0, -1, 0], "R": np.eye(3).tolist()}))
    assert read_camera_file(f)["K"] is None
    bad = {
        "unknown key": ({"K": np.eye(3).tolist(), "heigth": 1.0}, r"unknown key\(s\) \['heigth'\]"),
        "not a rotation": ({"R": [[1, 0, 0], [0, 2, 0], [0, 0, 1]]}, "R is not a rotation"),
        "focal": ({"K": [[-5, 0, 1], [0, 5, 1], [0, 0, 1]], "C": [0, 0, 0]}, "focal lengths must be"),
        "no height": ({"pitch": 3}, "needs 'height'"),
        "shape": ({"C": [0, 1]}, r"C: expected 3 finite"),
    }
    for doc, msg in bad.values():
        f.write_text(json.dumps(doc))
        with pytest.raises(Bike8dError, match=msg):
            read_camera_file(f)


def test_predict_with_a_camera_file_and_a_datasets_cameras(tmp_path, fixed_model):
    photo(tmp_path / "a.jpg")
    cam = tmp_path / "cam.json"
    cam.write_text(json.dumps({"height": 2.0, "pitch": 20, "roll": 0}))
    out = tmp_path / "o"
    assert main(["predict", str(tmp_path / "a.jpg"), "--box", "10,10,100,80", "--camera", str(cam),
                 "--out", str(out), "--model", str(fixed_model)]) == 0
    [im] = json.loads((out / "run.json").read_text())["images"]
    np.testing.assert_allclose(im["camera"]["C"], [0, -2.0, 0])
    np.testing.assert_allclose(im["camera"]["R"], camera_rotation(0, 20, 0), atol=1e-12)
    # a COCO dataset's own cameras are used per image
    R = camera_rotation(3, 7, 1)
    doc = {"images": [{"id": 3, "file_name": "a.jpg", "width": 160, "height": 120,
                       "camera": {"K": [[150, 0, 80], [0, 150, 60], [0, 0, 1]], "C": [1, -1, 2],
                                  "R": R.tolist()}}],
           "annotations": [{"id": 1, "image_id": 3, "category_id": 1, "bbox": [5, 5, 80, 60],
                            "keypoints": [0] * 33, "num_keypoints": 0, "area": 1, "iscrowd": 0}],
           "categories": [{"id": 1, "name": "bicycle"}]}
    (tmp_path / "gt.json").write_text(json.dumps(doc))
    out2 = tmp_path / "o2"
    assert main(["predict", str(tmp_path / "a.jpg"), "--detections", str(tmp_path / "gt.json"),
                 "--out", str(out2), "--model", str(fixed_model), "--no-vis"]) == 0
    [im] = json.loads((out2 / "run.json").read_text())["images"]
    assert im["camera_source"] == "dataset" and im["camera"]["K"][0][0] == 150
    np.testing.assert_allclose(im["camera"]["R"], R)


def _residual(p, K):
    """RMS pixels between a prediction's 3D keypoints, projected through K (C, R the SPEC's), and its
    network 2D keypoints."""
    uv = project(np.asarray(p["keypoints_3d"]), np.asarray(K, float), np.asarray(Camera.default().C))
    return float(np.sqrt(((uv - np.asarray(p["keypoints_2d"])) ** 2).sum(-1).mean()))


def test_the_fit_through_the_photos_intrinsics(fixed_model):
    """model.fit_camera "photo": the test-time fit projects through the photo's K (the forward's translation
    re-read into it first). Given the network's own camera it is the "network" answer; given square-pixel
    intrinsics its pose explains the network's 2D keypoints through them better; other values: an error."""
    img, box = _image(), [[40, 30, 110, 90]]
    network, photo = Predictor.from_checkpoint(fixed_model), Predictor.from_checkpoint(fixed_model)
    photo.model.cfg.fit_camera = "photo"
    assert network.model.cfg.fit_pose  # the tiny model fits, or there is nothing to compare
    own = Camera.spec_scaled(200, 150)
    [a], [b] = network.predict(img, box, own), photo.predict(img, box, own)
    for k in a["pose8d"]:
        assert b["pose8d"][k] == pytest.approx(a["pose8d"][k], abs=1e-4), k
    K = np.array([[220.0, 0, 100], [0, 220, 75], [0, 0, 1]])  # square pixels, unlike `own`
    [c], [d] = network.predict(img, box, K), photo.predict(img, box, K)
    assert _residual(d, K) < _residual(c, K)
    photo.model.cfg.fit_camera = "lens"
    with pytest.raises(Bike8dError, match="model.fit_camera: 'lens'"):
        photo.predict(img, box, K)


def _spread(uv):
    uv = np.asarray(uv, float)
    return float(np.linalg.norm(uv - uv.mean(0), axis=1).mean())


def test_the_depth_re_read_from_the_keypoints(fixed_model):
    """model.fit_depth "keypoints": before the fit, the pose moves along its ground keypoint's ray until its
    projection spreads as far as the network's 2D keypoints; without a fit after it that is the answer.
    Other values: an error naming the field."""
    img, box = _image(), [[40, 30, 110, 90]]
    K = np.array([[220.0, 0, 100], [0, 220, 75], [0, 0, 1]])
    network, keypoints = Predictor.from_checkpoint(fixed_model), Predictor.from_checkpoint(fixed_model)
    for p in (network, keypoints):
        p.model.cfg.fit_pose, p.model.cfg.fit_articulation, p.model.cfg.fit_half_turn = False, [], False
        p.model.cfg.fit_camera = "photo"
    keypoints.model.cfg.fit_depth = "keypoints"
    [a], [b] = network.predict(img, box, K), keypoints.predict(img, box, K)
    C = np.asarray(Camera.default().C)
    proj = lambda p: project(np.asarray(p["keypoints_3d"]), K, C)
    assert _spread(proj(b)) == pytest.approx(_spread(b["keypoints_2d"]), rel=0.02)
    assert abs(_spread(proj(a)) / _spread(a["keypoints_2d"]) - 1) > 0.05  # the forward's own depth differs
    ground = lambda p: project(np.array([[p["pose8d"][k] for k in ("t_x", "t_y", "t_z")]]), K, C)
    np.testing.assert_allclose(ground(b), ground(a), atol=1e-3)  # along the same ray
    assert b["pose8d"]["theta_y"] == pytest.approx(a["pose8d"]["theta_y"], abs=1e-4)
    keypoints.model.cfg.fit_depth = "height"
    with pytest.raises(Bike8dError, match="model.fit_depth: 'height'"):
        keypoints.predict(img, box, K)
