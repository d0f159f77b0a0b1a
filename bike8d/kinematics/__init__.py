"""Keypoint and parameter tables, forward kinematics (articulate, repose, heading), BicycleModel."""

from bike8d.kinematics.articulation import (
    articulate,
    articulation_transforms,
    body_transform,
    heading,
    heading_deg,
    repose,
    steering_axis,
)
from bike8d.kinematics.keypoints import NAMES, NUM_KEYPOINTS
from bike8d.kinematics.pose import DOMAINS, NUM_PARAMS, PARAMS

__all__ = [
    "DOMAINS", "NAMES", "NUM_KEYPOINTS", "NUM_PARAMS", "PARAMS", "articulate", "articulation_transforms",
    "body_transform", "heading", "heading_deg", "repose", "steering_axis",
]
