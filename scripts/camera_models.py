#!/usr/bin/env python3
"""A picture of the two shipped models through cameras that are not the paper's: each row one frame of a
random-camera set, the default (fixed-camera) model's answer on the left, `wild`'s on the right, the
labelled keypoints as white crosses, each answer's yaw error beneath it (docs/predict.md, "A calibrated
camera").

    python scripts/camera_models.py --data RANDVAL --out docs/camera-models.jpg [--rows 3]

RANDVAL: a random-camera set (`bike8d synth --camera random`); the first frames seen from more than
--elevation degrees above, whose box is wider than --min-width px (140) and whose tile lies inside the
image, each composited on a procedural scene and read through its own camera {K, C, R}.
"""

from __future__ import annotations

import argparse
import io

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from bike8d.atomic import write_bytes_atomic
from bike8d.data.coco import load_dataset
from bike8d.data.composite import alpha_blend, procedural_background
from bike8d.geometry.camera import Camera
from bike8d.kinematics.pose import THETA_Y, wrap_deg
from bike8d.photos.draw import overlay
from bike8d.predictor import Predictor

HEIGHT = 320  # px, each tile (square)
SIDE = 2.4  # each tile's side, box sides


def elevation(sample) -> float:
    """Degrees from above of the ray from the camera to the bicycle (world y points down)."""
    ray = np.asarray(sample.pose8d[5:8], float) - np.asarray(sample.C, float)
    return float(np.degrees(np.arcsin(ray[1] / np.linalg.norm(ray))))


def inside(sample) -> bool:
    """The whole bicycle in the frame, every keypoint in it, and the tile's square too."""
    x, y, w, h = sample.bbox
    half = SIDE * max(w, h) / 2
    cx, cy = x + w / 2, y + h / 2
    return (cx - half > 0 and cy - half > 0 and cx + half < sample.width and cy + half < sample.height
            and bool((sample.keypoints[:, 2] > 0).all()))


def tile(image: np.ndarray, pred: dict, camera: Camera, sample, label: str) -> Image.Image:
    """The answer drawn on the frame, cut to a square around the box (SIDE box sides), HEIGHT px."""
    img = overlay(image, [pred], camera, [np.asarray(pred["keypoints_3d_canonical"])])
    s = img.size[0] / image.shape[1]
    d = ImageDraw.Draw(img)
    for u, v, vis in sample.keypoints:
        if vis > 0:
            u, v = u * s, v * s
            d.line([u - 4, v - 4, u + 4, v + 4], fill=(255, 255, 255), width=2)
            d.line([u - 4, v + 4, u + 4, v - 4], fill=(255, 255, 255), width=2)
    x, y, w, h = (v * s for v in sample.bbox)
    half = SIDE * max(w, h) / 2
    cx, cy = x + w / 2, y + h / 2
    img = img.crop((round(cx - half), round(cy - half), round(cx + half), round(cy + half)))
    img = img.resize((HEIGHT, HEIGHT), Image.LANCZOS)
    d = ImageDraw.Draw(img)
    font = ImageFont.load_default(size=15)
    bb = d.textbbox((6, HEIGHT - 22), label, font=font)
    d.rectangle([0, bb[1] - 3, bb[2] + 6, HEIGHT], fill=(0, 0, 0))
    d.text((6, HEIGHT - 22), label, fill=(255, 255, 255), font=font)
    return img


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--rows", type=int, default=3)
    ap.add_argument("--elevation", type=float, default=18.0)
    ap.add_argument("--min-width", type=float, default=140.0, help="the box's least width, px")
    args = ap.parse_args(argv)
    chosen = [s for s in load_dataset(args.data, require_3d=True).samples
              if inside(s) and elevation(s) > args.elevation and s.bbox[2] > args.min_width][:args.rows]
    if not chosen:
        raise SystemExit(f"{args.data}: no frame seen from more than {args.elevation} deg above with a box "
                         f"wider than {args.min_width} px and its tile inside the image")
    models = {"default": Predictor.from_pretrained(), "wild": Predictor.from_pretrained(name="wild")}
    rng = np.random.default_rng(0)
    rows = []
    for s in chosen:
        rgba = np.asarray(Image.open(s.file_name).convert("RGBA"))
        image = alpha_blend(rgba, procedural_background(rng, s.width, s.height))
        camera = Camera(K=s.K, C=s.C, R=s.R, width=s.width, height=s.height)
        tiles = []
        for name, m in models.items():
            pred = m.predict(image, [s.bbox], camera)[0]
            err = abs(float(wrap_deg(pred["pose8d"]["theta_y"] - s.pose8d[THETA_Y])))
            tiles.append(tile(image, pred, camera, s, f"{name}: yaw {err:.0f}° off, "
                              f"seen {elevation(s):.0f}° from above"))
        rows.append(np.concatenate([np.asarray(t) for t in tiles], 1))
    picture = Image.fromarray(np.concatenate(rows, 0))
    buf = io.BytesIO()
    picture.save(buf, format="JPEG", quality=82)
    write_bytes_atomic(args.out, buf.getvalue())
    print(f"wrote {args.out} ({len(buf.getvalue()) / 1e3:.0f} kB, {len(chosen)} frames)")


if __name__ == "__main__":
    main()
