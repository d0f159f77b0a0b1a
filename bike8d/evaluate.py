"""`bike8d evaluate`: predict a dataset split with a checkpoint, write predictions.json and metrics.json."""

from __future__ import annotations

import dataclasses
import json
import logging
import os
from pathlib import Path

import torch

from bike8d.atomic import write_json_atomic
from bike8d.data.loader import RealDataset, SyntheticDataset, load_split
from bike8d.errors import Bike8dError
from bike8d.geometry.camera import Camera, spec_cameras
from bike8d.losses import LossConfig, compute_losses
from bike8d.model.checkpoint import load_model
from bike8d.predictor import carry_to_camera, to_predictions

log = logging.getLogger(__name__)
EVAL_SEED = 1_000_003  # validation backgrounds: seed = EVAL_SEED + sample index (same every time)


def eval_dataset(
    samples, root: str, model_cfg, backgrounds: str | None, synthetic: bool, background_scale: float = 1.0,
    box_kind: str = "cyclist", box_noise: float = 0.0,
):
    """The deterministic evaluation view of samples (fixed backgrounds, no augmentation or flip). box_kind:
    the box each sample is read with ("cyclist": bbox, "bicycle": bbox_bicycle, "either": one of the two
    per sample); box_noise: detector-like jitter of it (data.loader.jitter_box; synthetic sets only). The
    draws are seeded per sample, like the backgrounds."""
    if box_noise and not synthetic:
        raise Bike8dError(f"--box-noise {box_noise}: only for rendered sets (a real set's boxes are its own)")
    if synthetic:
        return SyntheticDataset(
            samples,
            root,
            model_cfg.crop_size,
            model_cfg.image_size,
            backgrounds,
            augment=False,
            background_scale=background_scale,
            perspective=model_cfg.perspective_crop,
            edge_context=model_cfg.edge_context,
            box_kind=box_kind,
            box_noise=box_noise,
        )
    return RealDataset(samples, root, model_cfg.crop_size, model_cfg.image_size, flip_p=0.0,
                       box_kind=box_kind, perspective=model_cfg.perspective_crop,
                       edge_context=model_cfg.edge_context)


@torch.inference_mode()
def predict(
    model,
    dataset,
    batch_size: int = 16,
    device="cpu",
    loss_cfg: LossConfig | None = None,
    num_workers: int = 0,
    synthetic: bool = True,
    channels_last: bool = False,
):
    """Predict every sample of `dataset` in order. -> (SPEC §6 list, mean loss terms or {})."""
    model.eval()
    keys = [
        [(i, EVAL_SEED + i) for i in range(s, min(s + batch_size, len(dataset)))]
        for s in range(0, len(dataset), batch_size)
    ]
    loader = torch.utils.data.DataLoader(
        dataset, batch_sampler=keys, num_workers=num_workers, generator=torch.Generator().manual_seed(0)
    )
    preds, sums, n = [], {}, 0
    mf = torch.channels_last if channels_last else torch.contiguous_format
    for batch in loader:
        batch = {k: v.to(device) for k, v in batch.items()}
        # a fixed-camera network works in the SPEC camera and its answer is carried into each image's
        cams = batch if model.cfg.camera_aware else spec_cameras(batch)
        crop, image = batch["crop"].to(memory_format=mf), batch["image"].to(memory_format=mf)
        # the flip test reads the mirrored crop too; the losses stay those of the input as it is
        out, fitted = model.read(crop, image, batch["box_info"], cams, batch["box"], model.cfg.fit_flip)
        samples = [dataset.samples[int(i)] for i in batch["index"]]
        new = to_predictions(fitted, batch["given_box"].cpu().numpy(), [s.image_id for s in samples],
                             model.cfg.crop_size,
                             batch["K"].double().cpu().numpy() if model.cfg.perspective_crop else None,
                             batch["box"].double().cpu().numpy())  # the crops' boxes (model.edge_context)
        if not model.cfg.camera_aware:
            kc = fitted["canonical"].double().cpu().numpy()
            for p, k, s, Kn in zip(new, kc, samples, cams["K"].double().cpu().numpy()):
                carry_to_camera(p, k, Camera(K=Kn, width=s.width, height=s.height),
                                Camera(K=s.K, C=s.C, R=s.R, width=s.width, height=s.height))
        preds += new
        if loss_cfg is not None:
            terms = compute_losses(
                out,
                batch,
                loss_cfg,
                model.kappa_mu,
                model.cfg.delta_scale_m,
                real=not synthetic,
                pairs=model.cfg.keypoint_pairs,
                perspective=model.cfg.perspective_crop,
            )
            for k, v in terms.items():
                sums[k] = sums.get(k, 0.0) + float(v) * len(samples)
        n += len(samples)
    return preds, {k: v / max(n, 1) for k, v in sums.items()}


def ground_truth(root: str) -> dict:
    path = os.path.join(root, "annotations.json")
    try:
        with open(path) as f:
            return json.load(f)
    except (OSError, json.JSONDecodeError) as e:
        raise Bike8dError(f"{path}: cannot be read ({e})") from None


def inference_overrides(model_cfg, items: list[str]):
    """--set model.fit_*=VALUE on a loaded model's config: only the test-time fit's fields, which do not
    touch the weights. -> the new config."""
    import yaml

    from bike8d.model.config import FIT_PREFIX, set_path

    for item in items:
        key, eq, value = item.partition("=")
        key = key.strip()
        if not eq or not key.startswith("model." + FIT_PREFIX):
            raise Bike8dError(
                f"--set {item!r}: evaluate takes only model.fit_* fields (KEY=VALUE), "
                "e.g. model.fit_pose_prior=[30,15,0.5,15,1.5,0.05,0.04,0.5]"
            )
        model_cfg = set_path(model_cfg, key[len("model.") :], yaml.safe_load(value), "--set")
    return model_cfg


def evaluate_checkpoint(
    checkpoint,
    data,
    out,
    split: str = "val",
    device: str = "cpu",
    fit: list[str] | None = None,
    overrides: list[str] = (),
    backgrounds: str = "checkpoint",
    fit_profile: str = "model",
    box_kind: str = "cyclist",
    box_noise: float = 0.0,
    keypoint_model=None,
) -> dict:
    """Predict `split` ("all": every sample) of dataset `data` with `checkpoint` (file or run folder); write
    OUT/predictions.json
    and OUT/metrics.json (SPEC §6, §7). `fit`: the angles to re-fit to the 2D keypoints (overrides the
    checkpoint's model.fit_articulation, and "pose" its model.fit_pose; [] for the network's own).
    `backgrounds` behind the renders: "checkpoint" (its train.backgrounds photos, else procedural scenes),
    "procedural" (the same scenes for every checkpoint), or a folder of photos; seeded per sample.
    `fit_profile`: photos.profiles' model.fit_* settings first (the samples keep their own cameras), then
    `overrides`. `box_kind`, `box_noise`: the boxes the samples are read with (eval_dataset; recorded in
    metrics.json as "boxes"). `keypoint_model`: a second checkpoint whose 2D keypoints the fit explains
    (Bike8dNet.keypoints_from; recorded in metrics.json). Returns the metrics."""
    from bike8d.photos import profiles

    model, meta = load_model(checkpoint, device)
    if keypoint_model is not None:
        model.keypoints_from(load_model(keypoint_model, device)[0])
    cfg = profiles.with_profile(model.cfg, profiles.fit_profile(fit_profile))
    model.cfg = inference_overrides(cfg, list(overrides))
    if fit is not None:
        model.cfg = dataclasses.replace(
            model.cfg, fit_articulation=[a for a in fit if a != "pose"], fit_pose="pose" in fit
        )
    train_cfg = meta["config"].get("train", {})
    ds, samples = load_split(data, None if split == "all" else split, synthetic=False)
    synthetic = ds.has_3d
    folder = {"checkpoint": train_cfg.get("backgrounds"), "procedural": None}.get(backgrounds, backgrounds)
    dataset = eval_dataset(
        samples,
        data,
        model.cfg,
        folder,
        synthetic,
        train_cfg.get("background_scale", 1.0),
        box_kind,
        box_noise,
    )
    preds, _ = predict(model, dataset, device=device)
    from bike8d.metrics import compute_metrics

    metrics = compute_metrics(ground_truth(data), preds, split)
    metrics["boxes"] = {"kind": box_kind, "noise": box_noise}
    if keypoint_model is not None:
        metrics["keypoint_model"] = str(keypoint_model)
    write_json_atomic(Path(out) / "predictions.json", preds)
    write_json_atomic(Path(out) / "metrics.json", metrics)
    log.info("evaluated %d samples of %s (%s) with %s -> %s", len(preds), data, split, meta["path"], out)
    return metrics


def parse_fit(text: str | None) -> list[str] | None:
    """--fit: e.g. "theta_p,theta_s,pose", "none" or None (the checkpoint's setting)."""
    if text is None:
        return None
    return [] if text.strip().lower() == "none" else [a.strip() for a in text.split(",") if a.strip()]


def evaluate_from_cli(args) -> None:
    m = evaluate_checkpoint(
        args.checkpoint, args.data, args.out, split=args.split, fit=parse_fit(args.fit), overrides=args.set,
        backgrounds=args.backgrounds, fit_profile=args.fit_profile, box_kind=args.box_kind,
        box_noise=args.box_noise, keypoint_model=args.keypoint_model,
    )
    mae = m.get("mae", {})
    print(f"n={m.get('n')} " + " ".join(f"{k}={v:.3g}" for k, v in mae.items() if isinstance(v, float)))
    ray = m.get("translation_ray") or {}
    if ray.get("range_m") is not None:
        print(f"translation along the viewing ray (range) {ray['range_m']:.3g} m "
              f"({100 * ray['range_rel']:.2f} % of the distance; signed mean "
              f"{100 * ray['range_bias_rel']:+.2f} %, > 0 too far), across it {ray['cross_range_m']:.3g} m")
    print(f"wrote {Path(args.out) / 'predictions.json'} and {Path(args.out) / 'metrics.json'}")


def trivial_predictions(samples, kappa_mu) -> list[dict]:
    """The trivial predictor: every parameter at its SPEC domain centre, keypoints kappa_mu reposed by it
    (the reference every trained model must beat)."""
    import numpy as np

    from bike8d.kinematics.articulation import heading, repose
    from bike8d.kinematics.pose import DOMAIN_CENTRE, pose_to_dict

    pose = DOMAIN_CENTRE.copy()
    k3 = np.asarray(repose(np.asarray(kappa_mu, float), pose))
    h = np.asarray(heading(np.asarray(kappa_mu, float), pose))
    return [
        {
            "image_id": int(s.image_id),
            "bbox": [float(v) for v in s.bbox],
            "pose8d": pose_to_dict(pose),
            "keypoints_3d": k3.tolist(),
            "heading": h.tolist(),
        }
        for s in samples
    ]


def dataset_trivial_predictions(data: str, split: str = "val") -> list[dict]:
    """The trivial predictor on a dataset split, kappa_mu from the dataset's train split."""
    from bike8d.data.loader import kappa_mu

    _, train_samples = load_split(data, "train", synthetic=True)
    _, samples = load_split(data, split, synthetic=True)
    return trivial_predictions(samples, kappa_mu(train_samples))


def write_trivial_predictions(data: str, path: str, split: str = "val") -> str:
    """Write the trivial predictor's predictions.json for a split."""
    write_json_atomic(path, dataset_trivial_predictions(data, split))
    return path


def trivial_metrics(data: str, split: str = "val") -> dict:
    """SPEC §7 metrics of the trivial predictor on a dataset split."""
    from bike8d.metrics import compute_metrics

    return compute_metrics(ground_truth(data), dataset_trivial_predictions(data, split), split)
