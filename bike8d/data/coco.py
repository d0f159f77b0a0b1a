"""Datasets on disk (SPEC §5): COCO keypoint files, synthetic 3D fields optional.

    DIR/annotations.json   {"images": [...], "annotations": [...], "categories": [bicycle]}
    DIR/<file_name>        the images it names (synthetic: RGBA PNG)

`load_dataset` validates every field it uses and raises Bike8dError naming the file and the field
(`annotations.json: annotations[3].keypoints: expected 33 numbers, got 30`).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass

import numpy as np

from bike8d import atomic
from bike8d.errors import Bike8dError
from bike8d.geometry.camera import Camera
from bike8d.kinematics.keypoints import NAMES, NUM_KEYPOINTS, SKELETON
from bike8d.kinematics.pose import pose_from_dict

ANNOTATIONS = "annotations.json"
CATEGORY = {
    "id": 1,
    "name": "bicycle",
    "supercategory": "vehicle",
    "keypoints": list(NAMES),
    "skeleton": [[a + 1, b + 1] for a, b in SKELETON],  # COCO: 1-based
}
SPLITS = ("train", "val")


@dataclass
class Sample:
    """One annotation joined with its image."""

    image_id: int
    file_name: str  # absolute path
    width: int
    height: int
    K: np.ndarray  # (3, 3); the SPEC default scaled to the size when the file has none
    C: np.ndarray  # (3,) camera centre, world
    bbox: np.ndarray  # (4,) [x, y, w, h]
    keypoints: np.ndarray  # (11, 3) [u, v, vis]
    pose8d: np.ndarray | None = None  # (8,) PARAMS order, degrees and metres
    keypoints_3d: np.ndarray | None = None  # (11, 3) world
    keypoints_3d_canonical: np.ndarray | None = None  # (11, 3) body frame
    box3d_canonical: dict | None = None  # {"min": [3], "max": [3]}
    bike_id: str | None = None
    rider_id: str | None = None
    split: str | None = None
    annotation_id: int | None = None


@dataclass
class Dataset:
    root: str
    samples: list[Sample]
    has_3d: bool  # every sample has pose8d, keypoints_3d, keypoints_3d_canonical, box3d_canonical

    def split(self, name: str) -> list[Sample]:
        """The samples whose `split` field is `name` ("train" or "val")."""
        return [s for s in self.samples if s.split == name]

    def __len__(self) -> int:
        return len(self.samples)


def write_json_atomic(path, obj) -> None:
    """Write compact JSON to `path` atomically (bike8d.atomic)."""
    atomic.write_json_atomic(path, obj, separators=(",", ":"))


def _array(value, shape: tuple[int, ...], where: str) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise Bike8dError(f"{where}: expected numbers of shape {shape}, got {str(value)[:60]}") from None
    if a.size != int(np.prod(shape)):
        raise Bike8dError(f"{where}: expected {int(np.prod(shape))} numbers {shape}, got {a.size}")
    a = a.reshape(shape)
    if not np.all(np.isfinite(a)):
        raise Bike8dError(f"{where}: contains non-finite values")
    return a


def _field(d: dict, key: str, where: str):
    if not isinstance(d, dict):
        raise Bike8dError(f"{where}: expected an object, got {type(d).__name__}")
    if key not in d:
        raise Bike8dError(f"{where}.{key}: missing")
    return d[key]


def load_dataset(root: str, *, require_3d: bool = False) -> Dataset:
    """Read and validate DIR/annotations.json (SPEC §5).

    Args:
        root: dataset folder.
        require_3d: raise unless every annotation has the synthetic 3D fields.
    Returns:
        Dataset with one Sample per annotation (file names made absolute).
    """
    root = os.path.abspath(os.fspath(root))
    path = os.path.join(root, ANNOTATIONS)
    if not os.path.isfile(path):
        raise Bike8dError(f"{root}: no {ANNOTATIONS} (not a bike8d/COCO dataset folder)")
    try:
        with open(path) as f:
            data = json.load(f)
    except json.JSONDecodeError as e:
        raise Bike8dError(f"{path}: not valid JSON ({e})") from None
    for key in ("images", "annotations", "categories"):
        if not isinstance(data.get(key) if isinstance(data, dict) else None, list):
            raise Bike8dError(f"{path}: field {key!r} missing or not a list")
    cats = data["categories"]
    if cats and cats[0].get("keypoints") not in (None, list(NAMES)):
        raise Bike8dError(f"{path}: categories[0].keypoints is not the 11 bike8d keypoint names "
                          f"{list(NAMES)}")

    images = {}
    for i, im in enumerate(data["images"]):
        where = f"{path}: images[{i}]"
        iid = _field(im, "id", where)
        w, h = int(_field(im, "width", where)), int(_field(im, "height", where))
        if w <= 0 or h <= 0:
            raise Bike8dError(f"{where}: width/height must be positive, got {w}x{h}")
        cam = im.get("camera")
        if cam is not None:
            K = _array(_field(cam, "K", f"{where}.camera"), (3, 3), f"{where}.camera.K")
            C = _array(_field(cam, "C", f"{where}.camera"), (3,), f"{where}.camera.C")
        else:
            default = Camera.default(w, h)
            K, C = default.K, default.C
        images[iid] = (os.path.join(root, str(_field(im, "file_name", where))), w, h, K, C)

    samples, has_3d = [], True
    for j, a in enumerate(data["annotations"]):
        where = f"{path}: annotations[{j}]"
        iid = _field(a, "image_id", where)
        if iid not in images:
            raise Bike8dError(f"{where}.image_id: {iid!r} names no image")
        fname, w, h, K, C = images[iid]
        kp = _array(_field(a, "keypoints", where), (NUM_KEYPOINTS * 3,), f"{where}.keypoints").reshape(-1, 3)
        if not np.isin(kp[:, 2], (0, 1, 2)).all():
            raise Bike8dError(f"{where}.keypoints: visibility flags must be 0, 1 or 2")
        s = Sample(image_id=iid, file_name=fname, width=w, height=h, K=K, C=C,
                   bbox=_array(_field(a, "bbox", where), (4,), f"{where}.bbox"), keypoints=kp,
                   annotation_id=a.get("id"))
        if "pose8d" in a:
            s.pose8d = pose_from_dict(a["pose8d"], where=f"{where}.pose8d")
        if "keypoints_3d" in a:
            s.keypoints_3d = _array(a["keypoints_3d"], (NUM_KEYPOINTS, 3), f"{where}.keypoints_3d")
        if "keypoints_3d_canonical" in a:
            s.keypoints_3d_canonical = _array(a["keypoints_3d_canonical"], (NUM_KEYPOINTS, 3),
                                              f"{where}.keypoints_3d_canonical")
        if "box3d_canonical" in a:
            b = a["box3d_canonical"]
            s.box3d_canonical = {k: _array(_field(b, k, f"{where}.box3d_canonical"), (3,),
                                           f"{where}.box3d_canonical.{k}").tolist() for k in ("min", "max")}
        s.bike_id, s.rider_id = a.get("bike_id"), a.get("rider_id")
        split = a.get("split")
        if split is not None and split not in SPLITS:
            raise Bike8dError(f"{where}.split: {split!r} is not one of {list(SPLITS)}")
        s.split = split
        complete = all(x is not None for x in (s.pose8d, s.keypoints_3d, s.keypoints_3d_canonical,
                                                s.box3d_canonical))
        if require_3d and not complete:
            missing = [k for k in ("pose8d", "keypoints_3d", "keypoints_3d_canonical", "box3d_canonical")
                       if k not in a]
            raise Bike8dError(f"{where}: synthetic 3D field(s) {missing} missing (a real dataset?)")
        has_3d &= complete
        samples.append(s)
    return Dataset(root=root, samples=samples, has_3d=has_3d and bool(samples))
