"""How well two independent labellings of the real-photo dev set agree: what its benchmark can resolve.

    python scripts/real_dev.py --out DEV                      # carries labels.json's `second` labellings
    python benchmarks/label_agreement.py --data DEV [--out AGREEMENT.json]
    python benchmarks/real_photos.py --data DEV --rescore OUT --labels second|mean   # a model against them

The held-out part's bicycles were labelled twice, by eye, by labellers who did not see each other's
points (benchmarks/real_dev/README.md). Read one labelling as if it were a model's answer and score it
against the other as benchmarks/real_photos.py scores a model:
- per keypoint: how many each placed, and where both did, the distance between the two in bicycle-box
  sides (the first labelling's longer side, as the benchmark normalises) and the share within 0.05,
  0.1 and 0.2 of it;
- PCK@0.1 / @0.2 as the benchmark counts (every keypoint the reference placed; one the other did not
  place is a miss), each labelling as the reference, with a 90 % bootstrap interval over the bicycles;
- the headings: |difference| (median, mean, largest, within 15° and 45°), the views, and whether both
  put the front wheel on the same side (side and three-quarter views) and see the bicycle coming or
  going alike (front and rear views), the benchmark's facing and front/rear tests.

A model whose keypoints are as close to the labels as the second labeller's scores about the agreement's
PCK; a difference between two models much smaller than the labellings' disagreement on a keypoint says
little about that keypoint.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from real_photos import BOOTSTRAP, INTERVAL, _resamples  # noqa: E402  (the benchmark's own bootstrap)

from bike8d.atomic import write_json_atomic  # noqa: E402
from bike8d.data.coco import ANNOTATIONS  # noqa: E402
from bike8d.kinematics.keypoints import NAMES  # noqa: E402
from bike8d.kinematics.pose import wrap_deg  # noqa: E402

THRESHOLDS = (0.05, 0.1, 0.2)  # in bicycle-box sides


def agreement(anns: list[dict], draws: int = BOOTSTRAP, seed: int = 0) -> dict:
    """The agreement of the first labelling (`keypoints`, `heading_deg`, `view`) and the second
    (`..._second`) of each annotation; every annotation must carry both."""
    missing = [a["id"] for a in anns if "keypoints_second" not in a]
    if missing:
        raise ValueError(f"annotations {missing} have no second labelling (labels.json `second`)")
    k1 = np.array([np.asarray(a["keypoints"], float).reshape(-1, 3) for a in anns])  # (n, 11, 3)
    k2 = np.array([np.asarray(a["keypoints_second"], float).reshape(-1, 3) for a in anns])
    side = np.array([max(a["bbox_bicycle"][2:]) for a in anns], float)
    on1, on2 = k1[..., 2] > 0, k2[..., 2] > 0
    d = np.linalg.norm(k1[..., :2] - k2[..., :2], axis=-1) / side[:, None]  # (n, 11)
    both = on1 & on2
    per_keypoint = {}
    for j, name in enumerate(NAMES):
        dj = d[both[:, j], j]
        per_keypoint[name] = {
            "first": int(on1[:, j].sum()), "second": int(on2[:, j].sum()), "both": int(both[:, j].sum()),
            "median": float(np.median(dj)) if len(dj) else None,
            **{f"within{t}": (float((dj < t).mean()) if len(dj) else None) for t in THRESHOLDS},
        }
    out = {"n": len(anns), "per_keypoint": per_keypoint,
           "both_placed": {f"within{t}": float((d[both] < t).mean()) for t in THRESHOLDS},
           "median_distance": float(np.median(d[both]))}
    idx = _resamples(len(anns), draws, seed)
    for ref, on_ref, on_other in (("first", on1, on2), ("second", on2, on1)):
        # the benchmark's count: every keypoint the reference placed; unplaced by the other is a miss
        for t in THRESHOLDS[1:]:
            hit = (on_ref & on_other & (d < t)).sum(axis=1)
            count = on_ref.sum(axis=1)
            out[f"pck{t}_against_{ref}"] = float(hit.sum() / count.sum())
            if t == 0.1:
                boot = hit[idx].sum(axis=1) / count[idx].sum(axis=1)
                out[f"pck{t}_against_{ref}_ci90"] = np.percentile(boot, INTERVAL).tolist()
    err = np.abs([float(wrap_deg(a["heading_deg_second"] - a["heading_deg"])) for a in anns])
    views = np.array([a["view"] for a in anns])
    h1 = np.radians([a["heading_deg"] for a in anns])
    h2 = np.radians([a["heading_deg_second"] for a in anns])
    sided, frontal = np.isin(views, ["side", "three_quarter"]), np.isin(views, ["front", "rear"])
    same_cos = np.sign(np.cos(h1)) == np.sign(np.cos(h2))
    same_sin = np.sign(np.sin(h1)) == np.sign(np.sin(h2))
    out["heading"] = {
        "median": float(np.median(err)), "mean": float(err.mean()), "max": float(err.max()),
        "within15": int((err <= 15).sum()), "within45": int((err < 45).sum()),
        "facing_side_same": [int(same_cos[sided].sum()), int(sided.sum())],
        "front_rear_same": [int(same_sin[frontal].sum()), int(frontal.sum())],
    }
    out["views_same"] = int(sum(a["view"] == a["view_second"] for a in anns))
    out["per_bicycle"] = {"id": [a["id"] for a in anns], "heading_difference": err.tolist(),
                          "median_distance": [float(np.median(r[b])) if b.any() else None
                                              for r, b in zip(d, both)]}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True, help="the dev set folder (scripts/real_dev.py --out)")
    ap.add_argument("--out", help="write the agreement here (JSON)")
    args = ap.parse_args()
    doc = json.load(open(os.path.join(args.data, ANNOTATIONS)))
    anns = [a for a in doc["annotations"] if "keypoints_second" in a]
    if not anns:
        raise SystemExit(f"{args.data}/{ANNOTATIONS}: no bicycle has a second labelling "
                         "(rebuild it with scripts/real_dev.py from a labels.json that has `second`)")
    m = agreement(anns)
    h = m["heading"]
    print(f"{m['n']} bicycles labelled twice\n")
    print("| keypoint | placed (first / second / both) | median distance "
          "| within 0.05 | within 0.1 | within 0.2 |")
    print("|---|---|---|---|---|---|")
    for name, r in m["per_keypoint"].items():
        cells = " | ".join(f"{100 * r[f'within{t}']:.0f} %" if r[f"within{t}"] is not None else "–"
                           for t in THRESHOLDS)
        med = f"{r['median']:.3f}" if r["median"] is not None else "–"
        print(f"| {name} | {r['first']} / {r['second']} / {r['both']} | {med} | {cells} |")
    b = m["both_placed"]
    print(f"| all, where both placed | | {m['median_distance']:.3f} | {100 * b['within0.05']:.0f} % | "
          f"{100 * b['within0.1']:.0f} % | {100 * b['within0.2']:.0f} % |\n")
    for ref in ("first", "second"):
        lo, hi = m[f"pck0.1_against_{ref}_ci90"]
        print(f"PCK@0.1 against the {ref} labelling (the benchmark's count): "
              f"{100 * m[f'pck0.1_against_{ref}']:.0f} % ({100 * lo:.0f}–{100 * hi:.0f}), "
              f"PCK@0.2 {100 * m[f'pck0.2_against_{ref}']:.0f} %")
    print(f"heading difference: median {h['median']:.0f}°, mean {h['mean']:.1f}°, largest {h['max']:.0f}°, "
          f"within 15° {h['within15']}/{m['n']}, within 45° {h['within45']}/{m['n']}; facing side the same "
          f"{h['facing_side_same'][0]}/{h['facing_side_same'][1]}, front/rear the same "
          f"{h['front_rear_same'][0]}/{h['front_rear_same'][1]}; views the same {m['views_same']}/{m['n']}")
    if args.out:
        write_json_atomic(args.out, m, indent=1)
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
