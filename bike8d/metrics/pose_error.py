"""Per-sample error functions of the SPEC §7 protocol: pure, batched numpy, one function per metric.

Rotation and translation errors are the BOP toolkit's `re` and `te` (Hodaň et al., "BOP: Benchmark for
6D Object Pose Estimation", ECCV 2018; bop_toolkit `pose_error.py`); ADD is Hinterstoisser et al.
(ACCV 2012) over the 11 keypoints instead of model vertices; the 3D box IoU follows Objectron
(Ahmadyan et al., CVPR 2021) with an exact convex intersection volume; the 2D keypoint errors and the
crop I_b follow Corral-Soto et al. (2025), SPEC §4 and §7.
"""

from __future__ import annotations

import numpy as np

from bike8d.geometry import crop_points, depth, project, rotation_angle_deg
from bike8d.geometry.box3d import OrientedBox, box_iou, make_box
from bike8d.kinematics.pose import wrap_deg

CROP_SIZE = 512  # S of the crop I_b (SPEC §4, §7)
MIN_BOX_EXTENT = 1e-3  # metres: the keypoint box of a degenerate (flat) keypoint set is padded to this


def angle_error_deg(est, gt) -> np.ndarray:
    """Signed smallest angular difference est - gt, wrapped to [-180, 180) degrees. (...) -> (...).

    >>> float(angle_error_deg(179.0, -179.0))
    -2.0
    """
    return wrap_deg(np.asarray(est, float) - np.asarray(gt, float))


def pedal_error_sym_deg(est, gt) -> np.ndarray:
    """Pedal-crank error modulo 180 degrees (the cranks look alike after half a turn), in [0, 90]. (...)."""
    d = np.abs(angle_error_deg(est, gt))
    return np.minimum(d, 180.0 - d)


def rotation_error_deg(R_est, R_gt) -> np.ndarray:
    """BOP `re`: arccos((trace(R_est^T R_gt) - 1) / 2) in degrees. (..., 3, 3) x2 -> (...)."""
    return np.asarray(rotation_angle_deg(np.asarray(R_est, float), np.asarray(R_gt, float)))


def translation_error(T_est, T_gt) -> np.ndarray:
    """BOP `te`: |T_est - T_gt| in metres. (..., 3) x2 -> (...)."""
    return np.linalg.norm(np.asarray(T_est, float) - np.asarray(T_gt, float), axis=-1)


def ray_errors(T_est, T_gt, C) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Translation error split along the viewing ray (range) and across it, metres, and the range itself.

    The ray runs from the camera centre C to the true ground keypoint T_gt; (..., 3) x3 -> three (...):
    error . ray (a depth error, signed: > 0 is too far), |error - (error . ray) ray| (a bearing error),
    |T_gt - C|. Away from the optical axis a range error moves the point sideways in the world, so world
    t_x and t_y mix the two.
    """
    T_est, T_gt, C = (np.asarray(a, float) for a in (T_est, T_gt, C))
    ray = T_gt - C
    dist = np.linalg.norm(ray, axis=-1)
    ray = ray / dist[..., None]
    err = T_est - T_gt
    along = np.sum(err * ray, axis=-1)
    across = np.linalg.norm(err - along[..., None] * ray, axis=-1)
    return along, across, dist


def add_error(k_est, k_gt) -> np.ndarray:
    """ADD: mean over the keypoints of |k_est - k_gt|, metres, world frame. (..., 11, 3) x2 -> (...)."""
    return np.linalg.norm(np.asarray(k_est, float) - np.asarray(k_gt, float), axis=-1).mean(-1)


def keypoint_errors_2d(uv_est, uv_gt) -> np.ndarray:
    """Euclidean 2D errors in pixels. (..., 11, 2) x2 -> (..., 11)."""
    return np.linalg.norm(np.asarray(uv_est, float) - np.asarray(uv_gt, float), axis=-1)


def project_keypoints(k_world, K, C, R=None) -> np.ndarray:
    """Project world keypoints (..., 11, 3) with K (..., 3, 3), C (..., 3), R (..., 3, 3) or None (the
    identity) -> pixels (..., 11, 2).

    Points at or behind the camera plane get +inf pixels (they can never count as hits).
    """
    X, C = np.asarray(k_world, float), np.asarray(C, float)
    R = None if R is None else np.asarray(R, float)
    uv = np.asarray(project(X, np.asarray(K, float), C, R))
    behind = np.asarray(depth(X, C, R)) <= 0  # (..., 11)
    uv[behind] = np.inf
    return uv


def crop_keypoint_errors(uv_est, uv_gt, box, size: int = CROP_SIZE) -> np.ndarray:
    """2D errors in crop I_b pixels (SPEC §4; both point sets mapped by the ground-truth box).

    Args:
        uv_est, uv_gt: (..., 11, 2) image pixels. box: (..., 4) COCO [x, y, w, h] of the ground truth.
    Returns:
        (..., 11) errors in crop pixels (S = size).
    """
    box = np.asarray(box, float)
    return keypoint_errors_2d(crop_points(np.asarray(uv_est, float), box, size),
                              crop_points(np.asarray(uv_gt, float), box, size))


def box3d_iou(box3d_canonical: dict, R_gt, T_gt, R_est, T_est) -> float:
    """IoU of the instance's canonical 3D box posed by the ground-truth and by the estimated R, T (SPEC §7).

    Args:
        box3d_canonical: {"min": [3], "max": [3]} body frame, metres (SPEC §5).
        R_*: (3, 3) body rotations; T_*: (3,) world translations, metres.
    Returns:
        exact IoU in [0, 1].
    """
    return box_iou(OrientedBox.from_canonical(box3d_canonical, R_gt, T_gt),
                   OrientedBox.from_canonical(box3d_canonical, R_est, T_est))


def keypoint_box(k_world, R, T) -> OrientedBox:
    """The body-frame axis-aligned box of world keypoints (11, 3) under body pose R, T, posed back by R, T.

    Unlike `box3d_canonical` it follows the articulation (steered bars, turned cranks), so it tells a
    rigid template from an articulated estimate.
    """
    R, T = np.asarray(R, float), np.asarray(T, float)
    q = (np.asarray(k_world, float) - T) @ R  # (11, 3) body frame: R^T (x - T)
    lo, hi = q.min(0), q.max(0)
    pad = np.maximum(MIN_BOX_EXTENT - (hi - lo), 0) / 2
    return make_box(lo - pad, hi + pad, R, T)


def keypoint_box_iou(k_gt, R_gt, T_gt, k_est, R_est, T_est) -> float:
    """IoU of the ground-truth and estimated articulated keypoint boxes (see `keypoint_box`), in [0, 1]."""
    return box_iou(keypoint_box(k_gt, R_gt, T_gt), keypoint_box(k_est, R_est, T_est))


def heading_errors_deg(h_est, h_gt) -> tuple[np.ndarray, np.ndarray]:
    """Travel-direction errors (SPEC §3) for unit world vectors (..., 3).

    Returns:
        (ground-plane error |wrap(heading_deg_est - heading_deg_gt)|, 3D angle between the vectors),
        both (...) degrees. heading_deg = atan2(-h_z, h_x).
    """
    h_est, h_gt = np.asarray(h_est, float), np.asarray(h_gt, float)
    ground = lambda h: np.degrees(np.arctan2(-h[..., 2], h[..., 0]))
    plane = np.abs(angle_error_deg(ground(h_est), ground(h_gt)))
    cos = (h_est * h_gt).sum(-1) / (np.linalg.norm(h_est, axis=-1) * np.linalg.norm(h_gt, axis=-1))
    return plane, np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
