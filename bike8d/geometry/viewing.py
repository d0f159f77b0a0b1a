"""What a camera-aware network reads and predicts about the view of a box (SPEC §1 "Any camera").

A crop cut from anywhere in any camera's image does not say by itself where it was seen from: a
bicycle off the image centre looks turned although its pose relative to the viewing ray is the same,
and its size in pixels means a distance only through the focal length. So, after CLIFF (Li et al.
2022) and allocentric pose estimation (Kundu et al. 2018):

- **view_info** (the network's box numbers): the box centre relative to the principal point and its
  side, both over the focal length; the aspect ratio; the viewing ray's elevation and the camera's
  roll (gravity in the image, from R); whether the box touches the image border (truncation).
- **ray yaw** psi: the bearing of the ray through the box centre on the ground plane, atan2(d_x, d_z)
  of its world direction d; 0 for a bicycle on the optical axis of the paper's camera. The body's yaw is
  learnt **allocentrically**, theta_y - psi: the same view of a bicycle gives the same number wherever
  it is in the frame. (theta_x, theta_z are small tilts from gravity, read with the elevation and roll.)
- **translation code** (du, dv, log q): the ground keypoint's image position relative to the box
  centre in box sides, and q = z_c s / f, its camera depth times the box side over the focal length
  (about the bicycle's size in metres, whatever the distance and lens). decode_translation turns it
  back into the world position T = C + R^T z_c K^-1 (u, v, 1).
"""

from __future__ import annotations

import math

import torch

from bike8d.geometry._backend import numpy_compatible
from bike8d.geometry.camera import project, rays, to_camera
from bike8d.geometry.crop import border_sides

VIEW_INFO_DIM = 7
LOG_Q_RANGE = (math.log(0.3), math.log(6.0))  # q = z s / f, metres: a truncated child's bike .. a tandem
UV_RANGE = 1.0  # |du|, |dv| of the ground keypoint from the box centre, box sides


def _box_centre_side(box: torch.Tensor):
    x, y, w, h = box.unbind(-1)
    return x + w / 2, y + h / 2, torch.maximum(w, h)


@numpy_compatible
def box_rays(box: torch.Tensor, K: torch.Tensor, R: torch.Tensor | None = None) -> torch.Tensor:
    """World unit rays (..., 3) through the centres of boxes (..., 4)."""
    cx, cy, _ = _box_centre_side(box)
    return rays(torch.stack([cx, cy], -1)[..., None, :], K, R)[..., 0, :]


@numpy_compatible
def ray_yaw(box: torch.Tensor, K: torch.Tensor, R: torch.Tensor | None = None) -> torch.Tensor:
    """psi (...,) degrees: the ground-plane bearing atan2(d_x, d_z) of the ray through each box centre."""
    d = box_rays(box, K, R)
    return torch.rad2deg(torch.atan2(d[..., 0], d[..., 2]))


@numpy_compatible
def view_info(box: torch.Tensor, K: torch.Tensor, R: torch.Tensor, size: torch.Tensor) -> torch.Tensor:
    """The camera-aware box numbers (..., VIEW_INFO_DIM) of boxes (..., 4) seen by cameras K, R
    (..., 3, 3) in images of size (..., 2) = (W, H); see the module docstring for their order."""
    batch = box.shape[:-1]
    K, R, size = K.expand(*batch, 3, 3), R.expand(*batch, 3, 3), size.expand(*batch, 2)
    cx, cy, s = _box_centre_side(box)
    fx, fy = K[..., 0, 0], K[..., 1, 1]
    x, y, w, h = box.unbind(-1)
    d = box_rays(box, K, R)  # (..., 3) world
    elevation = torch.asin((-d[..., 1]).clamp(-1, 1))  # radians, up is -Y
    g = (R @ torch.tensor([0.0, 1.0, 0.0], dtype=R.dtype, device=R.device)[..., None])[..., 0]  # world down
    roll = torch.atan2(g[..., 0], g[..., 1])  # radians; 0 for a level camera
    W, H = size.to(box.dtype).unbind(-1)
    left, top, right, bottom = border_sides(x, y, w, h, W, H)
    truncated = (left | top | right | bottom).to(box.dtype)
    return torch.stack([(cx - K[..., 0, 2]) / fx, (cy - K[..., 1, 2]) / fy, 4 * s / fx,
                        w / h.clamp_min(1e-6), elevation, roll, truncated], -1)


def _log_q_terms(dtype, device):
    lo, hi = LOG_Q_RANGE
    return torch.tensor((lo + hi) / 2, dtype=dtype, device=device), torch.tensor((hi - lo) / 2, dtype=dtype,
                                                                                  device=device)


@numpy_compatible
def encode_translation(T: torch.Tensor, K: torch.Tensor, C: torch.Tensor, R: torch.Tensor,
                       box: torch.Tensor) -> torch.Tensor:
    """World ground-keypoint positions (..., 3) -> normalised codes (..., 3): (du, dv) / UV_RANGE and
    (log q - centre) / half-range of LOG_Q_RANGE (the targets of a camera-aware translation head)."""
    cx, cy, s = _box_centre_side(box)
    uv = project(T[..., None, :], K, C, R)[..., 0, :]
    z = to_camera(T[..., None, :], C, R)[..., 0, 2]
    mid, half = _log_q_terms(T.dtype, T.device)
    q = z.clamp_min(1e-6) * s / K[..., 0, 0]
    return torch.stack([(uv[..., 0] - cx) / s / UV_RANGE, (uv[..., 1] - cy) / s / UV_RANGE,
                        (torch.log(q) - mid) / half], -1)


@numpy_compatible
def decode_translation(code: torch.Tensor, K: torch.Tensor, C: torch.Tensor, R: torch.Tensor,
                       box: torch.Tensor) -> torch.Tensor:
    """encode_translation's inverse: normalised codes (..., 3) -> world positions (..., 3)."""
    cx, cy, s = _box_centre_side(box)
    mid, half = _log_q_terms(code.dtype, code.device)
    u = cx + code[..., 0] * UV_RANGE * s
    v = cy + code[..., 1] * UV_RANGE * s
    z = torch.exp(code[..., 2] * half + mid) * K[..., 0, 0] / s
    ray = torch.stack([u, v, torch.ones_like(u)], -1)[..., None, :] @ torch.linalg.inv(K).transpose(-1, -2)
    Xc = z[..., None] * ray[..., 0, :]  # (..., 3) camera frame (ray has z = 1)
    return (Xc[..., None, :] @ R)[..., 0, :] + C  # R^T Xc + C
