"""The pinhole camera (SPEC §1): world X right, Y down, Z forward; camera axes = world axes.

    u = fx (X - Cx) / (Z - Cz) + cx,    v = fy (Y - Cy) / (Z - Cz) + cy

Pixel coordinates are COCO's: pixel (i, j) covers [i, i+1) x [j, j+1).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from bike8d.geometry._backend import check_shape, numpy_compatible

DEFAULT_SIZE = 512
DEFAULT_K = np.array([[800.0, 0.0, 256.0], [0.0, 800.0, 256.0], [0.0, 0.0, 1.0]])
DEFAULT_C = np.array([0.0, -0.75, -12.0])


@dataclass(frozen=True)
class Camera:
    """Intrinsics K (3, 3), centre C (3,) in the world, image width and height in pixels."""

    K: np.ndarray = field(default_factory=lambda: DEFAULT_K.copy())
    C: np.ndarray = field(default_factory=lambda: DEFAULT_C.copy())
    width: int = DEFAULT_SIZE
    height: int = DEFAULT_SIZE

    @classmethod
    def default(cls, width: int = DEFAULT_SIZE, height: int | None = None) -> Camera:
        """The SPEC camera, its intrinsics scaled from 512 x 512 to the given size."""
        height = width if height is None else height
        K = DEFAULT_K.copy()
        K[0] *= width / DEFAULT_SIZE
        K[1] *= height / DEFAULT_SIZE
        return cls(K=K, C=DEFAULT_C.copy(), width=width, height=height)

    def to_json(self) -> dict:
        return {"K": self.K.tolist(), "C": self.C.tolist()}

    @classmethod
    def from_json(cls, d: dict, width: int, height: int) -> Camera:
        return cls(K=np.asarray(d["K"], float), C=np.asarray(d["C"], float), width=width, height=height)


@numpy_compatible
def project(X: torch.Tensor, K: torch.Tensor, C: torch.Tensor) -> torch.Tensor:
    """Project world points to pixels.

    Args:
        X: (..., N, 3) world points, metres.
        K: (3, 3) or (..., 3, 3) intrinsics.
        C: (3,) or (..., 3) camera centre in the world.
    Returns:
        (..., N, 2) pixel coordinates (u, v).
    """
    check_shape(X, (3,), "X")
    check_shape(K, (3, 3), "K")
    check_shape(C, (3,), "C")
    Xc = X - C.to(X.dtype).unsqueeze(-2)  # (..., N, 3)
    uvw = Xc @ K.to(X.dtype).transpose(-1, -2)  # (..., N, 3)
    return uvw[..., :2] / uvw[..., 2:3]


@numpy_compatible
def depth(X: torch.Tensor, C: torch.Tensor) -> torch.Tensor:
    """Camera-frame depth Z - Cz of world points. (..., N, 3) -> (..., N)."""
    return X[..., 2] - C.to(X.dtype)[..., None, 2]


def inside_image(uv: np.ndarray, width: int, height: int) -> np.ndarray:
    """(..., 2) pixels -> bool (...): inside [0, width) x [0, height)."""
    uv = np.asarray(uv)
    return (uv[..., 0] >= 0) & (uv[..., 0] < width) & (uv[..., 1] >= 0) & (uv[..., 1] < height)
