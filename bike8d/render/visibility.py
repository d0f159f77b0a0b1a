"""Keypoint visibility (SPEC §5) from the rendered depth and item-index maps, and the foreground box.

    vis 0  outside the image (stored as 0, 0, 0)
    vis 1  inside the image, hidden by the bicycle itself or the rider
    vis 2  visible

Most keypoints lie *inside* a part (the pedal axle in the bottom bracket, wheel centres in their hubs,
the steering-axis points in the head tube, grip centres in the grips), so a bare z-buffer test would
call them hidden by their own part's surface. Each keypoint therefore has **owner** pieces, the meshes
whose surface passes within OWNER_DISTANCE of it at rest, and a depth tolerance tied to those owners'
size (the distance from the keypoint to the farthest vertex of an owner, at most LOCAL_RADIUS, plus
DEPTH_EPS: a 5 cm pedal gets a tight tolerance, a frame or a wheel at most 11 cm). At the keypoint's pixel:

- nothing rendered, or a surface no nearer than DEPTH_EPS in front of the keypoint -> visible;
- an owner's surface at most `tolerance` in front                                -> visible;
- anything else (another part, the rider) in front                                -> occluded.

The ground keypoint lies on no surface: it has no owners, so it is visible when nothing hides it.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from trimesh.triangles import closest_point

from bike8d.kinematics.keypoints import VIS_OCCLUDED, VIS_OUTSIDE, VIS_VISIBLE

OWNER_DISTANCE = 0.05  # m: a piece owns a keypoint when its surface passes this close
LOCAL_RADIUS = 0.10  # m: largest depth tolerance (minus DEPTH_EPS) of an owned keypoint
DEPTH_EPS = 0.01  # m: any surface this close to the keypoint's depth does not hide it
ALPHA_THRESHOLD = 128  # foreground: alpha >= 0.5 (uint8)


def point_mesh_distance(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Unsigned distance (N,) from points (N, 3) to a triangle mesh's surface, metres."""
    tris = vertices[faces]  # (F, 3, 3)
    n, f = len(points), len(tris)
    cp = closest_point(np.repeat(tris[None], n, 0).reshape(-1, 3, 3), np.repeat(points, f, 0))  # (N F, 3)
    d = np.linalg.norm(cp - np.repeat(points, f, 0), axis=1).reshape(n, f)
    return d.min(axis=1)


def keypoint_owners(keypoints: np.ndarray, meshes: Sequence, no_owner: Sequence[int] = ()
                    ) -> tuple[list[frozenset[int]], np.ndarray]:
    """Owner pieces and depth tolerances of each keypoint, from the meshes at rest.

    Args:
        keypoints: (K, 3) canonical keypoints (body frame, zero articulation), metres.
        meshes: K' trimesh meshes in the same frame (the bicycle's pieces at rest).
        no_owner: keypoint indices that own nothing (the ground point).
    Returns:
        owners: per keypoint, the indices into `meshes` of its owner pieces;
        tolerance: (K,) metres, DEPTH_EPS for keypoints without owners.
    """
    kp = np.asarray(keypoints, float)
    dist = np.stack([point_mesh_distance(kp, np.asarray(m.vertices, float), np.asarray(m.faces))
                     for m in meshes], 1) if len(meshes) else np.zeros((len(kp), 0))  # (K, P)
    owners, tol = [], np.full(len(kp), DEPTH_EPS)
    for j in range(len(kp)):
        near = np.nonzero(dist[j] <= OWNER_DISTANCE)[0] if j not in no_owner else []
        own = frozenset(int(p) for p in near)
        owners.append(own)
        for p in own:
            reach = np.linalg.norm(np.asarray(meshes[p].vertices, float) - kp[j], axis=1).max()
            tol[j] = max(tol[j], min(float(reach), LOCAL_RADIUS) + DEPTH_EPS)
    return owners, tol


def keypoint_visibility(uv: np.ndarray, z: np.ndarray, depth: np.ndarray, index: np.ndarray,
                        owners: Sequence[frozenset[int]], tolerance: np.ndarray) -> np.ndarray:
    """SPEC visibility flags of projected keypoints.

    Args:
        uv: (K, 2) pixel coordinates (COCO convention).
        z: (K,) camera depth of the keypoints, metres.
        depth: (H, W) rendered camera depth, inf on background.
        index: (H, W) index of the item seen at each pixel, -1 on background.
        owners: per keypoint, the item indices of its owner pieces (in this frame's item numbering).
        tolerance: (K,) depth tolerance for owner surfaces, metres.
    Returns:
        (K,) int flags VIS_OUTSIDE / VIS_OCCLUDED / VIS_VISIBLE.
    """
    H, W = depth.shape
    vis = np.full(len(uv), VIS_OUTSIDE, dtype=np.int64)
    for j, ((u, v), zk) in enumerate(zip(np.asarray(uv, float), np.asarray(z, float))):
        if not (0 <= u < W and 0 <= v < H) or zk <= 0:
            continue
        i, k = int(np.floor(u)), int(np.floor(v))
        seen, d = int(index[k, i]), float(depth[k, i])
        if seen < 0 or d >= zk - DEPTH_EPS or (seen in owners[j] and d >= zk - tolerance[j]):
            vis[j] = VIS_VISIBLE
        else:
            vis[j] = VIS_OCCLUDED
    return vis


def tight_box(alpha: np.ndarray, threshold: int = ALPHA_THRESHOLD) -> tuple[np.ndarray, int]:
    """Tight COCO box [x, y, w, h] of the pixels with alpha >= threshold, and their count.

    (H, W) uint8 -> ((4,) float, int); an empty foreground gives zeros.
    """
    mask = alpha >= threshold
    area = int(mask.sum())
    if area == 0:
        return np.zeros(4), 0
    rows, cols = np.nonzero(mask.any(1))[0], np.nonzero(mask.any(0))[0]
    x0, x1, y0, y1 = cols[0], cols[-1] + 1, rows[0], rows[-1] + 1
    return np.array([x0, y0, x1 - x0, y1 - y0], float), area
