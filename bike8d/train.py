"""`bike8d train`: the paper's training strategy (one readable loop).

- Synthetic batches (RGBA renders composited onto backgrounds at load time) update every trainable
  layer with L_total. After every `real_every` synthetic batches, one real (2D-only) batch updates
  only A_T, Dec_aux, A_K, L_K, Dec_2DK (and trainable encoders) with beta5 L_2DK + beta7 L_aux; every
  other module runs in eval mode (batch-norm statistics untouched) and its gradients are dropped
  before the step (Adam skips parameters without gradients, so their moments stay too).
- Data order and augmentation are a pure function of (seed, epoch, step): a run resumed from its last
  checkpoint (`--resume`) sees the same batches and RNG states as an uninterrupted one.
- Multi-process data parallel with torchrun (DDP; gloo on CPU, NCCL on GPU): each rank takes every
  world_size-th sample of the epoch's permutation; rank 0 logs, validates and writes checkpoints.
"""

from __future__ import annotations

import copy
import json
import logging
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist
import yaml
from torch.utils.tensorboard import SummaryWriter
from tqdm import tqdm

from bike8d.atomic import write_json_atomic
from bike8d.data.loader import RealDataset, SyntheticDataset, kappa_mu, load_split
from bike8d.data.looks import Looks
from bike8d.errors import Bike8dError
from bike8d.evaluate import eval_dataset, ground_truth, predict
from bike8d.geometry.camera import spec_cameras
from bike8d.losses import POSE_REAL_TERMS, REAL_TERMS, LossConfig, compute_losses, total_loss
from bike8d.model.checkpoint import (
    BEST,
    LAST,
    load_optimizer,
    load_weights,
    model_state,
    read_checkpoint,
    save_checkpoint,
)
from bike8d.model.config import network_differences, set_path, to_dict, update
from bike8d.model.network import Bike8dNet, NetworkConfig, build_network

log = logging.getLogger(__name__)
REAL_SEED_OFFSET = 7_919  # separates the real stream's seeds from the synthetic one's


@dataclass
class TrainConfig:
    epochs: int = 20  # passes over the synthetic training split (paper 20)
    batch_size: int = 10  # synthetic samples per step and process (paper 10)
    lr: float = 1e-3  # Adam learning rate (paper 1e-3)
    lr_schedule: str = "constant"  # "constant" (paper) or "cosine" (decay to lr_min over all steps)
    lr_min: float = 0.0  # final learning rate of the cosine schedule
    warmup_steps: int = 0  # linear warm-up steps
    real_every: int = 10  # one real batch after every N synthetic batches (paper 10); with --real
    real_batch_size: int = 0  # real samples per real step (0: batch_size)
    seed: int = 0  # data order, augmentation, initialisation
    num_workers: int = 0  # DataLoader worker processes
    backgrounds: str | None = None  # folder of background images; None: built-in procedural ones
    background_photos: float = 1.0  # with a folder: the fraction of backgrounds from it (the rest procedural)
    augment_p: float = 0.25  # probability of the foreground UV rotation (paper 0.25)
    augment_degrees: float = 30.0  # its maximum angle (paper 30)
    background_scale: float = 1.0  # backgrounds drawn at this fraction of the image size (speed)
    background_bank: int = (
        0  # > 0: draw this many backgrounds once and reuse them (speed); 0: fresh each time
    )
    cache: bool = False  # keep the cropped/resized foregrounds in memory (speed; ~170 kB a sample at 160/128)
    flip_p: float = 0.5  # horizontal flip probability of real samples (paper 0.5)
    box_kind: str = "cyclist"  # synthetic boxes: "cyclist" (bbox), "bicycle" (bbox_bicycle) or "either"
    box_noise: float = 0.0  # detector-like box jitter (data.loader.jitter_box; 1 = its ranges, 0 = exact)
    colour: float = 0.0  # probability of the foreground's brightness / contrast / saturation jitter
    photo: float = 0.0  # probability of a camera's look on an item (exposure, blur, noise, JPEG, ...)
    clutter: float = 0.0  # probability of distractors behind and occluders in front of the bicycle
    mask_grey: float = 0.0  # probability of the background greyed by a segmenter-like mask (--segmenter)
    clean: float = 0.0  # probability of an item with every lever above off, as the validation sees it
    amodal_keypoints: bool = False  # synthetic keypoints outside the image get 2D targets (their
    # projection, hidden) where they fall in the crop (data.loader.amodal_keypoints); False: none (paper)
    clean_box: str = "cyclist"  # a clean item's box, exact: "cyclist" (as the validation's), "bicycle",
    # or "either" (half and half, so the share of bicycle boxes stays box_kind's)
    frozen_samples: int = 0  # with a frozen crop encoder (model.encoder isnet): draw this many synthetic
    # items once and encode their crops once (OUT/encoded), then train over them; 0: every step anew
    frozen_real_passes: int = 10  # ... and the real set drawn this many times (flips, box kinds)
    init: str | None = None  # start from this checkpoint's weights: file, run folder or a shipped model's
    # name ("default", "wild"); fine-tuning. The network config must be the checkpoint's, or differ only in
    # the crop encoder (ENCODER_KEYS) or camera_aware: then every tensor of the same name and shape is loaded
    checkpoint_every: int = 200  # steps between last.safetensors writes (also at every epoch end)
    val_every: int = 1  # epochs between validations (loss terms, SPEC §7 metrics)
    val_max: int = 0  # samples used by intermediate validations (0: all); the final one uses all
    log_every: int = 10  # steps between TensorBoard scalars
    max_steps: int = 0  # stop (with a checkpoint) after this many steps (0: no limit)
    threads: int = 0  # torch intra-op threads (0: torch's default)
    channels_last: bool = True  # NHWC conv layout (15-30% faster on CPU)
    device: str = "auto"  # "auto" (cuda if available), "cpu", "cuda"
    grad_clip: float = 0.0  # gradient-norm clip (0: off)
    progress: bool = True  # tqdm progress bar


@dataclass
class Config:
    model: NetworkConfig = field(default_factory=NetworkConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    train: TrainConfig = field(default_factory=TrainConfig)


def load_config(path: str | os.PathLike | None, overrides: list[str] = ()) -> Config:
    """YAML file (sections model / loss / train override the dataclass defaults) + `KEY=VALUE` overrides."""
    cfg = Config()
    if path is not None:
        try:
            with open(path) as f:
                d = yaml.safe_load(f) or {}
        except OSError as e:
            raise Bike8dError(f"config {path}: cannot be read ({e.strerror})") from None
        except yaml.YAMLError as e:
            raise Bike8dError(f"config {path}: not valid YAML ({e})") from None
        cfg = update(cfg, d, f"config {path}")
    for item in overrides:
        if "=" not in item:
            raise Bike8dError(f"--set {item!r}: expected KEY=VALUE, e.g. train.lr=1e-4")
        k, v = item.split("=", 1)
        cfg = set_path(cfg, k.strip(), yaml.safe_load(v), "--set")
    if cfg.train.lr_schedule not in ("constant", "cosine"):
        raise Bike8dError(
            f"config {path}: train.lr_schedule {cfg.train.lr_schedule!r}: use constant or cosine"
        )
    cfg.loss.active()  # validates loss.disabled
    return cfg


def config_from_dict(d: dict, where: str) -> Config:
    return update(Config(), d, where)


def lr_at(step: int, total: int, cfg: TrainConfig) -> float:
    """Learning rate for (0-based) step of `total`."""
    if cfg.warmup_steps and step < cfg.warmup_steps:
        return cfg.lr * (step + 1) / cfg.warmup_steps
    if cfg.lr_schedule == "cosine":
        t = (step - cfg.warmup_steps) / max(1, total - cfg.warmup_steps)
        return cfg.lr_min + 0.5 * (cfg.lr - cfg.lr_min) * (1 + math.cos(math.pi * min(1.0, t)))
    return cfg.lr


def epoch_batches(
    n: int, batch: int, seed: int, epoch: int, rank: int = 0, world: int = 1
) -> list[list[tuple]]:
    """This rank's batches of one epoch: [(sample index, item seed)] lists; full global batches only."""
    perm = np.random.default_rng([seed, epoch]).permutation(n)
    steps = n // (batch * world)
    out = []
    for s in range(steps):
        g = perm[s * batch * world : (s + 1) * batch * world][rank::world]
        out.append([(int(i), int(seed * 1_000_003 + epoch * n + i) % 2**63) for i in g])
    return out


def real_batch(n: int, batch: int, seed: int, r: int, rank: int = 0, world: int = 1) -> list[tuple]:
    """The r-th real batch of this rank (cycling over shuffled passes of the real set)."""
    per = batch * world
    out, k = [], r * per
    while len(out) < per:
        epoch, pos = divmod(k, n)
        perm = np.random.default_rng([seed + REAL_SEED_OFFSET, epoch]).permutation(n)
        out.append((int(perm[pos]), int(seed * 7_777 + k) % 2**63))
        k += 1
    return out[rank::world]


def collate(items: list[dict]) -> dict:
    return torch.utils.data.default_collate(items)


def check_heading_labels(cfg: Config, samples, root: str) -> None:
    """loss.beta_heading needs a fixed-camera network (its theta_y is the camera frame's, as the labels
    are) and real samples that carry `heading_deg`."""
    if "heading" not in cfg.loss.active(REAL_TERMS):
        return
    if cfg.model.camera_aware:
        raise Bike8dError("loss.beta_heading: the labelled headings are camera-frame angles; a "
                          "camera-aware network (model.camera_aware) predicts world-frame ones - set it to 0")
    if not any(s.heading_deg is not None for s in samples):
        raise Bike8dError(f"loss.beta_heading: no annotation of {os.path.join(root, 'annotations.json')}'s "
                          "train split has a heading_deg - label them (benchmarks/real_dev) or set it to 0")


def set_real_mode(model: Bike8dNet) -> None:
    """Train mode for the modules a real batch updates, eval mode (frozen BN stats, no dropout) elsewhere."""
    model.eval()
    for name in model.REAL_GROUPS:
        m = getattr(model, name, None)
        if m is not None:
            m.train()


def _unwrap(model) -> Bike8dNet:
    return model.module if hasattr(model, "module") else model


def _to(batch: dict, device, channels_last: bool) -> dict:
    out = {k: [x.to(device) for x in v] if isinstance(v, list) else v.to(device, non_blocking=True)
           for k, v in batch.items()}
    if channels_last:
        for k in ("crop", "image"):
            out[k] = out[k].contiguous(memory_format=torch.channels_last)
    return out


def synthetic_step(model, optimizer, batch: dict, cfg: Config) -> dict[str, torch.Tensor]:
    net = _unwrap(model)
    model.train()
    out = model(batch["crop"], batch["image"], batch["box_info"], camera=batch, feats_k=batch.get("feats_k"))
    terms = compute_losses(out, batch, cfg.loss, net.kappa_mu, net.cfg.delta_scale_m,
                           pairs=net.cfg.keypoint_pairs, perspective=net.cfg.perspective_crop)
    loss = total_loss(terms, cfg.loss)
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    if cfg.train.grad_clip > 0:
        torch.nn.utils.clip_grad_norm_(net.parameters(), cfg.train.grad_clip)
    optimizer.step()
    return {**{k: v.detach() for k, v in terms.items()}, "total": loss.detach()}


def real_step(model, optimizer, batch: dict, cfg: Config) -> dict[str, torch.Tensor]:
    """beta5 L_2DK + beta7 L_aux (+ heat) on a real batch, updating only the REAL_GROUPS modules; with
    loss.beta_reproj the pose's projection is scored too (losses.loss_reproj), with loss.beta_heading its
    theta_y against the labelled heading (losses.loss_heading), and every trainable module learns from
    them (batch norm statistics outside REAL_GROUPS stay frozen all the same)."""
    net = _unwrap(model)
    set_real_mode(net)
    active = cfg.loss.active(REAL_TERMS)
    reproj = "reproj" in active
    pose = any(t in active for t in POSE_REAL_TERMS)
    # a fixed-camera network sees every image through the SPEC camera: its pose projects through that one
    # (spec_cameras: the whole batch, its K, C, R replaced)
    camera = batch if net.cfg.camera_aware or not reproj else spec_cameras(batch)
    out = model(batch["crop"], batch["image"], batch["box_info"], real=not pose, camera=camera,
                feats_k=batch.get("feats_k"))
    terms = compute_losses(out, camera, cfg.loss, real=True, pairs=net.cfg.keypoint_pairs,
                           perspective=net.cfg.perspective_crop)
    if not terms:
        return {}
    loss = total_loss(terms, cfg.loss)
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    if not pose:
        keep = {id(p) for p in net.real_parameters()}
        for p in net.parameters():
            if id(p) not in keep:
                p.grad = None
    if cfg.train.grad_clip > 0:
        torch.nn.utils.clip_grad_norm_(
            [p for p in net.parameters() if p.grad is not None], cfg.train.grad_clip
        )
    optimizer.step()
    net.train()
    return {f"real_{k}": v.detach() for k, v in terms.items()}


def _dist_setup(cfg: TrainConfig) -> tuple[int, int, torch.device]:
    world = int(os.environ.get("WORLD_SIZE", "1"))
    want = cfg.device if cfg.device != "auto" else ("cuda" if torch.cuda.is_available() else "cpu")
    if world > 1 and not dist.is_initialized():
        dist.init_process_group("nccl" if want == "cuda" else "gloo")
    rank = dist.get_rank() if world > 1 else 0
    if want == "cuda":
        local = int(os.environ.get("LOCAL_RANK", "0"))
        torch.cuda.set_device(local)
        return rank, world, torch.device("cuda", local)
    return rank, world, torch.device("cpu")


def _validate(net, val_ds, cfg: Config, device, gt: dict, limit: int = 0) -> tuple[dict, dict, list]:
    from bike8d.metrics import compute_metrics

    ds = val_ds
    if limit and limit < len(val_ds):  # the first `limit` samples, scored against their own truth
        ds = copy.copy(val_ds)
        ds.samples = val_ds.samples[:limit]
        ids = {s.image_id for s in ds.samples}
        gt = {**gt, "images": [im for im in gt["images"] if im["id"] in ids],
              "annotations": [a for a in gt["annotations"] if a["image_id"] in ids]}
    preds, terms = predict(
        net,
        ds,
        batch_size=max(cfg.train.batch_size, 16),
        device=device,
        loss_cfg=cfg.loss,
        num_workers=cfg.train.num_workers,
        channels_last=cfg.train.channels_last,
    )
    metrics = compute_metrics(gt, preds, "val")
    return terms, metrics, preds


def _scalars(metrics: dict, prefix: str = "val") -> dict[str, float]:
    out = {}
    for k, v in metrics.items():
        if isinstance(v, dict):
            out.update(_scalars(v, f"{prefix}/{k}"))
        elif isinstance(v, int | float) and not isinstance(v, bool) and v is not None:
            out[f"{prefix}/{k}"] = float(v)
    return out


ENCODER_KEYS = ("encoder", "encoder_t", "isnet_model", "minisam_weights", "sam_checkpoint", "sam_image_size",
                "share_encoder")
# the fields train.init lets differ between the checkpoint and the network (init_weights), with CAMERA_KEY
CAMERA_KEY = "camera_aware"
RETOLD = ("dec_t.2.weight", "dec_t.2.bias")  # Dec_T's output layer: its numbers mean another thing when
# camera_aware changes (domain-normalised T against the ground keypoint's place and depth code)
BOX_READERS = ("l_k.net.0.weight", "l_t.net.0.weight")  # the layers reading latent ++ box numbers
PERSPECTIVE_KEYS = ("perspective_crop", "perspective_translation", "edge_context")  # same weights, new crops


def init_weights(net: Bike8dNet, mc: NetworkConfig, path: str) -> None:
    """Load a checkpoint's weights into a fresh network of the same model config (train.init; a shipped
    model by its name: checkpoint.resolve). A config that differs only in ENCODER_KEYS (another crop encoder)
    loads every tensor whose name and shape match, and says how many did not (a new crop encoder: the
    weights reading its maps start fresh). Where the checkpoint's crop encoder is kept whole and maps are
    added after its own (conv -> conv+isnet), a weight reading more input channels gets the checkpoint's
    for the old ones and zeros for the new, so the network starts as the checkpoint's.
    A fixed-camera checkpoint may start a camera-aware network (or the other way round: `camera_aware`
    differs): the encoders, Dec_2DK and every head but Dec_T's output layer are loaded, and L_K / L_T get
    the checkpoint's weights on the latent vector and their own initial ones on the box numbers (CLIFF's
    four against the view numbers)."""
    tensors, meta = read_checkpoint(path)  # a shipped model by its name too ("default")
    saved = config_from_dict(meta["config"], f"train.init {path}").model
    diff = network_differences(to_dict(mc), to_dict(saved))  # the test-time fit may differ
    if [k for k in diff if k not in (*ENCODER_KEYS, CAMERA_KEY, *PERSPECTIVE_KEYS)]:
        raise Bike8dError(f"train.init {path}: its model config differs in {', '.join(diff)}")
    if not diff:
        load_weights(net, tensors, meta["path"])
        log.info("initialised from %s", meta["path"])
        return
    own = net.state_dict()
    sd = model_state(tensors)
    same = {k: v for k, v in sd.items() if k in own and own[k].shape == v.shape}
    if CAMERA_KEY in diff:
        for k in RETOLD:
            same.pop(k, None)
        for k in BOX_READERS:
            if k in sd and k in own and k not in same:
                w, n = own[k].clone(), mc.latent_dim
                w[:, :n] = sd[k][:, :n]
                same[k] = w
    old_maps = [k for k in sd if k.startswith("encoder_k.")]
    if old_maps and all(k in same for k in old_maps):  # the crop encoder kept, maps added after its own:
        for k, v in sd.items():  # the weights reading them get zeros for the new channels (old function)
            w = own.get(k)
            if (w is not None and k not in same and w.dim() == v.dim() >= 2 and w.shape[0] == v.shape[0]
                    and w.shape[2:] == v.shape[2:] and w.shape[1] > v.shape[1]):
                same[k] = torch.cat([v, v.new_zeros(w.shape[0], w.shape[1] - v.shape[1], *w.shape[2:])], 1)
    net.load_state_dict(same, strict=False)
    fresh = [k for k in own if k not in same and not k.startswith(net.frozen_prefixes())]
    log.info("initialised %d of %d tensors from %s (config differs in %s); %d new: %s",
             len(same), len(own), meta["path"], ", ".join(diff), len(fresh), ", ".join(fresh[:6]))


ITEM_KEYS = ("backgrounds", "background_photos", "augment_p", "augment_degrees", "background_scale",
             "background_bank", "box_kind", "box_noise", "flip_p", "colour", "photo", "clutter", "mask_grey",
             "clean", "clean_box", "amodal_keypoints")
# the train fields an item depends on: encoded items (train.frozen_samples) are kept only for the same


class EncodedSamples(torch.utils.data.Dataset):
    """`n` items of `ds` drawn once (item j: ds[(j mod len(ds), seed of j)]) with their crops encoded by
    a frozen encoder (`feats_k`, float16 at rest), so that it runs once an item and not once a step
    (train.frozen_samples). Kept as shards in `folder`, written atomically: a resumed run reads them."""

    SHARD = 256

    def __init__(self, ds, encoder, n: int, seed: int, folder: Path, desc: str = "encoding",
                 key: dict | None = None):
        from bike8d.atomic import atomic_path

        folder.mkdir(parents=True, exist_ok=True)
        key = {"n": n, "seed": seed, **(key or {})}
        key_file = folder / "key.json"
        if key_file.is_file() and json.loads(key_file.read_text()) != key:
            raise Bike8dError(f"{folder}: encoded with other settings than this run's ({key_file}); "
                              "remove the folder or choose another --out")
        write_json_atomic(key_file, key)
        self.items: list[dict] = []
        for start in tqdm(range(0, n, self.SHARD), desc=desc, dynamic_ncols=True, leave=False):
            path = folder / f"{start:07d}.pt"
            if path.is_file():
                self.items += torch.load(path, weights_only=True)
                continue
            part = []
            for j in range(start, min(n, start + self.SHARD)):
                item = ds[(j % len(ds), int(seed * 1_000_033 + j) % 2**63)]
                feats = encoder.features(item["crop"][None].float() / 255)
                part.append({**item, "feats_k": [f[0].half() for f in feats]})
            with atomic_path(str(path), suffix=".pt") as tmp:
                torch.save(part, tmp)
            self.items += part

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, key) -> dict:  # (index, seed) from epoch_batches / real_batch, or an index
        item = self.items[key[0] if isinstance(key, tuple) else key]
        return {**item, "feats_k": [f.float() for f in item["feats_k"]]}


def train(cfg: Config, data: str, out: str, real: str | None = None, resume: bool = False) -> dict:
    """Train; returns the final validation metrics (also OUT/metrics.json, OUT/predictions.json)."""
    rank, world, device = _dist_setup(cfg.train)
    if cfg.train.threads:
        torch.set_num_threads(cfg.train.threads)
    out_dir = Path(out)
    last = out_dir / LAST
    if rank == 0:
        if last.exists() and not resume:
            raise Bike8dError(
                f"run folder {out_dir} already has {LAST}: pass --resume to continue it "
                "or choose another --out"
            )
        if resume and not last.exists():
            raise Bike8dError(f"--resume: run folder {out_dir} has no {LAST}")
        out_dir.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(cfg.train.seed)

    _, train_samples = load_split(data, "train", synthetic=True)
    _, val_samples = load_split(data, "val", synthetic=True)
    mc = cfg.model
    train_ds = SyntheticDataset(
        train_samples,
        data,
        mc.crop_size,
        mc.image_size,
        cfg.train.backgrounds,
        augment=True,
        augment_p=cfg.train.augment_p,
        augment_degrees=cfg.train.augment_degrees,
        background_scale=cfg.train.background_scale,
        cache=cfg.train.cache,
        background_bank=cfg.train.background_bank,
        bank_seed=cfg.train.seed,
        box_kind=cfg.train.box_kind,
        box_noise=cfg.train.box_noise,
        background_photos=cfg.train.background_photos,
        clean=cfg.train.clean,
        clean_box=cfg.train.clean_box,
        perspective=mc.perspective_crop,
        edge_context=mc.edge_context,
        amodal=cfg.train.amodal_keypoints,
        looks=Looks(colour=cfg.train.colour, photo=cfg.train.photo, clutter=cfg.train.clutter,
                    mask_grey=cfg.train.mask_grey),
    )
    val_ds = eval_dataset(val_samples, data, mc, cfg.train.backgrounds, True, cfg.train.background_scale)
    real_ds = None
    if real is not None:
        _, real_samples = load_split(real, "train", synthetic=False)
        real_ds = RealDataset(real_samples, real, mc.crop_size, mc.image_size, flip_p=cfg.train.flip_p,
                              box_kind=cfg.train.box_kind, perspective=mc.perspective_crop,
                              edge_context=mc.edge_context)
        check_heading_labels(cfg, real_samples, real)

    net = build_network(mc, torch.tensor(kappa_mu(train_samples))).to(device)
    if cfg.train.channels_last:
        net = net.to(memory_format=torch.channels_last)
    params = [p for p in net.parameters() if p.requires_grad]
    optimizer = torch.optim.Adam(params, lr=cfg.train.lr)
    state = {
        "epoch": 0,
        "step_in_epoch": 0,
        "step": 0,
        "real_step": 0,
        "best_val": None,
        "train_seconds": 0.0,
    }
    if cfg.train.init and not resume:
        init_weights(net, cfg.model, cfg.train.init)
    if cfg.train.frozen_samples:
        frozen = net.encoder_k.frozen_part
        if frozen is None:
            raise Bike8dError(f"train.frozen_samples: model.encoder {mc.encoder!r} has no frozen part")
        tc = to_dict(cfg.train)
        encoded = ("crop_size", "image_size", "isnet_model", "minisam_weights")
        key = {"model": {k: getattr(mc, k) for k in encoded},
               "train": {k: tc[k] for k in ITEM_KEYS}}
        train_ds = EncodedSamples(train_ds, frozen, cfg.train.frozen_samples, cfg.train.seed,
                                  out_dir / "encoded" / "train", "encoding renders",
                                  {**key, "data": os.path.abspath(data)})
        if real_ds is not None:
            real_ds = EncodedSamples(real_ds, frozen, len(real_ds) * cfg.train.frozen_real_passes,
                                     cfg.train.seed + REAL_SEED_OFFSET, out_dir / "encoded" / "real",
                                     "encoding photos", {**key, "data": os.path.abspath(real)})
    if resume:
        tensors, meta = read_checkpoint(last)
        saved = config_from_dict(meta["config"], f"checkpoint {last}")
        if to_dict(saved.model) != to_dict(cfg.model):
            raise Bike8dError(f"--resume: the model config differs from the one in {last}")
        load_weights(net, tensors, str(last))
        load_optimizer(optimizer, tensors, meta["optim_groups"])
        torch.set_rng_state(tensors["rng.torch"])
        state.update(meta["state"])
        log.info("resumed %s at epoch %d step %d", last, state["epoch"], state["step"])

    model = net
    if world > 1:
        model = torch.nn.parallel.DistributedDataParallel(
            net, device_ids=[device.index] if device.type == "cuda" else None, find_unused_parameters=True
        )
    steps_per_epoch = len(train_ds) // (cfg.train.batch_size * world)
    if steps_per_epoch == 0:
        raise Bike8dError(
            f"{data}: {len(train_ds)} training samples is less than one batch "
            f"({cfg.train.batch_size} x {world} processes)"
        )
    total_steps = steps_per_epoch * cfg.train.epochs
    cfg_dict = to_dict(cfg)
    writer = SummaryWriter(str(out_dir / "tb")) if rank == 0 else None
    gt = ground_truth(data) if rank == 0 else None

    def save(path=last, full=True):
        if rank == 0:
            save_checkpoint(path, net, cfg_dict, optimizer=optimizer if full else None, state=state, rng=full)

    stop = False
    t_mark = time.perf_counter()
    while state["epoch"] < cfg.train.epochs and not stop:
        epoch = state["epoch"]
        batches = epoch_batches(len(train_ds), cfg.train.batch_size, cfg.train.seed, epoch, rank, world)
        loader = torch.utils.data.DataLoader(
            train_ds,
            batch_sampler=batches[state["step_in_epoch"] :],
            num_workers=cfg.train.num_workers,
            generator=torch.Generator().manual_seed(cfg.train.seed),
            persistent_workers=False,
        )
        bar = tqdm(
            loader,
            total=steps_per_epoch,
            initial=state["step_in_epoch"],
            desc=f"epoch {epoch + 1}",
            disable=rank != 0 or not cfg.train.progress,
            dynamic_ncols=True,
            leave=False,
        )
        t0, seen = time.perf_counter(), 0
        for batch in bar:
            for g in optimizer.param_groups:
                g["lr"] = lr_at(state["step"], total_steps, cfg.train)
            logs = synthetic_step(model, optimizer, _to(batch, device, cfg.train.channels_last), cfg)
            state["step"] += 1
            state["step_in_epoch"] += 1
            seen += len(batch["index"]) * world
            if real_ds is not None and cfg.train.real_every > 0 and state["step"] % cfg.train.real_every == 0:
                keys = real_batch(
                    len(real_ds),
                    cfg.train.real_batch_size or cfg.train.batch_size,
                    cfg.train.seed,
                    state["real_step"],
                    rank,
                    world,
                )
                rb = collate([real_ds[k] for k in keys])
                logs.update(real_step(model, optimizer, _to(rb, device, cfg.train.channels_last), cfg))
                state["real_step"] += 1
            rate = seen / max(time.perf_counter() - t0, 1e-9)
            if rank == 0:
                bar.set_postfix(
                    {
                        "loss": f"{float(logs['total']):.4f}",
                        "samples/s": f"{rate:.1f}",
                        **{k: f"{float(v):.3f}" for k, v in logs.items() if k != "total"},
                    }
                )
                if state["step"] % cfg.train.log_every == 0:
                    for k, v in logs.items():
                        writer.add_scalar(f"train/{k}", float(v), state["step"])
                    writer.add_scalar("train/lr", optimizer.param_groups[0]["lr"], state["step"])
                    writer.add_scalar("train/samples_per_s", rate, state["step"])
            if cfg.train.max_steps and state["step"] >= cfg.train.max_steps:
                stop = True
                break
            if state["step"] % cfg.train.checkpoint_every == 0:
                state["train_seconds"] += time.perf_counter() - t_mark
                t_mark = time.perf_counter()
                save()
        bar.close()
        if not stop:
            state["epoch"] += 1
            state["step_in_epoch"] = 0
        state["train_seconds"] += time.perf_counter() - t_mark
        t_mark = time.perf_counter()
        if (
            rank == 0
            and not stop
            and (state["epoch"] % cfg.train.val_every == 0 or state["epoch"] == cfg.train.epochs)
        ):
            terms, metrics, _ = _validate(net, val_ds, cfg, device, gt, cfg.train.val_max)
            val_total = sum(cfg.loss.weight(k) * v for k, v in terms.items())
            for k, v in {
                **{f"val/loss_{k}": v for k, v in terms.items()},
                "val/loss_total": val_total,
                **_scalars(metrics),
            }.items():
                writer.add_scalar(k, v, state["step"])
            log.info(
                "epoch %d: val loss %.4f %s",
                state["epoch"],
                val_total,
                " ".join(f"{k}={v:.3g}" for k, v in metrics.get("mae", {}).items() if v is not None),
            )
            if state["best_val"] is None or val_total < state["best_val"]:
                state["best_val"] = val_total
                save(out_dir / BEST, full=False)
        save()
        if world > 1:
            dist.barrier()
        t_mark = time.perf_counter()

    result: dict = {}
    if rank == 0:
        if not stop:
            result = finish(net, val_ds, cfg, device, gt, out_dir, state, data)
        writer.close()
    if world > 1:
        dist.barrier()
    return result


def finish(net, val_ds, cfg: Config, device, gt: dict, out_dir: Path, state: dict, data: str) -> dict:
    """Final validation on the whole val split with the best checkpoint: predictions.json, metrics.json."""
    best = out_dir / BEST
    if best.exists():
        tensors, _ = read_checkpoint(best)
        load_weights(net, tensors, str(best))
    _, metrics, preds = _validate(net, val_ds, cfg, device, gt)
    write_json_atomic(out_dir / "predictions.json", preds)
    write_json_atomic(out_dir / "metrics.json", metrics)
    write_json_atomic(
        out_dir / "train_summary.json",
        {
            "steps": state["step"],
            "epochs": state["epoch"],
            "train_seconds": state["train_seconds"],
            "samples": state["step"] * cfg.train.batch_size * max(1, _world()),
            "data": os.path.abspath(data),  # the dataset trained and validated on (for `bike8d report`)
        },
    )
    log.info("wrote %s", out_dir / "metrics.json")
    return metrics


def _world() -> int:
    return dist.get_world_size() if dist.is_initialized() else 1


def train_from_cli(args) -> None:
    cfg = load_config(args.config, args.set)
    try:
        metrics = train(cfg, args.data, args.out, real=args.real, resume=args.resume)
    finally:
        if dist.is_initialized():
            dist.destroy_process_group()
    if metrics:
        print(json.dumps({"mae": metrics.get("mae"), "add": metrics.get("add"), "n": metrics.get("n")}))
