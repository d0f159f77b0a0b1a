"""Flip test (`model.fit_flip`): the network also reads the image flipped left-right, and the two
readings are combined before the test-time fit.

A bicycle's mirror image is a bicycle (kinematics.pose.mirror_pose), so the flipped input asks the
network the same question a second time with other pixels, and its answer, mirrored back, is a second
estimate. The crop of the flipped image is the crop flipped (geometry.crop: H_b commutes with u -> W - u
when the box is mirrored too) and its camera is geometry.camera.mirror_camera. Combined:

- 2D keypoints: averaged, each left/right pair first given the naming of the unflipped reading that fits
  best (identity-free `axial` pairs; their which-is-nearer logits are averaged the same way) or renamed
  by the flip (`named` pairs);
- the body shape (canonical keypoints): averaged;
- the pose: averaged where the two readings agree on the heading (within AGREE_DEG of yaw); where they do
  not -- front read as rear, most often -- the reading whose projection explains the averaged keypoints
  better is kept whole (averaging two opposite headings would give a side view that neither saw); so is
  its crank angle where the cranks are more than a quarter turn apart.

Everything is symmetric in the two readings, so flipping the input flips the combined answer.
"""

from __future__ import annotations

import torch

from bike8d.geometry.camera import mirror_camera
from bike8d.geometry.crop import mirror_box
from bike8d.kinematics.articulation import mirror_canonical
from bike8d.kinematics.fit import keypoint_residual, pair_swaps, swap_pairs
from bike8d.kinematics.keypoints import FLIP_PERMUTATION
from bike8d.kinematics.pose import PERIODIC_INDEX, THETA_P, THETA_Y, mirror_pose, wrap_deg

AGREE_DEG = 60.0  # the two readings' yaws closer than this are averaged


def flip_inputs(crop, image, box_info, camera: dict) -> tuple:
    """The inputs of the image flipped left-right: crop and full image flipped, the CLIFF box numbers'
    centre x negated, the camera mirrored (K, C, R) and its box mirrored in the image."""
    W = camera["size"][:, 0].to(camera["K"].dtype)
    K, C, R = mirror_camera(camera["K"], camera["C"], camera["R"], W)
    box = mirror_box(camera["box"], W.to(camera["box"].dtype))
    info = box_info.clone()
    info[:, 0] = -info[:, 0]
    return crop.flip(-1), image.flip(-1), info, {**camera, "K": K, "C": C, "R": R, "box": box}


def _unflip_keypoints(kp2d: torch.Tensor, named: bool) -> torch.Tensor:
    """Normalised crop coordinates of the flipped crop -> the crop's (x -> -x); named pairs renamed."""
    out = kp2d * kp2d.new_tensor([-1.0, 1.0])
    return out[:, list(FLIP_PERMUTATION)] if named else out


def _circular_mean(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    return a + wrap_deg(b - a) / 2


def _residual(model, canonical, pose, kp2d, camera) -> torch.Tensor:
    return keypoint_residual(canonical, pose, kp2d, camera["K"], camera["C"], camera["box"], camera["R"],
                             named=model.cfg.keypoint_pairs == "named")


def combine(model, a: dict, b: dict, camera: dict) -> dict:
    """Output `a` of the input and `b` of the flipped input (same network, `camera` the input's) -> one
    output dict with kp2d, pair_near, canonical, pose, keypoints_3d and heading combined."""
    named = model.cfg.keypoint_pairs == "named"
    kb = _unflip_keypoints(b["kp2d"], named)
    out = dict(a)
    if not named:  # identity-free pairs: name b's the way that fits a's, and carry its nearness logits along
        swap = pair_swaps(kb, a["kp2d"])  # (B, 2)
        kb = swap_pairs(kb, swap)
        if "pair_near" in a:
            out["pair_near"] = (a["pair_near"] + torch.where(swap, -b["pair_near"], b["pair_near"])) / 2
    out["kp2d"] = (a["kp2d"] + kb) / 2
    if "pose" not in a:  # a real batch's outputs: keypoints only
        return out
    canonical = (a["canonical"] + mirror_canonical(b["canonical"])) / 2
    pa, pb = a["pose"], mirror_pose(b["pose"])
    mean = (pa + pb) / 2
    mean[:, PERIODIC_INDEX] = _circular_mean(pa[:, PERIODIC_INDEX], pb[:, PERIODIC_INDEX])
    agree = wrap_deg(pb[:, THETA_Y] - pa[:, THETA_Y]).abs() < AGREE_DEG
    keep_b = _residual(model, canonical, pb, out["kp2d"], camera) < _residual(
        model, canonical, pa, out["kp2d"], camera)
    # cranks half a turn apart are the pedals' usual confusion: keep the better reading's, not the middle
    crank_far = wrap_deg(pb[:, THETA_P] - pa[:, THETA_P]).abs() > 90
    mean[:, THETA_P] = torch.where(crank_far, torch.where(keep_b, pb[:, THETA_P], pa[:, THETA_P]),
                                   mean[:, THETA_P])
    pose = torch.where(agree[:, None], mean, torch.where(keep_b[:, None], pb, pa))
    bike = model.bicycle(pose, canonical - model.kappa_mu)
    out.update(pose=pose, canonical=bike.canonical, keypoints_3d=bike.keypoints_3d, heading=bike.heading)
    return out


def flip_forward(model, crop, image, box_info, camera: dict, out: dict | None = None) -> dict:
    """The network on the input and on its mirror image, combined (`combine`). camera: the CAMERA_KEYS
    dict the network works in (also for a fixed-camera network: its training camera). out: the
    unflipped forward when already computed."""
    if out is None:
        out = model(crop, image, box_info, camera=camera)
    fc, fi, fb, fcam = flip_inputs(crop, image, box_info, camera)
    return combine(model, out, model(fc, fi, fb, camera=fcam), camera)

