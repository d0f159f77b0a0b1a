"""`bike8d preview DIR --out sheet.png`: a contact sheet of a dataset for people to look at.

Each tile: a square crop around the box (CROP_MARGIN), composited on light grey, the box, the skeleton,
keypoints coloured by visibility (green 2 = visible, orange 1 = occluded; 0 not drawn) and, for
synthetic samples, the heading arrow (SPEC §3 travel direction, 0.8 m on the ground from the ground keypoint).
"""

from __future__ import annotations

import math
import os

import numpy as np
from PIL import Image, ImageDraw

from bike8d.data.coco import load_dataset
from bike8d.errors import Bike8dError
from bike8d.geometry.camera import project
from bike8d.kinematics.articulation import heading
from bike8d.kinematics.keypoints import GROUND, SKELETON, VIS_OCCLUDED, VIS_VISIBLE

TILE = 256  # pixels per tile side
CROP_MARGIN = 1.35  # tile side / longer box side
BACKDROP = (205, 205, 200)
BOX_COLOUR = (40, 90, 255)
VIS_COLOURS = {VIS_VISIBLE: (0, 200, 60), VIS_OCCLUDED: (255, 140, 0)}
SKELETON_COLOUR = (255, 255, 255)
HEADING_COLOUR = (220, 0, 200)
HEADING_LENGTH = 0.8  # m


def _tile(sample) -> Image.Image:
    img = Image.open(sample.file_name).convert("RGBA")
    base = Image.new("RGBA", img.size, BACKDROP + (255,))
    base.alpha_composite(img)
    bx, by, bw, bh = sample.bbox
    side = max(bw, bh, 8.0) * CROP_MARGIN
    o = np.array([bx + bw / 2 - side / 2, by + bh / 2 - side / 2])  # crop origin, image pixels
    s = TILE / side
    tile = Image.new("RGB", (TILE, TILE), BACKDROP)
    tile.paste(base.convert("RGB").transform((TILE, TILE), Image.AFFINE, (1 / s, 0, o[0], 0, 1 / s, o[1]),
                                             Image.BILINEAR, fillcolor=BACKDROP))
    base = tile
    d = ImageDraw.Draw(base)
    d.rectangle([(bx - o[0]) * s, (by - o[1]) * s, (bx + bw - o[0]) * s, (by + bh - o[1]) * s],
                outline=BOX_COLOUR, width=1)
    kp = sample.keypoints.copy()
    kp[:, :2] = (kp[:, :2] - o) * s  # tile pixels
    for a, b in SKELETON:
        if kp[a, 2] > 0 and kp[b, 2] > 0:
            d.line([tuple(kp[a, :2]), tuple(kp[b, :2])], fill=SKELETON_COLOUR, width=1)
    if all(x is not None for x in (sample.pose8d, sample.keypoints_3d, sample.keypoints_3d_canonical)):
        h3 = heading(sample.keypoints_3d_canonical, sample.pose8d)  # (3,) world
        h3 = np.array([h3[0], 0.0, h3[2]])
        h3 /= max(np.linalg.norm(h3), 1e-9)
        g = sample.keypoints_3d[GROUND]
        uv = (project(np.stack([g, g + HEADING_LENGTH * h3]), sample.K, sample.C, sample.R) - o) * s  # (2, 2)
        _arrow(d, uv[0], uv[1], HEADING_COLOUR)
    r = 3
    for u, v, vis in kp:
        if vis > 0:
            d.ellipse([u - r, v - r, u + r, v + r], fill=VIS_COLOURS[int(vis)], outline=(0, 0, 0))
    label = " ".join(str(t) for t in (sample.bike_id, sample.rider_id or "", sample.split or "") if t)
    if sample.pose8d is not None:
        label += f"  p={sample.pose8d[0]:.0f} s={sample.pose8d[1]:.0f}"
    d.text((3, 2), label, fill=(0, 0, 0))
    return base


def _arrow(d: ImageDraw.ImageDraw, p0, p1, colour) -> None:
    d.line([tuple(p0), tuple(p1)], fill=colour, width=2)
    v = np.asarray(p1, float) - np.asarray(p0, float)
    n = np.linalg.norm(v)
    if n < 1e-6:
        return
    v /= n
    for sgn in (1, -1):
        c, s = math.cos(sgn * 2.6), math.sin(sgn * 2.6)
        w = np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])
        d.line([tuple(p1), tuple(np.asarray(p1) + 7 * w)], fill=colour, width=2)


def preview(data: str, out: str, num: int = 16, seed: int = 0) -> str:
    """Write a contact sheet of `num` random samples of the dataset in `data` to `out` (PNG)."""
    ds = load_dataset(data)
    if not ds.samples:
        raise Bike8dError(f"{data}: the dataset has no annotations")
    if num < 1:
        raise Bike8dError(f"--num: must be at least 1, got {num}")
    rng = np.random.default_rng(seed)
    pick = sorted(rng.choice(len(ds.samples), size=min(num, len(ds.samples)), replace=False))
    tiles = [_tile(ds.samples[i]) for i in pick]
    cols = math.ceil(math.sqrt(len(tiles)))
    rows = math.ceil(len(tiles) / cols)
    sheet = Image.new("RGB", (cols * TILE, rows * TILE), (255, 255, 255))
    for k, t in enumerate(tiles):
        sheet.paste(t, ((k % cols) * TILE, (k // cols) * TILE))
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    sheet.save(out, optimize=True)
    return out
