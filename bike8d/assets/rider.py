"""Procedural riders: parameters, a fixed roster, fitting to a bicycle and posing by inverse kinematics.

A rider is a handful of simple shaped parts (tapered capsules for limbs, scaled icospheres for
pelvis, torso and head, boxes for shoes, a dome for the helmet) whose sizes follow standard
anthropometric ratios of the body height (Winter, *Biomechanics and Motor Control of Human
Movement*, segment lengths as fractions of height). Mounted on a bicycle it is posed in the
bicycle's **body frame** (SPEC §1: x forward, y down, z = the bicycle's left)::

              head (looks along +x)
               |  neck
    shoulders o====o------ elbow ---- hand on grip (keypoints 0 / 1, steered)
              \\ torso leans forward so the arms reach the bars at ARM_EXTENSION of full length
               \\
         hips   o  pelvis on the saddle (keypoint 8)
                 \\ thigh
                  o knee: bends forward (+x), in the plane of hip, ankle and +x
                 / shin
            ankle o__ shoe; the ball of the foot sits on the pedal (keypoints 5 / 6, cranked)

Legs and arms are two-bone chains solved by the law of cosines (`bike8d.assets.ik`). The torso lean
depends on the rider and the bicycle only (solved once at zero steering, cached), so steering moves
only the arms. Segment meshes are built once per rider (cached) and only transformed per call.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np
import trimesh

from bike8d.assets.bicycle import MeshPiece
from bike8d.assets.ik import circle_circle_upper, frame_from_axis, two_bone_ik, two_bone_mids, unit
from bike8d.assets.materials import RGB, Material
from bike8d.errors import Bike8dError
from bike8d.kinematics.articulation import articulate
from bike8d.kinematics.keypoints import (
    LEFT_HANDLE,
    NUM_KEYPOINTS,
    PEDAL_LEFT,
    PEDAL_RIGHT,
    RIGHT_HANDLE,
    SEAT,
    STEERING_AXIS_1,
)
from bike8d.kinematics.pose import NUM_PARAMS, THETA_P, THETA_S, pose_from_dict

# --- conventions (body frame) ------------------------------------------------------------------------
FORWARD = np.array([1.0, 0.0, 0.0])
UP = np.array([0.0, -1.0, 0.0])  # y points down
LEFT = np.array([0.0, 0.0, 1.0])
SIDES = ("left", "right")  # the rider's (and the bicycle's) left is +z
SIDE_SIGN = {"left": 1.0, "right": -1.0}
GRIP_OF = {"left": LEFT_HANDLE, "right": RIGHT_HANDLE}
PEDAL_OF = {"left": PEDAL_LEFT, "right": PEDAL_RIGHT}

# --- anthropometry, as fractions of body height (Winter's segment table) ----------------------------
HEIGHT_RANGE = (1.2, 1.95)  # m
ANKLE_HEIGHT_RATIO = 0.039  # ankle joint above the sole
FOOT_LENGTH_RATIO = 0.152  # heel to toe
THIGH_SHARE = 0.5  # thigh / (thigh + shin)
UPPER_ARM_SHARE = 0.49  # upper arm / (shoulder -> grip centre)
NECK_MIN_RATIO = 0.02  # what is left for the neck: 1 - ankle - leg - torso - head

# --- how a rider sits on a bicycle ----------------------------------------------------------------
HIP_ABOVE_SADDLE_RATIO = 0.03  # hip-joint centre above the saddle top (sit bones under the hips)
HIP_BEHIND_SADDLE_RATIO = 0.01  # ... and behind the saddle keypoint (sit bones on the wide rear)
ARM_EXTENSION = 0.85  # shoulder-grip distance / arm length at zero steering (elbows slightly bent)
LEAN_RANGE_DEG = (20.0, 80.0)  # torso angle above the horizontal
FOOT_PITCH_DEG = 8.0  # toes down: angle of the sole below the horizontal, legs bent
FOOT_PITCH_MAX_DEG = 40.0  # ankling: toes drop up to this where the leg would straighten
ANKLING_START = 0.96  # hip-ankle distance / leg length above which the toes drop
PEDAL_HALF_THICKNESS = 0.012  # m, pedal centre (keypoint) to the sole on it
BALL_FORWARD_SHARE = 0.42  # ball of the foot ahead of the ankle, as a share of the foot length
KNEE_POLE = np.array([1.0, 0.0, 0.0])  # knees bend forward
ELBOW_POLE = np.array([-0.35, 0.75, 0.45])  # elbows out (z flipped per side), down and back
NECK_TILT = 0.35  # neck direction = UP + NECK_TILT * torso direction (normalised)

# --- can_ride limits ----------------------------------------------------------------------------------
LEG_MAX_EXTENSION = 0.995  # hip-ankle distance / leg length at the lowest pedal (knee not locked)
KNEE_MIN_ANGLE_DEG = 60.0  # interior knee angle at the highest pedal (legs not too long)
KNEE_BAR_CLEARANCE = 0.01  # m between the knee surface and the handlebar at zero steering
CRANK_SAMPLES = 360  # crank angles checked by can_ride (1 deg apart)


@dataclass(frozen=True)
class RiderParams:
    """One rider: body height, proportions and clothing. Ratios are fractions of `height`."""

    name: str
    height: float  # standing height, m, in HEIGHT_RANGE
    leg_ratio: float = 0.49  # hip joint -> ankle joint (thigh + shin)
    torso_ratio: float = 0.29  # hip-joint centre -> shoulder-joint centre
    arm_ratio: float = 0.38  # shoulder joint -> grip centre (upper arm + forearm + half the hand)
    shoulder_ratio: float = 0.20  # distance between the shoulder joints
    hip_ratio: float = 0.10  # distance between the hip joints
    head_ratio: float = 0.13  # chin to crown
    girth: float = 1.0  # thickness of limbs and torso, 1 = average build
    top_color: RGB = (0.80, 0.12, 0.12)  # jersey / shirt (sRGB)
    bottoms_color: RGB = (0.08, 0.08, 0.10)  # shorts / trousers
    shoes_color: RGB = (0.15, 0.15, 0.15)
    skin_color: RGB = (0.87, 0.68, 0.55)
    hair_color: RGB = (0.25, 0.16, 0.08)
    helmet: bool = True
    helmet_color: RGB = (0.95, 0.95, 0.95)
    long_sleeves: bool = False
    long_trousers: bool = False

    def __post_init__(self):
        lo, hi = HEIGHT_RANGE
        if not lo <= self.height <= hi:
            raise Bike8dError(f"rider {self.name!r}: height {self.height} m outside [{lo}, {hi}]")
        ranges = {
            "leg_ratio": (0.40, 0.55),
            "torso_ratio": (0.24, 0.34),
            "arm_ratio": (0.32, 0.44),
            "shoulder_ratio": (0.15, 0.25),
            "hip_ratio": (0.07, 0.13),
            "head_ratio": (0.10, 0.18),
            "girth": (0.6, 1.6),
        }
        for f, (a, b) in ranges.items():
            if not a <= getattr(self, f) <= b:
                raise Bike8dError(f"rider {self.name!r}: {f} {getattr(self, f)} outside [{a}, {b}]")
        if self.neck_ratio < NECK_MIN_RATIO:
            raise Bike8dError(f"rider {self.name!r}: leg + torso + head ratios leave no neck")

    # Segment lengths, metres.
    @property
    def neck_ratio(self) -> float:
        return 1.0 - ANKLE_HEIGHT_RATIO - self.leg_ratio - self.torso_ratio - self.head_ratio

    @property
    def leg_length(self) -> float:
        return self.leg_ratio * self.height

    @property
    def thigh(self) -> float:
        return THIGH_SHARE * self.leg_length

    @property
    def shin(self) -> float:
        return (1 - THIGH_SHARE) * self.leg_length

    @property
    def arm_length(self) -> float:
        return self.arm_ratio * self.height

    @property
    def upper_arm(self) -> float:
        return UPPER_ARM_SHARE * self.arm_length

    @property
    def forearm(self) -> float:
        """Elbow -> grip centre (forearm and half the hand), m."""
        return (1 - UPPER_ARM_SHARE) * self.arm_length

    @property
    def torso(self) -> float:
        return self.torso_ratio * self.height

    @property
    def foot_length(self) -> float:
        return FOOT_LENGTH_RATIO * self.height

    @property
    def ankle_height(self) -> float:
        return ANKLE_HEIGHT_RATIO * self.height


# --- the roster ---------------------------------------------------------------------------------------
RIDERS: tuple[RiderParams, ...] = (
    RiderParams(
        "child-120",
        1.20,
        leg_ratio=0.45,
        torso_ratio=0.30,
        arm_ratio=0.37,
        shoulder_ratio=0.19,
        hip_ratio=0.10,
        head_ratio=0.165,
        girth=0.95,
        top_color=(0.98, 0.75, 0.10),
        bottoms_color=(0.15, 0.30, 0.65),
        shoes_color=(0.90, 0.20, 0.25),
        skin_color=(0.93, 0.76, 0.64),
        hair_color=(0.55, 0.38, 0.18),
        helmet=True,
        helmet_color=(0.20, 0.70, 0.35),
    ),
    RiderParams(
        "youth-140",
        1.40,
        leg_ratio=0.47,
        torso_ratio=0.29,
        arm_ratio=0.38,
        head_ratio=0.15,
        shoulder_ratio=0.19,
        girth=0.9,
        top_color=(0.25, 0.55, 0.90),
        bottoms_color=(0.30, 0.30, 0.32),
        shoes_color=(0.95, 0.95, 0.95),
        skin_color=(0.55, 0.37, 0.25),
        hair_color=(0.05, 0.04, 0.03),
        helmet=True,
        helmet_color=(0.95, 0.45, 0.10),
    ),
    RiderParams(
        "teen-158",
        1.58,
        leg_ratio=0.49,
        torso_ratio=0.28,
        arm_ratio=0.385,
        head_ratio=0.14,
        girth=0.9,
        top_color=(0.95, 0.95, 0.93),
        bottoms_color=(0.20, 0.25, 0.45),
        shoes_color=(0.10, 0.10, 0.10),
        skin_color=(0.80, 0.60, 0.45),
        hair_color=(0.12, 0.08, 0.05),
        helmet=False,
        long_trousers=True,
    ),
    RiderParams(
        "adult-155",
        1.55,
        leg_ratio=0.48,
        torso_ratio=0.29,
        arm_ratio=0.37,
        shoulder_ratio=0.19,
        hip_ratio=0.11,
        head_ratio=0.135,
        girth=1.0,
        top_color=(0.85, 0.25, 0.55),
        bottoms_color=(0.06, 0.06, 0.07),
        shoes_color=(0.95, 0.95, 0.95),
        skin_color=(0.92, 0.74, 0.62),
        hair_color=(0.75, 0.55, 0.25),
        helmet=True,
        helmet_color=(0.10, 0.10, 0.12),
    ),
    RiderParams(
        "adult-165",
        1.65,
        leg_ratio=0.49,
        torso_ratio=0.29,
        arm_ratio=0.38,
        girth=1.25,
        top_color=(0.30, 0.45, 0.25),
        bottoms_color=(0.35, 0.30, 0.22),
        shoes_color=(0.30, 0.18, 0.10),
        skin_color=(0.66, 0.46, 0.32),
        hair_color=(0.10, 0.08, 0.06),
        helmet=False,
        long_sleeves=True,
        long_trousers=True,
    ),
    RiderParams(
        "adult-172",
        1.72,
        top_color=(0.05, 0.20, 0.55),
        bottoms_color=(0.05, 0.05, 0.06),
        shoes_color=(0.05, 0.05, 0.05),
        skin_color=(0.85, 0.66, 0.52),
        helmet=True,
        helmet_color=(0.85, 0.10, 0.10),
    ),
    RiderParams(
        "adult-178",
        1.78,
        leg_ratio=0.51,
        torso_ratio=0.28,
        arm_ratio=0.39,
        shoulder_ratio=0.21,
        head_ratio=0.125,
        girth=0.9,
        top_color=(0.98, 0.85, 0.10),
        bottoms_color=(0.10, 0.10, 0.12),
        shoes_color=(0.95, 0.95, 0.95),
        skin_color=(0.40, 0.27, 0.18),
        hair_color=(0.03, 0.03, 0.03),
        helmet=True,
        helmet_color=(0.95, 0.95, 0.95),
    ),
    RiderParams(
        "adult-185",
        1.85,
        leg_ratio=0.47,
        torso_ratio=0.31,
        arm_ratio=0.38,
        shoulder_ratio=0.215,
        head_ratio=0.125,
        girth=1.15,
        top_color=(0.45, 0.45, 0.48),
        bottoms_color=(0.12, 0.18, 0.35),
        shoes_color=(0.45, 0.28, 0.15),
        skin_color=(0.95, 0.80, 0.70),
        hair_color=(0.60, 0.25, 0.10),
        helmet=False,
        long_sleeves=True,
        long_trousers=True,
    ),
    RiderParams(
        "adult-195",
        1.95,
        leg_ratio=0.50,
        torso_ratio=0.29,
        arm_ratio=0.39,
        shoulder_ratio=0.21,
        head_ratio=0.12,
        girth=1.05,
        top_color=(0.10, 0.60, 0.55),
        bottoms_color=(0.05, 0.05, 0.05),
        shoes_color=(0.10, 0.10, 0.10),
        skin_color=(0.78, 0.57, 0.42),
        hair_color=(0.20, 0.12, 0.06),
        helmet=True,
        helmet_color=(0.15, 0.15, 0.15),
    ),
    RiderParams(
        "commuter-168",
        1.68,
        leg_ratio=0.48,
        torso_ratio=0.30,
        arm_ratio=0.375,
        hip_ratio=0.115,
        head_ratio=0.13,
        girth=1.1,
        top_color=(0.55, 0.10, 0.15),
        bottoms_color=(0.15, 0.20, 0.40),
        shoes_color=(0.20, 0.12, 0.08),
        skin_color=(0.72, 0.52, 0.38),
        hair_color=(0.35, 0.33, 0.30),
        helmet=False,
        long_sleeves=True,
        long_trousers=True,
    ),
)


def get_rider(rider: int | str | RiderParams) -> RiderParams:
    """A roster rider by index or name (a RiderParams passes through); unknown -> Bike8dError listing ids."""
    if isinstance(rider, RiderParams):
        return rider
    names = [r.name for r in RIDERS]
    if isinstance(rider, str) and rider.strip().lstrip("-").isdigit():
        rider = int(rider)
    if isinstance(rider, int) and not isinstance(rider, bool):
        if 0 <= rider < len(RIDERS):
            return RIDERS[rider]
    elif isinstance(rider, str) and rider in names:
        return RIDERS[names.index(rider)]
    raise Bike8dError(
        f"unknown rider {rider!r}; riders are 0..{len(RIDERS) - 1} or one of {', '.join(names)}"
    )


# --- fitting a rider to a bicycle -----------------------------------------------------------------
def _canonical(bicycle) -> np.ndarray:
    kc = np.asarray(bicycle.keypoints, dtype=np.float64)
    if kc.shape != (NUM_KEYPOINTS, 3):
        raise ValueError(f"bicycle.keypoints: expected shape ({NUM_KEYPOINTS}, 3), got {kc.shape}")
    return kc


@dataclass(frozen=True)
class Fit:
    """How a rider sits on one bicycle, independent of the articulation (body frame, metres)."""

    hip_centre: np.ndarray  # (3,) midpoint of the hip joints
    torso_dir: np.ndarray  # (3,) unit, hip centre -> shoulder centre
    shoulder_centre: np.ndarray  # (3,)


def foot_axes(pitch: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit sole direction (heel -> toe) and sole normal (sole -> instep) for a toe-down pitch.

    (...,) rad -> two (..., 3)."""
    c, s, z = np.cos(pitch), np.sin(pitch), np.zeros_like(pitch)
    return np.stack([c, s, z], -1), np.stack([s, -c, z], -1)


def ankle_offset(rider: RiderParams, pitch: np.ndarray) -> np.ndarray:
    """Ankle joint minus pedal centre when the ball of the foot is on the pedal, (...,) rad -> (..., 3) m."""
    f, u = foot_axes(np.asarray(pitch, dtype=np.float64))
    return -BALL_FORWARD_SHARE * rider.foot_length * f + (rider.ankle_height + PEDAL_HALF_THICKNESS) * u


def foot_pitch(rider: RiderParams, hip: np.ndarray, pedal: np.ndarray) -> np.ndarray:
    """Toe-down pitch of the foot (rad) for a hip joint and a pedal centre, (..., 3) -> (...).

    FOOT_PITCH_DEG while the hip-ankle distance stays below ANKLING_START of the leg's length; beyond,
    the toes drop just enough to keep it there (the ankle rises towards the hip), at most
    FOOT_PITCH_MAX_DEG. Closed form: the ankle runs on a circle about the pedal as the pitch changes,
    d(p)^2 = dz^2 + D^2 + r^2 - 2 r D cos(psi0 + p - beta).
    """
    p0, p_max = np.deg2rad(FOOT_PITCH_DEG), np.deg2rad(FOOT_PITCH_MAX_DEG)
    o0 = ankle_offset(rider, 0.0)
    r, psi0 = np.hypot(o0[0], o0[1]), np.arctan2(o0[1], o0[0])
    D = np.asarray(hip, dtype=np.float64) - np.asarray(pedal, dtype=np.float64)  # (..., 3)
    Dxy = np.maximum(np.hypot(D[..., 0], D[..., 1]), 1e-9)
    beta = np.arctan2(D[..., 1], D[..., 0])
    d_t = ANKLING_START * rider.leg_length
    base = D[..., 2] ** 2 + Dxy**2 + r * r
    delta0 = (psi0 + p0 - beta + np.pi) % (2 * np.pi) - np.pi  # angle the pitch can still close
    d0_sq = base - 2 * r * Dxy * np.cos(delta0)
    c_t = (base - d_t**2) / (2 * r * Dxy)
    step = np.where(c_t >= 1.0, -delta0, -np.arccos(np.clip(c_t, -1.0, 1.0)) - delta0)
    need = (d0_sq > d_t**2) & (delta0 < 0)
    return np.where(need, np.clip(p0 + np.maximum(step, 0.0), p0, p_max), p0)


@functools.lru_cache(maxsize=512)
def _fit_cached(rider: RiderParams, kc_bytes: bytes) -> Fit:
    kc = np.frombuffer(kc_bytes, dtype=np.float64).reshape(NUM_KEYPOINTS, 3)
    H = rider.height
    hip = kc[SEAT] + HIP_ABOVE_SADDLE_RATIO * H * UP - HIP_BEHIND_SADDLE_RATIO * H * FORWARD
    # Torso lean: shoulders on the circle of radius `torso` about the hips, at ARM_EXTENSION of the
    # arm's length from the grips (zero steering), the higher of the two solutions.
    grip = (kc[LEFT_HANDLE] + kc[RIGHT_HANDLE]) / 2
    dz = abs(kc[LEFT_HANDLE, 2] - kc[RIGHT_HANDLE, 2]) / 2 - rider.shoulder_ratio * H / 2
    reach = ARM_EXTENSION * rider.arm_length
    planar = np.sqrt(max(reach**2 - dz**2, 1e-6))
    p = circle_circle_upper(hip[:2], rider.torso, grip[:2], planar)
    if p is not None:
        d = p - hip[:2]
    elif np.linalg.norm(grip[:2] - hip[:2]) > rider.torso + planar:
        d = grip[:2] - hip[:2]  # bars too far: lean straight at them
    else:
        d = np.array([0.0, -1.0])  # bars too close: sit upright
    lean = np.clip(np.rad2deg(np.arctan2(-d[1], d[0])), *LEAN_RANGE_DEG)
    torso_dir = np.array([np.cos(np.deg2rad(lean)), -np.sin(np.deg2rad(lean)), 0.0])
    return Fit(hip, torso_dir, hip + rider.torso * torso_dir)


def fit(rider: RiderParams, bicycle) -> Fit:
    """The rider's seat position and torso lean on a bicycle (cached per rider and bicycle geometry)."""
    return _fit_cached(rider, np.ascontiguousarray(_canonical(bicycle)).tobytes())


def _hip(fit_: Fit, rider: RiderParams, side: str) -> np.ndarray:
    return fit_.hip_centre + SIDE_SIGN[side] * rider.hip_ratio * rider.height / 2 * LEFT


def _shoulder(fit_: Fit, rider: RiderParams, side: str) -> np.ndarray:
    return fit_.shoulder_centre + SIDE_SIGN[side] * rider.shoulder_ratio * rider.height / 2 * LEFT


def _elbow_pole(side: str) -> np.ndarray:
    return ELBOW_POLE * np.array([1.0, 1.0, SIDE_SIGN[side]])


@dataclass(frozen=True)
class RiderPose:
    """The posed skeleton, body frame, metres. Joints keyed '<side>_<joint>' and 'hip_centre', ..."""

    joints: dict[str, np.ndarray]  # name -> (3,)
    hands_reached: dict[str, bool]  # side -> the hand is on its grip (else the arm points at it)
    feet_reached: dict[str, bool]  # side -> the foot is on its pedal
    foot_pitch: dict[str, float]  # side -> toe-down pitch of the sole, rad
    fit: Fit = field(repr=False)


def _as_pose(pose) -> np.ndarray:
    if isinstance(pose, dict):
        return pose_from_dict(pose, fill_missing=True)
    p = np.asarray(pose, dtype=np.float64).reshape(-1)
    if p.shape != (NUM_PARAMS,):
        raise ValueError(f"pose: expected shape ({NUM_PARAMS},), got {np.shape(pose)}")
    return p


def _articulated(kc: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """Steering and crank articulation only (the rider lives in the body frame). -> (11, 3)."""
    art = np.zeros(NUM_PARAMS)
    art[THETA_P], art[THETA_S] = pose[THETA_P], pose[THETA_S]
    return articulate(kc, art)


def solve(rider: RiderParams, bicycle, pose) -> RiderPose:
    """Inverse kinematics of the rider on a bicycle for pose's theta_p and theta_s (body frame).

    Hips on the saddle, feet (ball of the foot) on the cranked pedals, hands on the steered grips;
    a limb whose target is out of reach points straight at it at full length.
    """
    rider = get_rider(rider)
    kc = _canonical(bicycle)
    k = _articulated(kc, _as_pose(pose))  # (11, 3)
    F = fit(rider, bicycle)
    J: dict[str, np.ndarray] = {"hip_centre": F.hip_centre, "shoulder_centre": F.shoulder_centre}
    hands, feet, pitch = {}, {}, {}
    for side in SIDES:
        hip, pedal = _hip(F, rider, side), k[PEDAL_OF[side]]
        pitch[side] = float(foot_pitch(rider, hip, pedal))
        offset = ankle_offset(rider, pitch[side])
        leg = two_bone_ik(hip, pedal + offset, rider.thigh, rider.shin, KNEE_POLE)
        J[f"{side}_hip"], J[f"{side}_knee"], J[f"{side}_ankle"] = hip, leg.mid, leg.end
        J[f"{side}_foot"] = leg.end - offset  # the point that sits on the pedal centre
        feet[side] = leg.reached
        sh = _shoulder(F, rider, side)
        arm = two_bone_ik(sh, k[GRIP_OF[side]], rider.upper_arm, rider.forearm, _elbow_pole(side))
        J[f"{side}_shoulder"], J[f"{side}_elbow"], J[f"{side}_hand"] = sh, arm.mid, arm.end
        hands[side] = arm.reached
    neck_dir = unit(UP + NECK_TILT * F.torso_dir)
    J["neck_top"] = F.shoulder_centre + rider.neck_ratio * rider.height * neck_dir
    J["head_centre"] = J["neck_top"] + rider.head_ratio * rider.height / 2 * unit(UP + 0.15 * FORWARD)
    return RiderPose(J, hands, feet, pitch, F)


# --- can_ride -------------------------------------------------------------------------------------
def _segment_distances(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distances of points (N, 3) from the segment a-b. -> (N,)."""
    ab = b - a
    t = np.clip((p - a) @ ab / max(float(ab @ ab), 1e-12), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=-1)


def ride_problems(rider: RiderParams, bicycle) -> list[str]:
    """Why a rider cannot ride a bicycle (empty list: they can).

    Over a full crank turn (CRANK_SAMPLES angles) per leg: the hip-ankle distance (with ankling) stays
    within LEG_MAX_EXTENSION of the leg's length, the knee opens at least KNEE_MIN_ANGLE_DEG and clears
    the handlebar (zero steering); and both hands reach the grips at zero steering.
    """
    rider = get_rider(rider)
    kc = _canonical(bicycle)
    F = fit(rider, bicycle)
    problems = []
    a, b = rider.thigh, rider.shin
    d_fold = np.sqrt(a * a + b * b - 2 * a * b * np.cos(np.deg2rad(KNEE_MIN_ANGLE_DEG)))
    poses = np.zeros((CRANK_SAMPLES, NUM_PARAMS))
    poses[:, THETA_P] = np.linspace(-180.0, 180.0, CRANK_SAMPLES, endpoint=False)
    k = articulate(kc, poses)  # (CRANK_SAMPLES, 11, 3)
    knee_r = _limb_radii(rider)["knee"]
    bars = [(kc[STEERING_AXIS_1], kc[GRIP_OF[s]]) for s in SIDES]
    for side in SIDES:
        hip, pedals = _hip(F, rider, side), k[:, PEDAL_OF[side]]
        ankles = pedals + ankle_offset(rider, foot_pitch(rider, hip, pedals))  # (CRANK_SAMPLES, 3)
        d = np.linalg.norm(ankles - hip, axis=-1)
        if d.max() > LEG_MAX_EXTENSION * (a + b):
            problems.append(f"{side} leg too short: ankle {d.max():.3f} m from the hip, leg {a + b:.3f} m")
            continue
        if d.min() < d_fold:
            problems.append(f"{side} leg too long: knee closes below {KNEE_MIN_ANGLE_DEG:.0f} deg at the top")
            continue
        knees = two_bone_mids(hip, ankles, a, b, KNEE_POLE)  # (CRANK_SAMPLES, 3)
        gap = np.min([_segment_distances(knees, p, q) for p, q in bars], axis=0)
        hit = np.flatnonzero(gap < knee_r + KNEE_BAR_CLEARANCE)
        if hit.size:
            problems.append(f"{side} knee hits the handlebar at theta_p = {poses[hit[0], THETA_P]:.0f} deg")
    rp = solve(rider, bicycle, _pose(0.0, 0.0))
    for side in SIDES:
        if not rp.hands_reached[side]:
            problems.append(f"{side} hand does not reach its grip at zero steering")
    return problems


def can_ride(rider: RiderParams, bicycle) -> bool:
    """True when the rider's legs reach the pedals over the whole crank turn without folding too far or
    hitting the bars, and the hands reach the grips at zero steering (see `ride_problems`; cached)."""
    return _can_ride_cached(get_rider(rider), np.ascontiguousarray(_canonical(bicycle)).tobytes())


@functools.lru_cache(maxsize=4096)
def _can_ride_cached(rider: RiderParams, kc_bytes: bytes) -> bool:
    return not ride_problems(rider, _KeypointsOnly(np.frombuffer(kc_bytes).reshape(NUM_KEYPOINTS, 3)))


@dataclass(frozen=True)
class _KeypointsOnly:
    keypoints: np.ndarray


def _pose(theta_p: float, theta_s: float) -> np.ndarray:
    p = np.zeros(NUM_PARAMS)
    p[THETA_P], p[THETA_S] = theta_p, theta_s
    return p


# --- meshes ---------------------------------------------------------------------------------------
LIMB_SECTIONS = 12  # around a limb
ELLIPSOID_SUBDIVISIONS = 2  # icosphere level for torso and head (320 triangles)


def _limb_radii(r: RiderParams) -> dict[str, float]:
    """Limb radii at the joints, m (fractions of height scaled by girth)."""
    s = r.height * r.girth
    return {
        "hip": 0.048 * s,
        "knee": 0.029 * s,
        "ankle": 0.020 * s,
        "shoulder": 0.026 * s,
        "elbow": 0.020 * s,
        "wrist": 0.016 * s,
        "neck": 0.030 * s,
    }


@functools.lru_cache(maxsize=1)
def _unit_capsule() -> trimesh.Trimesh:
    return trimesh.creation.capsule(height=2.0, radius=1.0, count=[LIMB_SECTIONS, 8])


@functools.lru_cache(maxsize=1)
def _unit_sphere() -> trimesh.Trimesh:
    return trimesh.creation.icosphere(subdivisions=ELLIPSOID_SUBDIVISIONS)


def _tapered_limb(length: float, r0: float, r1: float) -> tuple[np.ndarray, np.ndarray]:
    """A capsule along local +z from 0 to `length`, radius r0 at 0 and r1 at the far end."""
    c = _unit_capsule()
    v = c.vertices.copy()
    top = v[:, 2] > 0
    r = np.where(top, r1, r0)[:, None]
    local = v[:, 2] - np.where(top, 1.0, -1.0)  # each hemisphere about its own centre, [-1, 1]
    out = np.column_stack(
        [v[:, 0] * r[:, 0], v[:, 1] * r[:, 0], local * r[:, 0] + np.where(top, length, 0.0)]
    )
    return out, c.faces


def _ellipsoid(rx: float, ry: float, rz: float, dome: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """An ellipsoid centred at the origin (dome: its z >= 0 half, flat below)."""
    s = _unit_sphere()
    v = s.vertices * np.array([rx, ry, rz])
    if dome:
        v[:, 2] = np.maximum(v[:, 2], 0.0)
    return v, s.faces


def _box(ex: float, ey: float, ez: float) -> tuple[np.ndarray, np.ndarray]:
    b = trimesh.creation.box(extents=[ex, ey, ez])
    return np.asarray(b.vertices), np.asarray(b.faces)


@dataclass(frozen=True)
class _Segment:
    name: str
    material: str  # key into the rider's materials
    vertices: np.ndarray  # (V, 3) local frame
    faces: np.ndarray  # (F, 3)


@functools.lru_cache(maxsize=64)
def _segments(rider: RiderParams) -> dict[str, _Segment]:
    """Every body segment of a rider in its local frame, built once."""
    H, g = rider.height, rider.girth
    R = _limb_radii(rider)
    top_arm = "top" if rider.long_sleeves else "skin"
    bottom_leg = "bottoms" if rider.long_trousers else "skin"
    head = rider.head_ratio * H
    segs = {
        # torso pieces in the torso frame: local z along the torso, x forward, y = the rider's right
        "pelvis": ("bottoms", _ellipsoid(0.065 * H * g, rider.hip_ratio * H / 2 + R["hip"] * 0.9, 0.06 * H)),
        "belly": ("top", _ellipsoid(0.06 * H * g, 0.085 * H * g, 0.65 * rider.torso / 2)),
        "chest": (
            "top",
            _ellipsoid(0.068 * H * g, rider.shoulder_ratio * H / 2 + 0.01 * H, 0.50 * rider.torso / 2),
        ),
        "neck": ("skin", _tapered_limb(rider.neck_ratio * H + 0.02 * H, R["neck"], R["neck"] * 0.9)),
        # head frame: z up, x forward (the face), y lateral
        "head": ("skin", _ellipsoid(0.40 * head, 0.33 * head, 0.5 * head)),
        "nose": ("skin", _ellipsoid(0.035 * head, 0.03 * head, 0.05 * head)),
    }
    if rider.helmet:
        segs["helmet"] = ("helmet", _ellipsoid(0.50 * head, 0.40 * head, 0.42 * head, dome=True))
    else:
        segs["hair"] = ("hair", _ellipsoid(0.42 * head, 0.35 * head, 0.36 * head, dome=True))
    for side in SIDES:
        segs[f"{side}_thigh"] = ("bottoms", _tapered_limb(rider.thigh, R["hip"], R["knee"]))
        segs[f"{side}_shin"] = (bottom_leg, _tapered_limb(rider.shin, R["knee"], R["ankle"]))
        segs[f"{side}_upper_arm"] = ("top", _tapered_limb(rider.upper_arm, R["shoulder"], R["elbow"]))
        wrist = rider.forearm - 0.05 * H
        segs[f"{side}_forearm"] = (top_arm, _tapered_limb(wrist, R["elbow"], R["wrist"]))
        segs[f"{side}_hand"] = ("skin", _ellipsoid(0.022 * H * g, 0.028 * H * g, 0.05 * H))
        fl = rider.foot_length
        segs[f"{side}_shoe"] = ("shoes", _box(1.05 * fl, 0.36 * fl * g, rider.ankle_height + 0.02 * H))
    return {
        n: _Segment(n, m, np.asarray(v, dtype=np.float64), np.asarray(f)) for n, (m, (v, f)) in segs.items()
    }


@functools.lru_cache(maxsize=64)
def rider_materials(rider: RiderParams) -> dict[str, Material]:
    """The rider's surfaces by role: skin, top, bottoms, shoes, hair, helmet."""
    return {
        "skin": Material("skin", rider.skin_color, metallic=0.0, roughness=0.7),
        "top": Material("cloth", rider.top_color, metallic=0.0, roughness=0.85),
        "bottoms": Material("cloth", rider.bottoms_color, metallic=0.0, roughness=0.85),
        "shoes": Material("shoes", rider.shoes_color, metallic=0.0, roughness=0.6),
        "hair": Material("hair", rider.hair_color, metallic=0.0, roughness=0.9),
        "helmet": Material("helmet", rider.helmet_color, metallic=0.0, roughness=0.35),
    }


def _frame(origin: np.ndarray, z: np.ndarray, x_hint: np.ndarray) -> np.ndarray:
    return frame_from_axis(origin, z, x_hint)


def _segment_transforms(rider: RiderParams, rp: RiderPose) -> dict[str, np.ndarray]:
    """4 x 4 local -> body-frame transform of every segment for a solved pose."""
    J, F, H = rp.joints, rp.fit, rider.height
    t = F.torso_dir
    hip, sh = J["hip_centre"], J["shoulder_centre"]
    T = {
        "pelvis": _frame(hip + 0.02 * H * t, t, FORWARD),
        "belly": _frame(hip + 0.38 * rider.torso * t, t, FORWARD),
        "chest": _frame(hip + 0.76 * rider.torso * t, t, FORWARD),
        "neck": _frame(sh - 0.02 * H * unit(J["neck_top"] - sh), J["neck_top"] - sh, FORWARD),
    }
    head_up = unit(J["head_centre"] - J["neck_top"])
    T["head"] = _frame(J["head_centre"], head_up, FORWARD)
    head = rider.head_ratio * H
    face = unit(FORWARD - np.dot(FORWARD, head_up) * head_up)
    T["nose"] = _frame(J["head_centre"] + 0.40 * head * face - 0.05 * head * head_up, head_up, FORWARD)
    cap = "helmet" if rider.helmet else "hair"
    lift = 0.10 if rider.helmet else 0.08
    T[cap] = _frame(J["head_centre"] + lift * head * head_up - 0.04 * head * face, head_up, FORWARD)
    for side in SIDES:
        h, k, a = J[f"{side}_hip"], J[f"{side}_knee"], J[f"{side}_ankle"]
        T[f"{side}_thigh"] = _frame(h, k - h, FORWARD)
        T[f"{side}_shin"] = _frame(k, a - k, FORWARD)
        s, e, w = J[f"{side}_shoulder"], J[f"{side}_elbow"], J[f"{side}_hand"]
        T[f"{side}_upper_arm"] = _frame(s, e - s, UP)
        T[f"{side}_forearm"] = _frame(e, w - e, UP)
        T[f"{side}_hand"] = _frame(w, w - e, UP)
        # Shoe box: x along the sole, z up from the sole, centred between heel and toe.
        fl = rider.foot_length
        f, u = foot_axes(np.asarray(rp.foot_pitch[side]))
        sole_mid = a + (0.30 * fl) * f - rider.ankle_height * u
        centre = sole_mid + (rider.ankle_height + 0.02 * H) / 2 * u
        M = np.eye(4)
        M[:3, 0], M[:3, 1], M[:3, 2] = f, np.cross(u, f), u
        M[:3, 3] = centre
        T[f"{side}_shoe"] = M
    return T


@functools.lru_cache(maxsize=64)
def _layout(rider: RiderParams) -> dict[str, tuple[list[str], np.ndarray]]:
    """Per material: the segments it gathers and their faces, concatenated with vertex offsets."""
    segs = _segments(rider)
    out: dict[str, tuple[list[str], np.ndarray]] = {}
    for mat in rider_materials(rider):
        names = [n for n, s in segs.items() if s.material == mat]
        if not names:
            continue
        faces, offset = [], 0
        for n in names:
            faces.append(segs[n].faces + offset)
            offset += len(segs[n].vertices)
        out[mat] = (names, np.concatenate(faces))
    return out


def mount(rider: RiderParams | int | str, bicycle, pose) -> list[MeshPiece]:
    """The rider's meshes on a bicycle, posed for pose's theta_p and theta_s, in the BODY frame.

    Args:
        rider: RiderParams, or a roster index or name.
        bicycle: anything with `.keypoints` (11, 3), canonical, body frame (a `Bicycle`).
        pose: (8,) in PARAMS order (degrees, metres) or a dict; only theta_p, theta_s are used.
    Returns:
        One MeshPiece per material ("rider_skin", "rider_top", ...), part "rider". World vertices are
        body_transform(pose) applied to these.
    """
    rider = get_rider(rider)
    rp = solve(rider, bicycle, pose)
    T = _segment_transforms(rider, rp)
    segs, mats = _segments(rider), rider_materials(rider)
    pieces = []
    for mat, (names, faces) in _layout(rider).items():
        verts = np.concatenate([segs[n].vertices @ T[n][:3, :3].T + T[n][:3, 3] for n in names])
        mesh = trimesh.Trimesh(vertices=verts, faces=faces, process=False)
        pieces.append(MeshPiece(name=f"rider_{mat}", part="rider", mesh=mesh, material=mats[mat]))
    return pieces


def format_riders() -> str:
    """The roster as a table (`bike8d riders`), with the catalogue bicycles each rider can ride."""
    from bike8d.assets.bicycle import canonical_keypoints, solve_geometry
    from bike8d.assets.catalogue import CATALOGUE

    bikes = [(p.name, _KeypointsOnly(canonical_keypoints(solve_geometry(p)))) for p in CATALOGUE]
    head = (
        f"{'id':>2}  {'name':<13} {'height':>6} {'leg':>5} {'torso':>5} {'arm':>5} {'helmet':<6} "
        f"{'clothing':<29} rides"
    )
    lines = [head, "-" * len(head)]
    for i, r in enumerate(RIDERS):
        sleeves = "long sleeves" if r.long_sleeves else "short sleeves"
        clothes = f"{sleeves}, {'trousers' if r.long_trousers else 'shorts'}"
        rides = [name for name, b in bikes if can_ride(r, b)]
        lines.append(
            f"{i:>2}  {r.name:<13} {r.height:>6.2f} {r.leg_length:>5.2f} {r.torso:>5.2f} "
            f"{r.arm_length:>5.2f} {'yes' if r.helmet else 'no':<6} {clothes:<29} "
            f"{len(rides):>2}/{len(bikes)}: {' '.join(rides)}"
        )
    lines.append("metres; leg = hip to ankle joint, torso = hips to shoulders, arm = shoulder to grip")
    return "\n".join(lines)
