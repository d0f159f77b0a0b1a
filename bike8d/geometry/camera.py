"""The pinhole camera (SPEC §1): world X right, Y down, Z forward; a camera is {K, C, R}.

    x_c = R (X - C),    u = fx x_c / z_c + cx,    v = fy y_c / z_c + cy

R (world -> camera; camera axes x right, y down, z forward) is the identity for the paper's camera,
whose axes are the world's. Pixel coordinates are COCO's: pixel (i, j) covers [i, i+1) x [j, j+1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from bike8d.geometry._backend import check_shape, numpy_compatible

DEFAULT_SIZE = 512
DEFAULT_K = np.array([[800.0, 0.0, 256.0], [0.0, 800.0, 256.0], [0.0, 0.0, 1.0]])
DEFAULT_C = np.array([0.0, -0.75, -12.0])
MIRROR = np.diag([-1.0, 1.0, 1.0])  # x -> -x: the world and camera of a horizontally flipped image


def mirror_camera(K, C, R, width):
    """The camera of the image flipped left-right (u -> W - u), in the world mirrored by MIRROR:
    cx -> W - cx (and the skew's sign), C -> M C, R -> M R M. Works on numpy arrays and tensors with
    leading batch dims (K (..., 3, 3), C (..., 3), R (..., 3, 3), width (...) or a number)."""
    K, C, R = K.clone() if hasattr(K, "clone") else np.array(K, float), C * 1.0, R * 1.0
    K[..., 0, 2] = width - K[..., 0, 2]
    K[..., 0, 1] = -K[..., 0, 1]
    C[..., 0] = -C[..., 0]
    R[..., 0, :] = -R[..., 0, :]  # M R M: row 0 and column 0 change sign (their shared entry twice)
    R[..., :, 0] = -R[..., :, 0]
    return K, C, R


@dataclass(frozen=True)
class Camera:
    """Intrinsics K (3, 3), centre C (3,) in the world, rotation R (3, 3) world -> camera, image size."""

    K: np.ndarray = field(default_factory=lambda: DEFAULT_K.copy())
    C: np.ndarray = field(default_factory=lambda: DEFAULT_C.copy())
    width: int = DEFAULT_SIZE
    height: int = DEFAULT_SIZE
    R: np.ndarray = field(default_factory=lambda: np.eye(3))

    @property
    def axis(self) -> np.ndarray:
        """The optical axis (camera +z) in the world, (3,)."""
        return np.asarray(self.R, float)[2]

    @classmethod
    def default(cls, width: int = DEFAULT_SIZE, height: int | None = None) -> Camera:
        """The SPEC camera, its intrinsics scaled from 512 x 512 to the given size."""
        return cls.spec_scaled(width, height)

    @classmethod
    def spec_scaled(cls, width: int = DEFAULT_SIZE, height: int | None = None) -> Camera:
        """The SPEC camera with fx scaled by width / 512 and fy by height / 512: what a fixed-camera
        network was trained in, any image being resized to its square input."""
        height = width if height is None else height
        K = DEFAULT_K.copy()
        K[0] *= width / DEFAULT_SIZE
        K[1] *= height / DEFAULT_SIZE
        return cls(K=K, C=DEFAULT_C.copy(), width=width, height=height)

    def to_json(self, digits: int | None = None) -> dict:
        """SPEC §5 `camera`: K and C, and R only when it is not the identity."""
        r = (lambda a: np.round(np.asarray(a, float), digits).tolist()) if digits else (lambda a: a.tolist())
        out = {"K": r(self.K), "C": r(self.C)}
        if not np.array_equal(np.asarray(self.R, float), np.eye(3)):
            out["R"] = r(self.R)
        return out

    @classmethod
    def from_json(cls, d: dict, width: int, height: int) -> Camera:
        R = np.eye(3) if d.get("R") is None else np.asarray(d["R"], float)
        return cls(K=np.asarray(d["K"], float), C=np.asarray(d["C"], float), width=width, height=height, R=R)

    def to_camera(self, X: np.ndarray) -> np.ndarray:
        """World points (..., 3) -> camera coordinates R (X - C)."""
        return (np.asarray(X, float) - np.asarray(self.C, float)) @ np.asarray(self.R, float).T


def spec_cameras(camera: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """A batch's cameras (K, C, R, size) replaced by the SPEC camera scaled to each image's size: what a
    fixed-camera network assumes."""
    size = camera["size"].cpu().numpy()
    K = np.stack([Camera.spec_scaled(int(w), int(h)).K for w, h in size])
    dt, dev = camera["K"].dtype, camera["K"].device
    return {**camera, "K": torch.as_tensor(K, dtype=dt, device=dev),
            "C": torch.as_tensor(DEFAULT_C, dtype=dt, device=dev).expand(len(size), 3),
            "R": torch.eye(3, dtype=dt, device=dev).expand(len(size), 3, 3)}


def camera_rotation(yaw_deg: float, pitch_deg: float, roll_deg: float) -> np.ndarray:
    """World -> camera rotation (3, 3) of a camera turned by yaw about the vertical, pitched down by
    pitch (negative: up) and rolled about its optical axis (SPEC §1: x right, y down, z forward)."""
    cam_to_world = Rotation.from_euler("YXZ", [yaw_deg, -pitch_deg, roll_deg], degrees=True).as_matrix()
    return cam_to_world.T


def fov_intrinsics(hfov_deg: float, width: int, height: int) -> np.ndarray:
    """K (3, 3) of square pixels, principal point at the image centre, horizontal field of view hfov_deg
    (in (0, 180); callers check user input)."""
    f = (width / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
    return np.array([[f, 0.0, width / 2.0], [0.0, f, height / 2.0], [0.0, 0.0, 1.0]])


@numpy_compatible
def to_camera(X: torch.Tensor, C: torch.Tensor, R: torch.Tensor | None = None) -> torch.Tensor:
    """World points (..., N, 3) -> camera coordinates R (X - C) (..., N, 3); R None is the identity."""
    Xc = X - C.to(X.dtype).unsqueeze(-2)  # (..., N, 3)
    return Xc if R is None else Xc @ R.to(X.dtype).transpose(-1, -2)


@numpy_compatible
def project(X: torch.Tensor, K: torch.Tensor, C: torch.Tensor, R: torch.Tensor | None = None) -> torch.Tensor:
    """Project world points to pixels.

    Args:
        X: (..., N, 3) world points, metres.
        K: (3, 3) or (..., 3, 3) intrinsics.
        C: (3,) or (..., 3) camera centre in the world.
        R: (3, 3) or (..., 3, 3) world -> camera rotation; None is the identity (the paper's camera).
    Returns:
        (..., N, 2) pixel coordinates (u, v).
    """
    check_shape(X, (3,), "X")
    check_shape(K, (3, 3), "K")
    check_shape(C, (3,), "C")
    if R is not None:
        check_shape(R, (3, 3), "R")
    uvw = to_camera(X, C, R) @ K.to(X.dtype).transpose(-1, -2)  # (..., N, 3)
    return uvw[..., :2] / uvw[..., 2:3]


@numpy_compatible
def retarget_translation(T: torch.Tensor, K_train: torch.Tensor, K: torch.Tensor, C: torch.Tensor
                         ) -> torch.Tensor:
    """Re-read translations (..., 3) regressed for the intrinsics K_train as if seen through K (the same
    centre C, R = I, the same pixel): the ground keypoint keeps its pixel, and its depth scales by the
    focal-length ratio (fx + fy) / (fx_train + fy_train) -- an object of the same apparent size is
    farther for a longer focal length. K_train, K (3, 3) or (..., 3, 3); C (3,) or (..., 3)."""
    K, Kt = K.to(T.dtype), K_train.to(T.dtype)
    Xc = T - C
    uv1 = (Kt @ Xc[..., None])[..., 0]
    uv = uv1[..., :2] / uv1[..., 2:3]
    z = Xc[..., 2] * (K[..., 0, 0] + K[..., 1, 1]) / (Kt[..., 0, 0] + Kt[..., 1, 1])
    x = (uv[..., 0] - K[..., 0, 2]) * z / K[..., 0, 0]
    y = (uv[..., 1] - K[..., 1, 2]) * z / K[..., 1, 1]
    return torch.stack([x, y, z], -1) + C


@numpy_compatible
def depth(X: torch.Tensor, C: torch.Tensor, R: torch.Tensor | None = None) -> torch.Tensor:
    """Camera-frame depth z_c of world points (Z - Cz for the identity R). (..., N, 3) -> (..., N)."""
    if R is None:
        return X[..., 2] - C.to(X.dtype)[..., None, 2]
    return to_camera(X, C, R)[..., 2]


@numpy_compatible
def rays(uv: torch.Tensor, K: torch.Tensor, R: torch.Tensor | None = None) -> torch.Tensor:
    """Unit viewing rays in the world through pixels (..., N, 2) -> (..., N, 3) (R^T K^-1 [u, v, 1])."""
    one = torch.ones_like(uv[..., :1])
    d = torch.cat([uv, one], -1) @ torch.linalg.inv(K.to(uv.dtype)).transpose(-1, -2)  # (..., N, 3)
    if R is not None:
        d = d @ R.to(uv.dtype)  # camera -> world: R^T d, row vectors
    return d / d.norm(dim=-1, keepdim=True)


def inside_image(uv: np.ndarray, width: int, height: int) -> np.ndarray:
    """(..., 2) pixels -> bool (...): inside [0, width) x [0, height)."""
    uv = np.asarray(uv)
    return (uv[..., 0] >= 0) & (uv[..., 0] < width) & (uv[..., 1] >= 0) & (uv[..., 1] < height)
