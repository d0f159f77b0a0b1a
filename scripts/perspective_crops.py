"""A picture of the affine crop H_b (left) against the perspective crop P_b (right) of frames far off the
optical axis, the labelled keypoints drawn in red through each map (docs/results.md, "Perspective crops").

    python scripts/perspective_crops.py --data RANDVAL --out docs/perspective-crop.jpg [--rows 3]

RANDVAL: a random-camera set (`bike8d synth --camera random`); the first frames whose box centre is more
than --off-axis focal lengths from the principal point and whose box is wider than 120 px.
"""

from __future__ import annotations

import argparse
import io

import numpy as np
from PIL import Image

from bike8d.atomic import write_bytes_atomic
from bike8d.data.coco import load_dataset
from bike8d.geometry.crop import crop_points, warp_crop

SIZE = 192


def tile(sample) -> np.ndarray:
    image = np.asarray(Image.open(sample.file_name).convert("RGB"))
    box, seen = np.asarray(sample.bbox, float), sample.keypoints[:, 2] > 0
    out = []
    for K in (None, sample.K):
        crop = warp_crop(image, box, SIZE, K=K).copy()
        for u, v in crop_points(sample.keypoints[:, :2], box, SIZE, K=K)[seen]:
            crop[max(int(v) - 1, 0):int(v) + 2, max(int(u) - 1, 0):int(u) + 2] = (255, 0, 0)
        out.append(crop)
    return np.concatenate(out, 1)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--rows", type=int, default=3)
    ap.add_argument("--off-axis", type=float, default=0.75)
    args = ap.parse_args(argv)
    chosen = []
    for s in load_dataset(args.data, require_3d=True).samples:
        x, y, w, h = s.bbox
        off = np.hypot((x + w / 2 - s.K[0, 2]) / s.K[0, 0], (y + h / 2 - s.K[1, 2]) / s.K[1, 1])
        if off > args.off_axis and w > 120:
            chosen.append(s)
        if len(chosen) == args.rows:
            break
    if not chosen:
        raise SystemExit(f"{args.data}: no frame more than {args.off_axis} focal lengths off the axis")
    picture = Image.fromarray(np.concatenate([tile(s) for s in chosen], 0))
    buf = io.BytesIO()
    picture.save(buf, format="JPEG", quality=85)
    write_bytes_atomic(args.out, buf.getvalue())


if __name__ == "__main__":
    main()
