"""Matching predictions to ground-truth annotations (SPEC §6).

By image id; where an image holds one annotation and one prediction they match whatever their boxes.
Where an image holds several, the assignment maximising the total 2D box IoU (Hungarian, scipy
`linear_sum_assignment`) is taken, and only pairs whose boxes overlap (IoU > 0) match.
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np
from scipy.optimize import linear_sum_assignment


def bbox_iou(a, b) -> np.ndarray:
    """IoU of COCO boxes [x, y, w, h]: (N, 4) x (M, 4) -> (N, M)."""
    a, b = np.asarray(a, float).reshape(-1, 4), np.asarray(b, float).reshape(-1, 4)
    lo = np.maximum(a[:, None, :2], b[None, :, :2])  # (N, M, 2)
    hi = np.minimum(a[:, None, :2] + a[:, None, 2:], b[None, :, :2] + b[None, :, 2:])
    inter = np.prod(np.clip(hi - lo, 0, None), axis=-1)
    union = np.prod(a[:, 2:], -1)[:, None] + np.prod(b[:, 2:], -1)[None, :] - inter
    return inter / np.maximum(union, 1e-12)


def match(gt_image_ids, gt_boxes, pred_image_ids, pred_boxes) -> tuple[dict[int, int], list[int]]:
    """Match predictions to ground truth.

    Args:
        gt_image_ids: (N,) image id of each ground-truth sample; gt_boxes (N, 4).
        pred_image_ids: (M,) image id of each prediction; pred_boxes (M, 4).
    Returns:
        ({ground-truth index: prediction index}, [indices of unmatched predictions]).
    """
    gts, preds = defaultdict(list), defaultdict(list)
    for i, iid in enumerate(gt_image_ids):
        gts[iid].append(i)
    for j, iid in enumerate(pred_image_ids):
        preds[iid].append(j)
    matched: dict[int, int] = {}
    for iid, js in preds.items():
        gi = gts.get(iid, [])
        if len(gi) == 1 and len(js) == 1:
            matched[gi[0]] = js[0]
            continue
        if not gi:
            continue
        iou = bbox_iou(np.asarray(gt_boxes)[gi], np.asarray(pred_boxes)[js])  # (len(gi), len(js))
        rows, cols = linear_sum_assignment(-iou)
        for r, c in zip(rows, cols):
            if iou[r, c] > 0:
                matched[gi[r]] = js[c]
    used = set(matched.values())
    return matched, [j for j in range(len(pred_image_ids)) if j not in used]
