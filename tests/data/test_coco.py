"""COCO reading/writing: validation errors name the file and the field; atomic writes."""

import json
import os

import numpy as np
import pytest

from bike8d.data.coco import CATEGORY, load_dataset, write_json_atomic
from bike8d.errors import Bike8dError
from bike8d.geometry.camera import Camera


def _real(tmp_path, **ann_over):
    ann = {"id": 1, "image_id": 7, "category_id": 1, "bbox": [1, 2, 30, 40], "keypoints": [0] * 33,
           "num_keypoints": 0, "iscrowd": 0, "area": 1200}
    ann.update(ann_over)
    write_json_atomic(tmp_path / "annotations.json", {
        "images": [{"id": 7, "file_name": "a.jpg", "width": 256, "height": 128}],
        "annotations": [ann], "categories": [CATEGORY]})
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
    ({"keypoints": [0] * 30}, r"annotations\[0\]\.keypoints: expected 33"),
    ({"bbox": [1, 2]}, r"annotations\[0\]\.bbox"),
    ({"image_id": 99}, r"annotations\[0\]\.image_id"),
    ({"pose8d": {"theta_p": 1}}, r"annotations\[0\]\.pose8d: missing pose parameter"),
    ({"split": "test"}, r"annotations\[0\]\.split"),
    ({"keypoints": [0, 0, 5] * 11}, r"visibility"),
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
