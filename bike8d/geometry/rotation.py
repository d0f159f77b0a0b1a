"""Rotations (SPEC §2): the body rotation and rotations about an axis, batched and differentiable."""

from __future__ import annotations

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from bike8d.geometry._backend import check_shape, numpy_compatible


@numpy_compatible
def axis_angle_matrix(axis: torch.Tensor, angle_deg: torch.Tensor) -> torch.Tensor:
    """Rotation by `angle_deg` about `axis` (right-hand rule), Rodrigues' formula.

    Args:
        axis: (..., 3), any non-zero length (normalised here).
        angle_deg: (...) degrees.
    Returns:
        (..., 3, 3) rotation matrices.

    >>> import numpy as np
    >>> np.round(axis_angle_matrix(np.array([0.0, 0, 1]), np.array(90.0)) @ [1, 0, 0], 6)
    array([0., 1., 0.])
    """
    check_shape(axis, (3,), "axis")
    k = axis / axis.norm(dim=-1, keepdim=True)
    a = torch.deg2rad(angle_deg).to(k.dtype)[..., None, None]
    kx, ky, kz = k.unbind(-1)
    zero = torch.zeros_like(kx)
    Kx = torch.stack([zero, -kz, ky, kz, zero, -kx, -ky, kx, zero], -1).reshape(*k.shape[:-1], 3, 3)
    eye = torch.eye(3, dtype=k.dtype, device=k.device).expand_as(Kx)
    return eye + torch.sin(a) * Kx + (1 - torch.cos(a)) * (Kx @ Kx)


def _elementary(angle_deg: torch.Tensor, axis: int) -> torch.Tensor:
    a = torch.deg2rad(angle_deg)
    c, s = torch.cos(a), torch.sin(a)
    o, z = torch.ones_like(a), torch.zeros_like(a)
    if axis == 0:
        m = [o, z, z, z, c, -s, z, s, c]
    elif axis == 1:
        m = [c, z, s, z, o, z, -s, z, c]
    else:
        m = [c, -s, z, s, c, z, z, z, o]
    return torch.stack(m, -1).reshape(*a.shape, 3, 3)


@numpy_compatible
def euler_xyz_to_matrix(angles_deg: torch.Tensor) -> torch.Tensor:
    """Body rotation R = Rz(theta_z) Ry(theta_y) Rx(theta_x): extrinsic x, then y, then z (SPEC §2).

    Equals `scipy.spatial.transform.Rotation.from_euler("xyz", angles, degrees=True).as_matrix()`.

    Args:
        angles_deg: (..., 3) = (theta_x, theta_y, theta_z) in degrees.
    Returns:
        (..., 3, 3).
    """
    check_shape(angles_deg, (3,), "angles_deg")
    tx, ty, tz = angles_deg.unbind(-1)
    return _elementary(tz, 2) @ _elementary(ty, 1) @ _elementary(tx, 0)


@numpy_compatible
def rotation_angle_deg(Ra: torch.Tensor, Rb: torch.Tensor) -> torch.Tensor:
    """Geodesic angle between rotations, arccos((trace(Ra^T Rb) - 1) / 2), degrees. (..., 3, 3) -> (...)."""
    c = ((Ra.transpose(-1, -2) @ Rb).diagonal(dim1=-2, dim2=-1).sum(-1) - 1) / 2
    return torch.rad2deg(torch.arccos(c.clamp(-1.0, 1.0)))


def euler_xyz_from_matrix(R) -> np.ndarray:
    """R (3, 3) -> (theta_x, theta_y, theta_z) degrees with R = Rz Ry Rx (SPEC §2).

    scipy returns theta_y in [-90, 90]; the equivalent (theta_x + 180, 180 - theta_y, theta_z + 180) is
    taken when it has the smaller |theta_x|, |theta_z| — the SPEC domains keep those within 5 degrees
    while theta_y covers the full turn.
    """
    a = Rotation.from_matrix(np.asarray(R, float)).as_euler("xyz", degrees=True)  # (3,)
    wrap = lambda d: (d + 180.0) % 360.0 - 180.0
    b = wrap(np.array([a[0] + 180.0, 180.0 - a[1], a[2] + 180.0]))
    a = wrap(a)
    return b if b[0] ** 2 + b[2] ** 2 < a[0] ** 2 + a[2] ** 2 else a
