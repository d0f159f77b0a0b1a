"""A rigid 6D baseline (`bike8d baseline`): the mean canonical template at zero articulation, fitted by PnP.

The paper's Fig. 1 argues that a rigid template (theta_p = theta_s = 0) mis-estimates articulated
bicycles. This measures it: the mean of the train split's `keypoints_3d_canonical` is fitted to 2D
keypoints with OpenCV (SQPnP, then Levenberg-Marquardt refinement, `cv2.solvePnPRefineLM`) using only
keypoints with vis > 0 (at least 4), once to the ground-truth 2D keypoints plus Gaussian pixel noise
of standard deviation sigma, once to a network's `keypoints_2d` from a predictions file. The fit is
written as a SPEC §6 predictions.json for the val split and scored with the SPEC §7 protocol
(bike8d.metrics), whose extra keys include the heading error (SPEC §3) and the IoU of the articulated
keypoints' body-frame box (`ar3d_kpbox`), which tell the articulation apart.

Camera (SPEC §1): camera axes = world axes, centre C, so OpenCV's x_cam = R_pnp X + t gives the body
pose R = R_pnp, T = t + C.
"""

from __future__ import annotations

import logging
import os

import cv2
import numpy as np

from bike8d.errors import Bike8dError
from bike8d.geometry.rotation import euler_xyz_from_matrix
from bike8d.kinematics import heading, repose
from bike8d.kinematics.pose import NUM_PARAMS, ROTATION, TRANSLATION, pose_to_dict
from bike8d.metrics.evaluate_files import read_json, summary_line, write_json, write_per_sample
from bike8d.metrics.inputs import GtSample, parse_ground_truth, parse_predictions
from bike8d.metrics.matching import match
from bike8d.metrics.protocol import evaluate

log = logging.getLogger(__name__)

MIN_PNP_POINTS = 4  # visible keypoints needed for a fit
GT_NOISE_DIR = "gt_noise"  # out/<dir>/: fit to ground-truth 2D keypoints + noise
NETWORK_DIR = "network_kp"  # out/<dir>/: fit to a predictions file's keypoints_2d


def mean_template(samples: list[GtSample], notes: list[str]) -> np.ndarray:
    """Mean canonical keypoints (11, 3), body frame, of the train split (of all samples if none is marked)."""
    train = [s for s in samples if s.split == "train" and s.keypoints_3d_canonical is not None]
    if not train:
        train = [s for s in samples if s.keypoints_3d_canonical is not None]
        if not train:
            raise Bike8dError("baseline: the dataset has no 'keypoints_3d_canonical' to build a template")
        notes.append(f"no train split: template = mean over all {len(train)} annotations")
    else:
        notes.append(f"template = mean canonical keypoints of {len(train)} train annotations")
    return np.mean([s.keypoints_3d_canonical for s in train], axis=0)


def fit_rigid_pnp(template, uv, vis, K, C, R_c=None) -> np.ndarray | None:
    """Fit the rigid template to 2D keypoints.

    Args:
        template: (11, 3) body frame, metres. uv: (11, 2) image pixels. vis: (11,) bool, the points to use.
        K: (3, 3) intrinsics. C: (3,) camera centre, world. R_c: (3, 3) world -> camera (None: identity).
    Returns:
        pose (8,) with theta_p = theta_s = 0 (degrees, metres), or None with fewer than 4 points or no
        solution in front of the camera.
    """
    vis = np.asarray(vis, bool)
    if vis.sum() < MIN_PNP_POINTS:
        return None
    obj = np.ascontiguousarray(np.asarray(template, float)[vis])  # (M, 3)
    img = np.ascontiguousarray(np.asarray(uv, float)[vis])  # (M, 2)
    K = np.asarray(K, float)
    ok, rvec, tvec = cv2.solvePnP(obj, img, K, None, flags=cv2.SOLVEPNP_SQPNP)
    if not ok:
        ok, rvec, tvec = cv2.solvePnP(obj, img, K, None, flags=cv2.SOLVEPNP_EPNP)
        if not ok:
            return None
    rvec, tvec = cv2.solvePnPRefineLM(obj, img, K, None, rvec, tvec)
    R = cv2.Rodrigues(rvec)[0]  # (3, 3) body -> camera
    if np.any((obj @ R.T + tvec.ravel())[:, 2] <= 0):
        return None
    R_c = np.eye(3) if R_c is None else np.asarray(R_c, float)
    pose = np.zeros(NUM_PARAMS)
    pose[list(ROTATION)] = euler_xyz_from_matrix(R_c.T @ R)  # body -> world
    pose[list(TRANSLATION)] = R_c.T @ tvec.ravel() + np.asarray(C, float)
    return pose


def _prediction(template: np.ndarray, pose: np.ndarray, image_id: int, bbox) -> dict:
    """A SPEC §6 entry for the rigid template at pose."""
    return {"image_id": int(image_id), "bbox": [float(v) for v in bbox], "pose8d": pose_to_dict(pose),
            "keypoints_3d": np.asarray(repose(template, pose)).tolist(),
            "heading": np.asarray(heading(template, pose)).tolist()}


def fit_split(samples: list[GtSample], template: np.ndarray, keypoints: dict[int, tuple[np.ndarray, list]]
              ) -> tuple[list[dict], int]:
    """Fit every sample; keypoints maps annotation id -> ((11, 2) pixels, bbox). -> (predictions, failed)."""
    preds, failed = [], 0
    for s in samples:
        if s.ann_id not in keypoints:
            failed += 1
            continue
        uv, bbox = keypoints[s.ann_id]
        pose = fit_rigid_pnp(template, uv, s.keypoints[:, 2] > 0, s.K, s.C, s.R)
        if pose is None:
            failed += 1
            continue
        preds.append(_prediction(template, pose, s.image_id, bbox))
    return preds, failed


def gt_noise_keypoints(samples: list[GtSample], sigma: float, seed: int) -> dict:
    """Ground-truth 2D keypoints plus N(0, sigma^2) pixel noise, per annotation id."""
    if sigma < 0 or not np.isfinite(sigma):
        raise Bike8dError(f"--sigma: must be a finite pixel count >= 0, got {sigma}")
    rng = np.random.default_rng(seed)
    return {s.ann_id: (s.keypoints[:, :2] + rng.normal(0.0, sigma, size=(len(s.keypoints), 2)), s.bbox)
            for s in samples}


def network_keypoints(samples: list[GtSample], preds: list, source: str, image_ids: set[int]) -> dict:
    """A predictions file's keypoints_2d per annotation id, matched by image id / box IoU.

    image_ids: every image id of the dataset (others are an error); predictions for images outside
    `samples` are ignored.
    """
    checked = parse_predictions(preds, image_ids, need_pose=False, source=source)
    for p in checked:
        if p.keypoints_2d is None:
            raise Bike8dError(f"{source}: entry {p.index} (image_id {p.image_id}): missing field "
                              "'keypoints_2d' (needed by --keypoints-from)")
    pairs, _ = match([s.image_id for s in samples], [s.bbox for s in samples],
                     [p.image_id for p in checked], [p.bbox for p in checked])
    return {samples[i].ann_id: (checked[j].keypoints_2d, checked[j].bbox) for i, j in pairs.items()}


def _run(gt: dict, samples: list[GtSample], split: str, template: np.ndarray, keypoints: dict,
         info: dict, out: str, notes: list[str]) -> str:
    preds, failed = fit_split(samples, template, keypoints)
    if not preds:
        raise Bike8dError(f"baseline ({info['source']}): no sample could be fitted")
    os.makedirs(out, exist_ok=True)
    write_json(os.path.join(out, "predictions.json"), preds)
    ev = evaluate(gt, preds, split, gt_source="annotations.json", pred_source="baseline predictions")
    m = ev.metrics
    m["baseline"] = dict(info, fit_failed=failed, notes=notes + [
        f"{failed} samples not fitted (fewer than {MIN_PNP_POINTS} visible keypoints, no keypoints or no "
        "solution): they count as missing"])
    write_json(os.path.join(out, "metrics.json"), m)
    write_per_sample(os.path.join(out, "metrics_per_sample.json"), ev.per_sample)
    return f"baseline {info['source']}: {summary_line(m)} -> {out}"


def run_baseline(data: str, out: str, sigma: float = 2.0, keypoints_from: str | None = None,
                 seed: int = 0) -> list[str]:
    """Fit the rigid template on the val split; write out/gt_noise/ (and out/network_kp/ with keypoints_from).

    Each folder holds predictions.json, metrics.json (SPEC §7 keys + heading, ar3d_kpbox, baseline info)
    and metrics_per_sample.json. Returns one summary line per variant.
    """
    ann = os.path.join(data, "annotations.json") if os.path.isdir(data) else data
    gt = read_json(ann, "dataset")
    notes: list[str] = []
    all_samples = parse_ground_truth(gt, ann)
    template = mean_template(all_samples, notes)
    split = "val" if any(s.split == "val" for s in all_samples) else "all"
    if split == "all":
        notes.append("no val split: all annotations evaluated")
    samples = [s for s in all_samples if split == "all" or s.split == "val"]
    method = "rigid mean template (theta_p = theta_s = 0), cv2 SQPnP + solvePnPRefineLM"
    kp = None
    if keypoints_from:  # checked before any fitting
        image_ids = {int(im["id"]) for im in gt["images"]}
        kp = network_keypoints(samples, read_json(keypoints_from, "predictions"), keypoints_from, image_ids)
    lines = [_run(gt, samples, split, template, gt_noise_keypoints(samples, sigma, seed),
                  {"method": method, "source": "ground-truth 2D keypoints + noise", "sigma_px": sigma,
                   "seed": seed}, os.path.join(out, GT_NOISE_DIR), notes)]
    if kp is not None:
        lines.append(_run(gt, samples, split, template, kp,
                          {"method": method, "source": f"keypoints_2d of {keypoints_from}"},
                          os.path.join(out, NETWORK_DIR), notes))
    return lines


def baseline_from_cli(args) -> None:
    for line in run_baseline(args.data, args.out, sigma=args.sigma, keypoints_from=args.keypoints_from,
                             seed=args.seed):
        print(line)
