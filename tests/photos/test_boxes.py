"""Boxes: the command line's, a detections file's (both layouts), their checks, riders merged."""

import json

import pytest

from bike8d.errors import Bike8dError
from bike8d.photos import boxes as bx


def test_parse_and_check_box():
    assert bx.parse_box("1,2,3.5,4") == (1, 2, 3.5, 4)
    with pytest.raises(Bike8dError, match="X,Y,W,H"):
        bx.parse_box("1,2,3")
    assert bx.check_box((-5, -5, 20, 20), 100, 50, "w") == (-5, -5, 20, 20)  # overlapping is fine


@pytest.mark.parametrize(
    "box,msg",
    [
        ((1, 2, 0, 5), "zero area"),
        ((float("nan"), 0, 5, 5), "not finite"),
        ((200, 0, 5, 5), "outside"),
        ((0, -30, 5, 20), "outside"),
    ],
)
def test_bad_boxes_named(box, msg):
    with pytest.raises(Bike8dError, match=f"photo.jpg: box 3.*{msg}"):
        bx.check_box(box, 100, 50, "photo.jpg: box 3")


def test_merge_cyclists_takes_the_rider_on_the_bicycle():
    bike = bx.Box((100, 200, 200, 120), score=0.9)
    rider = bx.Box(
        (150, 100, 80, 200), score=0.8
    )  # IoU with the bicycle is small; overlap of the smaller high
    walker = bx.Box((500, 100, 60, 200), score=0.9)
    [m] = bx.merge_cyclists([bike], [walker, rider])
    assert m.xywh == (100, 100, 200, 220) and m.kind == "cyclist" and m.score == 0.9
    [alone] = bx.merge_cyclists([bike], [walker])
    assert alone.xywh == bike.xywh
    # one rider, two bicycles: only the better-scored bicycle gets them
    other = bx.Box((120, 210, 190, 110), score=0.5)
    a, b = bx.merge_cyclists([other, bike], [rider])
    assert a.xywh == (100, 100, 200, 220) and b.xywh == other.xywh


def test_results_list(tmp_path):
    doc = [
        {"file_name": "a.jpg", "bbox": [10, 20, 30, 40], "score": 0.9, "category_id": 2},
        {"file_name": "a.jpg", "bbox": [15, 0, 10, 50], "score": 0.9, "category_id": 1},
        {"file_name": "a.jpg", "bbox": [0, 0, 5, 5], "score": 0.1, "category_id": 2},
        {"file_name": "sub/b.jpg", "bbox": [1, 2, 3, 4]},
        {"file_name": "c.jpg", "bbox": [1, 2, 3, 4], "category_id": 3},
    ]
    (tmp_path / "d.json").write_text(json.dumps(doc))
    det = bx.read_detections(tmp_path / "d.json", "bicycle", min_score=0.3)
    assert [b.xywh for b in det.boxes["a.jpg"]] == [(10, 20, 30, 40)]
    assert det.boxes["sub/b.jpg"][0].score is None and "c.jpg" not in det.boxes
    det = bx.read_detections(tmp_path / "d.json", "cyclist", min_score=0.3)
    assert det.boxes["a.jpg"][0].xywh == (10, 0, 30, 60)


def test_dataset_layout_takes_the_box_kind(tmp_path):
    doc = {
        "images": [
            {"id": 7, "file_name": "x.jpg", "width": 100, "height": 80},
            {"id": 8, "file_name": "y.jpg", "width": 100, "height": 80},
        ],
        "annotations": [
            {
                "id": 1,
                "image_id": 7,
                "category_id": 1,
                "bbox": [5, 1, 50, 70],
                "bbox_bicycle": [5, 30, 50, 40],
                "keypoints": [0] * 33,
                "num_keypoints": 0,
                "area": 1,
                "iscrowd": 0,
            }
        ],
        "categories": [{"id": 1, "name": "bicycle"}],
    }
    (tmp_path / "annotations.json").write_text(json.dumps(doc))
    cyc = bx.read_detections(tmp_path / "annotations.json", "cyclist")
    bik = bx.read_detections(tmp_path / "annotations.json", "bicycle")
    assert cyc.boxes["x.jpg"][0].xywh == (5, 1, 50, 70) and bik.boxes["x.jpg"][0].xywh == (5, 30, 50, 40)
    assert cyc.image_ids["x.jpg"] == 7 and cyc.boxes["y.jpg"] == [] and cyc.image_ids["y.jpg"] == 8


@pytest.mark.parametrize(
    "content,msg",
    [
        ("{}", "unknown layout"),
        ("[1, 2]", "entry 0"),
        ("{nope", "not a JSON"),
        ('[{"file_name": "a", "bbox": [1, 2]}]', "bbox must be"),
    ],
)
def test_bad_detections_files(tmp_path, content, msg):
    (tmp_path / "d.json").write_text(content)
    with pytest.raises(Bike8dError, match=f"d.json.*{msg}"):
        bx.read_detections(tmp_path / "d.json")
