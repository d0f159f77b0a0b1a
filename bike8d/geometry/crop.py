"""The crop I_b around a box (SPEC §4) and the box information fed to the network.

For box b = [x, y, w, h]: s = max(w, h), centre (x + w/2, y + h/2),

    H_b(u, v) = ((u - cx_b + s/2) S / s, (v - cy_b + s/2) S / s)

The crop image is the same affine map of the image (zeros outside), so pixels and keypoints
always agree. Normalised crop coordinates are 2 u' / S - 1.
"""

from __future__ import annotations

import cv2
import numpy as np
import torch

from bike8d.geometry._backend import check_shape, numpy_compatible
from bike8d.geometry.camera import project


def _box_terms(box: torch.Tensor):
    x, y, w, h = box.unbind(-1)
    s = torch.maximum(w, h)
    return x + w / 2, y + h / 2, s


@numpy_compatible
def crop_points(uv: torch.Tensor, box: torch.Tensor, size: int = 512) -> torch.Tensor:
    """H_b: image pixels (..., N, 2) -> crop pixels (..., N, 2) for boxes (..., 4) and crop size S."""
    check_shape(uv, (2,), "uv")
    check_shape(box, (4,), "box")
    cx, cy, s = (t.to(uv.dtype)[..., None] for t in _box_terms(box))
    u = (uv[..., 0] - cx + s / 2) * size / s
    v = (uv[..., 1] - cy + s / 2) * size / s
    return torch.stack([u, v], -1)


@numpy_compatible
def uncrop_points(uv_crop: torch.Tensor, box: torch.Tensor, size: int = 512) -> torch.Tensor:
    """H_b^-1: crop pixels (..., N, 2) -> image pixels (..., N, 2)."""
    check_shape(uv_crop, (2,), "uv_crop")
    cx, cy, s = (t.to(uv_crop.dtype)[..., None] for t in _box_terms(box))
    u = uv_crop[..., 0] * s / size + cx - s / 2
    v = uv_crop[..., 1] * s / size + cy - s / 2
    return torch.stack([u, v], -1)


def crop_matrix(box, size: int = 512) -> np.ndarray:
    """H_b as a 2 x 3 affine matrix (float64) acting on continuous pixel coordinates."""
    x, y, w, h = (float(t) for t in box)
    s = max(w, h)
    if s <= 0:
        raise ValueError(f"box {list(box)} has no extent")
    k = size / s
    return np.array([[k, 0.0, -(x + w / 2 - s / 2) * k], [0.0, k, -(y + h / 2 - s / 2) * k]])


def warp_affine(image: np.ndarray, A: np.ndarray, size: int,
                interpolation: int = cv2.INTER_LINEAR) -> np.ndarray:
    """image warped by the 2 x 3 affine A of continuous pixel coordinates into (size, size, ...), zeros
    outside. OpenCV maps pixel centres (integer indices); our coordinates put pixel i's centre at i + 0.5,
    so the matrix is conjugated by that half-pixel shift."""
    A_idx = np.asarray(A, np.float64).copy()
    # continuous -> index: subtract 0.5; index -> continuous: add 0.5.
    A_idx[:, 2] = A_idx[:, 2] + 0.5 * A_idx[:, :2].sum(1) - 0.5
    return cv2.warpAffine(image, A_idx, (size, size), flags=interpolation,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=0)


def warp_crop(image: np.ndarray, box, size: int = 512, interpolation: int = cv2.INTER_LINEAR) -> np.ndarray:
    """The crop image I_b: (H, W, C) or (H, W) -> (size, size, ...), zeros outside the image (exactly H_b)."""
    return warp_affine(image, crop_matrix(box, size), size, interpolation)


def recrop(crop: np.ndarray, crop_box, box, size: int) -> np.ndarray:
    """The crop of `box` (size x size) cut from an existing crop of the larger `crop_box` (of any side):
    the affine H_box o H_crop_box^-1, so a cached context crop serves boxes that move about in it."""
    src = np.vstack([crop_matrix(crop_box, crop.shape[0]), [0.0, 0.0, 1.0]])
    dst = np.vstack([crop_matrix(box, size), [0.0, 0.0, 1.0]])
    return warp_affine(crop, (dst @ np.linalg.inv(src))[:2], size)


@numpy_compatible
def normalise_crop(uv_crop: torch.Tensor, size: int = 512) -> torch.Tensor:
    """Crop pixels -> [-1, 1] (the crop's edges are +-1)."""
    return 2 * uv_crop / size - 1


@numpy_compatible
def denormalise_crop(x: torch.Tensor, size: int = 512) -> torch.Tensor:
    """[-1, 1] -> crop pixels."""
    return (x + 1) * size / 2


def world_to_crop(X: torch.Tensor, K: torch.Tensor, C: torch.Tensor, box: torch.Tensor, size: int = 512,
                  R: torch.Tensor | None = None):
    """World points (..., N, 3) -> H_b(Proj(X)) in normalised crop coordinates (..., N, 2); torch,
    differentiable, batch dims broadcast (K (..., 3, 3), C (..., 3), box (..., 4), R (..., 3, 3) or None
    for the identity). Normalised coordinates do not depend on `size`."""
    return normalise_crop(crop_points(project(X, K, C, R), box, size), size)


def cell_centres(n: int, dtype=None, device=None) -> torch.Tensor:
    """Normalised coordinates of the centres of n equal cells across [-1, 1] (a heatmap's grid)."""
    return (2 * torch.arange(n, dtype=dtype, device=device) + 1) / n - 1


def mirror_box(box, width):
    """The box (x, y, w, h) of the image flipped left-right (u -> W - u): x -> W - x - w. Numpy arrays
    and tensors with leading batch dims (box (..., 4), width (...) or a number); a new array."""
    out = box.clone() if hasattr(box, "clone") else np.array(box, np.float64)
    out[..., 0] = width - box[..., 0] - box[..., 2]
    return out


@numpy_compatible
def box_info(box: torch.Tensor, width: torch.Tensor, height: torch.Tensor) -> torch.Tensor:
    """The 4 box numbers fed to the network (after CLIFF): (..., 4) -> (..., 4).

    Normalised centre ((cx - W/2) / (W/2), (cy - H/2) / (H/2)), normalised max side max(w, h) / max(W, H)
    and aspect ratio w / h.
    """
    check_shape(box, (4,), "box")
    x, y, w, h = box.unbind(-1)
    W = torch.as_tensor(width, dtype=box.dtype)
    H = torch.as_tensor(height, dtype=box.dtype)
    cx = (x + w / 2 - W / 2) / (W / 2)
    cy = (y + h / 2 - H / 2) / (H / 2)
    return torch.stack([cx, cy, torch.maximum(w, h) / torch.maximum(W, H), w / h.clamp_min(1e-6)], -1)
