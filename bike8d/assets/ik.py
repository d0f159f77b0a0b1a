"""Analytic inverse kinematics for the riders: two-bone limbs and the torso lean.

Plain numpy on single 3-vectors (the rider is solved once per frame; no batching needed).
Lengths in metres; points and directions in the bicycle's body frame (x forward, y down, z left).

Two-bone chain (law of cosines)::

            mid (knee / elbow)
           /   \\
        a /     \\ b           d = |target - root|, clamped to [|a - b|, a + b]
         /  alpha\\            cos(alpha) = (a^2 + d^2 - b^2) / (2 a d)
    root -------- end          the bend lies in the plane of (target - root) and the pole,
                               on the pole's side
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Below this a length or a direction counts as degenerate (m).
EPS = 1e-9


def unit(v: np.ndarray) -> np.ndarray:
    """v / |v| for a 3-vector; raises ValueError on a zero vector."""
    n = float(np.linalg.norm(v))
    if n < EPS:
        raise ValueError(f"unit: zero-length vector {v}")
    return v / n


def perpendicular_part(v: np.ndarray, u: np.ndarray) -> np.ndarray:
    """The part of v perpendicular to the unit vector u."""
    return v - np.dot(v, u) * u


@dataclass(frozen=True)
class TwoBoneSolution:
    mid: np.ndarray  # (3,) the middle joint (knee, elbow)
    end: np.ndarray  # (3,) the end effector; equals the target when reached
    reached: bool  # the target lay within [|a - b|, a + b] of the root


def two_bone_ik(
    root: np.ndarray, target: np.ndarray, a: float, b: float, pole: np.ndarray
) -> TwoBoneSolution:
    """Place a two-bone chain root -> mid -> end with |mid - root| = a, |end - mid| = b.

    The end lands on the target when a + b >= d >= |a - b| (d = |target - root|). Beyond full
    reach the chain lies straight along the line to the target (end at distance a + b); closer than
    |a - b| it folds completely, still pointing at the target. The middle joint bends towards
    `pole` (a direction, not a point), in the plane containing the root-target line.

    Args:
        root, target: (3,) points, metres.
        a, b: bone lengths, metres (> 0).
        pole: (3,) bend direction; must not be parallel to target - root.
    """
    if a <= 0 or b <= 0:
        raise ValueError(f"two_bone_ik: bone lengths must be positive, got a={a}, b={b}")
    offset = target - root
    d_target = float(np.linalg.norm(offset))
    u = unit(offset) if d_target > EPS else unit(pole)
    d = min(max(d_target, abs(a - b)), a + b)
    reached = abs(a - b) - EPS <= d_target <= a + b + EPS
    v = perpendicular_part(pole, u)
    if np.linalg.norm(v) < EPS:
        raise ValueError("two_bone_ik: pole is parallel to the root-target line")
    v = unit(v)
    cos_alpha = np.clip((a * a + d * d - b * b) / (2 * a * d), -1.0, 1.0) if d > EPS else 1.0
    sin_alpha = np.sqrt(max(0.0, 1.0 - cos_alpha * cos_alpha))
    mid = root + a * (cos_alpha * u + sin_alpha * v)
    end = target.copy() if reached else root + d * u
    return TwoBoneSolution(mid=mid, end=end, reached=bool(reached))


def two_bone_mids(root: np.ndarray, targets: np.ndarray, a: float, b: float, pole: np.ndarray) -> np.ndarray:
    """Middle joints of `two_bone_ik` for many targets (same root, lengths and pole). (N, 3) -> (N, 3)."""
    offset = targets - root
    d_target = np.linalg.norm(offset, axis=-1, keepdims=True)
    u = offset / np.maximum(d_target, EPS)
    d = np.clip(d_target, abs(a - b), a + b)
    v = pole - (u @ pole)[:, None] * u
    v /= np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), EPS)
    cos_alpha = np.clip((a * a + d * d - b * b) / (2 * a * np.maximum(d, EPS)), -1.0, 1.0)
    return root + a * (cos_alpha * u + np.sqrt(1.0 - cos_alpha**2) * v)


def circle_circle_upper(c0: np.ndarray, r0: float, c1: np.ndarray, r1: float) -> np.ndarray | None:
    """Upper intersection (smaller y, i.e. higher, in the y-down frame) of two circles in the xy plane.

    Args:
        c0, c1: (2,) centres (x, y); r0, r1: radii, metres.
    Returns:
        (2,) the intersection point with the smaller y, or None when the circles do not meet.
    """
    delta = c1 - c0
    d = float(np.linalg.norm(delta))
    if d < EPS or d > r0 + r1 or d < abs(r0 - r1):
        return None
    along = (r0 * r0 - r1 * r1 + d * d) / (2 * d)
    h = np.sqrt(max(0.0, r0 * r0 - along * along))
    base = c0 + along * delta / d
    normal = np.array([-delta[1], delta[0]]) / d
    p, q = base + h * normal, base - h * normal
    return p if p[1] <= q[1] else q


def frame_from_axis(origin: np.ndarray, axis: np.ndarray, hint: np.ndarray) -> np.ndarray:
    """4 x 4 transform whose local z is `axis` (unit), local x the part of `hint` perpendicular to it.

    Maps a segment mesh built along local +z (from its joint at the origin) onto the body frame.
    """
    z = unit(axis)
    x = perpendicular_part(hint, z)
    if np.linalg.norm(x) < 1e-6:  # hint parallel to the axis: any perpendicular will do
        x = perpendicular_part(np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.9 else np.array([1.0, 0, 0]), z)
    x = unit(x)
    y = np.cross(z, x)
    M = np.eye(4)
    M[:3, 0], M[:3, 1], M[:3, 2], M[:3, 3] = x, y, z, origin
    return M
