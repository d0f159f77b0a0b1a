"""COCO reading/writing: validation errors name the file and the field; atomic writes."""

import json
import os

import numpy as np
import pytest

from bike8d.data.coco import CATEGORY, load_dataset, parse_coco, read_coco_boxes, write_json_atomic
from bike8d.errors import Bike8dError
from bike8d.geometry.camera import Camera
from bike8d.geometry.rotation import euler_xyz_to_matrix
from bike8d.metrics.inputs import parse_ground_truth


def _doc(**ann_over):
    ann = {"id": 1, "image_id": 7, "category_id": 1, "bbox": [1, 2, 30, 40], "keypoints": [0] * 33,
           "num_keypoints": 0, "iscrowd": 0, "area": 1200}
    ann.update(ann_over)
    return {"images": [{"id": 7, "file_name": "a.jpg", "width": 256, "height": 128}],
            "annotations": [ann], "categories": [CATEGORY]}


def _real(tmp_path, **ann_over):
    write_json_atomic(tmp_path / "annotations.json", _doc(**ann_over))
    return str(tmp_path)


def test_real_dataset_defaults_camera_and_has_no_3d(tmp_path):
    ds = load_dataset(_real(tmp_path))
    s = ds.samples[0]
    assert not ds.has_3d and s.pose8d is None and s.file_name == os.path.join(str(tmp_path), "a.jpg")
    np.testing.assert_allclose(s.K, Camera.default(256, 128).K)
    assert s.keypoints.shape == (11, 3) and ds.split("train") == []
    with pytest.raises(Bike8dError, match=r"annotations\[0\].*pose8d"):
        load_dataset(str(tmp_path), require_3d=True)


@pytest.mark.parametrize("over, field", [
    ({"keypoints": [0] * 30}, r"annotations\[0\] \(id 1\)\.keypoints: expected shape \(33,\)"),
    ({"bbox": [1, 2]}, r"annotations\[0\] \(id 1\)\.bbox"),
    ({"bbox": [1, 2, 0, 4]}, r"annotations\[0\] \(id 1\)\.bbox: width and height must be positive"),
    ({"bbox_bicycle": [1, 2, 3]}, r"annotations\[0\] \(id 1\)\.bbox_bicycle: expected shape \(4,\)"),
    ({"image_id": 99}, r"annotations\[0\] \(id 1\)\.image_id: no image with id 99"),
    ({"image_id": "7"}, r"annotations\[0\] \(id 1\)\.image_id: expected an integer id"),
    ({"pose8d": {"theta_p": 1}}, r"annotations\[0\] \(id 1\)\.pose8d: missing pose parameter"),
    ({"keypoints_3d": [[0, 0, 0]] * 10}, r"annotations\[0\] \(id 1\)\.keypoints_3d: expected shape"),
    ({"box3d_canonical": {"min": [0, 0, 0], "max": [1, 0, 1]}}, r"box3d_canonical: min .* below max"),
    ({"split": "test"}, r"annotations\[0\] \(id 1\)\.split"),
    ({"keypoints": [0, 0, 5] * 11}, r"annotations\[0\] \(id 1\)\.keypoints: visibility"),
    ({"heading_deg": 200}, r"annotations\[0\] \(id 1\)\.heading_deg: expected degrees in \[-180, 180\]"),
    ({"heading_deg": "left"}, r"annotations\[0\] \(id 1\)\.heading_deg: expected numbers"),
])
def test_validation_names_file_and_field(tmp_path, over, field):
    root = _real(tmp_path, **over)
    with pytest.raises(Bike8dError, match=field) as e:
        load_dataset(root)
    assert "annotations.json" in str(e.value)


def test_missing_or_broken_file(tmp_path):
    with pytest.raises(Bike8dError, match="no annotations.json"):
        load_dataset(str(tmp_path))
    (tmp_path / "annotations.json").write_text("{not json")
    with pytest.raises(Bike8dError, match="not valid JSON"):
        load_dataset(str(tmp_path))


def test_write_json_atomic_leaves_no_temporaries(tmp_path):
    p = tmp_path / "sub" / "x.json"
    write_json_atomic(p, {"a": 1})
    write_json_atomic(p, {"a": 2})
    assert json.loads(p.read_text()) == {"a": 2} and os.listdir(p.parent) == ["x.json"]
    with pytest.raises(TypeError):
        write_json_atomic(p, {"a": object()})
    assert json.loads(p.read_text()) == {"a": 2} and os.listdir(p.parent) == ["x.json"]


def test_bbox_bicycle_and_camera_rotation_are_read(tmp_path):
    doc = _doc(bbox_bicycle=[3, 4, 20, 25])
    R = euler_xyz_to_matrix(np.array([5.0, -20.0, 2.0]))
    doc["images"][0]["camera"] = {"K": Camera.default(256, 128).K.tolist(), "C": [0.0, -1.0, -10.0],
                                  "R": R.tolist()}
    coco = parse_coco(doc, "x.json")
    im, s = coco.images[7], coco.samples[0]
    assert im.file_name == "a.jpg" and s.file_name == "a.jpg" and not im.default_camera
    np.testing.assert_allclose(im.R, R)
    np.testing.assert_allclose(s.R, R)
    np.testing.assert_allclose(s.bbox_bicycle, [3, 4, 20, 25])
    np.testing.assert_allclose(s.C, [0.0, -1.0, -10.0])
    ds = load_dataset(_real(tmp_path, bbox_bicycle=[3, 4, 20, 25]))  # no camera: default, R = I
    s = ds.samples[0]
    assert s.default_camera and s.file_name == os.path.join(str(tmp_path), "a.jpg")
    np.testing.assert_array_equal(s.R, np.eye(3))
    np.testing.assert_allclose(s.bbox_bicycle, [3, 4, 20, 25])
    assert parse_coco(_doc(), "x.json").samples[0].bbox_bicycle is None
    assert parse_coco(_doc(), "x.json").samples[0].heading_deg is None
    assert parse_coco(_doc(heading_deg=-135), "x.json").samples[0].heading_deg == -135.0
    doc["images"][0]["camera"]["R"] = (2 * R).tolist()
    with pytest.raises(Bike8dError, match=r"x\.json: images\[0\] \(id 7\)\.camera\.R: not a rotation"):
        parse_coco(doc, "x.json")
    doc["images"][0]["camera"]["R"] = [[1, 0, 0], [0, 1, 0]]
    with pytest.raises(Bike8dError, match=r"images\[0\] \(id 7\)\.camera\.R: expected shape \(3, 3\)"):
        parse_coco(doc, "x.json")


def test_camera_focal_length_and_a_bicycle_behind_the_camera_refused():
    doc = _doc()
    doc["images"][0]["camera"] = {"K": [[0, 0, 128], [0, 500, 64], [0, 0, 1]], "C": [0, -1, -10]}
    with pytest.raises(Bike8dError, match=r"images\[0\] \(id 7\)\.camera\.K: focal lengths must be positive"):
        parse_coco(doc, "x.json")
    doc["images"][0]["camera"] = {"K": [[500, 0, 128], [0, 500, 64], [0, 0, 1]], "C": [0, -1, 10]}
    doc["annotations"][0]["keypoints_3d"] = [[0.1 * k, 0, 0] for k in range(11)]  # all at z = 0 < C_z
    with pytest.raises(Bike8dError, match=r"annotations\[0\] \(id 1\)\.keypoints_3d: the bicycle is behind"):
        parse_coco(doc, "x.json")
    doc["images"][0]["camera"]["R"] = [[-1, 0, 0], [0, 1, 0], [0, 0, -1]]  # turned round: now in front
    assert parse_coco(doc, "x.json").samples[0].keypoints_3d is not None


@pytest.mark.parametrize("parse", [parse_coco, parse_ground_truth])
def test_duplicate_image_id_refused(parse):
    doc = _doc()
    doc["images"].append({"id": 7, "file_name": "b.jpg", "width": 10, "height": 10})
    with pytest.raises(Bike8dError, match=r"gt\.json: images\[1\] \(id 7\): duplicate image id 7"):
        parse(doc, "gt.json")


@pytest.mark.parametrize("field, value, message", [
    ("width", 0, r"images\[0\] \(id 7\): 'width' and 'height' must be positive"),
    ("id", "seven", r"images\[0\]\.id: expected an integer id"),
    ("camera", {"K": [[1, 0, 0]], "C": [0, 0, 0]}, r"images\[0\] \(id 7\)\.camera\.K: expected shape"),
])
def test_bad_image_refused(field, value, message):
    doc = _doc()
    doc["images"][0][field] = value
    with pytest.raises(Bike8dError, match=message):
        parse_coco(doc, "gt.json")


def test_bad_category_keypoints_refused():
    doc = _doc()
    doc["categories"] = [dict(CATEGORY, keypoints=["a"] * 11)]
    with pytest.raises(Bike8dError, match=r"gt\.json: categories\[0\]\.keypoints"):
        parse_coco(doc, "gt.json")


def test_ground_truth_parser_refuses_a_bad_visibility_flag():
    gt = _doc(keypoints=[10, 10, 2] * 10 + [10, 10, 3])
    with pytest.raises(Bike8dError, match=r"gt\.json: annotations\[0\] \(id 1\)\.keypoints: visibility"):
        parse_ground_truth(gt, "gt.json")
    (g,) = parse_ground_truth(_doc(), "gt.json")  # same checks, GtSample as before
    assert g.ann_id == 1 and g.image_id == 7 and g.default_camera and g.pose is None and not g.has_3d


def test_read_coco_boxes():
    doc = _doc(bbox_bicycle=[3, 4, 20, 25])
    doc["images"].append({"id": 8, "file_name": "sub/b.jpg", "width": 64, "height": 48})
    doc["annotations"].append(dict(doc["annotations"][0], id=2, image_id=8, bbox=[0, 0, 5, 6],
                                   bbox_bicycle=None))
    images, boxes = read_coco_boxes(doc, "det.json")
    assert {k: v[:3] for k, v in images.items()} == {7: ("a.jpg", 256, 128), 8: ("sub/b.jpg", 64, 48)}
    assert images[8][3] is None  # no camera in the file
    assert boxes == [(7, [1.0, 2.0, 30.0, 40.0], [3.0, 4.0, 20.0, 25.0]), (8, [0.0, 0.0, 5.0, 6.0], None)]
    doc["annotations"][1]["image_id"] = 9
    with pytest.raises(Bike8dError, match=r"det\.json: annotations\[1\] \(id 2\)\.image_id: no image"):
        read_coco_boxes(doc, "det.json")
