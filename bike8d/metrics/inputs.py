"""Reading and checking the evaluation inputs: a SPEC §5 ground truth and a SPEC §6 predictions list.

Everything wrong is a Bike8dError naming the file, the entry and the field; nothing is silently skipped.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bike8d.errors import Bike8dError
from bike8d.geometry import Camera
from bike8d.kinematics.keypoints import NUM_KEYPOINTS
from bike8d.kinematics.pose import pose_from_dict

FIELDS_3D = ("pose8d", "keypoints_3d", "box3d_canonical")  # needed for the 3D metrics


@dataclass
class GtSample:
    """One ground-truth annotation joined with its image (world frame, metres, degrees, pixels)."""

    ann_id: int
    image_id: int
    bbox: np.ndarray  # (4,) COCO [x, y, w, h]
    keypoints: np.ndarray  # (11, 3) [u, v, vis]
    K: np.ndarray  # (3, 3)
    C: np.ndarray  # (3,)
    default_camera: bool  # True when the image had no "camera" and the SPEC default was used
    split: str | None
    pose: np.ndarray | None = None  # (8,)
    keypoints_3d: np.ndarray | None = None  # (11, 3) world
    keypoints_3d_canonical: np.ndarray | None = None  # (11, 3) body frame
    box3d_canonical: dict | None = None  # {"min": [3], "max": [3]}

    @property
    def has_3d(self) -> bool:
        return self.pose is not None and self.keypoints_3d is not None and self.box3d_canonical is not None


@dataclass
class Prediction:
    """One SPEC §6 entry, checked."""

    index: int  # position in the predictions list
    image_id: int
    bbox: np.ndarray  # (4,)
    pose: np.ndarray | None  # (8,)
    keypoints_3d: np.ndarray | None  # (11, 3) world
    keypoints_2d: np.ndarray | None  # (11, 2) image pixels
    heading: np.ndarray | None  # (3,)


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


def _int_id(value, where: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer | float) or int(value) != value:
        raise Bike8dError(f"{where}: expected an integer id, got {value!r}")
    return int(value)


def _box3d(value, where: str) -> dict:
    if not isinstance(value, dict) or "min" not in value or "max" not in value:
        raise Bike8dError(f"{where}: expected {{'min': [3], 'max': [3]}}, got {str(value)[:80]}")
    lo = as_array(value["min"], (3,), f"{where}.min")
    hi = as_array(value["max"], (3,), f"{where}.max")
    if not np.all(hi > lo):
        raise Bike8dError(f"{where}: min {lo.tolist()} must be below max {hi.tolist()} on every axis")
    return {"min": lo.tolist(), "max": hi.tolist()}


def parse_ground_truth(gt: dict, source: str = "ground truth") -> list[GtSample]:
    """A COCO dict (SPEC §5) -> samples, one per annotation, with each image's camera (or the default)."""
    if not isinstance(gt, dict) or not isinstance(gt.get("images"), list) \
            or not isinstance(gt.get("annotations"), list):
        raise Bike8dError(f"{source}: expected a COCO object with 'images' and 'annotations' lists")
    images = {}
    for i, im in enumerate(gt["images"]):
        where = f"{source}: images[{i}]"
        if not isinstance(im, dict) or "id" not in im:
            raise Bike8dError(f"{where}: missing field 'id'")
        iid = _int_id(im["id"], f"{where}.id")
        if iid in images:
            raise Bike8dError(f"{where}: duplicate image id {iid}")
        w, h = (im.get(k) for k in ("width", "height"))
        if not all(isinstance(x, int | float) and x > 0 for x in (w, h)):
            raise Bike8dError(f"{where} (id {iid}): 'width' and 'height' must be positive, got {w}, {h}")
        cam = im.get("camera")
        if cam is None:
            d = Camera.default(int(w), int(h))
            images[iid] = (d.K, d.C, True)
        else:
            if not isinstance(cam, dict):
                raise Bike8dError(f"{where} (id {iid}).camera: expected {{'K': 3x3, 'C': [3]}}")
            images[iid] = (as_array(cam.get("K"), (3, 3), f"{where} (id {iid}).camera.K"),
                           as_array(cam.get("C"), (3,), f"{where} (id {iid}).camera.C"), False)
    samples = []
    for j, a in enumerate(gt["annotations"]):
        where = f"{source}: annotations[{j}]"
        if not isinstance(a, dict):
            raise Bike8dError(f"{where}: expected an object")
        for f in ("id", "image_id", "bbox", "keypoints"):
            if f not in a:
                raise Bike8dError(f"{where}: missing field {f!r}")
        where = f"{where} (id {a['id']})"
        iid = _int_id(a["image_id"], f"{where}.image_id")
        if iid not in images:
            raise Bike8dError(f"{where}.image_id: no image with id {iid}")
        bbox = as_array(a["bbox"], (4,), f"{where}.bbox")
        if bbox[2] <= 0 or bbox[3] <= 0:
            raise Bike8dError(f"{where}.bbox: width and height must be positive, got {bbox.tolist()}")
        kp = as_array(a["keypoints"], (NUM_KEYPOINTS * 3,), f"{where}.keypoints").reshape(NUM_KEYPOINTS, 3)
        K, C, default = images[iid]
        s = GtSample(ann_id=_int_id(a["id"], f"{where}.id"), image_id=iid, bbox=bbox, keypoints=kp, K=K, C=C,
                     default_camera=default, split=a.get("split"))
        if a.get("pose8d") is not None:
            if not isinstance(a["pose8d"], dict):
                raise Bike8dError(f"{where}.pose8d: expected an object with the 8 named parameters")
            s.pose = pose_from_dict(a["pose8d"], where=f"{where}.pose8d")
        if a.get("keypoints_3d") is not None:
            s.keypoints_3d = as_array(a["keypoints_3d"], (NUM_KEYPOINTS, 3), f"{where}.keypoints_3d")
        if a.get("keypoints_3d_canonical") is not None:
            s.keypoints_3d_canonical = as_array(a["keypoints_3d_canonical"], (NUM_KEYPOINTS, 3),
                                                f"{where}.keypoints_3d_canonical")
        if a.get("box3d_canonical") is not None:
            s.box3d_canonical = _box3d(a["box3d_canonical"], f"{where}.box3d_canonical")
        samples.append(s)
    return samples


def parse_predictions(preds, image_ids: set[int], need_pose: bool,
                      source: str = "predictions") -> list[Prediction]:
    """A SPEC §6 list -> checked predictions. Unknown image ids, NaN and wrong shapes raise Bike8dError.

    Args:
        image_ids: the ground truth's image ids.
        need_pose: require `pose8d` (the 3D metrics are computed).
    """
    if not isinstance(preds, list):
        raise Bike8dError(f"{source}: expected a list of prediction objects (SPEC §6), "
                          f"got {type(preds).__name__}")
    out = []
    for i, p in enumerate(preds):
        where = f"{source}: entry {i}"
        if not isinstance(p, dict):
            raise Bike8dError(f"{where}: expected an object")
        if "image_id" not in p:
            raise Bike8dError(f"{where}: missing field 'image_id'")
        iid = _int_id(p["image_id"], f"{where}.image_id")
        where = f"{where} (image_id {iid})"
        if iid not in image_ids:
            raise Bike8dError(f"{where}.image_id: no image with id {iid} in the ground truth")
        for f in ("bbox", "keypoints_3d") + (("pose8d",) if need_pose else ()):
            if p.get(f) is None:
                raise Bike8dError(f"{where}: missing field {f!r}")
        pose = None
        if p.get("pose8d") is not None:
            if not isinstance(p["pose8d"], dict):
                raise Bike8dError(f"{where}.pose8d: expected an object with the 8 named parameters")
            pose = pose_from_dict(p["pose8d"], where=f"{where}.pose8d")
        out.append(Prediction(
            index=i, image_id=iid, bbox=as_array(p["bbox"], (4,), f"{where}.bbox"), pose=pose,
            keypoints_3d=as_array(p["keypoints_3d"], (NUM_KEYPOINTS, 3), f"{where}.keypoints_3d"),
            keypoints_2d=None if p.get("keypoints_2d") is None
            else as_array(p["keypoints_2d"], (NUM_KEYPOINTS, 2), f"{where}.keypoints_2d"),
            heading=None if p.get("heading") is None else as_array(p["heading"], (3,), f"{where}.heading"),
        ))
    return out
