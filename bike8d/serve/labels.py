"""The labels of a photo folder: `DIR/annotations.json` in SPEC §5 COCO keypoint format, read and
written one image at a time.

    DIR/annotations.json        images, annotations (bbox = the cyclist box, bbox_bicycle = the bicycle's
                                own box, 11 keypoints [u, v, vis] in SPEC order), categories
    DIR/.annotations.json.lock  the lock file (flock) that serialises writers, across processes too

Every save reads the file afresh under the lock, replaces only that image's annotations, checks the
whole document with `parse_coco` (so `bike8d train --real DIR` reads it as it is) and writes it
atomically (temporary file + rename): a crash leaves the old file, two writers never lose each
other's labels. Each image's labels carry a `revision` (a hash of its annotations): a save that names
the revision it started from is refused when another tab or client has changed them since.

File names from a client are only ever looked up among the folder's images (`LabelStore.path`); they
never become paths.

Pixel coordinates are those of the image as stored, without its EXIF rotation: that is how the
training loader (`bike8d.data.loader`) reads real photos.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import math
import os
import threading
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from PIL import Image, UnidentifiedImageError

from bike8d.data.coco import ANNOTATIONS, CATEGORY, VISIBILITY, parse_coco, write_json_atomic
from bike8d.errors import Bike8dError
from bike8d.kinematics.keypoints import NAMES, NUM_KEYPOINTS
from bike8d.photos.images import IMAGE_SUFFIXES

LOCK = ".annotations.json.lock"
BASIC_IMAGE_FIELDS = {"id", "file_name", "width", "height"}


class LabelConflict(Bike8dError):
    """The image's labels changed since the revision the client started from."""


class UnknownImage(Bike8dError):
    """A file name that is not one of the folder's images."""


@dataclass
class Bicycle:
    """One labelled bicycle, in image pixels (COCO continuous coordinates)."""

    bbox: list[float]  # [x, y, w, h]: the cyclist box (bicycle and rider), the bicycle box without rider
    bbox_bicycle: list[float] | None  # [x, y, w, h]: the bicycle's own box
    keypoints: list[list[float]]  # 11 x [u, v, vis], SPEC order; vis 0 is stored as [0, 0, 0]

    def annotation(self, ann_id: int, image_id: int) -> dict:
        """The SPEC §5 annotation."""
        a = {"id": ann_id, "image_id": image_id, "category_id": CATEGORY["id"], "bbox": self.bbox,
             "area": self.bbox[2] * self.bbox[3], "iscrowd": 0,
             "num_keypoints": sum(1 for k in self.keypoints if k[2] > 0),
             "keypoints": [v for k in self.keypoints for v in k]}
        if self.bbox_bicycle is not None:
            a["bbox_bicycle"] = self.bbox_bicycle
        return a

    def as_dict(self) -> dict:
        return {"bbox": self.bbox, "bbox_bicycle": self.bbox_bicycle, "keypoints": self.keypoints}


def _check_box(value, width: int, height: int, where: str) -> list[float]:
    try:
        b = [float(v) for v in value]
    except (TypeError, ValueError):
        raise Bike8dError(f"{where}: expected [x, y, w, h] pixels, got {value!r}") from None
    if len(b) != 4 or not all(math.isfinite(v) for v in b):
        raise Bike8dError(f"{where}: expected 4 finite numbers [x, y, w, h], got {value!r}")
    x, y, w, h = b
    if w <= 0 or h <= 0:
        raise Bike8dError(f"{where}: width and height must be positive, got {b}")
    if x >= width or y >= height or x + w <= 0 or y + h <= 0:
        raise Bike8dError(f"{where}: box {b} lies outside the {width} x {height} image")
    return b


def check_bicycle(value: dict, width: int, height: int, where: str) -> Bicycle:
    """A client's bicycle {bbox_bicycle?, bbox?, keypoints: 11 x [u, v, vis]} -> Bicycle, else
    Bike8dError naming `where` and the field. Without a cyclist box, `bbox` is the bicycle box."""
    if not isinstance(value, dict):
        raise Bike8dError(f"{where}: expected an object with bbox_bicycle, bbox and keypoints")
    bike = value.get("bbox_bicycle")
    bike = None if bike is None else _check_box(bike, width, height, f"{where}.bbox_bicycle")
    box = value.get("bbox")
    box = bike if box is None else _check_box(box, width, height, f"{where}.bbox")
    if box is None:
        raise Bike8dError(f"{where}: a box is needed (bbox_bicycle, and bbox when there is a rider)")
    kps = value.get("keypoints")
    if not isinstance(kps, list) or len(kps) != NUM_KEYPOINTS:
        raise Bike8dError(f"{where}.keypoints: expected {NUM_KEYPOINTS} [u, v, vis] in SPEC order "
                          f"({', '.join(NAMES)}), got {str(kps)[:80]}")
    out = []
    for i, k in enumerate(kps):
        at = f"{where}.keypoints[{i}] ({NAMES[i]})"
        try:
            u, v, vis = (float(t) for t in k)
        except (TypeError, ValueError):
            raise Bike8dError(f"{at}: expected [u, v, vis], got {k!r}") from None
        if vis not in VISIBILITY:
            raise Bike8dError(f"{at}: visibility must be 0 (not labelled), 1 (occluded) or 2 (visible), "
                              f"got {vis:g}")
        if vis == 0:
            out.append([0.0, 0.0, 0])
            continue
        if not (math.isfinite(u) and math.isfinite(v) and 0 <= u <= width and 0 <= v <= height):
            raise Bike8dError(f"{at}: ({u:g}, {v:g}) is outside the {width} x {height} image "
                              "(a point outside is 'not labelled', vis 0)")
        out.append([u, v, int(vis)])
    return Bicycle(bbox=box, bbox_bicycle=bike, keypoints=out)


def revision(annotations: list[dict]) -> str:
    """A short hash of one image's annotations (what a client saw)."""
    keys = ("bbox", "bbox_bicycle", "keypoints")
    text = json.dumps([{k: a.get(k) for k in keys} for a in annotations], sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def image_size(path: str | os.PathLike) -> tuple[int, int]:
    """(width, height) of the image as stored (no EXIF rotation), from its header."""
    try:
        with Image.open(path) as im:
            return im.size
    except (OSError, UnidentifiedImageError, ValueError) as e:
        raise Bike8dError(f"{path}: not a readable image ({e})") from None


class LabelStore:
    """The labels of the photos in `root` (one folder level, plus any image its annotations.json names)."""

    def __init__(self, root: str | os.PathLike):
        self.root = Path(root).resolve()
        if not self.root.is_dir():
            raise Bike8dError(f"--data {root}: no such folder")
        self.file = self.root / ANNOTATIONS
        self._lock = threading.Lock()
        self._read()  # refuse to start on a file that cannot be read: it would be overwritten

    @contextmanager
    def _locked(self):
        with self._lock, open(self.root / LOCK, "a") as f:
            fcntl.flock(f, fcntl.LOCK_EX)
            try:
                yield
            finally:
                fcntl.flock(f, fcntl.LOCK_UN)

    def _read(self) -> dict:
        if not self.file.is_file():
            return {"images": [], "annotations": [], "categories": [CATEGORY]}
        try:
            doc = json.loads(self.file.read_text())
        except (UnicodeDecodeError, json.JSONDecodeError) as e:
            raise Bike8dError(f"{self.file}: not valid JSON ({e}); fix or move it first") from None
        parse_coco(doc, str(self.file))
        if not doc["categories"]:
            doc["categories"] = [CATEGORY]
        return doc

    def names(self) -> dict[str, Path]:
        """{file name as written in annotations.json: path} of the folder's images, sorted by name."""
        found = {p.name: p for p in self.root.iterdir()
                 if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES and not p.name.startswith(".")}
        for im in self._read()["images"]:
            p = (self.root / im["file_name"]).resolve()
            if p.is_file() and p.is_relative_to(self.root):
                found[im["file_name"]] = p
        return dict(sorted(found.items()))

    def path(self, name: str) -> Path:
        """The path of the folder's image called `name`; UnknownImage for any other name."""
        p = self.names().get(name)
        if p is None:
            raise UnknownImage(f"{name!r} is not an image of {self.root}")
        return p

    def listing(self) -> list[dict]:
        """[{file_name, bicycles, keypoints (labelled, all bicycles)}] of every image, sorted by name."""
        doc = self._read()
        ids = {im["file_name"]: im["id"] for im in doc["images"]}
        per_image: dict[int, list[dict]] = {}
        for a in doc["annotations"]:
            per_image.setdefault(a["image_id"], []).append(a)
        out = []
        for name in self.names():
            anns = per_image.get(ids.get(name), [])
            out.append({"file_name": name, "bicycles": len(anns),
                        "keypoints": sum(sum(1 for v in a["keypoints"][2::3] if v > 0) for a in anns)})
        return out

    def get(self, name: str) -> dict:
        """{file_name, width, height, bicycles: [{bbox, bbox_bicycle, keypoints 11 x 3}], revision}."""
        path = self.path(name)
        doc = self._read()
        anns = self._annotations(doc, name)
        width, height = image_size(path)
        bicycles = [{"bbox": a["bbox"], "bbox_bicycle": a.get("bbox_bicycle"),
                     "keypoints": [a["keypoints"][i : i + 3] for i in range(0, 3 * NUM_KEYPOINTS, 3)]}
                    for a in anns]
        return {"file_name": name, "width": width, "height": height, "bicycles": bicycles,
                "revision": revision(anns)}

    @staticmethod
    def _annotations(doc: dict, name: str) -> list[dict]:
        ids = [im["id"] for im in doc["images"] if im["file_name"] == name]
        return [a for a in doc["annotations"] if a["image_id"] in ids]

    def save(self, name: str, bicycles: list[dict], base_revision: str | None = None) -> dict:
        """Replace the labels of image `name` by `bicycles` and write annotations.json atomically.

        Args:
            bicycles: [{bbox_bicycle?, bbox?, keypoints: 11 x [u, v, vis]}] (check_bicycle).
            base_revision: the revision the client started from; LabelConflict when it is stale.
        Returns:
            get(name) after the save.
        """
        path = self.path(name)
        width, height = image_size(path)
        checked = [check_bicycle(b, width, height, f"{name}: bicycles[{i}]") for i, b in enumerate(bicycles)]
        with self._locked():
            doc = self._read()
            old = self._annotations(doc, name)
            if base_revision is not None and base_revision != revision(old):
                raise LabelConflict(f"{name}: its labels were changed elsewhere (another tab or client) "
                                    "since you loaded them; reload the image to see them")
            image = next((im for im in doc["images"] if im["file_name"] == name), None)
            if image is None:
                image = {"id": max((im["id"] for im in doc["images"]), default=0) + 1, "file_name": name,
                         "width": width, "height": height}
                doc["images"].append(image)
            image["width"], image["height"] = width, height
            free = [a["id"] for a in old]  # an image keeps its annotation ids
            next_id = max((a["id"] for a in doc["annotations"]), default=0) + 1
            doc["annotations"] = [a for a in doc["annotations"] if a["image_id"] != image["id"]]
            for b in checked:
                if free:
                    ann_id = free.pop(0)
                else:
                    ann_id, next_id = next_id, next_id + 1
                doc["annotations"].append(b.annotation(ann_id, image["id"]))
            if not checked and set(image) <= BASIC_IMAGE_FIELDS:
                doc["images"].remove(image)  # nothing labelled and nothing else known about it
            parse_coco(doc, f"{self.file} (about to be written)")
            write_json_atomic(self.file, doc)
        return self.get(name)
