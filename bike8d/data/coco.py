"""Datasets on disk (SPEC §5): COCO keypoint files, synthetic 3D fields optional.

    DIR/annotations.json   {"images": [...], "annotations": [...], "categories": [bicycle]}
    DIR/<file_name>        the images it names (synthetic: RGBA PNG)

`parse_coco` is the one reader of that format: it checks every field and raises Bike8dError naming
the source, the entry and the field (`annotations.json: annotations[3] (id 4).keypoints: expected
shape (33,), got (30,)`). `load_dataset` (training), `metrics.inputs.parse_ground_truth` (evaluation)
and `read_coco_boxes` (detections given as a dataset) are built on it.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field

import numpy as np

from bike8d import atomic
from bike8d.errors import Bike8dError
from bike8d.geometry.camera import DEFAULT_C, Camera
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
VISIBILITY = (0, 1, 2)  # SPEC §5: outside / not labelled, occluded, visible
SYNTHETIC_FIELDS = ("pose8d", "keypoints_3d", "keypoints_3d_canonical", "box3d_canonical")  # synthetic data
ROTATION_TOL = 1e-3  # camera.R: |R R^T - I| and |det R - 1| below this


def _identity() -> np.ndarray:
    return np.eye(3)


@dataclass
class Image:
    """One `images[i]` entry, checked; the camera is the SPEC default scaled to the size when absent."""

    id: int
    file_name: str  # as written in the file
    width: int
    height: int
    K: np.ndarray  # (3, 3)
    C: np.ndarray  # (3,) camera centre, world
    R: np.ndarray = field(default_factory=_identity)  # (3, 3) world -> camera (SPEC §1)
    default_camera: bool = False  # True when the image had no "camera"


@dataclass
class Sample:
    """One annotation joined with its image."""

    image_id: int
    file_name: str  # absolute path from load_dataset; as written in the file from parse_coco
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
    R: np.ndarray = field(default_factory=_identity)  # (3, 3) world -> camera (SPEC §1)
    default_camera: bool = False  # True when the image had no "camera" and the SPEC default was used
    bbox_bicycle: np.ndarray | None = None  # (4,) the bicycle's own box (SPEC §5), when given
    heading_deg: float | None = None  # a real label's heading (camera frame, degrees), when given

    @property
    def complete_3d(self) -> bool:
        """Every synthetic 3D field (SYNTHETIC_FIELDS) is present."""
        return all(getattr(self, f) is not None for f in SYNTHETIC_FIELDS)


@dataclass
class Coco:
    """A checked SPEC §5 document: images by id and one Sample per annotation, in file order."""

    images: dict[int, Image]
    samples: list[Sample]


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


def as_array(value, shape: tuple[int, ...], where: str) -> np.ndarray:
    """A finite float array of exactly `shape`, else Bike8dError naming `where`."""
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise Bike8dError(f"{where}: expected numbers of shape {shape}, got {str(value)[:80]}") from None
    if a.shape != shape:
        raise Bike8dError(f"{where}: expected shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise Bike8dError(f"{where}: contains NaN or inf: {np.round(a, 4).tolist()}")
    return a


def int_id(value, where: str) -> int:
    """An integer (an integral float is accepted), else Bike8dError naming `where`."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer | float) \
            or (isinstance(value, float) and not math.isfinite(value)) or int(value) != value:
        raise Bike8dError(f"{where}: expected an integer id, got {value!r}")
    return int(value)


def _box(value, where: str) -> np.ndarray:
    b = as_array(value, (4,), where)
    if b[2] <= 0 or b[3] <= 0:
        raise Bike8dError(f"{where}: width and height must be positive, got {b.tolist()}")
    return b


def _box3d(value, where: str) -> dict:
    if not isinstance(value, dict) or "min" not in value or "max" not in value:
        raise Bike8dError(f"{where}: expected {{'min': [3], 'max': [3]}}, got {str(value)[:80]}")
    lo = as_array(value["min"], (3,), f"{where}.min")
    hi = as_array(value["max"], (3,), f"{where}.max")
    if not np.all(hi > lo):
        raise Bike8dError(f"{where}: min {lo.tolist()} must be below max {hi.tolist()} on every axis")
    return {"min": lo.tolist(), "max": hi.tolist()}


def _rotation(value, where: str) -> np.ndarray:
    R = as_array(value, (3, 3), where)
    if np.abs(R @ R.T - np.eye(3)).max() > ROTATION_TOL or abs(np.linalg.det(R) - 1.0) > ROTATION_TOL:
        raise Bike8dError(f"{where}: not a rotation matrix (orthonormal, det +1): {np.round(R, 4).tolist()}")
    return R


def _image(im, where: str) -> Image:
    if not isinstance(im, dict):
        raise Bike8dError(f"{where}: expected an object, got {type(im).__name__}")
    if "id" not in im:
        raise Bike8dError(f"{where}: missing field 'id'")
    iid = int_id(im["id"], f"{where}.id")
    where = f"{where} (id {iid})"
    w, h = im.get("width"), im.get("height")
    if not all(isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x) and x > 0
               and int(x) == x for x in (w, h)):
        raise Bike8dError(f"{where}: 'width' and 'height' must be positive integers, got {w}, {h}")
    w, h = int(w), int(h)
    name = im.get("file_name")
    if not isinstance(name, str) or not name:
        raise Bike8dError(f"{where}.file_name: expected a file name, got {name!r}")
    cam = im.get("camera")
    if cam is None:
        d = Camera.default(w, h)
        return Image(id=iid, file_name=name, width=w, height=h, K=d.K, C=d.C, default_camera=True)
    if not isinstance(cam, dict):
        raise Bike8dError(f"{where}.camera: expected {{'K': 3x3, 'C': [3], 'R': 3x3 (optional)}}, "
                          f"got {str(cam)[:80]}")
    if "K" not in cam:
        raise Bike8dError(f"{where}.camera: missing field 'K'")
    K = as_array(cam["K"], (3, 3), f"{where}.camera.K")
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        raise Bike8dError(f"{where}.camera.K: focal lengths must be positive, got fx {K[0, 0]}, fy {K[1, 1]}")
    # SPEC §1: C absent is the default centre, R absent the identity
    C = DEFAULT_C.copy() if cam.get("C") is None else as_array(cam["C"], (3,), f"{where}.camera.C")
    R = np.eye(3) if cam.get("R") is None else _rotation(cam["R"], f"{where}.camera.R")
    return Image(id=iid, file_name=name, width=w, height=h, K=K, C=C, R=R)


def _sample(a, images: dict[int, Image], where: str) -> Sample:
    if not isinstance(a, dict):
        raise Bike8dError(f"{where}: expected an object, got {type(a).__name__}")
    for f in ("id", "image_id", "bbox", "keypoints"):
        if f not in a:
            raise Bike8dError(f"{where}: missing field {f!r}")
    ann_id = int_id(a["id"], f"{where}.id")
    where = f"{where} (id {ann_id})"
    iid = int_id(a["image_id"], f"{where}.image_id")
    if iid not in images:
        raise Bike8dError(f"{where}.image_id: no image with id {iid}")
    im = images[iid]
    kp = as_array(a["keypoints"], (NUM_KEYPOINTS * 3,), f"{where}.keypoints").reshape(NUM_KEYPOINTS, 3)
    if not np.isin(kp[:, 2], VISIBILITY).all():
        raise Bike8dError(f"{where}.keypoints: visibility flags must be 0, 1 or 2, got "
                          f"{sorted(set(kp[:, 2].tolist()) - set(VISIBILITY))}")
    split = a.get("split")
    if split is not None and split not in SPLITS:
        raise Bike8dError(f"{where}.split: {split!r} is not one of {list(SPLITS)}")
    s = Sample(image_id=iid, file_name=im.file_name, width=im.width, height=im.height, K=im.K, C=im.C,
               R=im.R, default_camera=im.default_camera, bbox=_box(a["bbox"], f"{where}.bbox"),
               keypoints=kp, annotation_id=ann_id, split=split,
               bike_id=a.get("bike_id"), rider_id=a.get("rider_id"))
    if a.get("bbox_bicycle") is not None:
        s.bbox_bicycle = _box(a["bbox_bicycle"], f"{where}.bbox_bicycle")
    if a.get("heading_deg") is not None:  # beyond SPEC §5: the real dev set's labelled heading
        h = as_array(a["heading_deg"], (), f"{where}.heading_deg")
        if not -180.0 <= h <= 180.0:
            raise Bike8dError(f"{where}.heading_deg: expected degrees in [-180, 180], got {float(h)}")
        s.heading_deg = float(h)
    if a.get("pose8d") is not None:
        if not isinstance(a["pose8d"], dict):
            raise Bike8dError(f"{where}.pose8d: expected an object with the 8 named parameters")
        s.pose8d = pose_from_dict(a["pose8d"], where=f"{where}.pose8d")
    for f in ("keypoints_3d", "keypoints_3d_canonical"):
        if a.get(f) is not None:
            setattr(s, f, as_array(a[f], (NUM_KEYPOINTS, 3), f"{where}.{f}"))
    if s.keypoints_3d is not None:
        z = (s.keypoints_3d - s.C) @ s.R[2]  # camera depth of each keypoint
        if (z <= 0).all():
            raise Bike8dError(f"{where}.keypoints_3d: the bicycle is behind the camera of image {iid} "
                              f"(camera depth {z.max():.3f} m at most; C {s.C.tolist()}, R's optical axis "
                              f"{np.round(s.R[2], 4).tolist()})")
    if a.get("box3d_canonical") is not None:
        s.box3d_canonical = _box3d(a["box3d_canonical"], f"{where}.box3d_canonical")
    return s


def parse_coco(doc: dict, source: str) -> Coco:
    """Check a parsed SPEC §5 annotations.json and join each annotation with its image.

    Args:
        doc: the JSON object. source: named first in every error (the file, usually).
    Returns:
        Coco: images by id (file names as written), one Sample per annotation in file order.
    Raises:
        Bike8dError naming `source`, the entry (index and id) and the field.
    """
    if not isinstance(doc, dict):
        raise Bike8dError(f"{source}: expected a COCO object with 'images', 'annotations' and "
                          f"'categories' lists, got {type(doc).__name__}")
    for key in ("images", "annotations", "categories"):
        if not isinstance(doc.get(key), list):
            raise Bike8dError(f"{source}: field {key!r} missing or not a list")
    cats = doc["categories"]
    if cats:
        if not isinstance(cats[0], dict):
            raise Bike8dError(f"{source}: categories[0]: expected an object, got {type(cats[0]).__name__}")
        if cats[0].get("keypoints") not in (None, list(NAMES)):
            raise Bike8dError(f"{source}: categories[0].keypoints is not the 11 bike8d keypoint names "
                              f"{list(NAMES)}")
    images: dict[int, Image] = {}
    for i, entry in enumerate(doc["images"]):
        im = _image(entry, f"{source}: images[{i}]")
        if im.id in images:
            raise Bike8dError(f"{source}: images[{i}] (id {im.id}): duplicate image id {im.id}")
        images[im.id] = im
    samples = [_sample(a, images, f"{source}: annotations[{j}]") for j, a in enumerate(doc["annotations"])]
    return Coco(images=images, samples=samples)


def read_coco_boxes(doc: dict, source: str) -> tuple[dict[int, tuple[str, int, int]],
                                                     list[tuple[int, list[float], list[float] | None]]]:
    """The boxes of a SPEC §5 document (checked by parse_coco).

    Returns:
        images: {image id: (file_name as written, width, height, Camera or None when the image has none)};
        boxes: one (image id, bbox [x, y, w, h], bbox_bicycle [x, y, w, h] or None) per annotation.
    """
    coco = parse_coco(doc, source)
    images = {iid: (im.file_name, im.width, im.height, None if im.default_camera else
                    Camera(K=im.K, C=im.C, width=im.width, height=im.height, R=im.R))
              for iid, im in coco.images.items()}
    boxes = [(s.image_id, s.bbox.tolist(), None if s.bbox_bicycle is None else s.bbox_bicycle.tolist())
             for s in coco.samples]
    return images, boxes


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
            doc = json.load(f)
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise Bike8dError(f"{path}: not valid JSON ({e})") from None
    coco = parse_coco(doc, path)
    for j, s in enumerate(coco.samples):
        s.file_name = os.path.join(root, s.file_name)
        if require_3d and not s.complete_3d:
            missing = [f for f in SYNTHETIC_FIELDS if getattr(s, f) is None]
            raise Bike8dError(f"{path}: annotations[{j}] (id {s.annotation_id}): synthetic 3D field(s) "
                              f"{missing} missing (a real dataset?)")
    samples = coco.samples
    return Dataset(root=root, samples=samples, has_3d=bool(samples) and all(s.complete_3d for s in samples))
