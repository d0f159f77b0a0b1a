"""Reading photos as a user has them, and the camera each one implies.

`load_image` applies the EXIF orientation first, then converts any mode (grayscale, palette, CMYK,
16-bit, alpha) to 8-bit RGB. Every failure is a `Bike8dError` naming the file.

`camera_for` picks the intrinsics K, in this order: the user's `--intrinsics`, the user's `--fov`
(horizontal), the EXIF 35 mm-equivalent focal length, the SPEC default scaled to the image. It says
which one it used (`source`), because the translation is only as good as K.
"""

from __future__ import annotations

import math
import os
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

import numpy as np
from PIL import Image, ImageOps, UnidentifiedImageError

from bike8d.errors import Bike8dError
from bike8d.geometry.camera import Camera
from bike8d.geometry.camera import fov_intrinsics as geometry_fov_intrinsics

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".webp", ".bmp", ".tif", ".tiff")
MAX_PIXELS = 400_000_000  # refuse beyond this (PIL's decompression-bomb guard at 2x its 89 MP default)
FULL_FRAME_DIAGONAL_MM = math.hypot(36.0, 24.0)  # 35 mm film: the reference of "35 mm equivalent"
EXIF_IFD = 0x8769
EXIF_FOCAL_35MM = 0xA405  # FocalLengthIn35mmFilm


@dataclass
class Photo:
    """An RGB photo (H, W, 3) uint8 with the EXIF facts that matter here."""

    path: str
    rgb: np.ndarray
    focal_35mm: float | None = None  # EXIF FocalLengthIn35mmFilm, mm

    @property
    def width(self) -> int:
        return self.rgb.shape[1]

    @property
    def height(self) -> int:
        return self.rgb.shape[0]


def list_images(paths) -> list[str]:
    """Image files among `paths` (files, or folders searched one level deep, sorted). A named file is
    kept whatever its suffix (it is checked when read); a folder contributes its image files only."""
    out: list[str] = []
    for p in paths:
        p = Path(p)
        if p.is_dir():
            out += sorted(str(f) for f in p.iterdir() if f.is_file() and f.suffix.lower() in IMAGE_SUFFIXES)
        elif p.is_file():
            out.append(str(p))
        else:
            raise Bike8dError(f"{p}: no such file or folder")
    return out


def _to_rgb8(im: Image.Image) -> Image.Image:
    if im.mode in ("I;16", "I;16B", "I;16L", "I", "I;16N"):  # 16/32-bit grey: scale to 8 bits
        a = np.asarray(im, dtype=np.float64)
        top = 65535.0 if a.max() > 255 else 255.0
        im = Image.fromarray(np.clip(a / top * 255.0 + 0.5, 0, 255).astype(np.uint8), "L")
    elif im.mode == "F":
        a = np.asarray(im, dtype=np.float64)
        im = Image.fromarray(np.clip(a * (255.0 if a.max() <= 1 else 1.0), 0, 255).astype(np.uint8), "L")
    if im.mode in ("RGBA", "LA", "PA") or (im.mode == "P" and "transparency" in im.info):
        rgba = im.convert("RGBA")
        white = Image.new("RGBA", rgba.size, (255, 255, 255, 255))  # transparent parts on white
        im = Image.alpha_composite(white, rgba)
    return im.convert("RGB")


def load_image(path: str | os.PathLike, file: BinaryIO | None = None) -> Photo:
    """A photo file -> Photo (EXIF orientation applied, 8-bit RGB). Raises Bike8dError naming the file.

    `file`: an open binary file to read instead (an upload); `path` then only names it."""
    path = os.fspath(path)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", Image.DecompressionBombWarning)
            Image.MAX_IMAGE_PIXELS = MAX_PIXELS
            with Image.open(path if file is None else file) as im:
                exif = im.getexif()
                im = ImageOps.exif_transpose(im)
                im.load()
                rgb = np.asarray(_to_rgb8(im))
    except FileNotFoundError:
        raise Bike8dError(f"{path}: no such file") from None
    except UnidentifiedImageError:
        raise Bike8dError(f"{path}: not an image (or a format PIL cannot read)") from None
    except (Image.DecompressionBombError, Image.DecompressionBombWarning) as e:
        raise Bike8dError(f"{path}: too many pixels ({e})") from None
    except (OSError, SyntaxError, ValueError) as e:  # truncated, corrupt
        raise Bike8dError(f"{path}: unreadable image ({e})") from None
    if rgb.ndim != 3 or rgb.shape[0] == 0 or rgb.shape[1] == 0:
        raise Bike8dError(f"{path}: empty image ({rgb.shape[1] if rgb.ndim > 1 else 0} x {rgb.shape[0]})")
    return Photo(path=path, rgb=np.ascontiguousarray(rgb), focal_35mm=_focal_35mm(exif))


def _focal_35mm(exif) -> float | None:
    try:
        v = exif.get_ifd(EXIF_IFD).get(EXIF_FOCAL_35MM) or exif.get(EXIF_FOCAL_35MM)
        v = float(v) if v is not None else None
    except (TypeError, ValueError, KeyError):
        return None
    return v if v and 4.0 <= v <= 2000.0 else None


def intrinsics(fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def parse_intrinsics(text: str) -> np.ndarray:
    """'FX,FY,CX,CY' (pixels) -> K. Raises Bike8dError on anything else."""
    try:
        v = [float(t) for t in text.split(",")]
    except ValueError:
        v = []
    if len(v) != 4 or not all(math.isfinite(t) for t in v) or v[0] <= 0 or v[1] <= 0:
        raise Bike8dError(f"--intrinsics: expected FX,FY,CX,CY with FX, FY > 0, got {text!r}")
    return intrinsics(*v)


def fov_intrinsics(fov_deg: float, width: int, height: int) -> np.ndarray:
    """Square pixels, principal point at the image centre, horizontal field of view `fov_deg`."""
    if not (math.isfinite(fov_deg) and 1.0 <= fov_deg <= 179.0):
        raise Bike8dError(f"--fov: expected a horizontal field of view in (1, 179) degrees, got {fov_deg}")
    return geometry_fov_intrinsics(fov_deg, width, height)


def exif_intrinsics(focal_35mm: float, width: int, height: int) -> np.ndarray:
    """A 35 mm-equivalent focal length is defined on the diagonal: f_px = f_35 * diagonal_px / 43.27 mm."""
    f = focal_35mm * math.hypot(width, height) / FULL_FRAME_DIAGONAL_MM
    return intrinsics(f, f, width / 2, height / 2)


CAMERA_FILE_KEYS = ({"K", "C", "R"}, {"K", "height", "pitch", "roll", "yaw"})  # the two forms, K optional


def _numbers(value, shape: tuple[int, ...], where: str) -> np.ndarray:
    try:
        a = np.asarray(value, float)
    except (TypeError, ValueError):
        a = np.zeros(0)
    if a.shape != shape or not np.isfinite(a).all():
        what = "x".join(map(str, shape)) or "a"
        raise Bike8dError(f"{where}: expected {what} finite number(s), got {value!r}")
    return a


def read_camera_file(path: str | os.PathLike) -> dict:
    """A camera JSON file -> {"K": (3, 3) or None, "C": (3,), "R": (3, 3)} (SPEC §1).

    Either `{"K": 3x3, "C": [3], "R": 3x3}` (R world -> camera; C defaults to the SPEC centre, R to the
    identity) or `{"K": 3x3, "height": m, "pitch": deg, "roll": deg, "yaw": deg}`: a camera `height`
    metres above the ground plane y = 0, at x = z = 0, pitched down by `pitch` (negative: up), rolled and
    turned (both default 0; data.cameras.camera_rotation). K may be left out: then it comes from
    --intrinsics, --fov, EXIF or the default, as without a file. Unknown keys are an error."""
    import json

    from bike8d.geometry.camera import DEFAULT_C, camera_rotation

    try:
        with open(path) as f:
            d = json.load(f)
    except (OSError, json.JSONDecodeError) as e:
        raise Bike8dError(f"--camera {path}: cannot be read as JSON ({e})") from None
    if not isinstance(d, dict):
        raise Bike8dError(f"--camera {path}: expected a JSON object, got {type(d).__name__}")
    keys = set(d)
    form = next((f for f in CAMERA_FILE_KEYS if keys <= f), None)
    if form is None:
        near = min(CAMERA_FILE_KEYS, key=lambda f: len(keys - f))
        raise Bike8dError(f"--camera {path}: unknown key(s) {sorted(keys - near)}; a camera file is "
                          f"{{K, C, R}} or {{K, height, pitch, roll, yaw}} (K optional)")
    K = None
    if "K" in d:
        K = _numbers(d["K"], (3, 3), f"--camera {path}: K")
        if K[0, 0] <= 0 or K[1, 1] <= 0:
            raise Bike8dError(f"--camera {path}: K: focal lengths must be positive, got fx {K[0, 0]}, "
                              f"fy {K[1, 1]}")
    if form is CAMERA_FILE_KEYS[0]:
        C = _numbers(d["C"], (3,), f"--camera {path}: C") if "C" in d else DEFAULT_C.copy()
        R = _numbers(d["R"], (3, 3), f"--camera {path}: R") if "R" in d else np.eye(3)
        if np.abs(R @ R.T - np.eye(3)).max() > 1e-3 or abs(np.linalg.det(R) - 1) > 1e-3:
            raise Bike8dError(f"--camera {path}: R is not a rotation matrix (orthonormal, det +1): "
                              f"{np.round(R, 4).tolist()}")
    else:
        if "height" not in d:
            raise Bike8dError(f"--camera {path}: the {{height, pitch, roll}} form needs 'height' (metres)")
        h = float(_numbers(d["height"], (), f"--camera {path}: height"))
        angles = [float(_numbers(d.get(k, 0.0), (), f"--camera {path}: {k}"))
                  for k in ("yaw", "pitch", "roll")]
        C, R = np.array([0.0, -h, 0.0]), camera_rotation(*angles)
    return {"K": K, "C": C, "R": R}


def camera_for(photo: Photo, K: np.ndarray | None = None, fov: float | None = None,
               default_fov: float | None = None) -> tuple[np.ndarray, str]:
    """-> (K (3, 3), source): "intrinsics", "fov", "exif", then "profile" (square pixels of `default_fov`:
    photos.profiles) or "default" (SPEC §1, scaled to the image)."""
    if K is not None:
        return np.asarray(K, float), "intrinsics"
    if fov is not None:
        return fov_intrinsics(fov, photo.width, photo.height), "fov"
    if photo.focal_35mm:
        return exif_intrinsics(photo.focal_35mm, photo.width, photo.height), "exif"
    if default_fov is not None:
        return fov_intrinsics(default_fov, photo.width, photo.height), "profile"
    return Camera.default(photo.width, photo.height).K, "default"
