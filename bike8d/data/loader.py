"""torch Datasets for training and evaluation: synthetic (composited at load time) and real (2D only).

Items are dicts of tensors (collated by torch's default collate):
    crop (3, S, S) uint8        the crop I_b (SPEC §4) of the composited image
    image (3, F, F) uint8       the full image I resized to F x F for the translation branch
    box_info (4,)               CLIFF box numbers (geometry.box_info)
    box (4,)                    the box [x, y, w, h] on the image the crop is cut from, pixels
    given_box (4,) float64      the box as a detector would give it: the same, or the box before
                                model.edge_context grew it (what a prediction's bbox reports)
    kp2d (11, 2), vis (11,)     keypoints in normalised crop coordinates and their visibility
    K (3, 3), C (3,), R (3, 3)  camera (R world -> camera, SPEC §1)
    size (2,)                   the image's width and height, pixels
    pose (8,), canonical (11, 3), keypoints_3d (11, 3)   synthetic only (zeros on real items)
    index ()                    the sample's index in its list
Samples are addressed as (index, seed): every random choice of an item (background, appearance
augmentation, flip) comes from np.random.default_rng(seed), so data order and augmentation are
reproducible whatever the number of workers, and a resumed run sees the same batches.
"""

from __future__ import annotations

import os

import cv2
import numpy as np
import torch
from PIL import Image

from bike8d.data import coco, composite, looks
from bike8d.data.looks import Looks
from bike8d.errors import Bike8dError
from bike8d.geometry.camera import mirror_camera, project, to_camera
from bike8d.geometry.crop import (
    box_info,
    crop_points,
    edge_context_box,
    mirror_box,
    normalise_crop,
    recrop,
    warp_crop,
)
from bike8d.kinematics.keypoints import FLIP_PERMUTATION, NUM_KEYPOINTS
from bike8d.kinematics.pose import wrap_deg

# OpenCV's own pthreads pool, left at its default (all cores), keeps spinning between calls and slowed the
# torch training step ~50x (45 ms -> 2-5 s) on this 2-core machine. Data parallelism comes from DataLoader
# workers instead.
cv2.setNumThreads(1)

BOX_KINDS = ("cyclist", "bicycle", "either")  # train.box_kind: bbox, bbox_bicycle (SPEC §5), or either
# train.box_noise = 1: the box a detector returns, drawn around the exact one (uniform, per item):
BOX_SCALE = 0.15  # side x (1 +- this)
BOX_SHIFT = 0.10  # centre moved by +- this of the side, in x and y
BOX_ASPECT = 0.10  # w / h x exp(+- this)
CLEAN_STREAM = 7151  # the second key of an item's clean-or-not draw (train.clean)
CONTEXT = 1.6  # a cached crop covers this many box sides, so jittered boxes can be cut from it


def jitter_box(rng: np.random.Generator, box: np.ndarray, W: int, H: int, noise: float) -> np.ndarray:
    """A detector-like box around `box` [x, y, w, h] (scale, shift, aspect at `noise` x the BOX_* ranges),
    clipped to the W x H image as a detector's is; the bicycle may end up cut by the crop's edge."""
    x, y, w, h = (float(v) for v in box)
    scale = 1 + noise * rng.uniform(-BOX_SCALE, BOX_SCALE)
    aspect = np.exp(noise * rng.uniform(-BOX_ASPECT, BOX_ASPECT))
    side = max(w, h)
    cx = x + w / 2 + noise * rng.uniform(-BOX_SHIFT, BOX_SHIFT) * side
    cy = y + h / 2 + noise * rng.uniform(-BOX_SHIFT, BOX_SHIFT) * side
    w2, h2 = w * scale * np.sqrt(aspect), h * scale / np.sqrt(aspect)
    x0, y0 = max(0.0, cx - w2 / 2), max(0.0, cy - h2 / 2)
    x1, y1 = min(float(W), cx + w2 / 2), min(float(H), cy + h2 / 2)
    if x1 - x0 < 2 or y1 - y0 < 2:  # clipped to nothing (a box at the border): keep the exact one
        return np.array([x, y, w, h])
    return np.array([x0, y0, x1 - x0, y1 - y0])


def check_box_kind(kind: str, field: str = "train.box_kind") -> None:
    if kind not in BOX_KINDS:
        raise Bike8dError(f"{field}: one of {list(BOX_KINDS)}, got {kind!r}")


def pick_box(sample, kind: str, rng: np.random.Generator) -> np.ndarray:
    """The box of `kind` for a sample: its bbox, or its bbox_bicycle (where it has one) for "bicycle" and,
    at random, half of "either" (draws from rng only then)."""
    if sample.bbox_bicycle is not None and (kind == "bicycle" or (kind == "either" and rng.random() < 0.5)):
        return np.asarray(sample.bbox_bicycle, np.float64)
    return np.asarray(sample.bbox, np.float64)


def context_box(box) -> np.ndarray:
    """The square of CONTEXT box sides around a box's centre (what the crop cache keeps)."""
    x, y, w, h = (float(v) for v in box)
    s = CONTEXT * max(w, h)
    return np.array([x + w / 2 - s / 2, y + h / 2 - s / 2, s, s])


def check_samples(samples, root: str, *, synthetic: bool) -> None:
    """Bike8dError naming the dataset file and field for samples the loader cannot use."""
    where = os.path.join(root, "annotations.json")
    if not samples:
        raise Bike8dError(f"{where}: no samples")
    for s in samples:
        kp = np.asarray(s.keypoints)
        if kp.shape != (NUM_KEYPOINTS, 3):
            raise Bike8dError(
                f"{where}: image_id {s.image_id}: keypoints has shape {kp.shape}, "
                f"expected {NUM_KEYPOINTS} keypoints x (u, v, vis) = {(NUM_KEYPOINTS, 3)}"
            )
        if synthetic:
            for name in ("pose8d", "keypoints_3d", "keypoints_3d_canonical"):
                if getattr(s, name, None) is None:
                    raise Bike8dError(
                        f"{where}: image_id {s.image_id} has no {name}; a synthetic training "
                        "set needs the 3D fields (SPEC §5) - pass 2D-only sets as --real"
                    )
        if not os.path.isfile(s.file_name):
            raise Bike8dError(f"{where}: image_id {s.image_id}: image file {s.file_name} not found")


def kappa_mu(samples) -> np.ndarray:
    """Mean canonical keypoints of the distinct training bicycles (by bike_id, else per sample): (11, 3)."""
    per_bike: dict = {}
    for i, s in enumerate(samples):
        key = s.bike_id if s.bike_id is not None else f"#{i}"
        per_bike.setdefault(key, np.asarray(s.keypoints_3d_canonical, float))
    return np.mean(np.stack(list(per_bike.values())), 0)


def _read(path: str, mode: str) -> np.ndarray:
    try:
        with Image.open(path) as im:
            return np.asarray(im.convert(mode))
    except (OSError, ValueError) as e:
        raise Bike8dError(f"image {path}: cannot be read ({e})") from None


def amodal_keypoints(kp: np.ndarray, keypoints_3d, K: np.ndarray, C: np.ndarray, R: np.ndarray) -> np.ndarray:
    """kp (11, 3) = (u, v, vis) with each keypoint outside the image (vis 0, SPEC §5) replaced by the
    projection of its 3D keypoint and vis 1 (hidden), when it lies in front of the camera: a target for
    the part of a truncated bicycle the image cuts off. Real samples (no keypoints_3d) are unchanged."""
    if keypoints_3d is None:
        return kp
    X = np.asarray(keypoints_3d, np.float64)
    out = (kp[:, 2] <= 0) & (to_camera(X, C, R)[:, 2] > 0)
    if out.any():
        kp = kp.copy()
        kp[out, :2], kp[out, 2] = project(X, K, C, R)[out], 1.0
    return kp


def _targets(sample, W: int, H: int, crop_size: int, flip: bool, box: np.ndarray | None = None,
             perspective: bool = False, amodal: bool = False) -> dict:
    """Everything but the pixels: box numbers, crop keypoints, camera, 3D fields (zeros on real samples).
    A flipped sample's camera is mirrored too (geometry.camera.mirror_camera: u -> W - u, R -> M R M):
    the view numbers of a camera-aware network then describe the flipped image. box: the crop's box
    (the sample's bbox when None); perspective: the crop is P_b's (geometry.crop), through the camera;
    amodal: keypoints outside the image get their projection as a target where it falls in the crop
    (amodal_keypoints; train.amodal_keypoints)."""
    box = np.asarray(sample.bbox if box is None else box, np.float64).copy()
    kp = np.asarray(sample.keypoints, np.float64).copy()  # (11, 3)
    K, C, R = (np.asarray(a, np.float64) for a in (sample.K, sample.C, sample.R))
    filled = np.zeros(NUM_KEYPOINTS, bool)
    if amodal:
        kp_in = kp
        kp = amodal_keypoints(kp, getattr(sample, "keypoints_3d", None), K, C, R)
        filled = (kp[:, 2] > 0) & (kp_in[:, 2] <= 0)
    if flip:
        K, C, R = mirror_camera(K, C, R, W)
        box = mirror_box(box, W)
        seen = kp[:, 2] > 0
        kp[seen, 0] = W - kp[seen, 0]
        kp = kp[list(FLIP_PERMUTATION)]
        filled = filled[list(FLIP_PERMUTATION)]
    kp2d = normalise_crop(crop_points(kp[:, :2], box, crop_size, K if perspective else None), crop_size)
    kp[filled & (np.abs(kp2d) > 1).any(1), 2] = 0.0  # a cut-off keypoint beyond the crop: no target
    kp2d[kp[:, 2] <= 0] = 0.0
    zeros3 = np.zeros((NUM_KEYPOINTS, 3), np.float32)
    item = {
        "box_info": torch.from_numpy(box_info(box, float(W), float(H)).astype(np.float32)),
        "box": torch.from_numpy(box.astype(np.float32)),
        "kp2d": torch.from_numpy(kp2d.astype(np.float32)),
        "vis": torch.from_numpy(kp[:, 2].astype(np.float32)),
        "K": torch.from_numpy(K.astype(np.float32)),
        "C": torch.from_numpy(C.astype(np.float32)),
        "R": torch.from_numpy(R.astype(np.float32)),
        "size": torch.tensor([float(W), float(H)]),
        "pose": torch.zeros(8),
        "canonical": torch.from_numpy(zeros3),
        "keypoints_3d": torch.from_numpy(zeros3.copy()),
    }
    if getattr(sample, "pose8d", None) is not None and not flip:
        item["pose"] = torch.from_numpy(np.asarray(sample.pose8d, np.float32))
        item["canonical"] = torch.from_numpy(np.asarray(sample.keypoints_3d_canonical, np.float32))
        item["keypoints_3d"] = torch.from_numpy(np.asarray(sample.keypoints_3d, np.float32))
    return item


def _chw(a: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(np.ascontiguousarray(a.transpose(2, 0, 1)))


def make_item(rgb: np.ndarray, sample, crop_size: int, image_size: int, flip: bool = False,
              box=None, perspective: bool = False) -> dict:
    """Crop, resize and pack one (image, annotation); optional horizontal flip (swaps L/R keypoints).
    box: the crop's box on the unflipped image (the sample's bbox when None); perspective: P_b's crop
    through the (flipped) image's camera."""
    H, W = rgb.shape[:2]
    if flip:
        rgb = np.ascontiguousarray(rgb[:, ::-1])
    item = _targets(sample, W, H, crop_size, flip, box, perspective)
    K = item["K"].double().numpy() if perspective else None
    item["crop"] = _chw(warp_crop(rgb, item["box"].double().numpy(), crop_size, K=K))  # (3, S, S)
    item["image"] = _chw(cv2.resize(rgb, (image_size, image_size), interpolation=cv2.INTER_AREA))  # (3, F, F)
    return item


class SyntheticDataset(torch.utils.data.Dataset):
    """Synthetic RGBA renders composited onto backgrounds at load time, UV rotation on the foreground only.

    augment=False (validation): background from the item's seed, no appearance change.
    The render is cropped and resized first and composited in the (small) network input spaces, so the
    cost does not grow with the render size. Speed options (CPU training):
    - background_scale: backgrounds are drawn at this fraction of the image size (the crop samples them
      with the box scaled alike); 0.5 is 4x cheaper for the smooth procedural ones.
    - cache: keep every foreground's crop and resized image in memory (built once, ~S^2 + F^2 x 4 bytes
      a sample; shared with forked DataLoader workers), so no PNG is decoded after the first pass.
    - background_bank: draw this many backgrounds once (seeded) and pick one (randomly mirrored) per
      item, instead of a fresh one each time.
    Boxes (the issue of detector boxes, docs/training.md; validation items too where asked, as `bike8d
    evaluate --box-kind/--box-noise` does): box_kind "cyclist" (bbox), "bicycle" (bbox_bicycle, SPEC §5)
    or "either" (half and half), and box_noise > 0 jitters the box as a detector would (jitter_box);
    then the cache keeps a CONTEXT-times larger crop and each item's crop is cut from it
    (geometry.crop.recrop).
    perspective: every crop is P_b's (geometry.crop: a camera-aware network's model.perspective_crop),
    its keypoints, its re-crops from the cached context crop and its background's alike.
    amodal: the keypoints the image cuts off get 2D targets where they fall in the crop (amodal_keypoints).
    edge_context: boxes touching the image border are grown beyond it (geometry.crop.edge_context_box), the
    crop then cut from the cached context crop.
    clean: the probability an item is drawn as the validation sees it, every sim-to-real lever off: an
    exact box (of kind clean_box: the cyclist box, the validation's, by default; "either" keeps
    box_kind's share of bicycle boxes among the clean items too), no UV rotation, none of `looks`, a
    procedural background. Its draw is a stream of its own, so clean = 0 leaves every other item as it
    was (train.clean, train.clean_box, docs/training.md).
    """

    def __init__(
        self,
        samples,
        root: str,
        crop_size: int,
        image_size: int,
        backgrounds: str | None = None,
        augment: bool = True,
        augment_p: float = 0.25,
        augment_degrees: float = 30.0,
        background_scale: float = 1.0,
        cache: bool = False,
        background_bank: int = 0,
        bank_seed: int = 0,
        box_kind: str = "cyclist",
        box_noise: float = 0.0,
        looks: Looks | None = None,
        background_photos: float = 1.0,
        clean: float = 0.0,
        clean_box: str = "cyclist",
        perspective: bool = False,
        amodal: bool = False,
        edge_context: float = 0.0,
    ):
        check_samples(samples, root, synthetic=True)
        self.perspective, self.amodal, self.edge_context = perspective, amodal, edge_context
        if not 0.0 <= clean <= 1.0:
            raise Bike8dError(f"train.clean: a probability in [0, 1], got {clean}")
        check_box_kind(box_kind)
        check_box_kind(clean_box, "train.clean_box")
        if not 0.0 <= box_noise <= 2.0:
            raise Bike8dError(f"train.box_noise: must be in [0, 2] (1 = detector-like), got {box_noise}")
        self.box_kind, self.box_noise, self.looks = box_kind, box_noise, looks or Looks()
        self.clean, self.clean_box = (clean if augment else 0.0), clean_box
        self._context = (edge_context > 0 or box_noise > 0 or box_kind != "cyclist"
                         or (self.clean > 0 and clean_box != "cyclist"))
        self.samples, self.crop_size, self.image_size = list(samples), crop_size, image_size
        self.backgrounds = composite.Backgrounds(backgrounds, background_photos if augment else 1.0)
        self.augment, self.augment_p, self.augment_degrees = augment, augment_p, augment_degrees
        self.background_scale = background_scale
        self._cache: list | None = [self._foreground(i) for i in range(len(self.samples))] if cache else None
        self._bank: list[np.ndarray] = []
        if background_bank:
            W, H = self.samples[0].width, self.samples[0].height
            bw, bh = self._bg_size(W, H)
            rng = np.random.default_rng([bank_seed, 424242])
            self._bank = [self.backgrounds.sample(rng, bw, bh) for _ in range(background_bank)]

    def __len__(self) -> int:
        return len(self.samples)

    def _bg_size(self, W: int, H: int) -> tuple[int, int]:
        return max(1, round(W * self.background_scale)), max(1, round(H * self.background_scale))

    def _foreground(self, index: int) -> tuple[np.ndarray, np.ndarray, int, int]:
        """-> crop (S, S, 4) (alpha 0 outside the image), resized image (F, F, 4), W, H."""
        s = self.samples[index]
        rgba = _read(s.file_name, "RGBA")  # (H, W, 4)
        H, W = rgba.shape[:2]
        if self._context:  # a larger crop around the box, at the same pixels per box side
            side = round(CONTEXT * self.crop_size)
            fg_crop = warp_crop(rgba, context_box(s.bbox), side)
        else:
            fg_crop = warp_crop(rgba, np.asarray(s.bbox, np.float64), self.crop_size, K=self._K(s))
        fg_full = cv2.resize(rgba, (self.image_size, self.image_size), interpolation=cv2.INTER_AREA)
        return fg_crop, fg_full, W, H

    def _K(self, s, scale: float = 1.0) -> np.ndarray | None:
        """The sample's intrinsics for perspective crops (of an image `scale` times its size), or None."""
        if not self.perspective:
            return None
        return np.diag([scale, scale, 1.0]) @ np.asarray(s.K, np.float64)

    def _background(self, rng: np.random.Generator, W: int, H: int) -> np.ndarray:
        bw, bh = self._bg_size(W, H)
        if self._bank:  # images of another size (random cameras) get the bank's picture resized
            bg = self._bank[int(rng.integers(len(self._bank)))]
            if bg.shape[:2] != (bh, bw):
                bg = cv2.resize(bg, (bw, bh), interpolation=cv2.INTER_LINEAR)
            return bg[:, ::-1] if rng.random() < 0.5 else bg
        return self.backgrounds.sample(rng, bw, bh)

    def _box(self, s, rng: np.random.Generator, W: int, H: int) -> np.ndarray:
        """The item's box: the kind asked for, jittered (draws from rng only when asked to)."""
        box = pick_box(s, self.box_kind, rng)
        return jitter_box(rng, box, W, H, self.box_noise) if self.box_noise > 0 else box

    def __getitem__(self, key) -> dict:
        index, seed = key if isinstance(key, tuple) else (key, key)
        s = self.samples[index]
        rng = np.random.default_rng(seed)
        fg_crop, fg_full, W, H = self._cache[index] if self._cache is not None else self._foreground(index)
        clean = self.clean > 0 and np.random.default_rng([seed, CLEAN_STREAM]).random() < self.clean
        augment = self.augment and not clean
        box, given = None, np.asarray(s.bbox, np.float64)
        if self._context:
            given = pick_box(s, self.clean_box, rng) if clean else self._box(s, rng, W, H)
            box = edge_context_box(given, W, H, self.edge_context)
            fg_crop = recrop(fg_crop, context_box(s.bbox), box, self.crop_size, K=self._K(s))
        item = _targets(s, W, H, self.crop_size, flip=False, box=box, perspective=self.perspective,
                        amodal=self.amodal)
        item["given_box"] = torch.from_numpy(np.asarray(given, np.float64))  # before edge_context
        box = item["box"].double().numpy()
        if augment and self.augment_p > 0:  # the same draw for both views
            aug_seed = int(rng.integers(2**63))
            fg_crop = composite.appearance_augment(
                fg_crop, np.random.default_rng(aug_seed), p=self.augment_p, max_degrees=self.augment_degrees
            )
            fg_full = composite.appearance_augment(
                fg_full, np.random.default_rng(aug_seed), p=self.augment_p, max_degrees=self.augment_degrees
            )
        if clean:
            bg = composite.procedural_background(rng, *self._bg_size(W, H))
        else:
            bg = np.ascontiguousarray(self._background(rng, W, H))  # (bh, bw, 3)
        k = bg.shape[1] / W  # background pixels per image pixel
        bg_crop = warp_crop(bg, box * k, self.crop_size, K=self._K(s, k))  # zeros outside the image
        bg_full = cv2.resize(bg, (self.image_size, self.image_size), interpolation=cv2.INTER_AREA)
        if augment and self.looks.any:
            crop, image = self._looks(np.random.default_rng(int(rng.integers(2**63))), fg_crop, fg_full,
                                      bg_crop, bg_full, box, W)
        else:
            crop, image = composite.alpha_blend(fg_crop, bg_crop), composite.alpha_blend(fg_full, bg_full)
        item["crop"] = _chw(crop)  # (3, S, S)
        item["image"] = _chw(image)  # (3, F, F)
        item["index"] = torch.tensor(index)
        return item

    def _looks(self, rng, fg_crop, fg_full, bg_crop, bg_full, box, W: int) -> tuple[np.ndarray, np.ndarray]:
        """Composite with the sim-to-real levers of data.looks (each drawn from rng at its probability)."""
        L = self.looks
        u = rng.random(4)  # one draw a lever, whatever is on, so switching one leaves the others' draws
        if u[0] < L.colour:
            params = looks.draw_colour(rng)
            fg_crop, fg_full = looks.colour_jitter(fg_crop, params), looks.colour_jitter(fg_full, params)
        if u[1] < L.clutter:
            other = int(rng.integers(len(self.samples)))
            o_crop = self._cache[other][0] if self._cache is not None else self._foreground(other)[0]
            bg_crop = looks.paste(bg_crop, o_crop, rng)
        crop, image = composite.alpha_blend(fg_crop, bg_crop), composite.alpha_blend(fg_full, bg_full)
        if u[1] < L.clutter:
            crop = looks.occlude(crop, rng)
        side = max(float(box[2]), float(box[3]))  # the box side, photo px
        px_crop = self.crop_size / max(side, 1.0)  # crop px per photo px
        px_image = self.image_size / W
        if u[2] < L.mask_grey:
            spoil = looks.MaskSpoil.draw(rng)
            crop = looks.grey_background(crop, spoil.mask(fg_crop[..., 3], side * px_crop))
            image = looks.grey_background(image, spoil.mask(fg_full[..., 3], side * px_image))
        if u[3] < L.photo:
            look = looks.PhotoLook.draw(rng)
            crop, image = look.apply(crop, px_crop), look.apply(image, px_image)
        return crop, image


class RealDataset(torch.utils.data.Dataset):
    """Real images with 2D keypoints and boxes; horizontal flip with probability flip_p (training)."""

    def __init__(self, samples, root: str, crop_size: int, image_size: int, flip_p: float = 0.5,
                 box_kind: str = "cyclist", perspective: bool = False, edge_context: float = 0.0):
        check_samples(samples, root, synthetic=False)
        check_box_kind(box_kind)
        self.perspective, self.edge_context = perspective, edge_context
        self.samples, self.crop_size, self.image_size, self.flip_p = (
            list(samples),
            crop_size,
            image_size,
            flip_p,
        )
        self.box_kind = box_kind

    def __len__(self) -> int:
        return len(self.samples)

    def __getitem__(self, key) -> dict:
        index, seed = key if isinstance(key, tuple) else (key, key)
        s = self.samples[index]
        rng = np.random.default_rng(seed)
        flip = bool(rng.random() < self.flip_p)
        rgb = _read(s.file_name, "RGB")
        given = pick_box(s, self.box_kind, rng)
        box = edge_context_box(given, rgb.shape[1], rgb.shape[0], self.edge_context)
        item = make_item(rgb, s, self.crop_size, self.image_size, flip=flip, box=box,
                         perspective=self.perspective)
        item["given_box"] = torch.from_numpy(mirror_box(given, rgb.shape[1]) if flip else given)
        item["index"] = torch.tensor(index)
        item["heading_deg"], item["has_heading"] = heading_target(s.heading_deg, flip)
        return item


def heading_target(heading_deg: float | None, flip: bool) -> tuple[torch.Tensor, torch.Tensor]:
    """A real label's heading (camera frame, degrees) as a loss target and its mask: a mirrored image
    (u -> W - u) points the other way along x, h -> 180 - h; no label: (0, 0)."""
    if heading_deg is None:
        return torch.tensor(0.0), torch.tensor(0.0)
    h = 180.0 - heading_deg if flip else heading_deg
    return torch.tensor(wrap_deg(h)), torch.tensor(1.0)


def load_split(root: str, split: str | None, *, synthetic: bool):
    """Load a dataset folder's samples of a split (None: all) -> (Dataset, samples)."""
    ds = coco.load_dataset(root, require_3d=synthetic)
    if synthetic and not ds.has_3d:
        raise Bike8dError(
            f"{os.path.join(root, 'annotations.json')}: has no 3D fields (pose8d, keypoints_3d, "
            "...); a synthetic set is needed here (SPEC §5) - pass 2D-only sets as --real"
        )
    samples = ds.samples if split is None else ds.split(split)
    if split is not None and not samples and not synthetic:
        samples = ds.samples  # real sets may have no split field: use everything
    if not samples:
        raise Bike8dError(f"{os.path.join(root, 'annotations.json')}: no samples in split {split!r}")
    return ds, samples
