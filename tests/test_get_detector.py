"""scripts/get_detector.py's own steps, on graphs built here: the attributes it adds to a TF.js graph,
and the wrapper that turns an NHWC 0..255 export into the NCHW [0, 1] `nms` layout `--detector` reads.
(Fetching the npm package and running tf2onnx need npm, TensorFlow and the network: not in the tests.)"""

import numpy as np
import pytest

from bike8d.errors import Bike8dError
from bike8d.photos.detector import OnnxDetector
from tests.scripts import load_script

onnx = pytest.importorskip("onnx")
ort = pytest.importorskip("onnxruntime")
from onnx import TensorProto, helper, numpy_helper  # noqa: E402

get_detector = load_script("scripts/get_detector.py")


def test_patch_graph_adds_the_missing_attributes():
    graph = {"modelTopology": {"node": [
        {"name": "c", "op": "_FusedConv2D", "attr": {"num_args": {"i": "2"}, "T": {"type": "DT_FLOAT"}}},
        {"name": "d", "op": "FusedDepthwiseConv2dNative", "attr": {"num_args": {"i": "1"}}},
        {"name": "k", "op": "TopKV2", "attr": {"sorted": {"b": True}}},
        {"name": "t", "op": "TopKV2", "attr": {"index_type": {"type": "DT_INT64"}}},  # given: kept
        {"name": "x", "op": "Relu6"},
    ]}}
    assert get_detector.patch_graph(graph) == 3
    c, d, k, t, x = graph["modelTopology"]["node"]
    assert c["attr"]["TArgs"] == {"list": {"type": ["DT_FLOAT", "DT_FLOAT"]}}
    assert d["attr"]["TArgs"] == {"list": {"type": ["DT_FLOAT"]}}
    assert k["attr"]["index_type"] == {"type": "DT_INT32"} and t["attr"]["index_type"]["type"] == "DT_INT64"
    assert x["attr"] == {}
    assert get_detector.patch_graph(graph) == 0  # once is enough


def export_like(S: int, boxes: np.ndarray):
    """A model shaped like the TF.js export: input (1, S, S, 3) 0..255 named tower_0/images:0; output
    tower_0/detections = the constant rows `boxes` with column 4 (the score) replaced by the image's
    mean in 0..255 divided by 255, and a second output (tower_0/wh) of the input's own pixels."""
    x = helper.make_tensor_value_info("tower_0/images:0", TensorProto.FLOAT, [1, S, S, 3])
    n = len(boxes)
    inits = [numpy_helper.from_array(boxes[None].astype(np.float32), "rows"),
             numpy_helper.from_array(np.diag([1, 1, 1, 1, 0, 1]).astype(np.float32), "keep"),
             numpy_helper.from_array(np.array([0, 0, 0, 0, 1, 0], np.float32), "onehot"),
             numpy_helper.from_array(np.array(1 / 255, np.float32), "inv")]
    nodes = [
        helper.make_node("ReduceMean", ["tower_0/images:0"], ["m"], keepdims=0),
        helper.make_node("Mul", ["m", "inv"], ["score"]),
        helper.make_node("MatMul", ["rows", "keep"], ["kept"]),
        helper.make_node("Mul", ["onehot", "score"], ["col"]),
        helper.make_node("Add", ["kept", "col"], ["tower_0/detections"]),
        helper.make_node("Identity", ["tower_0/images:0"], ["tower_0/wh"]),
        helper.make_node("Transpose", ["tower_0/images:0"], ["feat"], perm=[0, 3, 1, 2]),  # an inner map
        helper.make_node("ReduceSum", ["feat"], ["feat_sum"], keepdims=0),
        helper.make_node("Add", ["tower_0/detections", "feat_sum"], ["unused"]),
    ]
    outs = [helper.make_tensor_value_info("tower_0/wh", TensorProto.FLOAT, [1, S, S, 3]),
            helper.make_tensor_value_info("tower_0/detections", TensorProto.FLOAT, [1, n, 6])]
    g = helper.make_graph(nodes, "export", [x], outs, inits)
    return helper.make_model(g, opset_imports=[helper.make_opsetid("", 17)])


def test_wrap_feeds_the_export_its_own_input_and_keeps_the_detections(tmp_path):
    S = 8
    boxes = np.array([[1, 2, 5, 7, 0, 1], [0, 0, 2, 2, 0, 2]], np.float32)
    raw = export_like(S, boxes)
    nhwc = np.random.default_rng(0).uniform(0, 255, (1, S, S, 3)).astype(np.float32)
    want = ort.InferenceSession(raw.SerializeToString()).run(["tower_0/detections"],
                                                               {"tower_0/images:0": nhwc})[0]
    wrapped = get_detector.wrap(raw)
    s = ort.InferenceSession(wrapped.SerializeToString())
    assert [i.name for i in s.get_inputs()] == ["images"] and s.get_inputs()[0].shape == [1, 3, S, S]
    assert [o.name for o in s.get_outputs()] == ["detections"]
    (got,) = s.run(None, {"images": nhwc.transpose(0, 3, 1, 2) / 255.0})
    cols = [0, 1, 2, 3, 5]
    assert np.allclose(got, want, atol=1e-4) and np.allclose(got[0][:, cols], boxes[:, cols])
    # and `--detector` reads it as the nms layout: a grey photo's bicycle at its box, scaled to the photo
    path = tmp_path / "det.onnx"
    onnx.save(wrapped, str(path))
    det = OnnxDetector(path, score_threshold=0.3)
    bikes, persons = det(np.full((16, 16, 3), 128, np.uint8))  # letterbox scale 0.5, no padding
    assert det.layout == "nms" and not persons
    assert np.allclose(bikes[0].xywh, (2, 4, 8, 10), atol=1e-3)
    assert bikes[0].score == pytest.approx(128 / 255, abs=1e-3)


def test_wrap_refuses_a_graph_without_the_named_input_or_output():
    raw = export_like(8, np.zeros((1, 6), np.float32))
    with pytest.raises(Bike8dError, match="no input 'images:0'"):
        get_detector.wrap(raw, export_input="images:0")
    with pytest.raises(Bike8dError, match="no output 'boxes'"):
        get_detector.wrap(export_like(8, np.zeros((1, 6), np.float32)), export_output="boxes")


def test_features_cut_the_wrapped_model_at_its_maps_and_say_how_to_feed_it(tmp_path):
    from bike8d.model import isnet

    S = 8
    cut = get_detector.features(get_detector.wrap(export_like(S, np.zeros((1, 6), np.float32))), ("feat",))
    path = tmp_path / "features.onnx"
    onnx.save(cut, str(path))
    session, name, names, channels, (mean, std) = isnet.feature_session(path, S, (1,))
    assert (name, names, channels, (mean, std)) == ("images", ["feat"], [3], (0.0, 255.0))
    # the frozen encoder feeds (255 x - mean) / std: the export then sees the photo in 0..255 as it expects
    x = np.random.default_rng(1).uniform(0, 1, (1, 3, S, S)).astype(np.float32)
    (feat,) = session.run(names, {name: (x * 255 - mean) / std})
    assert np.allclose(feat, x * 255, atol=1e-3)
    with pytest.raises(Bike8dError, match="no tensor 'nowhere'"):
        get_detector.features(get_detector.wrap(export_like(S, np.zeros((1, 6), np.float32))), ("nowhere",))


def test_an_export_without_the_metadata_is_normalised_as_isnet_and_bad_metadata_is_refused():
    from bike8d.model import isnet

    model = export_like(8, np.zeros((1, 6), np.float32))
    assert isnet.normalisation(model) == (isnet.MEAN, isnet.STD)
    helper.set_model_props(model, {"bike8d.input_mean": "0", "bike8d.input_std": "-1"})
    with pytest.raises(Bike8dError, match="bike8d.input_std must be positive"):
        isnet.normalisation(model, "m.onnx")
    helper.set_model_props(model, {"bike8d.input_mean": "zero", "bike8d.input_std": "1"})
    with pytest.raises(Bike8dError, match="m.onnx: metadata .* must be numbers"):
        isnet.normalisation(model, "m.onnx")
