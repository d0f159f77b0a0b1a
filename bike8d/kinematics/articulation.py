"""Forward kinematics of the articulated bicycle (SPEC §3): articulation, reposing, heading.

Pure, batched and differentiable (torch, float32/float64); numpy arrays work too (float64 out).
Shapes: canonical keypoints `kc` (..., 11, 3) in the body frame at zero articulation; poses
(..., 8) in `PARAMS` order, degrees and metres.
"""

from __future__ import annotations

import numpy as np
import torch

from bike8d.geometry._backend import check_shape, numpy_compatible
from bike8d.geometry.rotation import axis_angle_matrix, euler_xyz_from_matrix, euler_xyz_to_matrix
from bike8d.kinematics.keypoints import (
    FLIP_PERMUTATION,
    FRONT_WHEEL_CENTER,
    NUM_KEYPOINTS,
    PEDAL_AXLE,
    PEDALLED,
    REAR_WHEEL_CENTER,
    STEERED,
    STEERING_AXIS_1,
    STEERING_AXIS_2,
)
from bike8d.kinematics.pose import NUM_PARAMS, ROTATION, THETA_P, THETA_S, TRANSLATION, wrap_deg


def _check(kc: torch.Tensor, pose: torch.Tensor) -> None:
    check_shape(kc, (NUM_KEYPOINTS, 3), "kc")
    check_shape(pose, (NUM_PARAMS,), "pose")


@numpy_compatible
def steering_axis(kc: torch.Tensor) -> torch.Tensor:
    """Unit steering axis a_s = (k3 - k4) / |k3 - k4|, pointing up the head tube. (..., 11, 3) -> (..., 3)."""
    a = kc[..., STEERING_AXIS_1, :] - kc[..., STEERING_AXIS_2, :]
    return a / a.norm(dim=-1, keepdim=True)


@numpy_compatible
def articulation_transforms(kc: torch.Tensor, pose: torch.Tensor) -> dict[str, torch.Tensor]:
    """Body-frame 4 x 4 rigid transforms of the three parts for a pose.

    'body' is the identity, 'steering' rotates by theta_s about the line through keypoint 3 along
    a_s, 'crank' rotates by theta_p about the line through keypoint 7 along +z. Meshes and keypoints
    articulated with these always agree. Returns {part: (..., 4, 4)}.
    """
    _check(kc, pose)
    batch = torch.broadcast_shapes(kc.shape[:-2], pose.shape[:-1])
    dtype = torch.promote_types(kc.dtype, pose.dtype)
    kc, pose = kc.to(dtype).expand(*batch, -1, -1), pose.to(dtype).expand(*batch, -1)

    def about(R: torch.Tensor, pivot: torch.Tensor) -> torch.Tensor:
        M = torch.zeros(*batch, 4, 4, dtype=dtype, device=kc.device)
        M[..., :3, :3] = R
        M[..., :3, 3] = pivot - (R @ pivot[..., None])[..., 0]
        M[..., 3, 3] = 1
        return M

    Rs = axis_angle_matrix(steering_axis(kc), pose[..., THETA_S])
    z = torch.zeros_like(kc[..., 0, :])
    z[..., 2] = 1
    Rp = axis_angle_matrix(z, pose[..., THETA_P])
    eye = torch.eye(4, dtype=dtype, device=kc.device).expand(*batch, 4, 4)
    return {
        "body": eye,
        "steering": about(Rs, kc[..., STEERING_AXIS_1, :]),
        "crank": about(Rp, kc[..., PEDAL_AXLE, :]),
    }


@numpy_compatible
def body_transform(pose: torch.Tensor) -> torch.Tensor:
    """Body frame -> world, X = R p + T, as (..., 4, 4)."""
    check_shape(pose, (NUM_PARAMS,), "pose")
    M = torch.zeros(*pose.shape[:-1], 4, 4, dtype=pose.dtype, device=pose.device)
    M[..., :3, :3] = euler_xyz_to_matrix(pose[..., list(ROTATION)])
    M[..., :3, 3] = pose[..., list(TRANSLATION)]
    M[..., 3, 3] = 1
    return M


@numpy_compatible
def articulate(kc: torch.Tensor, pose: torch.Tensor) -> torch.Tensor:
    """Apply steering and pedal articulation in the body frame. -> (..., 11, 3), body frame."""
    T = articulation_transforms(kc, pose)
    kc = kc.to(T["body"].dtype).expand(*T["body"].shape[:-2], -1, -1)
    out = kc.clone()
    for part, idx in (("steering", list(STEERED)), ("crank", list(PEDALLED))):
        M = T[part]
        out[..., idx, :] = kc[..., idx, :] @ M[..., :3, :3].transpose(-1, -2) + M[..., None, :3, 3]
    return out


@numpy_compatible
def repose(kc: torch.Tensor, pose: torch.Tensor) -> torch.Tensor:
    """Canonical keypoints -> world keypoints: articulation, then X = R p + T (SPEC §3).

    Args:
        kc: (..., 11, 3) canonical keypoints, body frame, metres.
        pose: (..., 8) pose, degrees and metres.
    Returns:
        (..., 11, 3) world keypoints.
    """
    k = articulate(kc, pose)  # (..., 11, 3)
    pose = pose.to(k.dtype)
    R = euler_xyz_to_matrix(pose[..., list(ROTATION)])  # (..., 3, 3)
    return k @ R.transpose(-1, -2) + pose[..., None, list(TRANSLATION)]


@numpy_compatible
def heading(kc: torch.Tensor, pose: torch.Tensor) -> torch.Tensor:
    """Travel direction h = R Rot(a_s, theta_s) (1, 0, 0), a unit world vector (..., 3) (SPEC §3)."""
    _check(kc, pose)
    dtype = torch.promote_types(kc.dtype, pose.dtype)
    kc, pose = kc.to(dtype), pose.to(dtype)
    Rs = axis_angle_matrix(steering_axis(kc), pose[..., THETA_S])  # (..., 3, 3)
    R = euler_xyz_to_matrix(pose[..., list(ROTATION)])
    h = (R @ Rs)[..., :, 0]
    return h / h.norm(dim=-1, keepdim=True)


@numpy_compatible
def heading_deg(h: torch.Tensor) -> torch.Tensor:
    """Heading angle on the ground plane, atan2(-h_z, h_x) in degrees. (..., 3) -> (...)."""
    return torch.rad2deg(torch.atan2(-h[..., 2], h[..., 0]))


@numpy_compatible
def mirror_canonical(kc: torch.Tensor) -> torch.Tensor:
    """The canonical keypoints (..., 11, 3) of a bicycle's mirror image (pose: pose.mirror_pose).

    The mirror z -> -z of the body frame trades the left and right parts (FLIP_PERMUTATION); the pedals
    then also turn half a turn about the crank axis (x, y reflected through the axle), so that at zero
    articulation the right pedal is forward again (SPEC §3): mirror_pose's theta_p + 180 turns them back.
    repose(mirror_canonical(kc), mirror_pose(p)) = M repose(kc, p), renamed (M: x -> -x)."""
    out = kc[..., list(FLIP_PERMUTATION), :] * kc.new_tensor([1.0, 1.0, -1.0])
    axle = out[..., PEDAL_AXLE : PEDAL_AXLE + 1, :2]
    out[..., list(PEDALLED), :2] = 2 * axle - out[..., list(PEDALLED), :2]
    return out


def mirror_across(kc: torch.Tensor, pose: torch.Tensor, normal: torch.Tensor) -> tuple[torch.Tensor, ...]:
    """The bicycle mirrored across the plane through its ground point T with unit normal `normal`, as a
    bicycle again: (canonical keypoints (B, 11, 3), pose (B, 8)); `normal` (B, 3), world.

    The reflection P = I - 2 n n^T of a posed bicycle is a bicycle with its left and right parts traded
    (mirror_canonical): body rotation P R M_b (M_b: z -> -z of the body frame; a proper rotation again),
    the steering the other way (-theta_s), the pedals half a turn on (theta_p + 180), T unchanged. So
    repose(kc', pose') = P (repose(kc, pose) - T) + T, renamed by FLIP_PERMUTATION. With the normal along
    the line of sight it is the depth ambiguity of a distant view -- a bicycle riding towards the camera
    read as one riding away -- which moves no keypoint far in the image. (pose.mirror_pose is the case
    n = x with T reflected too.) Not differentiable (the angles are read back from the matrix)."""
    n = normal / normal.norm(dim=-1, keepdim=True)
    P = torch.eye(3, dtype=pose.dtype, device=pose.device) - 2 * n[:, :, None] * n[:, None, :]
    Mb = torch.diag(pose.new_tensor([1.0, 1.0, -1.0]))
    R = P @ euler_xyz_to_matrix(pose[:, list(ROTATION)]) @ Mb
    out = pose.clone()
    angles = np.array([euler_xyz_from_matrix(r) for r in R.detach().cpu().double().numpy()]).reshape(-1, 3)
    out[:, list(ROTATION)] = torch.as_tensor(angles, dtype=pose.dtype, device=pose.device)
    out[:, THETA_S] = -pose[:, THETA_S]
    out[:, THETA_P] = wrap_deg(pose[:, THETA_P] + 180.0)
    return mirror_canonical(kc), out


@numpy_compatible
def wheel_rims(kc: torch.Tensor, pose: torch.Tensor, n: int = 36) -> torch.Tensor:
    """Points on both wheels' outer edges, world frame: (..., 2 n, 3), rear wheel first. Each wheel is a
    circle about its hub in the bicycle's plane (body x-y), of the hub's height over the ground as radius
    (the wheels touch the ground plane y = 0, SPEC §1); the front wheel's circle is not turned with the
    steering, which moves its outline by a few per cent of the wheel at most."""
    check_shape(kc, (NUM_KEYPOINTS, 3), "kc")
    k = articulate(kc, pose)
    a = torch.arange(n, dtype=k.dtype, device=k.device) * (2 * np.pi / n)
    ring = torch.stack([torch.cos(a), torch.sin(a), torch.zeros_like(a)], -1)  # (n, 3)
    rims = []
    for hub in (REAR_WHEEL_CENTER, FRONT_WHEEL_CENTER):
        c = k[..., hub, :]  # (..., 3)
        r = (-c[..., 1]).clamp_min(0)[..., None, None]  # y is down: the hub's height
        rims.append(c[..., None, :] + r * ring)
    body = torch.cat(rims, -2)
    pose = pose.to(k.dtype)
    R = euler_xyz_to_matrix(pose[..., list(ROTATION)])
    return body @ R.transpose(-1, -2) + pose[..., None, list(TRANSLATION)]
