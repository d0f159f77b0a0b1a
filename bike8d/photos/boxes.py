"""Boxes for `bike8d predict`: given on the command line, read from a detections file, and checked.

A detections file is one of two layouts (anything else is refused, naming the file):
- COCO results: a JSON list of `{"file_name", "bbox": [x, y, w, h], "score"?, "category_id"?}`, file
  names relative to the photo folder. With category ids, COCO's are assumed (1 person, 2 bicycle;
  `bicycle_id` / `person_id` override): bicycles are kept, persons only serve `box_kind="cyclist"`.
- A COCO dataset (`annotations.json` with `images`, `annotations`, `categories`, SPEC §5): its bicycle
  annotations; `box_kind="bicycle"` takes `bbox_bicycle` where present, `"cyclist"` takes `bbox`
  (SPEC §5: bicycle and rider).
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field

import numpy as np

from bike8d.errors import Bike8dError

BOX_KINDS = ("bicycle", "cyclist")
COCO_PERSON, COCO_BICYCLE = 1, 2  # COCO's category ids


@dataclass
class Box:
    xywh: tuple[float, float, float, float]
    score: float | None = None
    kind: str = "cyclist"


@dataclass
class Detections:
    """Boxes by file name (relative to the photo folder, '/'-separated), the dataset's image ids and the
    cameras its images carry (geometry.camera.Camera; SPEC §5)."""

    boxes: dict[str, list[Box]] = field(default_factory=dict)
    image_ids: dict[str, int] = field(default_factory=dict)
    cameras: dict[str, object] = field(default_factory=dict)


def parse_box(text: str) -> tuple[float, float, float, float]:
    try:
        v = tuple(float(t) for t in text.split(","))
    except ValueError:
        v = ()
    if len(v) != 4:
        raise Bike8dError(f"--box: expected X,Y,W,H (pixels), got {text!r}")
    return v  # checked against the image in check_box


def check_box(xywh, width: int, height: int, where: str) -> tuple[float, float, float, float]:
    """A finite box of positive size that overlaps the image, else Bike8dError naming `where`."""
    try:
        x, y, w, h = (float(t) for t in xywh)
    except (TypeError, ValueError):
        raise Bike8dError(f"{where}: a box is [x, y, w, h], got {xywh!r}") from None
    if not all(math.isfinite(t) for t in (x, y, w, h)):
        raise Bike8dError(f"{where}: box {[x, y, w, h]} is not finite")
    if w <= 0 or h <= 0:
        raise Bike8dError(f"{where}: box {[x, y, w, h]} has zero area (w, h must be > 0)")
    if x >= width or y >= height or x + w <= 0 or y + h <= 0:
        raise Bike8dError(f"{where}: box {[x, y, w, h]} lies outside the {width} x {height} image")
    return x, y, w, h


def iou(a, b) -> float:
    ax, ay, aw, ah = a
    bx, by, bw, bh = b
    iw = max(0.0, min(ax + aw, bx + bw) - max(ax, bx))
    ih = max(0.0, min(ay + ah, by + bh) - max(ay, by))
    inter = iw * ih
    union = aw * ah + bw * bh - inter
    return inter / union if union > 0 else 0.0


def merge_cyclists(bicycles: list[Box], persons: list[Box], min_overlap: float = 0.3) -> list[Box]:
    """Each bicycle box grown to cover the person box that overlaps it most (a rider), if any.

    Overlap is the intersection over the smaller box: a rider's box is tall and thin, a bicycle's wide,
    so their IoU is small even when one sits on the other. Each person rides at most one bicycle."""
    used: set[int] = set()
    out = []
    for b in sorted(bicycles, key=lambda b: -(b.score or 0.0)):
        best, best_ov = None, min_overlap
        bx, by, bw, bh = b.xywh
        for i, p in enumerate(persons):
            if i in used:
                continue
            px, py, pw, ph = p.xywh
            iw = max(0.0, min(bx + bw, px + pw) - max(bx, px))
            ih = max(0.0, min(by + bh, py + ph) - max(by, py))
            ov = iw * ih / max(min(bw * bh, pw * ph), 1e-9)
            if ov > best_ov:
                best, best_ov = i, ov
        xywh = b.xywh
        if best is not None:
            used.add(best)
            px, py, pw, ph = persons[best].xywh
            x0, y0 = min(bx, px), min(by, py)
            x1, y1 = max(bx + bw, px + pw), max(by + bh, py + ph)
            xywh = (x0, y0, x1 - x0, y1 - y0)
        out.append(Box(xywh=xywh, score=b.score, kind="cyclist"))
    return out


def _norm(name: str) -> str:
    return os.path.normpath(str(name)).replace(os.sep, "/")


def read_detections(
    path: str | os.PathLike,
    box_kind: str = "cyclist",
    *,
    bicycle_id: int | None = None,
    person_id: int | None = None,
    min_score: float = 0.0,
) -> Detections:
    """A detections file (COCO results list or COCO dataset) -> Detections. Raises Bike8dError."""
    path = os.fspath(path)
    try:
        with open(path) as f:
            doc = json.load(f)
    except FileNotFoundError:
        raise Bike8dError(f"--detections {path}: no such file") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise Bike8dError(f"--detections {path}: not a JSON file ({e})") from None
    if isinstance(doc, dict) and "images" in doc and "annotations" in doc:
        return _from_dataset(doc, path, box_kind)
    if isinstance(doc, list):
        return _from_results(doc, path, box_kind, bicycle_id, person_id, min_score)
    raise Bike8dError(
        f"--detections {path}: unknown layout (expected a COCO results list of "
        "{{file_name, bbox, score?, category_id?}} or a COCO dataset with images and annotations)"
    )


def _from_dataset(doc: dict, path: str, box_kind: str) -> Detections:
    # One reader for SPEC §5 files: the metrics' ground-truth parser checks the COCO structure.
    from bike8d.data.coco import read_coco_boxes

    images, boxes = read_coco_boxes(doc, path)
    det = Detections()
    for image_id, (file_name, _, _, camera) in images.items():
        det.image_ids[_norm(file_name)] = image_id
        det.boxes.setdefault(_norm(file_name), [])
        if camera is not None:
            det.cameras[_norm(file_name)] = camera
    for image_id, bbox, bbox_bicycle in boxes:
        xywh = bbox_bicycle if box_kind == "bicycle" and bbox_bicycle is not None else bbox
        det.boxes[_norm(images[image_id][0])].append(Box(xywh=tuple(xywh), kind=box_kind))
    return det


def _from_results(doc: list, path: str, box_kind: str, bicycle_id, person_id, min_score) -> Detections:
    bicycle_id = COCO_BICYCLE if bicycle_id is None else bicycle_id
    person_id = COCO_PERSON if person_id is None else person_id
    bikes: dict[str, list[Box]] = {}
    persons: dict[str, list[Box]] = {}
    for i, d in enumerate(doc):
        where = f"--detections {path}: entry {i}"
        if not isinstance(d, dict) or "file_name" not in d or "bbox" not in d:
            raise Bike8dError(f"{where}: expected an object with file_name and bbox, got {str(d)[:80]}")
        bbox = d["bbox"]
        if not (isinstance(bbox, list) and len(bbox) == 4):
            raise Bike8dError(f"{where}: bbox must be [x, y, w, h], got {bbox!r}")
        score = d.get("score")
        if score is not None and not isinstance(score, (int, float)):
            raise Bike8dError(f"{where}: score must be a number, got {score!r}")
        if score is not None and score < min_score:
            continue
        cat = d.get("category_id", bicycle_id)
        name = _norm(d["file_name"])
        box = Box(xywh=tuple(bbox), score=None if score is None else float(score), kind="bicycle")
        if cat == bicycle_id:
            bikes.setdefault(name, []).append(box)
        elif cat == person_id:
            persons.setdefault(name, []).append(box)
    det = Detections()
    for name in set(bikes) | set(persons):
        b = bikes.get(name, [])
        det.boxes[name] = merge_cyclists(b, persons.get(name, [])) if box_kind == "cyclist" else b
    return det


def boxes_array(boxes: list[Box]) -> np.ndarray:
    return np.array([b.xywh for b in boxes], float).reshape(-1, 4)
