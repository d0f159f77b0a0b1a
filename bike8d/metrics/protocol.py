"""The SPEC §7 protocol: match predictions to ground truth, compute the per-sample errors, accumulate.

Conventions (SPEC §7, stated once here):
- recalls and ARs are over every evaluated ground-truth sample; a sample without a matching prediction
  is a failure at every threshold (its visible keypoints are 2D misses). Means (mae, add, heading) are
  over the matched samples; `missing` says how many had no prediction.
- thresholds are strict: errors `<` the angle / distance / pixels, IoU `>` the threshold.
- ar2d pools (sample, keypoint) pairs with vis > 0 and uses the projection of the estimated 3D keypoints
  (K, C of the image, or the SPEC default camera scaled to its size). Where predictions also carry
  `keypoints_2d`, the same AR of those is reported as the extra key `ar2d_keypoints_2d`.
- which samples: `split=None` evaluates the ground truth's splits that the predictions touch (all of it
  when it has no split field), "all" everything, else that split.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from bike8d.errors import Bike8dError
from bike8d.geometry import euler_xyz_to_matrix
from bike8d.kinematics import heading
from bike8d.kinematics.pose import ANGLE_PARAMS, PARAMS, ROTATION, THETA_P, TRANSLATION
from bike8d.metrics.accumulate import HitMiss, JointHitMiss, mean_or_none
from bike8d.metrics.inputs import FIELDS_3D, GtSample, Prediction, parse_ground_truth, parse_predictions
from bike8d.metrics.matching import match
from bike8d.metrics.pose_error import (
    CROP_SIZE,
    add_error,
    angle_error_deg,
    box3d_iou,
    crop_keypoint_errors,
    heading_errors_deg,
    keypoint_box_iou,
    keypoint_errors_2d,
    pedal_error_sym_deg,
    project_keypoints,
    ray_errors,
    rotation_error_deg,
    translation_error,
)

IOU_THRESHOLDS = {"iou10": 0.10, "iou25": 0.25, "iou50": 0.50}
RECALL_THRESHOLDS = {"5deg5cm": (5.0, 0.05), "10deg10cm": (10.0, 0.10), "40deg20cm": (40.0, 0.20),
                     "60deg30cm": (60.0, 0.30)}  # (degrees, metres)
PIXEL_THRESHOLDS = {"px5": 5.0, "px10": 10.0, "px20": 20.0, "px30": 30.0}


@dataclass
class Evaluation:
    """metrics: the metrics.json object; per_sample: one record per evaluated sample; notes: said aloud."""

    metrics: dict
    per_sample: list[dict]
    notes: list[str] = field(default_factory=list)


def _select(samples: list[GtSample], preds: list[Prediction], split: str | None,
            notes: list[str]) -> list[GtSample]:
    have_split = any(s.split is not None for s in samples)
    if split == "all" or (split is None and not have_split):
        return samples
    if split is None:
        by_image = {}
        for s in samples:
            by_image.setdefault(s.image_id, set()).add(s.split)
        touched = set().union(*(by_image.get(p.image_id, set()) for p in preds))
        chosen = [s for s in samples if s.split in touched]
        notes.append(f"evaluated split(s) {sorted(map(str, touched))}: those the predictions cover")
        return chosen
    if not have_split:
        raise Bike8dError(f"split {split!r} requested but the ground truth has no 'split' fields; use 'all'")
    chosen = [s for s in samples if s.split == split]
    if not chosen:
        found = sorted({str(s.split) for s in samples})
        raise Bike8dError(f"split {split!r}: no annotation has it (splits present: {found})")
    return chosen


def _check_3d(samples: list[GtSample], source: str, notes: list[str]) -> bool:
    with3d = [s.has_3d for s in samples]
    if all(with3d):
        return True
    if any(with3d):
        s = samples[with3d.index(False)]
        lacking = [f for f, v in zip(FIELDS_3D, (s.pose, s.keypoints_3d, s.box3d_canonical)) if v is None]
        raise Bike8dError(f"{source}: annotation id {s.ann_id} lacks {lacking} while others have them; "
                          "evaluate synthetic and real annotations separately")
    notes.append(f"{source} has no 3D fields ({', '.join(FIELDS_3D)}): only the 2D metrics (ar2d) are "
                 "computed; mae, mae_sym, ar3d, recall and add are absent")
    return False


def evaluate(gt: dict, preds: list, split: str | None = None, *, gt_source: str = "ground truth",
             pred_source: str = "predictions") -> Evaluation:
    """Score SPEC §6 predictions against a SPEC §5 COCO ground truth.

    Args:
        gt: the parsed annotations.json. preds: the parsed predictions.json list.
        split: None (the splits the predictions cover), "all", or a split name such as "val".
    Returns:
        Evaluation with the SPEC §7 metrics (percent, degrees, metres) plus extra keys
        (matched, missing, extra_predictions, outside_split, has_3d, notes, heading, ar3d_kpbox, ...).
    """
    notes: list[str] = []
    all_samples = parse_ground_truth(gt, gt_source)
    if not all_samples:
        raise Bike8dError(f"{gt_source}: no annotations to evaluate")
    has_3d_any = any(s.has_3d for s in all_samples)
    predictions = parse_predictions(preds, {s.image_id for s in all_samples} |
                                    {int(im["id"]) for im in gt["images"]}, need_pose=has_3d_any,
                                    source=pred_source)
    if not predictions:
        raise Bike8dError(f"{pred_source}: no predictions")
    samples = _select(all_samples, predictions, split, notes)
    has_3d = _check_3d(samples, gt_source, notes)
    if any(s.default_camera for s in samples):
        notes.append("images without 'camera': the SPEC default camera scaled to the image size was used")

    selected_images = {s.image_id for s in samples}
    inside = [p for p in predictions if p.image_id in selected_images]
    outside = len(predictions) - len(inside)
    pairs, unmatched = match([s.image_id for s in samples], [s.bbox for s in samples],
                             [p.image_id for p in inside], [p.bbox for p in inside])
    idx = sorted(pairs)
    G = [samples[i] for i in idx]
    P = [inside[pairs[i]] for i in idx]
    missing = [s for i, s in enumerate(samples) if i not in pairs]
    if missing:
        notes.append(f"{len(missing)} of {len(samples)} samples have no prediction: "
                     "failures in every recall/AR")
    if unmatched:
        notes.append(f"{len(unmatched)} predictions matched no annotation (ignored)")
    if outside:
        notes.append(f"{outside} predictions are for images outside the evaluated split(s) (ignored)")

    records = [{"annotation_id": s.ann_id, "image_id": s.image_id, "matched": True} for s in G]
    records += [{"annotation_id": s.ann_id, "image_id": s.image_id, "matched": False} for s in missing]
    m: dict = {"n": len(samples)}

    # --- 2D keypoints: the projection of the estimated 3D keypoints, image and crop I_b ---------------
    vis = np.array([s.keypoints[:, 2] > 0 for s in G], bool).reshape(-1, 11)  # (N, 11)
    uv_gt = np.array([s.keypoints[:, :2] for s in G]).reshape(-1, 11, 2)
    boxes = np.array([s.bbox for s in G]).reshape(-1, 4)
    missed_kp = int(sum((s.keypoints[:, 2] > 0).sum() for s in missing))

    def ar2d(uv_est) -> tuple[dict, np.ndarray, np.ndarray]:
        e_img = keypoint_errors_2d(uv_est, uv_gt)  # (N, 11) px
        e_crop = crop_keypoint_errors(uv_est, uv_gt, boxes, CROP_SIZE)  # (N, 11) crop px
        out = {}
        for name, e in (("image", e_img), ("crop", e_crop)):
            acc = HitMiss(PIXEL_THRESHOLDS, below=True)
            acc.add(e[vis])
            acc.add_misses(missed_kp)
            out[name] = acc.percent()
        return out, e_img, e_crop

    uv_proj = project_keypoints(np.array([p.keypoints_3d for p in P]).reshape(-1, 11, 3),
                                np.array([s.K for s in G]).reshape(-1, 3, 3),
                                np.array([s.C for s in G]).reshape(-1, 3),
                                np.array([s.R for s in G]).reshape(-1, 3, 3))  # (N, 11, 2)
    ar, e_img, e_crop = ar2d(uv_proj)
    for r, ei, ec, v in zip(records, e_img, e_crop, vis):
        r["err2d_image_px"] = float(ei[v].mean()) if v.any() else None
        r["err2d_crop_px"] = float(ec[v].mean()) if v.any() else None
    extra_2d = None
    if G and all(p.keypoints_2d is not None for p in P):
        extra_2d, _, _ = ar2d(np.array([p.keypoints_2d for p in P]))

    if has_3d:
        m.update(_metrics_3d(G, P, len(missing), records))
    m["ar2d"] = ar
    m.update({"matched": len(G), "missing": len(missing), "extra_predictions": len(unmatched),
              "outside_split": outside, "has_3d": has_3d, "notes": notes})
    if extra_2d is not None:
        m["ar2d_keypoints_2d"] = extra_2d
    if has_3d:
        _heading(G, P, m, records, notes)
    return Evaluation(metrics=m, per_sample=records, notes=notes)


def _metrics_3d(G: list[GtSample], P: list[Prediction], n_missing: int, records: list[dict]) -> dict:
    pg = np.array([s.pose for s in G]).reshape(-1, 8)  # (N, 8)
    pe = np.array([p.pose for p in P]).reshape(-1, 8)
    err = np.empty_like(pg)
    for i, name in enumerate(PARAMS):
        err[:, i] = angle_error_deg(pe[:, i], pg[:, i]) if name in ANGLE_PARAMS else pe[:, i] - pg[:, i]
    sym = pedal_error_sym_deg(pe[:, THETA_P], pg[:, THETA_P])
    Rg = np.asarray(euler_xyz_to_matrix(pg[:, list(ROTATION)]))  # (N, 3, 3)
    Re = np.asarray(euler_xyz_to_matrix(pe[:, list(ROTATION)]))
    Tg, Te = pg[:, list(TRANSLATION)], pe[:, list(TRANSLATION)]  # (N, 3)
    r_err = rotation_error_deg(Re, Rg) if len(G) else np.zeros(0)  # (N,) degrees
    t_err = translation_error(Te, Tg)  # (N,) metres
    rng_signed, cross_err, dist = ray_errors(Te, Tg, np.array([s.C for s in G]).reshape(-1, 3))  # (N,) x3
    rng_err = np.abs(rng_signed)
    kg = np.array([s.keypoints_3d for s in G]).reshape(-1, 11, 3)
    ke = np.array([p.keypoints_3d for p in P]).reshape(-1, 11, 3)
    add = add_error(ke, kg)  # (N,) metres
    iou = np.array([box3d_iou(s.box3d_canonical, Rg[i], Tg[i], Re[i], Te[i]) for i, s in enumerate(G)])
    kp_iou = np.array([keypoint_box_iou(kg[i], Rg[i], Tg[i], ke[i], Re[i], Te[i]) for i in range(len(G))])

    ar3d, recall, ar_kp = HitMiss(IOU_THRESHOLDS, below=False), JointHitMiss(RECALL_THRESHOLDS), \
        HitMiss(IOU_THRESHOLDS, below=False)
    ar3d.add(iou)
    recall.add(r_err, t_err)
    ar_kp.add(kp_iou)
    for acc in (ar3d, recall, ar_kp):
        acc.add_misses(n_missing)
    for i, r in enumerate(records[:len(G)]):
        r.update({f"err_{k}": float(err[i, j]) for j, k in enumerate(PARAMS)})
        r.update({"gt_" + k: float(pg[i, j]) for j, k in enumerate(PARAMS)})
        r.update({"err_theta_p_sym": float(sym[i]), "rot_err_deg": float(r_err[i]),
                  "trans_err_m": float(t_err[i]), "add_m": float(add[i]), "iou3d": float(iou[i]),
                  "iou3d_kpbox": float(kp_iou[i]), "range_err_m": float(rng_err[i]),
                  "cross_range_err_m": float(cross_err[i])})
    return {
        "mae": {k: mean_or_none(np.abs(err[:, j])) for j, k in enumerate(PARAMS)},
        "mae_sym": {"theta_p": mean_or_none(sym)},
        "ar3d": ar3d.percent(),
        "recall": recall.percent(),
        "add": mean_or_none(add),
        "ar3d_kpbox": ar_kp.percent(),
        "kpbox_iou_mean": mean_or_none(kp_iou),
        "iou3d_mean": mean_or_none(iou),
        "translation_ray": {"range_m": mean_or_none(rng_err), "cross_range_m": mean_or_none(cross_err),
                            "range_rel": mean_or_none(rng_err / dist),
                            "cross_range_rel": mean_or_none(cross_err / dist),
                            "range_bias_rel": mean_or_none(rng_signed / dist)},
    }


def _heading(G: list[GtSample], P: list[Prediction], m: dict, records: list[dict], notes: list[str]) -> None:
    """Heading errors (SPEC §3) where a prediction has `heading` and the truth its canonical keypoints."""
    use = [i for i, (s, p) in enumerate(zip(G, P))
           if p.heading is not None and s.keypoints_3d_canonical is not None]
    if not use:
        notes.append("no heading error: predictions without 'heading' or ground truth without "
                     "'keypoints_3d_canonical'")
        return
    kc = np.array([G[i].keypoints_3d_canonical for i in use])  # (N, 11, 3)
    hg = np.asarray(heading(kc, np.array([G[i].pose for i in use])))  # (N, 3)
    he = np.array([P[i].heading for i in use])
    plane, angle = heading_errors_deg(he, hg)
    for k, i in enumerate(use):
        records[i]["heading_err_deg"] = float(plane[k])
    m["heading"] = {"mae_deg": mean_or_none(plane), "mean_angle_3d_deg": mean_or_none(angle), "n": len(use)}


def compute_metrics(gt: dict, preds: list, split: str | None = None) -> dict:
    """SPEC §7 metrics of predictions (SPEC §6 list) against a COCO ground truth dict; see `evaluate`."""
    return evaluate(gt, preds, split).metrics
