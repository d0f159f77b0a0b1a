"""The optional segmenter (photos.segmenter) on a tiny ONNX model with IS-Net's interface: the input
normalisation, the mask stretched back to the photo, the background greyed, and --segmenter in predict."""

import json

import numpy as np
import pytest
import torch

from bike8d.cli import main
from bike8d.errors import Bike8dError
from tests.photos.test_run import photo

pytest.importorskip("onnxruntime")


class GreenIsForeground(torch.nn.Module):
    """(1, 3, S, S) normalised RGB -> (1, 1, S, S): 1 where green dominates, 0 elsewhere; plus a
    second output, as IS-Net has several."""

    def forward(self, x):
        rgb = x * 256 + 128  # undo (x - 128) / 256
        m = (rgb[:, 1:2] > rgb[:, 0:1] + 40).float()
        return m, m * 0.5


def _export(tmp_path, size=32):
    path = tmp_path / "seg.onnx"
    torch.onnx.export(GreenIsForeground(), torch.zeros(1, 3, size, size), str(path), input_names=["input"],
                      output_names=["output", "side"], dynamo=False)
    return path


def test_mask_and_suppress(tmp_path):
    from bike8d.data.looks import GREY
    from bike8d.photos.segmenter import Segmenter

    seg = Segmenter(_export(tmp_path))
    assert seg.size == 32
    rgb = np.zeros((60, 90, 3), np.uint8)
    rgb[..., 0] = 200  # red background
    rgb[20:40, 30:60] = (10, 220, 10)  # a green object
    m = seg.mask(rgb)
    assert m.shape == (60, 90) and m[30, 45] == pytest.approx(1.0) and m[5, 5] == pytest.approx(0.0)
    out = seg.suppress(rgb, m)
    assert tuple(out[5, 5]) == (GREY, GREY, GREY) and tuple(out[30, 45]) == (10, 220, 10)
    with pytest.raises(Bike8dError, match="no such file"):
        Segmenter(tmp_path / "none.onnx")
    (tmp_path / "junk.onnx").write_bytes(b"junk")
    with pytest.raises(Bike8dError, match="not a loadable ONNX model"):
        Segmenter(tmp_path / "junk.onnx")


def test_predict_with_a_segmenter(tmp_path):
    from tests.photos.test_cameras import _model

    class Factory:  # tmp_path_factory's one method, for _model
        def mktemp(self, name):
            p = tmp_path / name
            p.mkdir()
            return p

    model = _model(Factory())
    photo(tmp_path / "a.jpg")
    out = tmp_path / "o"
    args = ["predict", str(tmp_path / "a.jpg"), "--box", "10,10,100,80", "--out", str(out),
            "--model", str(model), "--no-vis"]
    assert main(args + ["--segmenter", str(_export(tmp_path))]) == 0
    assert json.loads((out / "run.json").read_text())["segmenter"].endswith("seg.onnx")
    with_seg = json.loads((out / "predictions.json").read_text())[0]
    assert main(args) == 0
    without = json.loads((out / "predictions.json").read_text())[0]
    assert with_seg["keypoints_2d"] != without["keypoints_2d"]  # the network saw another image
