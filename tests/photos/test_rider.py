"""The rider's body as the front/rear cue (photos.rider) and the turn it asks of a reading
(Bike8dNet.turned): the rule on keypoints made here, a stand-in ONNX body-pose model, the turn's geometry."""

import json

import numpy as np
import pytest
import torch

from bike8d.cli import main
from bike8d.errors import Bike8dError
from bike8d.kinematics.articulation import repose
from bike8d.kinematics.keypoints import FLIP_PERMUTATION
from bike8d.kinematics.pose import PARAMS, T_X, T_Z, THETA_P, THETA_S, THETA_Y
from bike8d.model.network import build_network
from bike8d.photos.rider import (
    LEFT_HIP,
    LEFT_SHOULDER,
    NUM_BODY,
    RIGHT_HIP,
    RIGHT_SHOULDER,
    RiderPose,
    facing,
    rider_box,
)
from tests.model.test_network import KMU, tiny
from tests.photos.test_cameras import fixed_model  # noqa: F401 (a fixture)
from tests.photos.test_run import photo

onnx = pytest.importorskip("onnx")
pytest.importorskip("onnxruntime")
from onnx import TensorProto, helper, numpy_helper  # noqa: E402

SPEC_C = torch.tensor([0.0, -0.75, -12.0])


def body(left_x, right_x, score=0.8, hips=None, hip_score=0.8):
    """Body keypoints (17, 3) (y, x, score) with the shoulders at these x, the hips at `hips` (left, right)
    or under the shoulders; every other point unsure."""
    b = np.zeros((NUM_BODY, 3))
    b[:, 2] = 0.1
    b[LEFT_SHOULDER], b[RIGHT_SHOULDER] = [0.3, left_x, score], [0.3, right_x, score]
    lh, rh = hips if hips is not None else (left_x, right_x)
    b[LEFT_HIP], b[RIGHT_HIP] = [0.5, lh, hip_score], [0.5, rh, hip_score]
    return b


def test_the_shoulders_order_tells_towards_from_away():
    assert facing(body(0.6, 0.4)) == 1  # left shoulder on the image's right: facing the camera
    assert facing(body(0.4, 0.6)) == -1
    assert facing(body(0.52, 0.49)) == 0  # shoulders in line: a side view says nothing
    assert facing(body(0.6, 0.4, score=0.2)) == 0  # no rider found
    assert facing(body(0.6, 0.4, hips=(0.45, 0.55))) == 0  # the hips say the other way
    assert facing(body(0.6, 0.4, hips=(0.45, 0.55), hip_score=0.1)) == 1  # unsure hips are not asked
    with pytest.raises(Bike8dError, match=r"expected \(17, 3\)"):
        facing(np.zeros((5, 3)))


def test_the_rider_is_looked_for_above_a_bicycle_box():
    assert rider_box([10, 50, 40, 30], "cyclist") == (10, 50, 40, 30)
    assert rider_box([10, 50, 40, 30], "bicycle") == (10, 20, 40, 60)
    with pytest.raises(Bike8dError, match="box kind 'rider'"):
        rider_box([0, 0, 1, 1], "rider")


def movenet_like(path, keypoints, size=64, shape=(1, 1, NUM_BODY, 3)):
    """An ONNX model of MoveNet's layout (input (1, S, S, 3) int32 named input:0) whose output is the
    constant `keypoints` plus 0 times the image's mean (so that the input is used)."""
    x = helper.make_tensor_value_info("input:0", TensorProto.INT32, [1, size, size, 3])
    inits = [numpy_helper.from_array(np.asarray(keypoints, np.float32).reshape(shape), "kp"),
             numpy_helper.from_array(np.array(0.0, np.float32), "zero")]
    nodes = [helper.make_node("Cast", ["input:0"], ["f"], to=TensorProto.FLOAT),
             helper.make_node("ReduceMean", ["f"], ["m"], keepdims=0),
             helper.make_node("Mul", ["m", "zero"], ["z"]),
             helper.make_node("Add", ["kp", "z"], ["Identity:0"])]
    out = helper.make_tensor_value_info("Identity:0", TensorProto.FLOAT, list(shape))
    model = helper.make_model(helper.make_graph(nodes, "movenet", [x], [out], inits),
                              opset_imports=[helper.make_opsetid("", 17)])
    onnx.save(model, str(path))
    return path


def test_a_body_pose_model_of_movenets_layout(tmp_path):
    towards = RiderPose(movenet_like(tmp_path / "t.onnx", body(0.6, 0.4)))
    away = RiderPose(movenet_like(tmp_path / "a.onnx", body(0.4, 0.6)))
    rgb = np.random.default_rng(0).integers(0, 255, (120, 160, 3), dtype=np.uint8)
    boxes = [[10, 20, 50, 80], [140, 100, 40, 40]]  # the second reaches past the photo's edge
    np.testing.assert_array_equal(towards.facing(rgb, boxes, ["cyclist", "bicycle"]), [1, 1])
    np.testing.assert_array_equal(away.facing(rgb, boxes, ["cyclist", "bicycle"]), [-1, -1])
    with pytest.raises(Bike8dError, match="no such file"):
        RiderPose(tmp_path / "missing.onnx")
    with pytest.raises(Bike8dError, match="expected one"):
        RiderPose(movenet_like(tmp_path / "d.onnx", np.zeros((1, 100, 6)), shape=(1, 100, 6)))


def _reading(theta_y):
    """A network's output dict for one bicycle at the SPEC camera's ground point, yaw theta_y."""
    torch.manual_seed(0)
    net = build_network(tiny(), KMU).eval()
    pose = torch.zeros(1, len(PARAMS))
    pose[0, THETA_Y], pose[0, THETA_P], pose[0, THETA_S], pose[0, T_Z] = theta_y, 30.0, 10.0, 1.0
    bike = net.bicycle(pose, torch.zeros(1, *KMU.shape))
    return net, {"pose": pose, "canonical": bike.canonical, "keypoints_3d": bike.keypoints_3d,
                 "heading": bike.heading}


def test_a_reading_that_rides_the_other_way_is_turned_round():
    """theta_y -90: riding away from the SPEC camera (heading_deg -90). A cue that says towards turns it
    round: the mirror across the plane normal to the line of sight through its ground point -- yaw +90,
    the steering the other way, the pedals half a turn on, the keypoints reflected in depth only."""
    net, out = _reading(-90.0)
    turned = net.turned(out, torch.tensor([1.0]), SPEC_C[None])
    assert turned["turned"].tolist() == [True]
    p = turned["pose"][0]
    assert float(p[THETA_Y]) == pytest.approx(90.0, abs=1e-4)
    assert float(p[THETA_S]) == pytest.approx(-10.0) and float(p[THETA_P]) == pytest.approx(-150.0)
    np.testing.assert_allclose(p[T_X : T_Z + 1], out["pose"][0, T_X : T_Z + 1])
    X, Y = out["keypoints_3d"][0], turned["keypoints_3d"][0]
    n = SPEC_C - out["pose"][0, T_X : T_Z + 1]
    n[1] = 0
    n = n / n.norm()
    T = out["pose"][0, T_X : T_Z + 1]
    reflected = (X - T) - 2 * ((X - T) @ n)[:, None] * n + T
    np.testing.assert_allclose(Y, reflected[list(FLIP_PERMUTATION)], atol=1e-5)
    np.testing.assert_allclose(repose(turned["canonical"], turned["pose"])[0], Y, atol=1e-5)
    assert float(turned["heading"][0, 2]) < 0  # now towards the camera (heading_deg +90)


@pytest.mark.parametrize("theta_y, cue",
                         [(-90.0, -1.0), (-90.0, 0.0), (0.0, 1.0), (0.0, -1.0), (-160.0, 1.0)])
def test_a_reading_the_cue_agrees_with_or_a_side_view_is_left_alone(theta_y, cue):
    """The cue agrees, says nothing, or the frame points across the line of sight (a side view at 0°,
    or 70° off it at -160°, beyond TURN_DEG): the reading is kept as it is."""
    net, out = _reading(theta_y)
    kept = net.turned(out, torch.tensor([cue]), SPEC_C[None])
    assert kept["turned"].tolist() == [False]
    assert torch.equal(kept["pose"], out["pose"])


def test_predict_with_a_rider_model_records_the_cue(tmp_path, fixed_model, capsys):  # noqa: F811
    photo(tmp_path / "a.jpg", (200, 100))
    argv = ["predict", str(tmp_path / "a.jpg"), "--box", "10,10,100,80", "--model", str(fixed_model),
            "--no-vis"]
    for name, cue in (("towards", body(0.6, 0.4)), ("away", body(0.4, 0.6))):
        rider = movenet_like(tmp_path / f"{name}.onnx", cue)
        assert main([*argv, "--out", str(tmp_path / name), "--rider-pose", str(rider)]) == 0
        run = json.loads((tmp_path / name / "run.json").read_text())
        [pred] = json.loads((tmp_path / name / "predictions.json").read_text())
        assert run["rider_pose"] == str(rider) and pred["rider_facing"] == (1 if name == "towards" else -1)
    assert main([*argv, "--out", str(tmp_path / "none")]) == 0  # the default, "built": none is built here
    [plain] = json.loads((tmp_path / "none" / "predictions.json").read_text())
    assert "rider_facing" not in plain and "turned" not in plain
    assert json.loads((tmp_path / "none" / "run.json").read_text())["rider_pose"] is None
    assert main([*argv, "--out", str(tmp_path / "auto"), "--rider-pose", "auto"]) == 2
    assert "no rider model built" in capsys.readouterr().err


def test_the_built_rider_model_is_used_by_default_and_none_turns_it_off(tmp_path, fixed_model,  # noqa: F811
                                                                         monkeypatch):
    """predict's default `--rider-pose built` takes the model get_detector.py built where it is there;
    `--rider-pose none` reads without it."""
    photo(tmp_path / "a.jpg", (200, 100))
    built = movenet_like(tmp_path / "movenet-thunder.onnx", body(0.4, 0.6))  # riding away
    monkeypatch.setattr("bike8d.photos.rider.DEFAULT_RIDER_POSE", str(built))
    argv = ["predict", str(tmp_path / "a.jpg"), "--box", "10,10,100,80", "--model", str(fixed_model),
            "--no-vis"]
    assert main([*argv, "--out", str(tmp_path / "default")]) == 0
    [pred] = json.loads((tmp_path / "default" / "predictions.json").read_text())
    assert pred["rider_facing"] == -1
    assert json.loads((tmp_path / "default" / "run.json").read_text())["rider_pose"] == str(built)
    assert main([*argv, "--out", str(tmp_path / "off"), "--rider-pose", "none"]) == 0
    [off] = json.loads((tmp_path / "off" / "predictions.json").read_text())
    assert "rider_facing" not in off
    assert json.loads((tmp_path / "off" / "run.json").read_text())["rider_pose"] is None
