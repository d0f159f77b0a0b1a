"""The picture of a prediction: the photo with each bicycle's box, keypoints and skeleton, posed 3D box,
heading arrow and angles, beside a bird's-eye panel (ground plane seen from above: the camera and its
field of view, each bicycle's footprint and heading, a metre grid).

Everything is drawn on a copy of the photo at most `MAX_SIDE` pixels long (a 100-megapixel photo is
not copied at full size); geometry is projected with the photo's own K and scaled.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from PIL import Image, ImageDraw, ImageFont

from bike8d.geometry.box3d import box_corners, make_box
from bike8d.geometry.camera import Camera, project
from bike8d.geometry.rotation import euler_xyz_to_matrix
from bike8d.kinematics.keypoints import (
    FRONT_WHEEL_CENTER,
    GROUND,
    LEFT_HANDLE,
    PEDAL_LEFT,
    PEDAL_RIGHT,
    REAR_WHEEL_CENTER,
    RIGHT_HANDLE,
    SEAT,
    SKELETON,
    STEERING_AXIS_1,
)
from bike8d.kinematics.pose import ROTATION, TRANSLATION, pose_from_dict

MAX_SIDE = 1280
HEADING_LENGTH = 1.2  # m, the arrow on the ground
COLOURS = [(255, 70, 40), (40, 160, 255), (60, 200, 80), (240, 180, 0), (200, 60, 220), (0, 200, 200)]
BOX_EDGES = [(0, 1), (1, 3), (3, 2), (2, 0), (4, 5), (5, 7), (7, 6), (6, 4), (0, 4), (1, 5), (2, 6), (3, 7)]


def box3d_from_canonical(kc: np.ndarray) -> dict:
    """An instance's body-frame box from its canonical keypoints (11, 3): wheel to wheel (the wheel radius
    is the hub height), ground to the highest point, as wide as the handlebar and the pedals."""
    kc = np.asarray(kc, float)
    r_front, r_rear = -kc[FRONT_WHEEL_CENTER, 1], -kc[REAR_WHEEL_CENTER, 1]
    top = min(kc[[LEFT_HANDLE, RIGHT_HANDLE, SEAT, STEERING_AXIS_1], 1])
    half = max(np.abs(kc[[LEFT_HANDLE, RIGHT_HANDLE, PEDAL_LEFT, PEDAL_RIGHT], 2]).max(), 0.05)
    return {"min": [kc[REAR_WHEEL_CENTER, 0] - r_rear, top, -half],
            "max": [kc[FRONT_WHEEL_CENTER, 0] + r_front, 0.0, half]}


def posed_box_corners(pred: dict, kc: np.ndarray) -> np.ndarray:
    pose = pose_from_dict(pred["pose8d"])
    R = euler_xyz_to_matrix(pose[list(ROTATION)])
    b = box3d_from_canonical(kc)
    return box_corners(make_box(b["min"], b["max"], R, pose[list(TRANSLATION)]))


def _font(size: int):
    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1
        return ImageFont.load_default()


def _in_front(X: np.ndarray, camera: Camera) -> bool:
    return bool((camera.to_camera(X)[..., 2] > 0.05).all())


def overlay(rgb: np.ndarray, preds: list[dict], camera: Camera, canonicals: list[np.ndarray]) -> Image.Image:
    """The photo (downscaled to MAX_SIDE) with every prediction (in `camera`'s world) drawn on it."""
    K, C, R = camera.K, camera.C, camera.R
    H, W = rgb.shape[:2]
    s = min(1.0, MAX_SIDE / max(H, W))
    small = cv2.resize(rgb, (max(1, round(W * s)), max(1, round(H * s))), interpolation=cv2.INTER_AREA) \
        if s < 1 else rgb
    img = Image.fromarray(small).convert("RGB")
    d = ImageDraw.Draw(img)
    lw = max(2, round(max(img.size) / 400))
    font = _font(max(12, round(max(img.size) / 55)))
    for i, (p, kc) in enumerate(zip(preds, canonicals)):
        col = COLOURS[i % len(COLOURS)]
        x, y, w, h = (v * s for v in p["bbox"])
        d.rectangle([x, y, x + w, y + h], outline=col, width=lw)
        kp3 = np.asarray(p["keypoints_3d"])
        corners = posed_box_corners(p, kc)
        if _in_front(corners, camera):
            uv = project(corners, K, C, R) * s
            for a, b in BOX_EDGES:
                d.line([tuple(uv[a]), tuple(uv[b])], fill=(255, 255, 255), width=max(1, lw // 2))
        if _in_front(kp3, camera):
            uv = project(kp3, K, C, R) * s
            for a, b in SKELETON:
                d.line([tuple(uv[a]), tuple(uv[b])], fill=col, width=lw)
            r = lw + 1
            for u, v in uv:
                d.ellipse([u - r, v - r, u + r, v + r], fill=col, outline=(0, 0, 0))
            g = kp3[GROUND]
            tip = g + HEADING_LENGTH * np.asarray(p["heading"]) * [1, 0, 1]  # along the ground
            if _in_front(tip[None], camera):
                a, b = project(np.stack([g, tip]), K, C, R) * s
                _arrow(d, a, b, (255, 0, 200), lw + 1)
        pose = p["pose8d"]
        text = (f"#{i} heading {p.get('heading_deg', 0):.0f}°  steer {pose['theta_s']:.0f}°  "
                f"crank {pose['theta_p']:.0f}°  depth {camera.to_camera(kp3[GROUND])[2]:.1f} m")
        tx, ty = x, max(0, y - font.size - 6)
        bb = d.textbbox((tx, ty), text, font=font)
        d.rectangle([bb[0] - 2, bb[1] - 2, bb[2] + 2, bb[3] + 2], fill=(0, 0, 0))
        d.text((tx, ty), text, fill=col, font=font)
    return img


def _arrow(d: ImageDraw.ImageDraw, a, b, colour, width: int) -> None:
    a, b = np.asarray(a, float), np.asarray(b, float)
    d.line([tuple(a), tuple(b)], fill=colour, width=width)
    v = b - a
    n = np.linalg.norm(v)
    if n < 1e-6:
        return
    v /= n
    head = min(max(6.0, 0.3 * n), 40.0)
    left = b - head * (v * math.cos(0.45) + np.array([-v[1], v[0]]) * math.sin(0.45))
    right = b - head * (v * math.cos(0.45) - np.array([-v[1], v[0]]) * math.sin(0.45))
    d.polygon([tuple(b), tuple(left), tuple(right)], fill=colour)


def birds_eye(preds: list[dict], camera: Camera, canonicals: list[np.ndarray], size: int) -> Image.Image:
    """Top-down view of the world's ground plane around the camera (x right, z up the panel), square
    `size`; the field-of-view lines are those of a camera without yaw."""
    K, C, width = camera.K, camera.C, camera.width
    img = Image.new("RGB", (size, size), (28, 30, 34))
    d = ImageDraw.Draw(img)
    font = _font(max(11, size // 45))
    feet = [posed_box_corners(p, kc)[:, [0, 2]] for p, kc in zip(preds, canonicals)]
    far = max([f[:, 1].max() - C[2] for f in feet] + [8.0]) * 1.15
    half_fov = math.atan2(width / 2, K[0, 0])
    span = max(far * math.tan(half_fov), max([np.abs(f[:, 0] - C[0]).max() for f in feet] + [2.0]) * 1.1)
    extent = max(far, 2 * span)  # metres shown along each side
    m = size * 0.9 / extent  # px per metre
    origin = np.array([size / 2, size * 0.95])  # the camera

    def to_px(xz):
        xz = np.asarray(xz, float)
        return np.stack([origin[0] + (xz[..., 0] - C[0]) * m, origin[1] - (xz[..., 1] - C[2]) * m], -1)

    step = next(v for v in (1, 2, 5, 10, 20, 50, 100) if extent / v <= 12)
    for k in range(0, int(extent / step) + 2):  # range rings every `step` metres
        r = k * step * m
        d.arc([origin[0] - r, origin[1] - r, origin[0] + r, origin[1] + r], 180, 360, fill=(60, 64, 70))
        if k:
            d.text((origin[0] + 3, origin[1] - r + 2), f"{k * step} m", fill=(120, 126, 134), font=font)
    for sgn in (-1, 1):  # field of view
        end = origin + 2 * size * np.array([sgn * math.sin(half_fov), -math.cos(half_fov)])
        d.line([tuple(origin), tuple(end)], fill=(110, 110, 60), width=1)
    d.polygon([tuple(origin + [0, -8]), tuple(origin + [-7, 6]), tuple(origin + [7, 6])], fill=(240, 240, 90))
    for i, (p, f) in enumerate(zip(preds, feet)):
        col = COLOURS[i % len(COLOURS)]
        hull = cv2.convexHull(to_px(f).astype(np.float32)).reshape(-1, 2)
        d.polygon([tuple(q) for q in hull], outline=col, width=2)
        g = np.array([p["pose8d"]["t_x"], p["pose8d"]["t_z"]])
        h = np.asarray(p["heading"])[[0, 2]]
        h = h / max(np.linalg.norm(h), 1e-9)
        _arrow(d, to_px(g), to_px(g + HEADING_LENGTH * 1.5 * h), col, 2)
        c = hull.mean(0)
        d.text((c[0] + 8, c[1] - 8), f"#{i}", fill=col, font=font)
    d.text((6, 6), f"bird's-eye: ground plane, rings every {step} m, arrows = heading", fill=(200, 200, 200),
           font=font)
    return img


def picture(rgb: np.ndarray, preds: list[dict], camera, canonicals: list[np.ndarray]) -> Image.Image:
    """The photo with its predictions, and the bird's-eye panel to its right. camera: a Camera, or the
    (3, 3) K of the SPEC camera's centre and axes."""
    if not isinstance(camera, Camera):
        camera = Camera(K=np.asarray(camera, float), width=rgb.shape[1], height=rgb.shape[0])
    left = overlay(rgb, preds, camera, canonicals)
    right = birds_eye(preds, camera, canonicals, left.height)
    out = Image.new("RGB", (left.width + right.width, left.height), (0, 0, 0))
    out.paste(left, (0, 0))
    out.paste(right, (left.width, 0))
    return out
