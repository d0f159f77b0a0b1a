"""Reading and checking the evaluation inputs: a SPEC §5 ground truth and a SPEC §6 predictions list.

Everything wrong is a Bike8dError naming the file, the entry and the field; nothing is silently skipped.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from bike8d.data.coco import as_array, parse_coco
from bike8d.data.coco import int_id as _int_id
from bike8d.errors import Bike8dError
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
    R: np.ndarray = field(default_factory=lambda: np.eye(3))  # (3, 3) world -> camera (SPEC §1)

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


def parse_ground_truth(gt: dict, source: str = "ground truth") -> list[GtSample]:
    """A COCO dict (SPEC §5) -> samples, one per annotation, with each image's camera (or the default).

    The checks are `bike8d.data.coco.parse_coco`'s (the one reader of SPEC §5); errors name `source`."""
    return [GtSample(ann_id=s.annotation_id, image_id=s.image_id, bbox=s.bbox, keypoints=s.keypoints, K=s.K,
                     C=s.C, default_camera=s.default_camera, split=s.split, pose=s.pose8d,
                     keypoints_3d=s.keypoints_3d, keypoints_3d_canonical=s.keypoints_3d_canonical,
                     box3d_canonical=s.box3d_canonical, R=s.R)
            for s in parse_coco(gt, source).samples]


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
