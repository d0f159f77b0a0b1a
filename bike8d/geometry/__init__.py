"""Pure geometry (numpy/torch): rotations, camera projection, the crop map H_b, oriented 3D boxes."""

from bike8d.geometry.camera import DEFAULT_C, DEFAULT_K, Camera, depth, inside_image, project
from bike8d.geometry.crop import (
    box_info,
    crop_matrix,
    crop_points,
    denormalise_crop,
    mirror_box,
    normalise_crop,
    uncrop_points,
    warp_crop,
)
from bike8d.geometry.rotation import axis_angle_matrix, euler_xyz_to_matrix, rotation_angle_deg

__all__ = [
    "DEFAULT_C", "DEFAULT_K", "Camera", "axis_angle_matrix", "box_info", "crop_matrix", "crop_points",
    "denormalise_crop", "depth", "euler_xyz_to_matrix", "inside_image", "mirror_box", "normalise_crop",
    "project", "rotation_angle_deg", "uncrop_points", "warp_crop",
]
