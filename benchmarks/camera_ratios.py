"""The any-camera issue's ratios: random-camera MAEs over paper-camera ones, on all samples and on the
random-camera samples that look like the paper camera's.

    python benchmarks/camera_ratios.py --paper DATA EVAL_DIR --random RANDVAL EVAL_DIR [--json OUT]

EVAL_DIR: a `bike8d evaluate` output (its predictions.json) on that set; DATA the paper-camera set
(its `val` split), RANDVAL the random-camera one (every frame). Prints per parameter the paper-camera
MAE, the random-camera MAE and their ratio, then the same ratio on subsets of the random-camera set:

- **paper size**: the bicycle's box (its longer side, px) within the paper set's 5-95 % range;
- **near the axis**: the box's centre no farther from the principal point, in focal lengths, than the
  paper set's 95th percentile;
- **not truncated**: the bicycle wholly inside the frame (the annotation's `truncated` false; the paper
  camera never cuts one off, a random camera does when the bicycle is near an edge).

The paper's camera shows every bicycle at about 12 m, near the optical axis, 3-4 degrees from above; a
random camera shows it at 2.5-40 m, up to 50 degrees off the axis and up to 30 degrees from above. The
subsets and bands say which of these the whole-set ratio comes from: is the model as good through another
camera on the views the paper camera shows? Then, in bands of the box's size and of its distance from
the axis, the random-camera MAE of the steering, the yaw and the depth (also over the distance). The
whole-set MAEs are checked against the evaluation's own metrics.json.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from bike8d.kinematics.pose import PARAMS, TRANSLATION
from bike8d.metrics.protocol import evaluate

SIZE_BANDS = (0, 40, 80, 160, 320, 10_000)  # px, the bicycle box's longer side
OFF_AXIS_BANDS = (0, 0.1, 0.2, 0.4, 0.7, 10)  # the box centre from the principal point, focal lengths


def per_sample(data: str, eval_dir: str, split: str) -> tuple[np.ndarray, dict[str, np.ndarray], dict]:
    """(|err| (N, 8) in PARAMS order, per-sample view numbers, the evaluation's metrics.json)."""
    gt = json.load(open(Path(data) / "annotations.json"))
    preds = json.load(open(Path(eval_dir) / "predictions.json"))
    ev = evaluate(gt, preds, split)
    anns = {a["id"]: a for a in gt["annotations"]}
    images = {im["id"]: im for im in gt["images"]}
    err, size, elev, off, dist, cut = [], [], [], [], [], []
    for r in ev.per_sample:
        if not r.get("matched"):
            raise SystemExit(f"{eval_dir}: image {r['image_id']} has no prediction")
        a, im = anns[r["annotation_id"]], images[r["image_id"]]
        err.append([abs(r[f"err_{k}"]) for k in PARAMS])
        box = np.asarray(a.get("bbox_bicycle") or a["bbox"], float)
        size.append(max(box[2], box[3]))
        cut.append(bool(a.get("truncated", False)))
        cam = im.get("camera") or {}
        K = np.asarray(cam.get("K", [[800, 0, im["width"] / 2], [0, 800, im["height"] / 2], [0, 0, 1]]),
                       float)
        C = np.asarray(cam.get("C", [0.0, -0.75, -12.0]), float)
        T = np.asarray([r["gt_" + PARAMS[i]] for i in TRANSLATION], float)
        ray = T - C
        dist.append(np.linalg.norm(ray))
        elev.append(np.degrees(np.arcsin(ray[1] / np.linalg.norm(ray))))  # world y points down (SPEC §1)
        cx, cy = box[0] + box[2] / 2, box[1] + box[3] / 2
        off.append(np.hypot((cx - K[0, 2]) / K[0, 0], (cy - K[1, 2]) / K[1, 1]))
    err = np.asarray(err)
    m = json.load(open(Path(eval_dir) / "metrics.json"))
    for j, k in enumerate(PARAMS):  # the same samples and errors as the evaluation's own
        if not np.isclose(err[:, j].mean(), m["mae"][k], rtol=1e-6, atol=1e-9):
            raise SystemExit(f"{eval_dir}: MAE of {k} {err[:, j].mean():.6g} is not metrics.json's "
                             f"{m['mae'][k]:.6g}")
    view = {"size": np.asarray(size), "elevation": np.asarray(elev), "off_axis": np.asarray(off),
            "distance": np.asarray(dist), "truncated": np.asarray(cut)}
    return err, view, m


def within(values: np.ndarray, ref: np.ndarray) -> np.ndarray:
    lo, hi = np.percentile(ref, [5, 95])
    return (values >= lo) & (values <= hi)


def band_rows(er: np.ndarray, values: np.ndarray, dist: np.ndarray, edges) -> list[dict]:
    """The random-camera MAE of the steering, the yaw and the depth (also over the distance) by band."""
    rows = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        sel = (values >= lo) & (values < hi)
        if sel.any():
            e = er[sel]
            rows.append({"band": [lo, hi], "n": int(sel.sum()),
                         **{k: float(e[:, PARAMS.index(k)].mean()) for k in ("theta_s", "theta_y", "t_z")},
                         "t_z_over_distance": float(np.mean(e[:, PARAMS.index("t_z")] / dist[sel]))})
    return rows


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--paper", nargs=2, metavar=("DATA", "EVAL_DIR"), required=True)
    ap.add_argument("--random", nargs=2, metavar=("RANDVAL", "EVAL_DIR"), required=True)
    ap.add_argument("--split-paper", default="val")
    ap.add_argument("--split-random", default="all")
    ap.add_argument("--json", help="also write the numbers here")
    args = ap.parse_args(argv)
    ep, vp, _ = per_sample(*args.paper, args.split_paper)
    er, vr, _ = per_sample(*args.random, args.split_random)
    axis = float(np.percentile(vp["off_axis"], 95))
    subsets = {"all": np.ones(len(er), bool), "paper size": within(vr["size"], vp["size"]),
               "near the axis": vr["off_axis"] <= axis, "not truncated": ~vr["truncated"]}
    paper = ep.mean(0)
    rows = {k: er[sel].mean(0) for k, sel in subsets.items()}
    counts = {k: int(sel.sum()) for k, sel in subsets.items()}
    lo, hi = np.percentile(vp["size"], [5, 95])
    elo, ehi = np.percentile(vp["elevation"], [5, 95])
    print(f"paper camera: n = {len(ep)}; box {lo:.0f}-{hi:.0f} px, elevation {elo:.1f}-{ehi:.1f} deg, "
          f"off the axis <= {axis:.3f} focal lengths (5-95 %)")
    heads = " | ".join(f"random, {k} (n = {counts[k]}) | ratio" for k in rows)
    print(f"| parameter | paper camera | {heads} |")
    print("|---|---|" + "---|---|" * len(rows))
    for j, k in enumerate(PARAMS):
        cells = " | ".join(f"{v[j]:.3f} | {v[j] / paper[j]:.2f}x" for v in rows.values())
        print(f"| {k} | {paper[j]:.3f} | {cells} |")
    bands = {"size": band_rows(er, vr["size"], vr["distance"], SIZE_BANDS),
             "off_axis": band_rows(er, vr["off_axis"], vr["distance"], OFF_AXIS_BANDS)}
    for name, unit in (("size", "the bicycle box's longer side, px"),
                       ("off_axis", "the box centre's distance from the axis, focal lengths")):
        print(f"\nrandom cameras by {unit}:")
        print("| band | n | theta_s | theta_y | t_z | t_z error / distance |")
        print("|---|---|---|---|---|---|")
        for b in bands[name]:
            print(f"| {b['band'][0]}-{b['band'][1]} | {b['n']} | {b['theta_s']:.1f} | {b['theta_y']:.1f} | "
                  f"{b['t_z']:.3f} | {b['t_z_over_distance']:.3f} |")
    out = {"paper": dict(zip(PARAMS, paper.tolist())), "n_paper": len(ep), "counts": counts,
           **{k: dict(zip(PARAMS, v.tolist())) for k, v in rows.items()}, "bands": bands}
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))
    return out


if __name__ == "__main__":
    main()
