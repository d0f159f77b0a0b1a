"""Procedural bicycles: real frame geometry -> part meshes (trimesh) + canonical keypoints.

One pure function does the geometry (`solve_geometry`: where the axles, bottom bracket, head tube,
saddle and grips are, from the parameters); the meshes and the 11 canonical keypoints are both
built from that one solution, so they cannot disagree. Body frame (SPEC §1), metres::

        handles 0/1          8 saddle top
              \\  3            |
               \\ | head tube  | seat tube (seat_angle)
                 4 crown      |
     front axle  2     down   7 bottom bracket          10 rear axle
                  \\   tube  / \\ cranks (5 right, forward at theta_p = 0; 6 left)
    ---------------+--------9--------------------------+----- ground y = 0
                   x <--- forward          y down, z = bicycle's left (out of the page)

Pieces belong to one rigid part (`PARTS`): "body" (frame, rear wheel, saddle, seatpost, chain),
"steering" (fork, front wheel, stem, bars, grips) and "crank" (arms, pedals, chainring, spindle).
Lengths follow the industry's definitions: wheel size is the nominal size (ISO bead-seat diameter
table below), saddle height is measured from the bottom-bracket centre to the saddle top along the
seat tube, head/seat angles from the horizontal, BB drop below the axle line (negative: BB rise).
Spokes are drawn thicker than real (4 mm) so that wheels read at 512 px.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import torch
import trimesh
from shapely.geometry import Polygon

from bike8d.assets.materials import (
    ALUMINIUM,
    BLACK_METAL,
    CHAIN,
    CHROME,
    RUBBER,
    SADDLE_BLACK,
    SADDLE_BROWN,
    SADDLE_WHITE,
    TYRE_BLACK,
    TYRE_GUM,
    TYRE_WHITE,
    Material,
    paint,
)
from bike8d.kinematics.articulation import articulation_transforms, body_transform
from bike8d.kinematics.keypoints import (
    FRONT_WHEEL_CENTER,
    GROUND,
    LEFT_HANDLE,
    NUM_KEYPOINTS,
    PEDAL_AXLE,
    PEDAL_LEFT,
    PEDAL_RIGHT,
    REAR_WHEEL_CENTER,
    RIGHT_HANDLE,
    SEAT,
    STEERING_AXIS_1,
    STEERING_AXIS_2,
)
from bike8d.kinematics.pose import NUM_PARAMS

PARTS = ("body", "steering", "crank")  # rigid parts (SPEC §3); riders use part "rider"

KINDS = ("road", "gravel", "mountain", "city", "hybrid", "bmx", "kids", "cruiser", "folding")
BAR_SHAPES = ("drop", "flat", "riser", "cruiser", "bmx")
FRAME_STYLES = ("diamond", "step_through", "cruiser", "folding")
RIM_FINISHES = ("silver", "black")
TYRE_WALLS = ("black", "gum", "white")
SADDLE_COLOURS = ("black", "brown", "white")

# Nominal wheel size (inches) -> ISO bead-seat diameter (m): 16", 20", 24", 26", 27.5", 28"/700c, 29".
WHEEL_NOMINAL_IN = (16.0, 20.0, 24.0, 26.0, 27.5, 28.0, 29.0)
WHEEL_BSD_M = (0.305, 0.406, 0.507, 0.559, 0.584, 0.622, 0.622)

MIN_SEATPOST = 0.10  # m of seatpost between the seat-tube top and the saddle top, at least
SPOKE_RADIUS = 0.002  # m (drawn thicker than a real 2 mm spoke so it shows at 512 px)
TUBE_SECTIONS = 10  # polygon sides of frame tubes
WHEEL_SECTIONS = 64  # around a tyre / rim
GRIP_LENGTH = 0.12  # m
GRIP_RADIUS = 0.016  # m
BAR_RADIUS = 0.0115  # m
CRANK_ARM_Z = 0.062  # m, |z| of the crank arms' mid-plane
CHAINLINE_Z = -0.045  # m, chainring and rear cog plane (right side)
TOOTH_PITCH = 0.0127  # m, 1/2" chain pitch


@dataclass(frozen=True)
class BicycleParams:
    """Geometry and finish of one bicycle. Lengths in metres, angles in degrees (see module doc)."""

    name: str  # catalogue name, e.g. "road-1"
    kind: str  # bicycle type, one of KINDS
    wheel_in: float  # nominal wheel size, inches (16 .. 29)
    tyre_width: float  # m (tyre height taken equal to its width)
    wheelbase: float  # m, rear axle to front axle
    chainstay: float  # m, bottom-bracket centre to rear axle
    head_angle: float  # deg, head tube from the horizontal
    seat_angle: float  # deg, seat tube from the horizontal
    bb_drop: float  # m, bottom bracket below the axle line (negative: above)
    fork_length: float  # m, axle to crown along the steering axis
    fork_offset: float  # m, axle ahead of the steering axis (rake)
    head_tube: float  # m, head-tube length
    steerer_stack: float  # m, head-tube top to the stem (spacers, quill, folding post), along the axis
    top_tube_slope: float  # deg, top tube's drop towards the seat tube
    saddle_height: float  # m, BB centre to saddle top along the seat tube
    crank_length: float  # m
    pedal_spacing: float  # m, half the distance between the pedal centres (w in SPEC §3)
    stem_length: float  # m
    stem_angle: float  # deg, stem rise from the perpendicular of the steering axis
    bar_shape: str  # one of BAR_SHAPES
    bar_width: float  # m, end to end (drop bars: between the hoods)
    frame_style: str  # one of FRAME_STYLES
    tube_radius: float  # m, main frame tubes
    frame_color: tuple[float, float, float]  # sRGB
    accent_color: tuple[float, float, float]  # sRGB, fork (rigid) and saddle/grip accents
    rim_finish: str = "silver"  # RIM_FINISHES
    tyre_wall: str = "black"  # TYRE_WALLS
    saddle_color: str = "black"  # SADDLE_COLOURS
    spokes: int = 32
    chainring_teeth: int = 42
    cog_teeth: int = 16
    cassette: bool = False  # several rear cogs (derailleur gearing)
    fenders: bool = False
    suspension: bool = False  # telescopic front fork
    disc_brakes: bool = False
    seed: int | None = None  # the seed the catalogue drew this from (None: hand-made)

    def __post_init__(self):
        choices = {"kind": KINDS, "bar_shape": BAR_SHAPES, "frame_style": FRAME_STYLES,
                   "rim_finish": RIM_FINISHES, "tyre_wall": TYRE_WALLS, "saddle_color": SADDLE_COLOURS}
        for f, allowed in choices.items():
            if getattr(self, f) not in allowed:
                raise ValueError(f"BicycleParams {self.name!r}: {f}={getattr(self, f)!r} not in {allowed}")
        ranges = {"wheel_in": (16, 29), "tyre_width": (0.015, 0.1), "wheelbase": (0.6, 1.4),
                  "chainstay": (0.25, 0.6), "head_angle": (55, 80), "seat_angle": (60, 80),
                  "bb_drop": (-0.08, 0.1), "fork_length": (0.15, 0.7), "fork_offset": (0.0, 0.08),
                  "head_tube": (0.05, 0.3), "steerer_stack": (0.0, 0.6), "top_tube_slope": (-10, 25),
                  "saddle_height": (0.35, 1.0), "crank_length": (0.08, 0.2), "pedal_spacing": (0.07, 0.16),
                  "stem_length": (0.0, 0.2), "stem_angle": (-30, 40), "bar_width": (0.3, 0.9),
                  "tube_radius": (0.008, 0.04), "spokes": (8, 48), "chainring_teeth": (20, 60),
                  "cog_teeth": (8, 30)}
        for f, (lo, hi) in ranges.items():
            v = getattr(self, f)
            if not lo <= v <= hi:
                raise ValueError(f"BicycleParams {self.name!r}: {f}={v} outside [{lo}, {hi}]")
        if abs(self.bb_drop) >= self.chainstay:
            raise ValueError(f"BicycleParams {self.name!r}: bb_drop {self.bb_drop} >= chainstay")

    @property
    def wheel_radius(self) -> float:
        """Outer radius of the wheel with its tyre (m): half the bead-seat diameter + the tyre height."""
        return outer_wheel_radius(self.wheel_in, self.tyre_width)


def outer_wheel_radius(wheel_in: float, tyre_width: float) -> float:
    """Outer wheel radius (m) of a nominal wheel size (inches) with a tyre of that width (m)."""
    return float(np.interp(wheel_in, WHEEL_NOMINAL_IN, WHEEL_BSD_M)) / 2 + tyre_width


# --- geometry: one solution that meshes and keypoints share ---------------------------------------
@dataclass(frozen=True)
class Geometry:
    """Solved positions (body frame, metres) of a bicycle at zero articulation."""

    R: float  # outer wheel radius incl. tyre
    rear: np.ndarray  # (3,) rear axle
    front: np.ndarray  # (3,) front axle
    bb: np.ndarray  # (3,) bottom-bracket centre
    u: np.ndarray  # (3,) unit steering axis, up the head tube
    n: np.ndarray  # (3,) unit, perpendicular to u in the xy-plane, forward
    v: np.ndarray  # (3,) unit seat-tube direction, up
    crown: np.ndarray  # (3,) fork crown on the steering axis (keypoint 4)
    head_top: np.ndarray  # (3,) top of the head tube
    stem: np.ndarray  # (3,) stem on the steering axis (keypoint 3)
    bar_clamp: np.ndarray  # (3,) centre of the handlebar clamp
    seat_join: np.ndarray  # (3,) top tube meets the seat tube
    seat_top: np.ndarray  # (3,) top of the seat tube
    saddle_top: np.ndarray  # (3,) top centre of the saddle (keypoint 8)
    bar_path: np.ndarray  # (n, 3) left half of the handlebar centre line, body frame, clamp -> end
    grip_left: np.ndarray  # (3,) centre of the left grip / hood (keypoint 0)
    grip_dir: np.ndarray  # (3,) unit axis of the left grip
    pedal_right: np.ndarray  # (3,) keypoint 5
    pedal_left: np.ndarray  # (3,) keypoint 6


def _unit(a) -> np.ndarray:
    a = np.asarray(a, float)
    return a / np.linalg.norm(a)


def _dir_xy(angle_deg: float, back: bool = True) -> np.ndarray:
    """Unit vector up (y < 0) at angle_deg from the horizontal, leaning back (-x) or forward."""
    a = math.radians(angle_deg)
    return np.array([-math.cos(a) if back else math.cos(a), -math.sin(a), 0.0])


def _chaikin(points: np.ndarray, iterations: int = 3) -> np.ndarray:
    """Corner-cutting smoothing of a polyline (n, 3), endpoints kept."""
    p = np.asarray(points, float)
    for _ in range(iterations):
        q = 0.75 * p[:-1] + 0.25 * p[1:]
        r = 0.25 * p[:-1] + 0.75 * p[1:]
        mid = np.stack([q, r], 1).reshape(-1, 3)[1:-1]
        p = np.vstack([p[:1], mid, p[-1:]])
    return p


def _bar_path_local(shape: str, width: float) -> tuple[np.ndarray, float]:
    """Left half of a handlebar centre line in the clamp frame (x fwd, y down, z left), and the
    distance from its end to the grip centre. The last segment is straight (the grip or hood)."""
    h = width / 2
    if shape == "flat":
        pts = [(0, 0, 0), (0, 0, 0.06), (-0.004, 0, h - 0.13), (-0.02, 0, h)]
    elif shape == "riser":
        pts = [(0, 0, 0), (0, 0, 0.05), (-0.004, -0.012, 0.1), (-0.01, -0.038, 0.15),
               (-0.014, -0.045, h - 0.13), (-0.03, -0.045, h)]
    elif shape == "cruiser":
        pts = [(0, 0, 0), (0, 0, 0.05), (-0.02, -0.05, 0.15), (-0.09, -0.09, h - 0.04),
               (-0.12, -0.095, h - 0.01), (-0.24, -0.095, h)]
    elif shape == "bmx":
        pts = [(0, 0, 0), (0, 0, 0.08), (-0.03, -0.19, 0.12), (-0.04, -0.2, 0.16), (-0.045, -0.2, h - 0.13),
               (-0.055, -0.2, h)]
    elif shape == "drop":
        # tops out to the bend, forward over the ramps to the hood, down the drop and back.
        pts = [(0, 0, 0), (0, 0, h - 0.05), (0.06, 0.005, h - 0.005), (0.1, 0.03, h + 0.005),
               (0.09, 0.1, h + 0.012), (0.03, 0.13, h + 0.02), (-0.04, 0.13, h + 0.025)]
        return _chaikin(np.array(pts, float), 3), 0.0  # grip = hood, placed separately
    else:
        raise ValueError(f"unknown bar shape {shape!r}; expected one of {BAR_SHAPES}")
    pts = np.array(pts, float)
    return np.vstack([_chaikin(pts[:-1], 3), pts[-1:]]), GRIP_LENGTH / 2


# Hood (brake-lever body) position on drop bars in the clamp frame, left side; keypoint 0 sits here.
def _hood_local(width: float) -> np.ndarray:
    return np.array([0.085, -0.012, width / 2])


def solve_geometry(p: BicycleParams) -> Geometry:
    """Place axles, bottom bracket, head tube, saddle, bars and pedals from the parameters."""
    R = p.wheel_radius
    cs_x = math.sqrt(p.chainstay**2 - p.bb_drop**2)
    rear = np.array([-cs_x, -R, 0.0])
    front = np.array([p.wheelbase - cs_x, -R, 0.0])
    bb = np.array([0.0, -(R - p.bb_drop), 0.0])
    if front[0] < R + 0.02:
        raise ValueError(f"{p.name}: front wheel (front centre {front[0]:.3f} m) would hit the bottom "
                         "bracket")

    u = _dir_xy(p.head_angle)  # up the head tube
    n = np.array([-u[1], u[0], 0.0])  # perpendicular to u, forward: (sin ha, -cos ha, 0)
    v = _dir_xy(p.seat_angle)
    axis_foot = front - p.fork_offset * n  # axle's foot on the steering axis
    crown = axis_foot + p.fork_length * u
    head_top = crown + p.head_tube * u
    stem = head_top + p.steerer_stack * u
    a = math.radians(p.stem_angle)
    bar_clamp = stem + p.stem_length * (math.cos(a) * n + math.sin(a) * u)

    saddle_top = bb + p.saddle_height * v
    s_max = p.saddle_height - MIN_SEATPOST
    if p.frame_style == "folding":
        s_join = min(0.3, s_max)
    else:
        # top tube from just below the head-tube top, sloping down towards the seat tube
        ht_join = head_top - 0.025 * u
        t = _dir_xy(-p.top_tube_slope)  # backwards, descending for positive slope
        A = np.array([[t[0], -v[0]], [t[1], -v[1]]])
        s_join = float(np.linalg.solve(A, (bb - ht_join)[:2])[1])
        s_join = min(s_join, s_max)
    if s_join < 0.15:
        raise ValueError(f"{p.name}: seat tube would be {s_join:.3f} m long")
    seat_join = bb + s_join * v
    seat_top = bb + min(s_join + 0.03, s_max + 0.03) * v if p.frame_style != "folding" else bb + 0.42 * v

    path_local, grip_back = _bar_path_local(p.bar_shape, p.bar_width)
    bar_path = bar_clamp + path_local
    if p.bar_shape == "drop":
        grip_left = bar_clamp + _hood_local(p.bar_width)
        grip_dir = np.array([1.0, 0.0, 0.0])
    else:
        grip_dir = _unit(path_local[-1] - path_local[-2])
        grip_left = bar_clamp + path_local[-1] - grip_back * grip_dir

    L, w = p.crank_length, p.pedal_spacing
    pedal_right = bb + np.array([L, 0.0, -w])  # SPEC §3: right pedal forward at theta_p = 0
    pedal_left = bb + np.array([-L, 0.0, w])
    return Geometry(R, rear, front, bb, u, n, v, crown, head_top, stem, bar_clamp, seat_join, seat_top,
                    saddle_top, bar_path, grip_left, grip_dir, pedal_right, pedal_left)


def canonical_keypoints(g: Geometry) -> np.ndarray:
    """The 11 canonical keypoints (SPEC §3) from the solved geometry -> (11, 3), body frame."""
    kp = np.zeros((NUM_KEYPOINTS, 3))
    kp[LEFT_HANDLE] = g.grip_left
    kp[RIGHT_HANDLE] = g.grip_left * [1, 1, -1]
    kp[FRONT_WHEEL_CENTER] = g.front
    kp[STEERING_AXIS_1] = g.stem
    kp[STEERING_AXIS_2] = g.crown
    kp[PEDAL_RIGHT] = g.pedal_right
    kp[PEDAL_LEFT] = g.pedal_left
    kp[PEDAL_AXLE] = g.bb
    kp[SEAT] = g.saddle_top
    kp[GROUND] = 0.0
    kp[REAR_WHEEL_CENTER] = g.rear
    return kp


# --- mesh primitives --------------------------------------------------------------------------------
def _frames(path: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Parallel-transport frames (tangent, normal, binormal) along a polyline (n, 3)."""
    d = np.gradient(path, axis=0)
    T = d / np.linalg.norm(d, axis=1, keepdims=True)
    ref = np.array([0.0, 0.0, 1.0]) if abs(T[0, 2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    N = np.zeros_like(T)
    N[0] = _unit(np.cross(T[0], ref))
    for i in range(1, len(T)):
        nn = N[i - 1] - T[i] * np.dot(N[i - 1], T[i])
        N[i] = nn / np.linalg.norm(nn)
    return T, N, np.cross(T, N)


def tube(path, radius, sections: int = TUBE_SECTIONS, closed: bool = False) -> trimesh.Trimesh:
    """A tube of `radius` (scalar or (n,)) swept along a polyline (n, 3); capped unless closed."""
    path = np.asarray(path, float)
    if closed:
        path = np.vstack([path, path[:1]])
    n = len(path)
    r = np.broadcast_to(np.asarray(radius, float), (n,))
    T, N, B = _frames(path)
    ang = np.linspace(0, 2 * np.pi, sections, endpoint=False)
    ring = np.cos(ang)[None, :, None] * N[:, None] + np.sin(ang)[None, :, None] * B[:, None]
    verts = (path[:, None] + r[:, None, None] * ring).reshape(-1, 3)  # (n * sections, 3)
    i, j = np.meshgrid(np.arange(n - 1), np.arange(sections), indexing="ij")
    a, b = i * sections + j, i * sections + (j + 1) % sections
    c, d = a + sections, b + sections
    faces = np.concatenate([np.stack([a, b, d], -1).reshape(-1, 3), np.stack([a, d, c], -1).reshape(-1, 3)])
    if not closed:
        verts = np.vstack([verts, path[0], path[-1]])
        s0, s1 = len(verts) - 2, len(verts) - 1
        j = np.arange(sections)
        last = (n - 1) * sections
        cap0 = np.stack([np.full(sections, s0), (j + 1) % sections, j], -1)
        cap1 = np.stack([np.full(sections, s1), last + j, last + (j + 1) % sections], -1)
        faces = np.concatenate([faces, cap0, cap1])
    return trimesh.Trimesh(verts, faces, process=False)


def rods(a, b, radius: float, sides: int = 3) -> trimesh.Trimesh:
    """Many thin straight prisms from a[i] to b[i] ((m, 3) each) in one mesh (spokes, stays)."""
    a, b = np.atleast_2d(np.asarray(a, float)), np.atleast_2d(np.asarray(b, float))
    meshes = [tube(np.stack([p, q]), radius, sections=sides) for p, q in zip(a, b)]
    return trimesh.util.concatenate(meshes)


def bezier(p0, p1, p2, num: int = 16) -> np.ndarray:
    """Quadratic Bezier curve from p0 to p2 with control p1 -> (num, 3)."""
    t = np.linspace(0, 1, num)[:, None]
    p0, p1, p2 = (np.asarray(x, float) for x in (p0, p1, p2))
    return (1 - t) ** 2 * p0 + 2 * (1 - t) * t * p1 + t**2 * p2


def _revolve(profile_rz, centre, sections: int = WHEEL_SECTIONS, angle=None, start_deg: float = 0.0):
    """Revolve a (radius, z) profile about the wheel axis (+z) through `centre`; trimesh's revolve."""
    m = trimesh.creation.revolve(np.asarray(profile_rz, float), angle=angle, sections=sections)
    M = trimesh.transformations.rotation_matrix(math.radians(start_deg), [0, 0, 1])
    M[:3, 3] = centre
    m.apply_transform(M)
    return m


def _disc(centre, radius: float, z: float, thick: float, sections: int = 32) -> trimesh.Trimesh:
    c = np.asarray(centre, float) + [0, 0, z]
    return trimesh.creation.cylinder(radius, segment=[c - [0, 0, thick / 2], c + [0, 0, thick / 2]],
                                     sections=sections)


def _sprocket(centre, teeth: int, z: float, thick: float = 0.004, hole: float | None = None):
    """A toothed ring in the xy-plane (chainring or cog), pitch radius from the tooth count."""
    r = teeth * TOOTH_PITCH / (2 * math.pi)
    ang = np.linspace(0, 2 * np.pi, 2 * teeth, endpoint=False)
    rad = np.where(np.arange(2 * teeth) % 2 == 0, r + 0.004, r - 0.003)
    outline = np.stack([rad * np.cos(ang), rad * np.sin(ang)], 1)
    holes = []
    if hole is not None:
        ha = np.linspace(0, 2 * np.pi, 24, endpoint=False)[::-1]
        holes = [np.stack([hole * np.cos(ha), hole * np.sin(ha)], 1)]
    m = trimesh.creation.extrude_polygon(Polygon(outline, holes), thick)
    m.apply_translation(np.asarray(centre, float) + [0, 0, z - thick / 2])
    return m, r


def _box(centre, extents, rotation=None) -> trimesh.Trimesh:
    M = np.eye(4)
    if rotation is not None:
        M[:3, :3] = rotation
    M[:3, 3] = centre
    return trimesh.creation.box(extents=extents, transform=M)


def _box_between(a, b, height: float, thick: float) -> trimesh.Trimesh:
    """A flat bar from a to b in a plane z = const (crank arm): width `height` in y, `thick` in z."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    d = b - a
    x = _unit(d)
    z = np.array([0.0, 0.0, 1.0])
    y = np.cross(z, x)
    return _box((a + b) / 2, [np.linalg.norm(d) + height, height, thick], np.stack([x, y, z], 1))


# --- assembly -----------------------------------------------------------------------------------------
@dataclass
class MeshPiece:
    name: str  # "front_tyre", "fork", "crank_right", ...
    part: str  # one of PARTS (or "rider")
    mesh: trimesh.Trimesh  # body frame, metres, at zero articulation (riders: already posed)
    material: Material


@dataclass
class Bicycle:
    name: str  # catalogue name, e.g. "road-1"; used as `bike_id` in datasets
    params: BicycleParams
    pieces: list[MeshPiece]
    keypoints: np.ndarray  # (11, 3) canonical keypoints, body frame, from the same geometry
    box3d_canonical: dict  # {"min": [3], "max": [3]} of all pieces at zero articulation
    geometry: Geometry | None = field(default=None, repr=False)

    def posed_pieces(self, pose) -> list[tuple[MeshPiece, np.ndarray]]:
        """(piece, 4x4 body-frame-at-rest -> world transform) for pose (8,): body_transform(pose) @
        articulation_transforms(keypoints, pose)[piece.part]."""
        pose = torch.as_tensor(np.asarray(pose, dtype=np.float64).reshape(NUM_PARAMS))
        kc = torch.tensor(np.array(self.keypoints, dtype=np.float64))
        W = body_transform(pose).numpy()
        A = {k: v.numpy() for k, v in articulation_transforms(kc, pose).items()}
        A["rider"] = np.eye(4)
        return [(pc, W @ A[pc.part]) for pc in self.pieces]

    @property
    def num_triangles(self) -> int:
        return int(sum(len(pc.mesh.faces) for pc in self.pieces))

    def piece(self, name: str) -> MeshPiece:
        """The piece called `name` (KeyError naming the pieces if absent)."""
        for pc in self.pieces:
            if pc.name == name:
                return pc
        raise KeyError(f"{self.name}: no piece {name!r}; pieces: {[pc.name for pc in self.pieces]}")


def _wheel(prefix: str, part: str, centre, p: BicycleParams, R: float, hub_half: float,
           tyre_mat: Material, rim_mat: Material, disc: bool) -> list[MeshPiece]:
    """Tyre (torus), rim (revolved box profile), hub (revolved, with flanges) and spokes."""
    tw = p.tyre_width
    tyre = trimesh.creation.torus(R - tw / 2, tw / 2, major_sections=WHEEL_SECTIONS, minor_sections=10)
    tyre.apply_translation(centre)
    r_in, r_out = R - tw - 0.018, R - tw + 0.004  # rim inner (spoke bed) and outer (bead) radius
    rw = min(0.5 * tw + 0.006, 0.035) / 2
    rim = _revolve([(r_out, -rw), (r_out, rw), (r_in + 0.004, rw * 0.7), (r_in, 0.0),
                    (r_in + 0.004, -rw * 0.7), (r_out, -rw)], centre)
    hub = _revolve([(0.006, -hub_half), (0.016, -hub_half), (0.016, -hub_half + 0.003),
                    (0.030, -hub_half + 0.006), (0.030, -hub_half + 0.01), (0.016, -hub_half + 0.013),
                    (0.019, 0.0), (0.016, hub_half - 0.013), (0.030, hub_half - 0.01),
                    (0.030, hub_half - 0.006), (0.016, hub_half - 0.003), (0.016, hub_half),
                    (0.006, hub_half)], centre, sections=16)
    ns = p.spokes
    k = np.arange(ns)
    rim_ang = 2 * np.pi * k / ns
    side = np.where(k % 2 == 0, 1.0, -1.0)
    hub_ang = rim_ang + np.where((k // 2) % 2 == 0, 1.0, -1.0) * 2 * np.pi * 3 / ns  # 3-cross-ish
    c = np.asarray(centre, float)
    ra = c + np.stack([(r_in + 0.003) * np.cos(rim_ang), (r_in + 0.003) * np.sin(rim_ang), 0.002 * side], 1)
    ha = c + np.stack([0.027 * np.cos(hub_ang), 0.027 * np.sin(hub_ang), (hub_half - 0.008) * side], 1)
    pieces = [MeshPiece(f"{prefix}_tyre", part, tyre, tyre_mat),
              MeshPiece(f"{prefix}_rim", part, rim, rim_mat),
              MeshPiece(f"{prefix}_hub", part, hub, ALUMINIUM),
              MeshPiece(f"{prefix}_spokes", part, rods(ra, ha, SPOKE_RADIUS), CHROME)]
    if disc:
        pieces.append(MeshPiece(f"{prefix}_rotor", part, _disc(c, 0.08, hub_half - 0.004, 0.002, 32), CHROME))
    return pieces


def _fender(prefix: str, part: str, centre, R: float, tw: float, phi_from: float, phi_to: float,
            mat: Material) -> MeshPiece:
    """A mudguard arc over the tyre from angle phi_from to phi_to (deg, in the x/up plane, 0 = forward)."""
    fw = tw + 0.016
    zs = np.linspace(-fw / 2, fw / 2, 5)
    rr = R + 0.012 - 0.012 * (2 * zs / fw) ** 2
    m = _revolve(np.stack([rr, zs], 1), centre, sections=24, angle=math.radians(phi_to - phi_from),
                 start_deg=-phi_to)
    return MeshPiece(f"{prefix}_fender", part, m, mat)


def _saddle(p: BicycleParams, top: np.ndarray) -> trimesh.Trimesh:
    """A rounded saddle (tapered, flattened ellipsoid) whose top centre is `top`."""
    if p.kind == "cruiser":
        length, width, thick, nose = 0.27, 0.25, 0.075, 0.45
    elif p.kind == "city":
        length, width, thick, nose = 0.27, 0.2, 0.06, 0.35
    elif p.kind in ("road", "gravel"):
        length, width, thick, nose = 0.27, 0.14, 0.045, 0.22
    else:
        length, width, thick, nose = 0.25, 0.16, 0.05, 0.28
    m = trimesh.creation.icosphere(subdivisions=2)
    v = m.vertices.copy()
    t = (v[:, 0] + 1) / 2  # 0 at the rear, 1 at the nose
    taper = np.where(t > 0.45, 1 - (1 - nose) * (np.clip(t - 0.45, 0, None) / 0.55) ** 0.8, 1.0)
    v[:, 2] *= taper
    v[:, 1] = np.where(v[:, 1] < 0, v[:, 1] * 0.6, v[:, 1])  # flatter top (y down: y < 0 is up)
    v *= [length / 2, thick / 2, width / 2]
    m = trimesh.Trimesh(v, m.faces, process=False)
    lo, hi = m.bounds
    m.apply_translation(top - np.array([(lo[0] + hi[0]) / 2, lo[1], 0.0]))
    return m


def _frame(p: BicycleParams, g: Geometry) -> trimesh.Trimesh:
    """Frame tubes (body part): head tube, top/down/seat tubes by frame style, stays, BB shell."""
    r = p.tube_radius
    hub_r = 0.055 if p.kind == "bmx" else 0.066
    meshes = [tube([g.crown - 0.01 * g.u, g.head_top], r * 1.25),  # head tube
              tube([g.bb + [0, 0, -0.036], g.bb + [0, 0, 0.036]], 0.021, sections=12)]  # BB shell
    dt_start = g.crown + 0.035 * g.u
    if p.frame_style == "diamond":
        meshes.append(tube([g.head_top - 0.025 * g.u, g.seat_join], r))
        meshes.append(tube([dt_start, g.bb], r * 1.15))
    elif p.frame_style == "step_through":
        a = g.crown + 0.6 * p.head_tube * g.u
        low = g.bb + 0.3 * (g.seat_join - g.bb)
        ctrl = np.array([a[0] - 0.2, low[1] - 0.02, 0.0])
        meshes.append(tube(bezier(a, ctrl, low), r))
        meshes.append(tube(bezier(dt_start, (dt_start + g.bb) / 2 + [0.03, 0.03, 0], g.bb), r * 1.15))
    elif p.frame_style == "cruiser":
        a = g.head_top - 0.02 * g.u
        ctrl = np.array([(a[0] + g.seat_join[0]) / 2, g.seat_join[1] + 0.12, 0.0])
        meshes.append(tube(bezier(a, ctrl, g.seat_join), r))
        a2 = g.crown + 0.5 * p.head_tube * g.u
        j2 = g.bb + 0.7 * (g.seat_join - g.bb)
        meshes.append(tube(bezier(a2, np.array([(a2[0] + j2[0]) / 2, j2[1] + 0.1, 0]), j2), r * 0.7))
        ctrl = (dt_start + g.bb) / 2 + [0.06, 0.07, 0]
        meshes.append(tube(bezier(dt_start, ctrl, g.bb), r * 1.1))
    elif p.frame_style == "folding":
        a = g.crown + 0.45 * p.head_tube * g.u
        meshes.append(tube([a, g.seat_join], r * 1.3, sections=12))
        meshes.append(_box(g.seat_join * 0.5 + a * 0.5 + [0, 0.0, 0], [0.06, 0.05, 0.06]))  # hinge
    meshes.append(tube([g.bb, g.seat_top], r * 0.95))  # seat tube
    for side in (1.0, -1.0):
        z_bb, z_ax = np.array([0, 0, 0.04 * side]), np.array([0, 0, hub_r * side])
        meshes.append(tube([g.bb + z_bb, g.rear + z_ax], r * 0.55, sections=8))  # chainstay
        stay_top = g.seat_join - 0.02 * g.v + [0, 0, 0.012 * side]
        meshes.append(tube([stay_top, g.rear + z_ax + [0.005, -0.01, 0]], r * 0.45, sections=8))  # seatstay
        meshes.append(_box(g.rear + z_ax + [0.005, -0.005, 0], [0.035, 0.03, 0.006]))  # dropout
    return trimesh.util.concatenate(meshes)


def _fork(p: BicycleParams, g: Geometry) -> trimesh.Trimesh:
    """Fork (steering part): crown at keypoint 4, blades to the front axle; telescopic if suspension."""
    hw = 0.058
    meshes = [_box(g.crown - 0.012 * g.u + 0.4 * p.fork_offset * g.n, [0.05, 0.025, 2 * hw + 0.03])]
    for side in (1.0, -1.0):
        z = np.array([0, 0, hw * side])
        if p.suspension:
            top = g.crown + p.fork_offset * g.n + z
            mid = g.front + z + 0.45 * (top - g.front - z)
            meshes.append(tube([top + 0.01 * g.u, mid], 0.017))  # stanchion
            meshes.append(tube([mid + 0.04 * g.u, g.front + z - 0.01 * g.u], 0.022))  # lower
        else:
            top = g.crown - 0.02 * g.u + z
            ctrl = g.front - p.fork_offset * g.n + 0.35 * p.fork_length * g.u + z
            meshes.append(tube(bezier(top, ctrl, g.front + z, 10), [0.014] * 5 + [0.011] * 5, sections=8))
    if p.suspension:
        arch = g.front + 0.55 * (g.crown - g.front) + 0.03 * g.n
        meshes.append(tube([arch + [0, 0, -hw], arch + [0.02, -0.02, 0], arch + [0, 0, hw]], 0.012, 8))
    return trimesh.util.concatenate(meshes)


def _chain(p: BicycleParams, g: Geometry, ring_r: float, cog_r: float) -> trimesh.Trimesh:
    """Closed chain loop around the chainring and rear cog (external tangents), in the chainline."""
    c1, c2 = g.bb[:2], g.rear[:2]
    d = np.linalg.norm(c1 - c2)
    e = (c1 - c2) / d
    beta = math.acos(np.clip((ring_r - cog_r) / d, -1, 1))
    gam = math.atan2(e[1], e[0])
    top, bot = gam - beta, gam + beta  # normals of the upper (y < 0) and lower tangents
    a1 = np.linspace(top, bot, 24)  # round the front of the ring
    a2 = np.linspace(bot, top + 2 * np.pi, 12)  # round the back of the cog
    ring = c1 + ring_r * np.stack([np.cos(a1), np.sin(a1)], 1)
    cog = c2 + cog_r * np.stack([np.cos(a2), np.sin(a2)], 1)
    loop = np.vstack([ring, cog])
    loop3 = np.column_stack([loop, np.full(len(loop), CHAINLINE_Z)])
    return tube(loop3, 0.0035, sections=5, closed=True)


def build_bicycle(p: BicycleParams) -> Bicycle:
    """Build the meshes and canonical keypoints of one bicycle from its parameters."""
    g = solve_geometry(p)
    kp = canonical_keypoints(g)
    frame_mat = paint(p.frame_color)
    accent = paint(p.accent_color)
    tyre_mat = {"black": TYRE_BLACK, "gum": TYRE_GUM, "white": TYRE_WHITE}[p.tyre_wall]
    rim_mat = ALUMINIUM if p.rim_finish == "silver" else BLACK_METAL
    saddle_mat = {"black": SADDLE_BLACK, "brown": SADDLE_BROWN, "white": SADDLE_WHITE}[p.saddle_color]
    rear_hub = 0.055 if p.kind == "bmx" else 0.066
    pieces: list[MeshPiece] = []

    # body: frame, rear wheel, saddle, seatpost, drivetrain that does not turn with the crank
    pieces.append(MeshPiece("frame", "body", _frame(p, g), frame_mat))
    pieces += _wheel("rear", "body", g.rear, p, g.R, rear_hub, tyre_mat, rim_mat, p.disc_brakes)
    post_top = g.saddle_top - 0.025 * g.v  # into the saddle base
    post_mat = BLACK_METAL if p.kind in ("mountain", "bmx", "gravel") else CHROME
    pieces.append(MeshPiece("seatpost", "body", tube([g.seat_top - 0.02 * g.v, post_top], 0.0135), post_mat))
    pieces.append(MeshPiece("saddle", "body", _saddle(p, g.saddle_top), saddle_mat))
    ring_r = p.chainring_teeth * TOOTH_PITCH / (2 * math.pi)
    if p.cassette:
        radii = np.linspace(p.cog_teeth, p.cog_teeth * 2.6, 7) * TOOTH_PITCH / (2 * math.pi)
        cogs = [_disc(g.rear, r, CHAINLINE_Z + 0.0045 * i, 0.0025, 24) for i, r in enumerate(radii)]
        pieces.append(MeshPiece("cassette", "body", trimesh.util.concatenate(cogs), CHROME))
        cog_r = radii[0]
    else:
        cog, cog_r = _sprocket(g.rear, p.cog_teeth, CHAINLINE_Z, 0.003, hole=0.018)
        pieces.append(MeshPiece("cog", "body", cog, CHROME))
    pieces.append(MeshPiece("chain", "body", _chain(p, g, ring_r, cog_r), CHAIN))
    if p.fenders:
        pieces.append(_fender("rear", "body", g.rear, g.R, p.tyre_width, 15.0, 200.0, accent))

    # steering: fork, front wheel, steerer/stem, bars, grips
    fork_mat = BLACK_METAL if p.suspension else frame_mat
    pieces.append(MeshPiece("fork", "steering", _fork(p, g), fork_mat))
    pieces += _wheel("front", "steering", g.front, p, g.R, 0.05, tyre_mat, rim_mat, p.disc_brakes)
    stem = trimesh.util.concatenate([
        tube([g.head_top - 0.005 * g.u, g.stem + 0.02 * g.u], 0.016 if p.frame_style != "folding" else 0.02),
        tube([g.stem, g.bar_clamp], 0.017),
        tube([g.bar_clamp + [0, 0, -0.03], g.bar_clamp + [0, 0, 0.03]], 0.019)])
    stem_mat = CHROME if p.kind in ("city", "cruiser") else BLACK_METAL
    pieces.append(MeshPiece("stem", "steering", stem, stem_mat))
    half = g.bar_path
    full = np.vstack([(half * [1, 1, -1])[::-1], half[1:]])
    bars = [tube(full, BAR_RADIUS)]
    if p.bar_shape == "bmx":  # crossbar
        cb = g.bar_clamp + np.array([-0.02, -0.11, 0.0])
        bars.append(tube([cb + [0, 0, -0.115], cb + [0, 0, 0.115]], 0.009))
    bar_mat = CHROME if p.kind in ("city", "cruiser", "bmx") else BLACK_METAL
    pieces.append(MeshPiece("handlebar", "steering", trimesh.util.concatenate(bars), bar_mat))
    grip_mat = SADDLE_BROWN if p.saddle_color == "brown" else RUBBER
    for side, sign in (("left", 1.0), ("right", -1.0)):
        c = g.grip_left * [1, 1, sign]
        d = g.grip_dir * [1, 1, sign]
        if p.bar_shape == "drop":
            grip = _box(c, [0.075, 0.035, 0.026])
        else:
            grip = tube([c - d * GRIP_LENGTH / 2, c + d * GRIP_LENGTH / 2], GRIP_RADIUS, sections=10)
        pieces.append(MeshPiece(f"grip_{side}", "steering", grip, grip_mat))
    if p.fenders:
        pieces.append(_fender("front", "steering", g.front, g.R, p.tyre_width, 40.0, 170.0, accent))

    # crank: spindle, arms, pedals, chainring (all turn with theta_p about keypoint 7)
    crank = [tube([g.bb + [0, 0, -CRANK_ARM_Z], g.bb + [0, 0, CRANK_ARM_Z]], 0.011, sections=10)]
    ring, _ = _sprocket(g.bb, p.chainring_teeth, CHAINLINE_Z, 0.004, hole=max(ring_r - 0.025, 0.03))
    spider = [_box_between(g.bb, g.bb + ring_r * 0.92 * np.array([math.cos(a), math.sin(a), 0]), 0.012,
                           0.005) for a in np.linspace(0, 2 * np.pi, 5, endpoint=False)]
    pieces.append(MeshPiece("chainring", "crank", trimesh.util.concatenate([ring, *spider]), CHROME))
    pieces.append(MeshPiece("spindle", "crank", crank[0], ALUMINIUM))
    arm_mat = BLACK_METAL if p.kind in ("mountain", "bmx", "gravel") else ALUMINIUM
    for side, pedal, sign in (("right", g.pedal_right, -1.0), ("left", g.pedal_left, 1.0)):
        z_arm = np.array([0, 0, sign * CRANK_ARM_Z])
        arm_end = np.array([pedal[0], pedal[1], 0.0]) + z_arm
        arm = _box_between(g.bb + z_arm, arm_end, 0.026, 0.013)
        axle = tube([arm_end, pedal], 0.006, sections=6)  # pedal spindle
        pieces.append(MeshPiece(f"crank_{side}", "crank", trimesh.util.concatenate([arm, axle]), arm_mat))
        depth = min(0.095, 2 * (abs(pedal[2]) - CRANK_ARM_Z - 0.012))
        body = _box(pedal, [0.095 if p.kind != "road" else 0.075, 0.02, depth])  # centred on keypoint 5/6
        pieces.append(MeshPiece(f"pedal_{side}", "crank", body, RUBBER))

    verts = np.vstack([pc.mesh.vertices for pc in pieces])
    box = {"min": verts.min(0).tolist(), "max": verts.max(0).tolist()}
    kp.setflags(write=False)
    return Bicycle(p.name, p, pieces, kp, box, g)
