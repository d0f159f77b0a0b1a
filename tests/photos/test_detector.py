"""The ONNX detector adapter on small ONNX models built here, one per accepted layout: each returns
known boxes in its input's letterboxed pixels, and the adapter must give them back in photo pixels."""

import math

import numpy as np
import pytest
import torch

from bike8d.errors import Bike8dError
from bike8d.photos.detector import OnnxDetector

pytest.importorskip("onnxruntime")


class Constant(torch.nn.Module):
    """Outputs a fixed tensor (plus 0 x the input, so the input stays in the graph)."""

    def __init__(self, out: np.ndarray):
        super().__init__()
        self.register_buffer("out", torch.tensor(out, dtype=torch.float32))

    def forward(self, x):
        return self.out + 0.0 * x.mean()


def export(tmp_path, out: np.ndarray, size: int, name="det.onnx"):
    path = tmp_path / name
    torch.onnx.export(
        Constant(out),
        torch.zeros(1, 3, size, size),
        str(path),
        input_names=["images"],
        output_names=["output0"],
        dynamo=False,
    )
    return path


def yolov8_rows(boxes_cls_score):
    rows = np.zeros((len(boxes_cls_score), 84), np.float32)
    for i, ((cx, cy, w, h), c, s) in enumerate(boxes_cls_score):
        rows[i, :4] = (cx, cy, w, h)
        rows[i, 4 + c] = s
    return rows


def test_yolov8_layout_letterboxed_to_the_centre(tmp_path):
    # photo 128 x 64 -> input 64: scale 0.5, image 64 x 32 padded 16 px above and below.
    # photo box (20, 10, 40, 30) -> centre (20, 28.5), size (20, 15) in the input
    rows = yolov8_rows(
        [
            ((20, 28.5, 20, 15), 1, 0.9),  # bicycle
            ((20.5, 28.5, 20, 15), 1, 0.85),  # a duplicate: suppressed
            ((50, 30, 10, 10), 1, 0.1),  # below the threshold
            ((20, 23.5, 10, 15), 0, 0.8),
        ]
    )  # a person on the bicycle: photo (30, 0, 20, 30)
    det = OnnxDetector(export(tmp_path, rows.T[None], 64), score_threshold=0.3)
    photo = np.zeros((64, 128, 3), np.uint8)
    bikes, persons = det(photo)
    assert len(bikes) == 1 and len(persons) == 1
    assert np.allclose(bikes[0].xywh, (20, 10, 40, 30), atol=1e-3) and bikes[0].score == pytest.approx(0.9)
    assert np.allclose(persons[0].xywh, (30, 0, 20, 30), atol=1e-3)
    [cyc] = det.boxes(photo, "cyclist")
    assert np.allclose(cyc.xywh, (20, 0, 40, 40), atol=1e-3) and cyc.kind == "cyclist"
    # transposed (1, N, 84) is the same model family
    det_t = OnnxDetector(export(tmp_path, rows[None], 64, "t.onnx"))
    assert np.allclose(det_t(photo)[0][0].xywh, (20, 10, 40, 30), atol=1e-3)


def test_yolox_raw_outputs_decoded_with_strides(tmp_path):
    S = 96  # 12^2 + 6^2 + 3^2 = 189 anchors
    rows = np.zeros((189, 85), np.float32)
    # photo 192 x 96 -> scale 0.5, top-left, no padding. Photo box (40, 20, 80, 60) -> centre (40, 25),
    # size (40, 30): at stride 8, cell (5, 3): offsets (0, 0.125), log sizes log(5), log(3.75)
    r = 3 * 12 + 5
    rows[r, :4] = (0.0, 0.125, math.log(40 / 8), math.log(30 / 8))
    rows[r, 4], rows[r, 5 + 1] = 0.9, 1.0
    det = OnnxDetector(export(tmp_path, rows[None], S))
    bikes, persons = det(np.zeros((96, 192, 3), np.uint8))
    assert det.layout == "yolox" and not persons
    assert np.allclose(bikes[0].xywh, (40, 20, 80, 60), atol=1e-3) and bikes[0].score == pytest.approx(0.9)


def test_nms_layout(tmp_path):
    out = np.array([[[10, 20, 30, 44, 0.7, 1], [0, 0, 5, 5, 0.9, 2]]], np.float32)  # x1 y1 x2 y2 score class
    det = OnnxDetector(export(tmp_path, out, 64), layout="nms")
    bikes, persons = det(np.zeros((64, 64, 3), np.uint8))
    assert [b.xywh for b in bikes] == [(10, 20, 20, 24)] and not persons  # class 2 (car) ignored


def test_unexpected_outputs_and_files_refused(tmp_path):
    det = OnnxDetector(export(tmp_path, np.zeros((1, 10, 7), np.float32), 64))
    with pytest.raises(Bike8dError, match=r"det.onnx: output shape \[1, 10, 7\] fits no accepted layout"):
        det(np.zeros((64, 64, 3), np.uint8))
    (tmp_path / "junk.onnx").write_bytes(b"not onnx")
    with pytest.raises(Bike8dError, match="junk.onnx: not a loadable ONNX model"):
        OnnxDetector(tmp_path / "junk.onnx")
    with pytest.raises(Bike8dError, match="no such file"):
        OnnxDetector(tmp_path / "none.onnx")


def test_tiles_cover_a_wide_or_tall_photo_with_overlapping_squares():
    from bike8d.photos.detector import tiles

    assert tiles(640, 600) == []  # about square: the whole photo is the tile
    t = tiles(1242, 375)
    assert [x for x, _, _ in t] == [0, 217, 434, 650, 867] and {(y, s) for _, y, s in t} == {(0, 375)}
    assert t[-1][0] + 375 == 1242 and all(b[0] - a[0] <= 375 * 2 / 3 for a, b in zip(t, t[1:]))
    assert tiles(375, 1242)[1] == (0, 217, 375)  # tall: along y


def test_tiled_detection_keeps_what_a_tile_sees_whole(tmp_path):
    from bike8d.photos.detector import tiles

    det = OnnxDetector(export(tmp_path, np.zeros((1, 1, 6), np.float32), 64, "n.onnx"), layout="nms",
                       tiles=True)
    photo = np.zeros((64, 128, 3), np.uint8)
    assert tiles(128, 64) == [(0, 0, 64), (32, 0, 64), (64, 0, 64)]

    def fake(rgb):  # nothing in the whole photo; in each 64 px tile a bicycle and one cut by its right edge
        if rgb.shape[1] != 64:
            return np.zeros((0, 4)), np.zeros(0), np.zeros(0, int)
        return np.array([[10.0, 10, 20, 20], [50, 10, 64, 20]]), np.array([0.9, 0.8]), np.array([1, 1])

    det._detect = fake
    bikes, persons = det(photo)
    xs = sorted(b.xywh[0] for b in bikes)
    # each tile's whole bicycle at its offset; the cut one only where the tile's right edge is the photo's
    assert xs == [10, 42, 74, 114] and not persons
    det.tiles = False
    assert det(photo) == ([], [])
