"""A toy bicycle of trimesh primitives with the assets contract (pieces, keypoints, posed_pieces)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import trimesh

from bike8d.assets.materials import CHROME, RUBBER, TYRE_BLACK, Material, paint
from bike8d.kinematics.articulation import articulation_transforms, body_transform

# Canonical keypoints, body frame (x forward, y down, z left), SPEC order.
KEYPOINTS = np.array([
    [0.45, -0.95, 0.22],   # left_handle
    [0.45, -0.95, -0.22],  # right_handle
    [0.60, -0.34, 0.0],    # front_wheel_center
    [0.50, -0.85, 0.0],    # steering_axis_1
    [0.56, -0.68, 0.0],    # steering_axis_2
    [0.17, -0.28, -0.10],  # pedal_right
    [-0.17, -0.28, 0.10],  # pedal_left
    [0.0, -0.28, 0.0],     # pedal_axle
    [-0.20, -0.95, 0.0],   # seat
    [0.0, 0.0, 0.0],       # ground
    [-0.42, -0.34, 0.0],   # rear_wheel_center
])


@dataclass
class Piece:
    name: str
    part: str
    mesh: trimesh.Trimesh
    material: Material


def _tube(a, b, r=0.018):
    return trimesh.creation.cylinder(radius=r, segment=np.array([a, b], float), sections=24)


def _axle(c, r, half):
    c = np.asarray(c, float)
    return trimesh.creation.cylinder(radius=r, segment=[c - [0, 0, half], c + [0, 0, half]], sections=24)


def _wheel(c):
    t = trimesh.creation.torus(major_radius=0.31, minor_radius=0.03, major_sections=48, minor_sections=12)
    t.apply_translation(c)  # the torus axis is z: the wheel lies in the x-y plane
    return t


def _box(c, extents):
    b = trimesh.creation.box(extents=extents)
    b.apply_translation(c)
    return b


class ToyBicycle:
    def __init__(self, name="toy", color=(0.8, 0.1, 0.1)):
        k = KEYPOINTS
        frame = paint(color)
        self.name = name
        self.keypoints = k.copy()
        self.pieces = [
            Piece("rear_tyre", "body", _wheel(k[10]), TYRE_BLACK),
            Piece("front_tyre", "steering", _wheel(k[2]), TYRE_BLACK),
            Piece("rear_hub", "body", _axle(k[10], 0.025, 0.05), CHROME),
            Piece("front_hub", "steering", _axle(k[2], 0.025, 0.05), CHROME),
            Piece("bottom_bracket", "body", _axle(k[7], 0.025, 0.04), frame),
            Piece("head_tube", "body", _tube(k[4], k[3], 0.022), frame),
            Piece("down_tube", "body", _tube(k[4], k[7]), frame),
            Piece("seat_tube", "body", _tube(k[7], k[8] + [0, 0.04, 0]), frame),
            Piece("top_tube", "body", _tube(k[3] + [0.02, 0.05, 0], k[8] + [0.05, 0.08, 0]), frame),
            Piece("chain_stay", "body", _tube(k[7], k[10], 0.012), frame),
            Piece("fork", "steering", _tube(k[4], k[2], 0.015), CHROME),
            Piece("stem", "steering", _tube(k[3], (k[0] + k[1]) / 2, 0.015), CHROME),
            Piece("bar", "steering", _tube(k[0], k[1], 0.012), CHROME),
            Piece("grip_left", "steering", _axle(k[0], 0.017, 0.05), RUBBER),
            Piece("grip_right", "steering", _axle(k[1], 0.017, 0.05), RUBBER),
            Piece("crank_right", "crank", _box([k[5, 0] / 2, k[7, 1], -0.045], (0.17, 0.03, 0.01)), CHROME),
            Piece("crank_left", "crank", _box([k[6, 0] / 2, k[7, 1], 0.045], (0.17, 0.03, 0.01)), CHROME),
            Piece("pedal_right", "crank", _box(k[5], (0.08, 0.02, 0.09)), RUBBER),
            Piece("pedal_left", "crank", _box(k[6], (0.08, 0.02, 0.09)), RUBBER),
            Piece("saddle", "body", _box(k[8] + [0, 0.025, 0], (0.25, 0.05, 0.12)), RUBBER),
        ]
        allv = np.concatenate([p.mesh.vertices for p in self.pieces])
        self.box3d_canonical = {"min": allv.min(0).tolist(), "max": allv.max(0).tolist()}

    def posed_pieces(self, pose):
        pose = torch.as_tensor(np.asarray(pose, float))
        B = body_transform(pose).numpy()
        A = {k: v.numpy() for k, v in articulation_transforms(torch.as_tensor(self.keypoints), pose).items()}
        return [(p, B @ A[p.part]) for p in self.pieces]


def box_rider(centre, extents=(0.3, 0.5, 0.1)):
    """A 'rider' made of one box in the body frame (part 'rider')."""
    return [Piece("rider_box", "rider", _box(centre, extents), Material("cloth", (0.2, 0.3, 0.8)))]
