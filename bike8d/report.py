"""Reports: the paper's Tables 1-4 and figures (Fig. 4-style qualitative grids, error histograms,
error against distance and yaw, training curves) from ground truth and one or more predictions files.

Every number comes from `bike8d.metrics.evaluate` (SPEC §7), so a report measures what `bike8d eval`
measures. The paper's numbers stand beside ours, labelled: they were measured on the paper's data.
"""

from __future__ import annotations

import logging
import math
import os
from dataclasses import dataclass, field

import numpy as np

from bike8d.atomic import write_json_atomic, write_text_atomic
from bike8d.errors import Bike8dError
from bike8d.geometry.box3d import box_corners, make_box
from bike8d.geometry.camera import project
from bike8d.geometry.rotation import euler_xyz_to_matrix
from bike8d.kinematics.keypoints import GROUND, NUM_KEYPOINTS, SKELETON
from bike8d.kinematics.pose import PARAMS, ROTATION, TRANSLATION
from bike8d.losses import ABLATIONS, TERMS
from bike8d.metrics import evaluate
from bike8d.metrics.evaluate_files import read_json

log = logging.getLogger(__name__)

# The paper's numbers (its synthetic validation set; PAPER_NOTES.md), for the tables.
PAPER_MAE = {"theta_x": 1.91, "theta_y": 6.02, "theta_z": 1.24, "t_x": 0.022, "t_y": 0.020, "t_z": 0.251,
             "theta_p": 30.98, "theta_s": 25.27}
PAPER_AR3D = {"iou10": 99.20, "iou25": 91.50, "iou50": 59.40}
PAPER_RECALL = {"5deg5cm": 5.03, "10deg10cm": 20.42, "40deg20cm": 45.23, "60deg30cm": 64.41}
PAPER_ADD = 0.271
PAPER_AR2D = {"image": {"px5": 7.68, "px10": 23.72, "px20": 52.76, "px30": 70.53},
              "crop": {"px5": 22.53, "px10": 48.74, "px20": 78.77, "px30": 91.33},
              "real_coco_image": {"px5": 3.14, "px10": 10.62, "px20": 31.92, "px30": 50.05}}
# Table 4 rows of the paper: (3D25, 3D50, 5deg5cm, ADD, theta_p MAE, theta_s MAE); rows as losses.ABLATIONS.
PAPER_ABLATION = {
    "full": (91.50, 59.40, 5.03, 0.271, 30.98, 25.27),
    "no_ps": (88.69, 50.83, 4.82, 0.305, None, None),
    "no_ps_3d": (85.80, 46.21, 5.53, 0.325, None, None),
    "no_2dk": (87.20, 49.62, 3.96, 0.307, 31.12, 24.60),
    "6d": (96.95, 73.20, 7.51, 0.226, None, None),
}
ABLATION_TERMS = {row: tuple(t for t in TERMS if t not in off) for row, off in ABLATIONS.items()}
LOSS_COLUMNS = TERMS
SYMBOL = {"theta_x": "θX", "theta_y": "θY", "theta_z": "θZ", "t_x": "tX", "t_y": "tY", "t_z": "tZ",
          "theta_p": "θp", "theta_s": "θs"}
TABLE1_ORDER = ("theta_x", "theta_y", "theta_z", "t_x", "t_y", "t_z", "theta_p", "theta_s")


@dataclass
class Method:
    """One row of the tables: a name and the SPEC §6 predictions it made."""

    name: str
    predictions: str  # path to predictions.json
    is_articulated: bool = True  # False for rigid 6D methods: no pedal / steering columns
    evaluation: object = field(default=None, repr=False)


def _fmt(v, digits: int) -> str:
    return "–" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{digits}f}"


# --- tables -------------------------------------------------------------------------------------------
def table_mae(rows: list[tuple[str, dict, bool]]) -> str:
    """Table 1: per-parameter MAE (degrees / metres)."""
    head = "| method | " + " | ".join(SYMBOL[k] for k in TABLE1_ORDER) + " |"
    lines = [head, "|" + "---|" * (len(TABLE1_ORDER) + 1)]
    for name, m, articulated in rows:
        mae = m.get("mae", {})
        cells = [_fmt(mae.get(k), 3 if k.startswith("t_") else 2)
                 if articulated or k not in ("theta_p", "theta_s") else "" for k in TABLE1_ORDER]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    lines.append("| *paper, its data* | " + " | ".join(
        _fmt(PAPER_MAE[k], 3 if k.startswith("t_") else 2) for k in TABLE1_ORDER) + " |")
    return "\n".join(lines)


def table_ar3d(rows: list[tuple[str, dict, bool]]) -> str:
    """Table 2: 3D-box IoU average recall, rotation/translation recall, ADD."""
    cols = ["3D10", "3D25", "3D50", "5°,5cm", "10°,10cm", "40°,20cm", "60°,30cm", "ADD (m)"]
    lines = ["| method | " + " | ".join(cols) + " |", "|" + "---|" * (len(cols) + 1)]

    def cells(ar3d, rec, add):
        return [_fmt(ar3d.get(k), 2) for k in ("iou10", "iou25", "iou50")] + \
               [_fmt(rec.get(k), 2) for k in ("5deg5cm", "10deg10cm", "40deg20cm", "60deg30cm")] + \
               [_fmt(add, 3)]

    for name, m, _ in rows:
        lines.append(f"| {name} | " + " | ".join(cells(m.get("ar3d", {}), m.get("recall", {}),
                                                        m.get("add"))) + " |")
    lines.append("| *paper, its data* | " + " | ".join(cells(PAPER_AR3D, PAPER_RECALL, PAPER_ADD)) + " |")
    return "\n".join(lines)


def table_ar2d(rows: list[tuple[str, str, str, dict]]) -> str:
    """Table 3: 2D keypoint average recall. rows: (method, validation set, keypoints, ar2d dict)."""
    cols = ["2D5px", "2D10px", "2D20px", "2D30px"]
    lines = ["| method | validation set | 2D keypoints | " + " | ".join(cols) + " |", "|" + "---|" * 7]
    for name, dataset, which, ar in rows:
        lines.append(f"| {name} | {dataset} | {which} | " +
                     " | ".join(_fmt(ar.get(k), 2) for k in ("px5", "px10", "px20", "px30")) + " |")
    for key, dataset, which in (("real_coco_image", "COCO (real)", "Proj(κ3D, P)"),
                                ("image", "3DArticCyclists (synthetic)", "Proj(κ3D, P)"),
                                ("crop", "3DArticCyclists (synthetic)", "H_b(Proj(κ3D, P))")):
        lines.append(f"| *paper* | {dataset} | {which} | " +
                     " | ".join(_fmt(PAPER_AR2D[key][k], 2) for k in ("px5", "px10", "px20", "px30")) + " |")
    return "\n".join(lines)


def table_ablation(rows: list[tuple[str, dict]]) -> str:
    """Table 4: ablations. rows: (row name in ABLATION_TERMS, metrics)."""
    cols = [f"L_{c}" for c in LOSS_COLUMNS] + ["3D25", "3D50", "5°,5cm", "ADD", "θp MAE", "θs MAE"]
    lines = ["| row | " + " | ".join(cols) + " |", "|" + "---|" * (len(cols) + 1)]
    for name, m in rows:
        terms = ABLATION_TERMS.get(name, ())
        articulated = "ps" in terms
        mae = m.get("mae", {})
        vals = [_fmt(m.get("ar3d", {}).get("iou25"), 2), _fmt(m.get("ar3d", {}).get("iou50"), 2),
                _fmt(m.get("recall", {}).get("5deg5cm"), 2), _fmt(m.get("add"), 3),
                _fmt(mae.get("theta_p"), 2) if articulated else "", _fmt(mae.get("theta_s"), 2) if articulated
                else ""]
        lines.append(f"| {name} | " + " | ".join("✓" if c in terms else "" for c in LOSS_COLUMNS) + " | " +
                     " | ".join(vals) + " |")
        if name in PAPER_ABLATION:
            p = PAPER_ABLATION[name]
            lines.append(f"| *paper {name}* | " + " | ".join("✓" if c in terms else "" for c in LOSS_COLUMNS)
                         + " | " + " | ".join([_fmt(p[0], 2), _fmt(p[1], 2), _fmt(p[2], 2), _fmt(p[3], 3),
                                               _fmt(p[4], 2), _fmt(p[5], 2)]) + " |")
    return "\n".join(lines)


# --- figures ------------------------------------------------------------------------------------------
def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _load_rgb(path: str, size: tuple[int, int]) -> np.ndarray:
    from PIL import Image

    if not os.path.exists(path):
        return np.full((size[1], size[0], 3), 235, np.uint8)
    im = Image.open(path).convert("RGBA")
    bg = Image.new("RGBA", im.size, (235, 235, 235, 255))
    return np.asarray(Image.alpha_composite(bg, im).convert("RGB"))


def _pose_RT(pose: dict) -> tuple[np.ndarray, np.ndarray]:
    p = np.array([pose[k] for k in PARAMS], float)
    return np.asarray(euler_xyz_to_matrix(p[list(ROTATION)])), p[list(TRANSLATION)]


def _draw_box(ax, corners_uv: np.ndarray, color: str, style: str) -> None:
    # corners from geometry.box3d.box_corners: index bits (x, y, z) -> edges differ in one bit.
    for i in range(8):
        for b in (1, 2, 4):
            j = i ^ b
            if j > i:
                ax.plot(*corners_uv[[i, j]].T, color=color, lw=0.8, ls=style)


def figure_qualitative(gt: dict, data_root: str, preds: list[dict], out_png: str, num: int = 8,
                       seed: int = 0) -> str:
    """Fig. 4-style grid: image with 2D keypoints (ground truth blue, predicted red), 3D boxes
    (ground truth dashed green, estimate red), heading arrows, and the lifted 3D keypoints from the
    front, top and side (predicted blue, ground truth grey)."""
    plt = _plt()
    anns = {a["image_id"]: a for a in gt["annotations"]}
    imgs = {i["id"]: i for i in gt["images"]}
    chosen = [p for p in preds if p["image_id"] in anns]
    rng = np.random.default_rng(seed)
    chosen = [chosen[i] for i in sorted(rng.choice(len(chosen), min(num, len(chosen)), replace=False))]
    if not chosen:
        raise Bike8dError("figure_qualitative: no predictions match the ground truth")
    fig, axes = plt.subplots(len(chosen), 4, figsize=(10, 2.6 * len(chosen)),
                             gridspec_kw={"width_ratios": [2, 1, 1, 1]})
    axes = np.atleast_2d(axes)
    for row, pr in zip(axes, chosen):
        a, im = anns[pr["image_id"]], imgs[pr["image_id"]]
        K = np.asarray(im.get("camera", {}).get("K", np.eye(3)), float)
        C = np.asarray(im.get("camera", {}).get("C", np.zeros(3)), float)
        Rc = np.asarray(im.get("camera", {}).get("R") or np.eye(3), float)  # SPEC §5: absent = identity
        rgb = _load_rgb(os.path.join(data_root, im["file_name"]), (im["width"], im["height"]))
        ax = row[0]
        ax.imshow(rgb)
        kp = np.asarray(a["keypoints"], float).reshape(NUM_KEYPOINTS, 3)
        k3e = np.asarray(pr["keypoints_3d"], float)
        uv_e = np.asarray(project(k3e, K, C, Rc))
        for i, j in SKELETON:
            ax.plot(*uv_e[[i, j]].T, color="red", lw=1)
            if kp[i, 2] > 0 and kp[j, 2] > 0:
                ax.plot(*kp[[i, j], :2].T, color="blue", lw=1)
        v = kp[:, 2] > 0
        ax.scatter(kp[v, 0], kp[v, 1], s=8, c="blue", zorder=3)
        ax.scatter(uv_e[:, 0], uv_e[:, 1], s=8, c="red", zorder=3)
        if "box3d_canonical" in a and "pose8d" in a:
            b = a["box3d_canonical"]
            for pose, color, style in ((a["pose8d"], "green", "--"), (pr["pose8d"], "red", "-")):
                R, T = _pose_RT(pose)
                corners = box_corners(make_box(b["min"], b["max"], R, T))  # (8, 3) world
                _draw_box(ax, np.asarray(project(corners, K, C, Rc)), color, style)
        for kps, h, color in ((a.get("keypoints_3d"), None, "blue"), (k3e, pr.get("heading"), "red")):
            if kps is None:
                continue
            kps = np.asarray(kps, float)
            if h is None and "pose8d" in a and "keypoints_3d_canonical" in a:
                from bike8d.kinematics import heading

                h = heading(np.asarray(a["keypoints_3d_canonical"]),
                            np.array([a["pose8d"][k] for k in PARAMS]))
            if h is None:
                continue
            base = kps[9]
            tip = base + 0.8 * np.asarray(h, float)
            uv = np.asarray(project(np.stack([base, tip]), K, C, Rc))
            arrow = {"arrowstyle": "->", "color": color, "lw": 1.5}
            ax.annotate("", xy=uv[1], xytext=uv[0], arrowprops=arrow)
        x, y, w, h = a["bbox"]  # zoom on the box (square, 30 % margin), as the paper's figure
        half = 0.65 * max(w, h)
        ax.set_xlim(x + w / 2 - half, x + w / 2 + half)
        ax.set_ylim(y + h / 2 + half, y + h / 2 - half)
        ax.set_axis_off()
        ax.set_title(f"image {pr['image_id']} ({a.get('bike_id', '')})", fontsize=7)
        k3g = np.asarray(a["keypoints_3d"], float) if "keypoints_3d" in a else None
        # Shapes compared in place: each set centred on its own ground keypoint (translation removed).
        k3e = k3e - k3e[GROUND]
        k3g = None if k3g is None else k3g - k3g[GROUND]
        # front: x-y (looking along +z), top: x-z, side: z-y. World Y is down, so flip it for viewing.
        for ax, (i, j, title) in zip(row[1:], ((0, 1, "front"), (0, 2, "top"), (2, 1, "side"))):
            for kps, color in ((k3g, "0.6"), (k3e, "blue")):
                if kps is None:
                    continue
                for a_, b_ in SKELETON:
                    ax.plot(kps[[a_, b_], i], kps[[a_, b_], j], color=color, lw=1)
                ax.scatter(kps[:, i], kps[:, j], s=5, c=color)
            ax.set_aspect("equal")
            if j == 1:
                ax.invert_yaxis()
            ax.set_title(title, fontsize=7)
            ax.tick_params(labelsize=5)
    fig.tight_layout()
    fig.savefig(out_png, dpi=70)
    plt.close(fig)
    return out_png


def figure_histograms(records: list[dict], out_png: str, label: str = "") -> str:
    """Per-parameter error histograms (degrees / metres), absolute errors."""
    plt = _plt()
    fig, axes = plt.subplots(2, 4, figsize=(12, 5))
    for ax, k in zip(axes.ravel(), TABLE1_ORDER):
        e = np.abs([r[f"err_{k}"] for r in records if f"err_{k}" in r])
        ax.hist(e, bins=30, color="tab:blue")
        ax.set_title(f"|error| {SYMBOL[k]} ({'m' if k.startswith('t_') else 'deg'})"
                     f" — MAE {e.mean():.3g}" if len(e) else SYMBOL[k], fontsize=8)
    fig.suptitle(f"per-parameter errors {label}", fontsize=9)
    fig.tight_layout()
    fig.savefig(out_png, dpi=80)
    plt.close(fig)
    return out_png


def figure_error_vs(records: list[dict], out_png: str) -> str:
    """Errors against distance (ground-truth t_z) and against yaw (ground-truth theta_y), binned means."""
    plt = _plt()
    rec = [r for r in records if "gt_t_z" in r]
    keys = ("theta_y", "t_z", "theta_p", "theta_s")
    fig, axes = plt.subplots(2, len(keys) + 1, figsize=(15, 5.5))
    for row, (x_key, xlabel, bins) in zip(axes, (("gt_t_z", "t_z (m, ground truth)", np.linspace(-5, 2, 8)),
                                                 ("gt_theta_y", "yaw θY (deg)", np.linspace(-180, 180, 13)))):
        x = np.array([r[x_key] for r in rec])
        for ax, k in zip(row, (*keys, "add")):
            name = "add_m" if k == "add" else f"err_{k}"
            e = np.abs([r[name] for r in rec])
            ax.scatter(x, e, s=3, alpha=0.4)
            idx = np.digitize(x, bins)
            centres = (bins[:-1] + bins[1:]) / 2
            means = [e[idx == i + 1].mean() if np.any(idx == i + 1) else np.nan for i in range(len(centres))]
            ax.plot(centres, means, "r-o", ms=3)
            ax.set_xlabel(xlabel, fontsize=7)
            ax.set_title("ADD (m)" if k == "add" else f"|error| {SYMBOL[k]}", fontsize=8)
            ax.tick_params(labelsize=6)
    fig.tight_layout()
    fig.savefig(out_png, dpi=80)
    plt.close(fig)
    return out_png


def read_scalars(log_dir: str) -> dict[str, list[tuple[int, float]]]:
    """TensorBoard scalars {tag: [(step, value)]} from the event files under log_dir."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    out: dict[str, list[tuple[int, float]]] = {}
    for root, _, files in os.walk(log_dir):
        if not any(f.startswith("events.out.tfevents") for f in files):
            continue
        acc = EventAccumulator(root, size_guidance={"scalars": 0})
        acc.Reload()
        for tag in acc.Tags().get("scalars", []):
            out.setdefault(tag, []).extend((e.step, e.value) for e in acc.Scalars(tag))
    return {k: sorted(v) for k, v in out.items()}


# Panels of the training-curve figure: (title, tag prefixes or names, log scale).
CURVE_PANELS = (
    ("training loss terms", ("train/R", "train/T", "train/ps", "train/3D", "train/2DK", "train/2Dcon",
                             "train/aux", "train/total"), True),
    ("validation loss terms", ("val/loss_",), True),
    ("validation MAE, angles (deg)", ("val/mae/theta_", "val/mae_sym/theta_p", "val/heading/mae_deg"), False),
    ("validation MAE, translation (m) and ADD", ("val/mae/t_", "val/add"), False),
    ("validation recall / AR (%)", ("val/ar3d/", "val/recall/", "val/ar2d/crop/px20"), False),
)


def figure_training_curves(log_dir: str, out_png: str) -> str | None:
    """Loss terms and validation metrics against step (TensorBoard scalars), one panel a group."""
    scalars = read_scalars(log_dir)
    panels = [(title, [t for t in sorted(scalars) if any(t.startswith(p) for p in prefixes)], log_y)
              for title, prefixes, log_y in CURVE_PANELS]
    panels = [p for p in panels if p[1]]
    if not panels:
        return None
    plt = _plt()
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.4), squeeze=False)
    for ax, (title, tags, log_y) in zip(axes[0], panels):
        for tag in tags:
            s, v = zip(*scalars[tag])
            ax.plot(s, v, label=tag.split("/", 1)[1], lw=1, marker="." if len(s) < 30 else None)
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("step", fontsize=7)
        if log_y:
            ax.set_yscale("log")
        ax.legend(fontsize=5, ncol=2)
        ax.tick_params(labelsize=6)
    fig.tight_layout()
    fig.savefig(out_png, dpi=80)
    plt.close(fig)
    return out_png


# --- the report ---------------------------------------------------------------------------------------
def write_report(out_dir: str, gt_path: str, methods: list[Method], *, log_dir: str | None = None,
                 ablation: dict[str, dict] | None = None, real: list[tuple[str, str, str]] | None = None,
                 split: str = "val", title: str = "bike8d report") -> str:
    """Write report.md and its figures into out_dir; returns the report's path.

    Args:
        gt_path: the synthetic validation set's annotations.json (its images beside it).
        methods: rows of the tables; the first one is the network whose figures are drawn.
        log_dir: TensorBoard folder for the training curves.
        ablation: {row name in ABLATION_TERMS: metrics dict} for Table 4.
        real: [(method, real annotations.json, predictions.json)] for Table 3's real rows.
    """
    os.makedirs(out_dir, exist_ok=True)
    gt = read_json(gt_path, "ground truth")
    data_root = os.path.dirname(os.path.abspath(gt_path))
    rows = []
    for m in methods:
        m.evaluation = evaluate(gt, read_json(m.predictions, m.name), split, pred_source=m.predictions)
        rows.append((m.name, m.evaluation.metrics, m.is_articulated))
    main = methods[0]
    figs = {
        "qualitative": figure_qualitative(gt, data_root, read_json(main.predictions, main.name),
                                          os.path.join(out_dir, "qualitative.png")),
        "histograms": figure_histograms(main.evaluation.per_sample, os.path.join(out_dir, "histograms.png"),
                                        main.name),
        "error_vs": figure_error_vs(main.evaluation.per_sample, os.path.join(out_dir, "error_vs.png")),
    }
    if log_dir and os.path.isdir(log_dir):
        curves = figure_training_curves(log_dir, os.path.join(out_dir, "training_curves.png"))
        if curves:
            figs["training_curves"] = curves
    ar2d_rows = [(n, "synthetic val", "Proj(κ3D, P)", m["ar2d"]["image"]) for n, m, _ in rows]
    ar2d_rows += [(n, "synthetic val", "H_b(Proj(κ3D, P))", m["ar2d"]["crop"]) for n, m, _ in rows]
    for name, real_gt, real_pred in real or []:
        ev = evaluate(read_json(real_gt, "real ground truth"), read_json(real_pred, name), "all")
        ar2d_rows.append((name, f"real ({os.path.basename(os.path.dirname(real_gt))})", "Proj(κ3D, P)",
                          ev.metrics["ar2d"]["image"]))
    n = rows[0][1]["n"]
    md = [f"# {title}", "",
          f"Ground truth: `{gt_path}` ({split} split, n = {n}). Every number is SPEC §7, computed by "
          "`bike8d.metrics` (the same code as `bike8d eval`). Rows marked *paper* are the paper's numbers on "
          "**its own data** (3DArticCyclists, not public): they are context, not a like-for-like comparison.",
          ""]
    for name, m, _ in rows:
        for note in m.get("notes", []):
            md.append(f"- {name}: {note}")
    md += ["", "## Table 1 — per-parameter MAE (degrees / metres) ↓", "", table_mae(rows), "",
           "## Table 2 — 3D average recall (%) ↑ and ADD (m) ↓", "", table_ar3d(rows), "",
           "## Table 3 — 2D keypoint average recall (%) ↑ on 512 × 512", "", table_ar2d(ar2d_rows), ""]
    extra = [(n_, m) for n_, m, _ in rows if "heading" in m]
    if extra:
        md += ["## Heading (travel direction, SPEC §3) and pedal error modulo 180°", "",
               "| method | heading MAE on the ground plane (deg) | θp MAE mod 180° (deg) | "
               "3D10 of the articulated keypoints' box (%) |", "|---|---|---|---|"]
        for n_, m in extra:
            md.append(f"| {n_} | {_fmt(m['heading'].get('mae_deg'), 2)} | "
                      f"{_fmt(m.get('mae_sym', {}).get('theta_p'), 2)} | "
                      f"{_fmt(m.get('ar3d_kpbox', {}).get('iou10'), 2)} |")
        md.append("")
    if ablation:
        md += ["## Table 4 — ablations", "", table_ablation(list(ablation.items())), ""]
    md += ["## Figures", ""]
    captions = {"qualitative": "2D keypoints (ground truth blue, predicted red), 3D boxes (ground truth "
                               "dashed green, estimate red), heading arrows; lifted 3D keypoints from front, "
                               "top and side, each centred on its ground keypoint (predicted blue, "
                               "ground truth grey).",
                "histograms": "Absolute error per parameter.",
                "error_vs": "Absolute errors against distance (t_z) and yaw (θY): points and binned means.",
                "training_curves": "Loss terms and validation metrics during training."}
    for key, path in figs.items():
        img = f"![{key}]({os.path.basename(path)})"
        md += [f"### {key.replace('_', ' ')}", "", captions[key], "", img, ""]
    summary = {name: m for name, m, _ in rows}
    write_json_atomic(os.path.join(out_dir, "report_metrics.json"), summary, indent=1, default=float)
    path = os.path.join(out_dir, "report.md")
    write_text_atomic(path, "\n".join(md) + "\n")
    return path


def work_folder_inputs(work: str) -> tuple[str, list[Method], str]:
    """(dataset, table rows, TensorBoard folder) of a `bike8d reproduce` work folder."""
    base = os.path.join(work, "baseline")
    sigma = ""
    gt_noise_metrics = os.path.join(base, "gt_noise", "metrics.json")
    if os.path.exists(gt_noise_metrics):
        info = read_json(gt_noise_metrics, "baseline metrics").get("baseline", {})
        sigma = f" σ={info.get('sigma_px', '?')}px"
    methods = [Method("bike8d (ours, 8D)", os.path.join(work, "evaluate", "predictions.json")),
               Method(f"rigid template + PnP, GT 2D{sigma}",
                      os.path.join(base, "gt_noise", "predictions.json"), is_articulated=False),
               Method("rigid template + PnP, network 2D",
                      os.path.join(base, "network_kp", "predictions.json"), is_articulated=False),
               Method("trivial (domain centres)", os.path.join(work, "trivial", "predictions.json"))]
    return os.path.join(work, "data"), [m for m in methods if os.path.exists(m.predictions)], \
        os.path.join(work, "run", "tb")


def report_from_cli(args) -> None:
    """`bike8d report RUN`: RUN is a `bike8d reproduce` work folder or a `bike8d train` run folder."""
    run = args.run
    if os.path.isdir(os.path.join(run, ".stages")):  # a reproduce work folder: everything is known
        data, methods, log_dir = work_folder_inputs(run)
    else:
        summary = os.path.join(run, "train_summary.json")
        data = args.data
        if data is None and os.path.exists(summary):
            data = read_json(summary, "run summary").get("data")
        if not data:
            raise Bike8dError(f"{run}: no train_summary.json naming its dataset; pass --data DIR")
        methods = [Method("bike8d (ours, 8D)", os.path.join(run, "predictions.json"))]
        log_dir = os.path.join(run, "tb")
        from bike8d.evaluate import write_trivial_predictions

        trivial = write_trivial_predictions(data, os.path.join(args.out or os.path.join(run, "report"),
                                                                "trivial_predictions.json"))
        methods.append(Method("trivial (domain centres)", trivial))
    if args.baseline:
        for sub, name in (("gt_noise", "rigid template + PnP, GT 2D + noise"),
                          ("network_kp", "rigid template + PnP, network 2D")):
            path = os.path.join(args.baseline, sub, "predictions.json")
            if os.path.exists(path):
                methods.append(Method(name, path, is_articulated=False))
    ablation = read_json(os.path.join(args.ablation, "ablation.json"), "ablation results") \
        if args.ablation else None
    out = args.out or os.path.join(run, "report")
    path = write_report(out, os.path.join(data, "annotations.json"), methods, log_dir=log_dir,
                        ablation=ablation, title=f"bike8d report: {os.path.basename(os.path.abspath(run))}")
    print(f"report: {os.path.abspath(path)}")
