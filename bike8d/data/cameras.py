"""Cameras of `bike8d synth --camera random`: any focal length, height, pitch, roll, image size and
distance, placed around a bicycle whose own pose stays in the SPEC domains (SPEC §1 "Any camera").

Per frame, after the bicycle's pose, a camera is drawn (uniform in each range unless said otherwise):

    image       width 480-1280 px (integer), aspect 1:1, 4:3 or 16:9 (landscape), square pixels,
                principal point at the image centre
    field       horizontal field of view 30-100 deg (fx = fy = (W / 2) / tan(fov / 2))
    height      0.3-2.5 m above the bicycle's ground (the ground keypoint's height t_y)
    pitch       25 deg down to 10 deg up (positive = looking down, towards the ground)
    roll        +-5 deg about the optical axis; yaw +-15 deg about the vertical
    distance    2.5-40 m, log-uniform: horizontal distance from the camera to the bicycle's centre
    placement   the bicycle's centre (its 3D box centre, posed) at a bearing uniform across the
                horizontal field of view widened by EDGE_MARGIN on each side; its image row follows
                from height, pitch and distance, and draws whose centre falls more than EDGE_MARGIN
                outside the image are redrawn -- so bicycles appear anywhere in the frame, cut by its
                edges too (the annotation records `truncated`).

The camera's rotation is geometry.camera.camera_rotation(yaw, pitch, roll) = (Ry(yaw) Rx(-pitch)
Rz(roll))^T (world -> camera, SPEC §1 conventions: Y down, so looking down turns the optical axis
towards +Y). At yaw = pitch = roll = 0 it is the paper's orientation (R = I).
"""

from __future__ import annotations

import math

import numpy as np

from bike8d.errors import Bike8dError
from bike8d.geometry.camera import Camera, camera_rotation, fov_intrinsics

WIDTH_PX = (480, 1280)
ASPECTS = (1.0, 4.0 / 3.0, 16.0 / 9.0)
HFOV_DEG = (30.0, 100.0)
HEIGHT_M = (0.3, 2.5)
PITCH_DEG = (-10.0, 25.0)  # positive: looking down
ROLL_DEG = (-5.0, 5.0)
YAW_DEG = (-15.0, 15.0)
DISTANCE_M = (2.5, 40.0)  # log-uniform
EDGE_MARGIN = 0.05  # of the image side: how far outside the frame the bicycle's centre may lie
MAX_TRIES = 200


def sample_camera(rng: np.random.Generator, centre: np.ndarray, ground_y: float) -> Camera:
    """A random camera (module docstring) seeing the world point `centre` (3,) (the bicycle's posed box
    centre); the ground is the plane y = ground_y."""
    centre = np.asarray(centre, float)
    for _ in range(MAX_TRIES):
        W = int(rng.integers(WIDTH_PX[0], WIDTH_PX[1] + 1))
        H = int(round(W / ASPECTS[int(rng.integers(len(ASPECTS)))]))
        hfov = rng.uniform(*HFOV_DEG)
        K = fov_intrinsics(hfov, W, H)
        height = rng.uniform(*HEIGHT_M)
        pitch, roll, yaw = rng.uniform(*PITCH_DEG), rng.uniform(*ROLL_DEG), rng.uniform(*YAW_DEG)
        dist = math.exp(rng.uniform(math.log(DISTANCE_M[0]), math.log(DISTANCE_M[1])))
        half = math.degrees(math.atan((1 + 2 * EDGE_MARGIN) * math.tan(math.radians(hfov) / 2)))
        bearing = math.radians(yaw + rng.uniform(-half, half))
        C = np.array([centre[0] - dist * math.sin(bearing), ground_y - height,
                      centre[2] - dist * math.cos(bearing)])
        cam = Camera(K=K, C=C, width=W, height=H, R=camera_rotation(yaw, pitch, roll))
        xc = cam.to_camera(centre)
        if xc[2] <= 0.5:
            continue
        u, v = (K @ xc)[:2] / xc[2]
        if -EDGE_MARGIN * W <= u <= (1 + EDGE_MARGIN) * W and -EDGE_MARGIN * H <= v <= (1 + EDGE_MARGIN) * H:
            return cam
    raise Bike8dError(f"no random camera sees the bicycle at {centre.round(3).tolist()} in {MAX_TRIES} draws")
