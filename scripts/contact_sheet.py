"""Contact sheet of the bicycle catalogue: every catalogue bicycle from a few poses, through the SPEC
camera (flat-shaded preview renderer of bike8d.assets.viewer), one labelled row of tiles per bicycle.

Usage:
    python scripts/contact_sheet.py [--out docs/catalogue.png] [--riders] [--poses N] [--tile 200]

--riders mounts catalogue riders (bike8d.assets.rider) on the bicycles they fit, round-robin.
The sheet is written as an 8-bit palette PNG so it stays well under 1 MB.
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np
from PIL import Image, ImageDraw

from bike8d.assets.catalogue import CATALOGUE, get_bicycle
from bike8d.assets.viewer import BACKGROUND, render_camera
from bike8d.kinematics.pose import PARAMS

# Poses per tile (degrees, metres), in PARAMS order: a right-side view, a three-quarter view with
# steering and pedalling, a left rear three-quarter view, a near-front view.
POSES = (
    dict(theta_p=15.0, theta_y=0.0, t_z=-6.0),
    dict(theta_p=100.0, theta_s=25.0, theta_y=-40.0, theta_x=3.0, t_z=-6.0),
    dict(theta_p=-60.0, theta_s=-20.0, theta_y=145.0, t_z=-6.0),
    dict(theta_p=45.0, theta_s=10.0, theta_y=-75.0, t_z=-6.0),
)


def _pose(d: dict) -> np.ndarray:
    return np.array([d.get(k, 0.0) for k in PARAMS])


def _fit(img: Image.Image, w: int, h: int) -> Image.Image:
    """Crop to the foreground (non-background pixels) and fit into w x h, centred."""
    a = np.asarray(img).astype(int)
    fg = np.abs(a - np.array(BACKGROUND)).sum(-1) > 12
    ys, xs = np.nonzero(fg)
    if len(xs):
        img = img.crop((max(xs.min() - 4, 0), max(ys.min() - 4, 0), xs.max() + 5, ys.max() + 5))
    s = min(w / img.width, h / img.height)
    img = img.resize((max(1, int(img.width * s)), max(1, int(img.height * s))), Image.LANCZOS)
    tile = Image.new("RGB", (w, h), BACKGROUND)
    tile.paste(img, ((w - img.width) // 2, (h - img.height) // 2))
    return tile


def _riders(with_riders: bool):
    if not with_riders:
        return None
    try:
        from bike8d.assets import rider as rider_mod
    except ImportError as e:
        sys.exit(f"contact_sheet: --riders needs bike8d.assets.rider ({e})")
    return rider_mod


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "..", "docs", "catalogue.png"))
    ap.add_argument("--riders", action="store_true", help="mount riders (bike8d.assets.rider)")
    ap.add_argument("--poses", type=int, default=3, help="poses per bicycle (1..4)")
    ap.add_argument("--tile", type=int, default=200, help="tile width in pixels")
    ap.add_argument("--columns", type=int, default=3, help="bicycles per row")
    args = ap.parse_args(argv)
    rider_mod = _riders(args.riders)
    poses = POSES[: max(1, min(args.poses, len(POSES)))]
    tw, th, label = args.tile, int(args.tile * 0.72), 16
    cell_w, cell_h = tw * len(poses) + 8, th + label + 6
    rows = -(-len(CATALOGUE) // args.columns)
    sheet = Image.new("RGB", (cell_w * args.columns, cell_h * rows), (255, 255, 255))
    draw = ImageDraw.Draw(sheet)
    for i, p in enumerate(CATALOGUE):
        bike = get_bicycle(i)
        rider = None
        if rider_mod is not None:
            fits = [r for r in rider_mod.RIDERS if rider_mod.can_ride(r, bike)]
            rider = fits[i % len(fits)].name if fits else None
        x0, y0 = (i % args.columns) * cell_w, (i // args.columns) * cell_h
        text = f"{i} {p.name}: {p.kind}, {p.wheel_in:g}\", {p.bar_shape} bars"
        draw.text((x0 + 4, y0 + 2), text + (f", rider {rider}" if rider else ""), fill=(0, 0, 0))
        for k, pose in enumerate(poses):
            img = render_camera(bike, _pose(pose), rider=rider, size=512)
            sheet.paste(_fit(img, tw - 4, th), (x0 + k * tw, y0 + label))
        print(f"{p.name} done", file=sys.stderr)
    out = os.path.abspath(args.out)
    os.makedirs(os.path.dirname(out), exist_ok=True)
    tmp = out + ".tmp.png"
    sheet.quantize(colors=256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE).save(
        tmp, optimize=True)
    os.replace(tmp, out)
    print(f"wrote {out} ({os.path.getsize(out) / 1e3:.0f} kB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
