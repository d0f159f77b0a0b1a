"""The crop I_b around a box (SPEC §4) and the box information fed to the network.

For box b = [x, y, w, h]: s = max(w, h), centre (x + w/2, y + h/2),

    H_b(u, v) = ((u - cx_b + s/2) S / s, (v - cy_b + s/2) S / s)

The crop image is the same affine map of the image (zeros outside), so pixels and keypoints
always agree. Normalised crop coordinates are 2 u' / S - 1.

The perspective crop (a camera-aware network's `model.perspective_crop`, past SPEC; after Yu et al.
2021, perspective crop layers) replaces H_b by the homography P_b = K_v R_v K^-1 of a virtual camera
at the same centre, turned to look along the ray through the box centre (pan about the camera's y, then
tilt about its x: mirror-symmetric, so a flipped image's crop is the flipped crop) with square pixels
and its focal length set so that the box's wider extent fills S. A bicycle far off the optical axis is
then seen as from a camera pointed at it, not through a stretched piece of the image plane. On the axis
(box centre at the principal point, square pixels) P_b is H_b. Functions taking `K=` use P_b.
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
def crop_camera(box: torch.Tensor, K: torch.Tensor, size: int = 512) -> tuple[torch.Tensor, torch.Tensor]:
    """The virtual camera of P_b (module docstring): boxes (..., 4) and intrinsics (..., 3, 3) -> its
    intrinsics K_v (..., 3, 3), in crop pixels, and its turn R_v (..., 3, 3) from the camera's frame.
    Seen through (K_v, C, R_v R) a world point lands where P_b puts its image point, so the affine crop of
    the box [0, 0, S, S] (the identity) with that camera is the perspective crop (`as_crop_camera`)."""
    check_shape(box, (4,), "box")
    K = K.to(box.dtype)
    cx, cy, s = _box_terms(box)
    one, zero = torch.ones_like(cx), torch.zeros_like(cx)
    K_inv = torch.linalg.inv(K)
    d = (K_inv @ torch.stack([cx, cy, one], -1)[..., None])[..., 0]  # (..., 3)
    dx, dy = d[..., 0] / d[..., 2], d[..., 1] / d[..., 2]
    n = torch.sqrt(1 + dx**2)
    m = torch.sqrt(dy**2 + n**2)
    cp, sp, ct, st = 1 / n, dx / n, n / m, dy / m  # pan, tilt: cos, sin
    pan = torch.stack([torch.stack([cp, zero, -sp], -1), torch.stack([zero, one, zero], -1),
                       torch.stack([sp, zero, cp], -1)], -2)  # Ry(-pan): the ray's x to 0
    tilt = torch.stack([torch.stack([one, zero, zero], -1), torch.stack([zero, ct, -st], -1),
                        torch.stack([zero, st, ct], -1)], -2)  # Rx(tilt): then its y to 0
    R_v = tilt @ pan

    def intrinsics(f):  # square pixels, the principal point at the crop's centre
        return torch.stack([torch.stack([f, zero, one * size / 2], -1),
                            torch.stack([zero, f, one * size / 2], -1),
                            torch.stack([zero, zero, one], -1)], -2)

    f0 = (K[..., 0, 0] + K[..., 1, 1]) / 2 * size / s
    x, y, w, h = box.unbind(-1)
    mids = torch.stack([torch.stack([x, cy], -1), torch.stack([x + w, cy], -1),
                        torch.stack([cx, y], -1), torch.stack([cx, y + h], -1)], -2)  # (..., 4, 2)
    e = apply_map(intrinsics(f0) @ R_v @ K_inv, mids)
    extent = torch.maximum((e[..., 1, 0] - e[..., 0, 0]).abs(), (e[..., 3, 1] - e[..., 2, 1]).abs())
    return intrinsics(f0 * size / extent), R_v


@numpy_compatible
def perspective_map(box: torch.Tensor, K: torch.Tensor, size: int = 512) -> torch.Tensor:
    """P_b = K_v R_v K^-1 (module docstring): boxes (..., 4), intrinsics (..., 3, 3) -> (..., 3, 3)
    homographies of image pixels to crop pixels (continuous coordinates)."""
    K_v, R_v = crop_camera(box, K, size)
    return K_v @ R_v @ torch.linalg.inv(K.to(K_v.dtype))


def as_crop_camera(K: torch.Tensor, R: torch.Tensor | None, box: torch.Tensor, size: int
                   ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(K, R, box) of a perspective crop as the (K_v, R_v R, [0, 0, S, S]) with which the affine crop
    functions (world_to_crop, the test-time fit, L_2Dcon) give P_b's crop coordinates; torch, batched
    (K (B, 3, 3), R (B, 3, 3) or None, box (B, 4))."""
    K_v, R_v = crop_camera(box.to(torch.float64), K.to(torch.float64), size)
    R_new = R_v if R is None else R_v @ R.to(torch.float64)
    unit = box.new_tensor([0.0, 0.0, float(size), float(size)]).expand(box.shape)
    return K_v.to(K.dtype), R_new.to(K.dtype), unit


@numpy_compatible
def apply_map(H: torch.Tensor, uv: torch.Tensor) -> torch.Tensor:
    """Homographies (..., 3, 3) applied to points (..., N, 2) -> (..., N, 2)."""
    h = torch.cat([uv, torch.ones_like(uv[..., :1])], -1) @ H.to(uv.dtype).transpose(-1, -2)
    return h[..., :2] / h[..., 2:3]


@numpy_compatible
def crop_points(uv: torch.Tensor, box: torch.Tensor, size: int = 512, K: torch.Tensor | None = None
                ) -> torch.Tensor:
    """H_b (P_b with K): image pixels (..., N, 2) -> crop pixels (..., N, 2) for boxes (..., 4), crop
    size S."""
    check_shape(uv, (2,), "uv")
    check_shape(box, (4,), "box")
    if K is not None:
        return apply_map(perspective_map(box.to(uv.dtype), K, size), uv)
    cx, cy, s = (t.to(uv.dtype)[..., None] for t in _box_terms(box))
    u = (uv[..., 0] - cx + s / 2) * size / s
    v = (uv[..., 1] - cy + s / 2) * size / s
    return torch.stack([u, v], -1)


@numpy_compatible
def uncrop_points(uv_crop: torch.Tensor, box: torch.Tensor, size: int = 512, K: torch.Tensor | None = None
                  ) -> torch.Tensor:
    """H_b^-1 (P_b^-1 with K): crop pixels (..., N, 2) -> image pixels (..., N, 2)."""
    check_shape(uv_crop, (2,), "uv_crop")
    if K is not None:
        P = perspective_map(box.to(uv_crop.dtype), K, size)
        return apply_map(torch.linalg.inv(P), uv_crop)
    cx, cy, s = (t.to(uv_crop.dtype)[..., None] for t in _box_terms(box))
    u = uv_crop[..., 0] * s / size + cx - s / 2
    v = uv_crop[..., 1] * s / size + cy - s / 2
    return torch.stack([u, v], -1)


@numpy_compatible
def carry_points(x: torch.Tensor, from_box: torch.Tensor, to_box: torch.Tensor, size: int = 512,
                 K: torch.Tensor | None = None) -> torch.Tensor:
    """Normalised coordinates (..., N, 2) of points in the crop of `from_box` -> the same image points in the
    normalised coordinates of the crop of `to_box` (boxes (..., 4); K: perspective crops' cameras)."""
    uv = uncrop_points(denormalise_crop(x, size), from_box.to(x.dtype), size, K)
    return normalise_crop(crop_points(uv, to_box.to(x.dtype), size, K), size)


def border_sides(x, y, w, h, W, H):
    """Which sides of boxes (x, y, w, h) touch the W x H image's border, within half a pixel: (left, top,
    right, bottom) booleans, numpy or torch alike (the view numbers' truncation flag, edge_context_box)."""
    return x <= 0.5, y <= 0.5, x + w >= W - 0.5, y + h >= H - 0.5


def edge_context_box(boxes, W: float, H: float, frac: float) -> np.ndarray:
    """Boxes (..., 4) [x, y, w, h] that touch the W x H image's border (border_sides) grown by `frac` box
    sides (max(w, h)) beyond each border they touch, so the crop shows where the image ends and the part
    of the bicycle it cuts off has room (model.edge_context). frac 0 returns the boxes as they are."""
    b = np.array(boxes, np.float64, copy=True)
    if frac <= 0:
        return b
    x, y, w, h = (b[..., i] for i in range(4))
    grow = frac * np.maximum(w, h)
    left, top, right, bottom = (side * grow for side in border_sides(x, y, w, h, W, H))
    return np.stack([x - left, y - top, w + left + right, h + top + bottom], -1)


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


def warp_perspective(image: np.ndarray, P: np.ndarray, size: int,
                     interpolation: int = cv2.INTER_LINEAR) -> np.ndarray:
    """image warped by the 3 x 3 homography P of continuous pixel coordinates into (size, size, ...),
    zeros outside (the half-pixel conjugation of warp_affine)."""
    shift = np.array([[1.0, 0.0, 0.5], [0.0, 1.0, 0.5], [0.0, 0.0, 1.0]])
    P_idx = np.linalg.inv(shift) @ np.asarray(P, np.float64) @ shift
    return cv2.warpPerspective(image, P_idx, (size, size), flags=interpolation,
                               borderMode=cv2.BORDER_CONSTANT, borderValue=0)


def warp_crop(image: np.ndarray, box, size: int = 512, interpolation: int = cv2.INTER_LINEAR,
              K=None) -> np.ndarray:
    """The crop image I_b: (H, W, C) or (H, W) -> (size, size, ...), zeros outside the image (exactly H_b;
    P_b with K)."""
    if K is not None:
        return warp_perspective(image, perspective_map(np.asarray(box, np.float64), K, size), size,
                                interpolation)
    return warp_affine(image, crop_matrix(box, size), size, interpolation)


def recrop(crop: np.ndarray, crop_box, box, size: int, K=None) -> np.ndarray:
    """The crop of `box` (size x size) cut from an existing crop of the larger `crop_box` (of any side):
    the affine H_box o H_crop_box^-1 (P_box o H_crop_box^-1 with K), so a cached context crop serves boxes
    that move about in it."""
    src = np.vstack([crop_matrix(crop_box, crop.shape[0]), [0.0, 0.0, 1.0]])
    if K is not None:
        dst = perspective_map(np.asarray(box, np.float64), K, size)
        return warp_perspective(crop, dst @ np.linalg.inv(src), size)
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
                  R: torch.Tensor | None = None, perspective: bool = False):
    """World points (..., N, 3) -> H_b(Proj(X)) (P_b with `perspective`) in normalised crop coordinates
    (..., N, 2); torch, differentiable, batch dims broadcast (K (..., 3, 3), C (..., 3), box (..., 4),
    R (..., 3, 3) or None for the identity). Normalised coordinates do not depend on `size`."""
    return normalise_crop(crop_points(project(X, K, C, R), box, size, K if perspective else None), size)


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
