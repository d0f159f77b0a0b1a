"""Oriented 3D boxes: corners, half-spaces and the exact IoU of two boxes (SPEC §7, ar3d).

An oriented box is an axis-aligned box [bmin, bmax] in its own frame (e.g. a bicycle's body frame,
SPEC §5 `box3d_canonical`), placed in the world by a rotation R and translation T::

    box = {R q + T : bmin <= q <= bmax}

Corner order: corner k has q_x = bmax_x if bit 0 of k is set (else bmin_x), q_y from bit 1, q_z from
bit 2 (the same "binary counting" order as trimesh's box vertices)::

              (6) +-----------+ (7)
                 /|          /|          y
                / |         / |          |
           (2) +-----------+ (3)         +---- x
               |  |        |  |         /
               |  +--------|--+ (5)    z
               | /(4)      | /
               |/          |/
           (0) +-----------+ (1)

(drawn with y up for readability; in the body frame y points down — the order only uses min/max.)

The exact IoU intersects the 12 half-spaces of the two boxes (scipy's HalfspaceIntersection), with
an interior point found as the Chebyshev centre of the intersection by linear programming, and takes
the volume of the convex hull of the intersection vertices. Disjoint or merely touching boxes have
IoU 0 (the Chebyshev radius is 0). Compare PyTorch3D `ops/iou_box3d.py` (same quantity, by clipping).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linprog
from scipy.spatial import ConvexHull, HalfspaceIntersection, QhullError

NUM_CORNERS = 8
# Corner k uses max along axis i iff bit i of k is set (see the diagram above).
CORNER_BITS = np.array([[(k >> i) & 1 for i in range(3)] for k in range(NUM_CORNERS)], dtype=bool)  # (8, 3)
# Relative Chebyshev radius (of the smaller box's size) below which two boxes count as touching.
TOUCH_TOLERANCE = 1e-9


@dataclass(frozen=True)
class OrientedBox:
    """{R q + T : bmin <= q <= bmax}: bmin, bmax (3,) in the box frame (metres), R (3, 3), T (3,) world."""

    bmin: np.ndarray
    bmax: np.ndarray
    R: np.ndarray
    T: np.ndarray

    @classmethod
    def from_canonical(cls, box3d: dict, R=None, T=None) -> OrientedBox:
        """A SPEC §5 `box3d_canonical` {"min": [3], "max": [3]} posed by R (3, 3) and T (3,)."""
        return make_box(box3d["min"], box3d["max"], R, T)

    @property
    def volume(self) -> float:
        """Volume, cubic metres."""
        return float(np.prod(self.bmax - self.bmin))

    @property
    def centre(self) -> np.ndarray:
        """World centre (3,)."""
        return self.R @ ((self.bmin + self.bmax) / 2) + self.T


def make_box(bmin, bmax, R=None, T=None) -> OrientedBox:
    """Build an OrientedBox, checking shapes and bmin < bmax (ValueError naming the field)."""
    bmin = np.asarray(bmin, dtype=float)
    bmax = np.asarray(bmax, dtype=float)
    R = np.eye(3) if R is None else np.asarray(R, dtype=float)
    T = np.zeros(3) if T is None else np.asarray(T, dtype=float)
    for name, a, shape in (("bmin", bmin, (3,)), ("bmax", bmax, (3,)), ("R", R, (3, 3)), ("T", T, (3,))):
        if a.shape != shape:
            raise ValueError(f"{name}: expected shape {shape}, got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{name}: not finite: {a.tolist()}")
    if not np.all(bmax > bmin):
        raise ValueError(f"box: need min < max on every axis, got min {bmin.tolist()} max {bmax.tolist()}")
    return OrientedBox(bmin, bmax, R, T)


def box_corners(box: OrientedBox) -> np.ndarray:
    """The 8 world corners (8, 3), in the order of the module diagram."""
    q = np.where(CORNER_BITS, box.bmax, box.bmin)  # (8, 3) box frame
    return q @ box.R.T + box.T  # (8, 3) world


def box_halfspaces(box: OrientedBox) -> np.ndarray:
    """The box as 6 half-spaces in scipy's form [A | b] with A x + b <= 0. -> (6, 4).

    Face i-: -(R e_i) . x + (R e_i) . T + bmin_i <= 0;  face i+: (R e_i) . x - (R e_i) . T - bmax_i <= 0.
    """
    n = box.R.T  # (3, 3): row i is the world direction of box axis i
    off = n @ box.T  # (3,)
    lower = np.hstack([-n, (off + box.bmin)[:, None]])  # (3, 4)
    upper = np.hstack([n, (-off - box.bmax)[:, None]])  # (3, 4)
    return np.vstack([lower, upper])


def _chebyshev_centre(hs: np.ndarray) -> tuple[np.ndarray, float]:
    """Centre and radius of the largest ball inside {x : A x + b <= 0}. hs (M, 4) -> ((3,), r)."""
    A, b = hs[:, :3], hs[:, 3]
    norm = np.linalg.norm(A, axis=1, keepdims=True)  # (M, 1)
    # maximise r  s.t.  A x + r |A_i| <= -b,  r >= 0
    res = linprog(c=[0, 0, 0, -1], A_ub=np.hstack([A, norm]), b_ub=-b,
                  bounds=[(None, None)] * 3 + [(0, None)], method="highs")
    if res.status != 0:
        return np.zeros(3), 0.0
    return res.x[:3], float(res.x[3])


def intersection_volume(a: OrientedBox, b: OrientedBox) -> float:
    """Exact volume (cubic metres) of the intersection of two oriented boxes; 0 when disjoint or touching."""
    # Work around a's centre: better conditioned than world coordinates 12 m from the camera.
    origin = a.centre
    a = OrientedBox(a.bmin, a.bmax, a.R, a.T - origin)
    b = OrientedBox(b.bmin, b.bmax, b.R, b.T - origin)
    ra = np.linalg.norm(a.bmax - a.bmin) / 2
    rb = np.linalg.norm(b.bmax - b.bmin) / 2
    if np.linalg.norm(b.centre) >= ra + rb:  # bounding spheres apart
        return 0.0
    hs = np.vstack([box_halfspaces(a), box_halfspaces(b)])  # (12, 4)
    centre, r = _chebyshev_centre(hs)
    scale = min(np.min(a.bmax - a.bmin), np.min(b.bmax - b.bmin))
    if r <= TOUCH_TOLERANCE * scale:
        return 0.0
    try:
        vertices = HalfspaceIntersection(hs, centre).intersections  # (V, 3)
        return float(ConvexHull(vertices).volume)
    except QhullError:
        # Nearly coincident faces can trip qhull; joggling the input gives the volume to ~1e-10.
        vertices = HalfspaceIntersection(hs, centre, qhull_options="QJ").intersections
        return float(ConvexHull(vertices, qhull_options="QJ").volume)


def box_iou(a: OrientedBox, b: OrientedBox) -> float:
    """Exact intersection over union of two oriented boxes, in [0, 1]; 0 for disjoint or touching boxes.

    >>> unit = make_box([0, 0, 0], [1, 1, 1])
    >>> round(box_iou(unit, make_box([0, 0, 0], [1, 1, 1], T=[0.5, 0, 0])), 6)  # (1 - d) / (1 + d)
    0.333333
    """
    inter = intersection_volume(a, b)
    union = a.volume + b.volume - inter
    return float(min(max(inter / union, 0.0), 1.0))
