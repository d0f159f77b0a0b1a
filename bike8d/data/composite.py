"""Compositing rendered RGBA foregrounds onto backgrounds, and the paper's appearance augmentation.

Backgrounds come from a folder of the user's photos (random scale and crop) or, by default, from
built-in procedural scenes (sky over road, building facades, textured noise), so nothing is needed
from outside. `appearance_augment` is the paper's: rotate the UV plane of the foreground in YUV by up
to +-30 degrees with p = 0.25, the background untouched.
"""

from __future__ import annotations

import os

import cv2
import numpy as np
from PIL import Image

from bike8d.errors import Bike8dError

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".webp")
MAX_CROP_SCALE = 2.0  # a photo is scaled so the crop covers 1/s of it, s in [1, MAX_CROP_SCALE]

# BT.601 RGB <-> YUV (Y in [0, 1], U and V centred on 0) and its exact inverse.
RGB_TO_YUV = np.array([[0.299, 0.587, 0.114], [-0.14713, -0.28886, 0.436], [0.615, -0.51499, -0.10001]])
YUV_TO_RGB = np.linalg.inv(RGB_TO_YUV)


def alpha_blend(rgba: np.ndarray, background: np.ndarray) -> np.ndarray:
    """Straight-alpha 'over': (H, W, 4) uint8 foreground on (H, W, 3) uint8 background -> (H, W, 3) uint8."""
    if rgba.ndim != 3 or rgba.shape[2] != 4:
        raise ValueError(f"rgba: expected shape (H, W, 4), got {rgba.shape}")
    if background.shape != rgba.shape[:2] + (3,):
        raise ValueError(f"background: expected shape {rgba.shape[:2] + (3,)}, got {background.shape}")
    a = rgba[..., 3:4].astype(np.float32) / 255.0
    out = rgba[..., :3].astype(np.float32) * a + background.astype(np.float32) * (1.0 - a)
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


def rotate_uv(rgb: np.ndarray, degrees: float, mask: np.ndarray | None = None) -> np.ndarray:
    """Rotate the chroma (U, V) plane of RGB pixels by `degrees` in YUV, luma kept.

    Args:
        rgb: (H, W, 3) uint8.
        degrees: rotation angle; 0 is the identity.
        mask: optional (H, W) bool or weights in [0, 1]: where to apply it (elsewhere untouched).
    Returns:
        (H, W, 3) uint8.
    """
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"rgb: expected shape (H, W, 3), got {rgb.shape}")
    a = np.deg2rad(degrees)
    rot = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    M = YUV_TO_RGB @ rot @ RGB_TO_YUV  # (3, 3): RGB -> rotated RGB
    x = rgb.astype(np.float64) / 255.0
    y = np.clip(x @ M.T, 0.0, 1.0) * 255.0  # (H, W, 3)
    if mask is not None:
        w = np.asarray(mask, np.float64)[..., None]
        y = w * y + (1.0 - w) * rgb
    return np.clip(np.rint(y), 0, 255).astype(np.uint8)


def appearance_augment(rgba: np.ndarray, rng: np.random.Generator, p: float = 0.25,
                       max_degrees: float = 30.0) -> np.ndarray:
    """With probability p, rotate the foreground's (alpha > 0) UV plane by U(-max, max) degrees.

    (H, W, 4) uint8 -> (H, W, 4) uint8; alpha and transparent pixels are unchanged.
    """
    if rng.random() >= p:
        return rgba
    out = rgba.copy()
    out[..., :3] = rotate_uv(rgba[..., :3], rng.uniform(-max_degrees, max_degrees), mask=rgba[..., 3] > 0)
    return out


class Backgrounds:
    """Random backgrounds: photos from `folder` (any size; random scale and crop) or procedural scenes;
    with a folder, `photo_fraction` of them are its photos and the rest procedural."""

    def __init__(self, folder: str | None = None, photo_fraction: float = 1.0):
        if not 0.0 <= photo_fraction <= 1.0:
            raise Bike8dError(f"train.background_photos: a fraction in [0, 1], got {photo_fraction}")
        self.folder, self.photo_fraction = folder, photo_fraction
        self.files: list[str] = []
        if folder is not None:
            if not os.path.isdir(folder):
                raise Bike8dError(f"backgrounds folder {folder}: not a folder")
            for dirpath, _, names in sorted(os.walk(folder)):
                self.files += [os.path.join(dirpath, n) for n in sorted(names)
                               if n.lower().endswith(IMAGE_SUFFIXES)]
            if not self.files:
                raise Bike8dError(f"backgrounds folder {folder}: no images ({', '.join(IMAGE_SUFFIXES)})")

    def sample(self, rng: np.random.Generator, width: int, height: int) -> np.ndarray:
        """One background (height, width, 3) uint8."""
        if self.files and (self.photo_fraction >= 1.0 or rng.random() < self.photo_fraction):
            return self._photo(self.files[int(rng.integers(len(self.files)))], rng, width, height)
        return procedural_background(rng, width, height)

    @staticmethod
    def _photo(path: str, rng: np.random.Generator, width: int, height: int) -> np.ndarray:
        try:
            img = np.asarray(Image.open(path).convert("RGB"))
        except OSError as e:
            raise Bike8dError(f"background {path}: cannot read ({e})") from None
        h, w = img.shape[:2]
        # Scale so the crop (width x height) covers 1/s of the photo's shorter relative side.
        s = rng.uniform(1.0, MAX_CROP_SCALE)
        f = max(width / w, height / h) * s
        size = (max(width, round(w * f)), max(height, round(h * f)))
        img = cv2.resize(img, size, interpolation=cv2.INTER_AREA if f < 1 else cv2.INTER_LINEAR)
        y0 = int(rng.integers(img.shape[0] - height + 1))
        x0 = int(rng.integers(img.shape[1] - width + 1))
        crop = img[y0:y0 + height, x0:x0 + width]
        return np.ascontiguousarray(crop[:, ::-1] if rng.random() < 0.5 else crop)


def _noise(rng: np.random.Generator, width: int, height: int, octaves: int = 4) -> np.ndarray:
    """Fractal value noise in [0, 1], (height, width) float32."""
    out = np.zeros((height, width), np.float32)
    amp, total = 1.0, 0.0
    for o in range(octaves):
        cells = 2 ** (o + 2)
        small = rng.random((cells, cells)).astype(np.float32)
        out += amp * cv2.resize(small, (width, height), interpolation=cv2.INTER_CUBIC)
        total += amp
        amp *= 0.5
    return np.clip(out / total, 0.0, 1.0)


def _gradient(top, bottom, height: int, width: int) -> np.ndarray:
    t = np.linspace(0.0, 1.0, height, dtype=np.float32)[:, None, None]
    return (1 - t) * np.asarray(top, np.float32) + t * np.asarray(bottom, np.float32) * np.ones((1, width, 1))


def procedural_background(rng: np.random.Generator, width: int, height: int) -> np.ndarray:
    """A random built-in scene: sky over road/grass, a building facade, or textured noise. (H, W, 3) uint8."""
    kind = int(rng.integers(3))
    H, W = height, width
    if kind == 0:  # sky, horizon, road or grass
        horizon = int(H * rng.uniform(0.3, 0.7))
        zenith = rng.uniform([90, 130, 180], [170, 200, 250])
        haze = rng.uniform([180, 190, 200], [240, 240, 250])
        sky = _gradient(zenith, haze, horizon, W)
        road, grass = [rng.uniform(60, 140)] * 3, rng.uniform([40, 80, 20], [110, 150, 70])
        ground_col = road if rng.random() < 0.6 else grass
        ground = _gradient(np.asarray(ground_col) * 0.8, ground_col, H - horizon, W)
        img = np.concatenate([sky, ground], 0)
        img[horizon:] *= (0.8 + 0.4 * _noise(rng, W, H - horizon, 5))[..., None]
        if rng.random() < 0.5:  # lane marking
            y = int(horizon + (H - horizon) * rng.uniform(0.4, 0.8))
            img[y:y + max(2, H // 100)] = 230
    elif kind == 1:  # building facade: wall, window grid, pavement
        img = np.ones((H, W, 3), np.float32) * rng.uniform([80, 70, 60], [220, 210, 200])
        img *= (0.85 + 0.3 * _noise(rng, W, H, 5))[..., None]
        nx, ny = int(rng.integers(3, 9)), int(rng.integers(3, 8))
        glass = rng.uniform([30, 40, 50], [120, 140, 160])
        for i in range(nx):
            for j in range(ny):
                x0, y0 = int((i + 0.2) * W / nx), int((j + 0.2) * H / ny)
                img[y0:y0 + int(0.6 * H / ny), x0:x0 + int(0.6 * W / nx)] = glass * rng.uniform(0.7, 1.3)
        base = int(H * rng.uniform(0.75, 0.95))
        img[base:] = rng.uniform(90, 160)
    else:  # textured noise (foliage, gravel, clutter)
        c1, c2 = rng.uniform(0, 255, 3), rng.uniform(0, 255, 3)
        t = _noise(rng, W, H, 6)[..., None]
        img = (1 - t) * c1 + t * c2
    sigma = rng.uniform(0.0, 2.5)
    if sigma > 0.3:
        img = cv2.GaussianBlur(img, (0, 0), sigma)
    img += rng.normal(0.0, rng.uniform(0.0, 6.0), img.shape).astype(np.float32)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)
