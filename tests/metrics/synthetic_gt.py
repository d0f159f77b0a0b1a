"""Small synthetic SPEC §5 ground truth for the metric and baseline tests (no renderer).

Random plausible bicycles (canonical keypoints in the body frame), random poses in the SPEC domains,
reposed and projected with the default camera; boxes from the projected points.
"""

from __future__ import annotations

import numpy as np

from bike8d.geometry import DEFAULT_C, DEFAULT_K, inside_image, project
from bike8d.kinematics import NAMES, PARAMS, heading, repose
from bike8d.kinematics.pose import pose_to_dict, sample_uniform

WHEEL_RADIUS = 0.35  # metres, before scaling
# A 1 m-ish city bicycle at zero articulation: body frame x forward, y down, z left (SPEC §1, §3).
BASE_KEYPOINTS = np.array([
    [0.40, -1.00, 0.25],    # left_handle
    [0.40, -1.00, -0.25],   # right_handle
    [0.60, -0.35, 0.00],    # front_wheel_center
    [0.45, -0.95, 0.00],    # steering_axis_1
    [0.52, -0.72, 0.00],    # steering_axis_2
    [0.17, -0.28, -0.10],   # pedal_right = k7 + (L, 0, -w)
    [-0.17, -0.28, 0.10],   # pedal_left = k7 + (-L, 0, w)
    [0.00, -0.28, 0.00],    # pedal_axle
    [-0.15, -0.95, 0.00],   # seat
    [0.00, 0.00, 0.00],     # ground
    [-0.42, -0.35, 0.00],   # rear_wheel_center
])


def random_bicycle(rng: np.random.Generator, vary: bool = True) -> tuple[np.ndarray, dict]:
    """(canonical keypoints (11, 3), box3d_canonical) of a random bicycle (the base one unless vary)."""
    s = rng.uniform(0.85, 1.15) if vary else 1.0
    kc = BASE_KEYPOINTS * s
    if vary:
        kc[[3, 4, 8], :2] += rng.normal(scale=0.02, size=(3, 2))  # frame geometry varies a little
    r = WHEEL_RADIUS * s
    lo = [kc[10, 0] - r, kc[:, 1].min() - 0.05, -np.abs(kc[:, 2]).max() - 0.02]
    hi = [kc[2, 0] + r, 0.0, np.abs(kc[:, 2]).max() + 0.02]
    return kc, {"min": [float(v) for v in lo], "max": [float(v) for v in hi]}


def make_gt(n: int = 20, seed: int = 0, articulated: bool = True, with_3d: bool = True,
            vary_bikes: bool = True) -> dict:
    """A COCO dict with n images of one bicycle each; splits alternate train / val."""
    rng = np.random.default_rng(seed)
    poses = sample_uniform(rng, n)  # (n, 8)
    if not articulated:
        poses[:, :2] = 0.0
    images, anns = [], []
    for i in range(n):
        kc, box = random_bicycle(rng, vary_bikes)
        k3 = repose(kc, poses[i])  # (11, 3)
        uv = project(k3, DEFAULT_K, DEFAULT_C)  # (11, 2)
        vis = inside_image(uv, 512, 512)
        kp = np.where(vis[:, None], np.hstack([uv, np.full((11, 1), 2.0)]), 0.0)  # (11, 3)
        lo, hi = uv.min(0), uv.max(0)
        bbox = [float(lo[0]), float(lo[1]), float(hi[0] - lo[0]), float(hi[1] - lo[1])]
        images.append({"id": i + 1, "file_name": f"{i:06d}.png", "width": 512, "height": 512,
                       "camera": {"K": DEFAULT_K.tolist(), "C": DEFAULT_C.tolist()}})
        a = {"id": 100 + i, "image_id": i + 1, "category_id": 1, "bbox": bbox, "area": bbox[2] * bbox[3],
             "iscrowd": 0, "num_keypoints": int(vis.sum()), "keypoints": kp.ravel().tolist(),
             "split": "train" if i % 2 == 0 else "val"}
        if with_3d:
            a.update({"pose8d": pose_to_dict(poses[i]), "keypoints_3d": k3.tolist(),
                      "keypoints_3d_canonical": kc.tolist(), "box3d_canonical": box,
                      "bike_id": f"test-{i}", "rider_id": None})
        anns.append(a)
    cat = {"id": 1, "name": "bicycle", "keypoints": list(NAMES), "skeleton": []}
    return {"images": images, "annotations": anns, "categories": [cat]}


def perfect_predictions(gt: dict) -> list[dict]:
    """Predictions equal to the ground truth (SPEC §6)."""
    preds = []
    for a in gt["annotations"]:
        kc = np.array(a["keypoints_3d_canonical"])
        pose = np.array([a["pose8d"][k] for k in PARAMS])
        preds.append({"image_id": a["image_id"], "bbox": list(a["bbox"]), "pose8d": dict(a["pose8d"]),
                      "keypoints_3d": [list(r) for r in a["keypoints_3d"]],
                      "heading": heading(kc, pose).tolist()})
    return preds
