"""Tiny SPEC §5 datasets for the network/training tests, made without the renderer.

`make_synthetic_set` draws each bicycle's skeleton with PIL lines on a transparent background (an
RGBA PNG), from random plausible canonical keypoints reposed by a pose sampled in the SPEC domains and
projected with the SPEC camera scaled to the image size. `make_real_set` writes RGB images of other
sizes with 2D keypoints and boxes only (no 3D fields).
"""

from __future__ import annotations

import json
import os

import numpy as np
from PIL import Image, ImageDraw

from bike8d.geometry.camera import Camera, project
from bike8d.kinematics.articulation import repose
from bike8d.kinematics.keypoints import NAMES, NUM_KEYPOINTS, SKELETON, VIS_OUTSIDE, VIS_VISIBLE
from bike8d.kinematics.pose import THETA_Y, pose_to_dict, sample_uniform

# A plain bicycle, body frame (x forward, y down, z left), metres.
BASE_KEYPOINTS = np.array(
    [
        [0.42, -1.00, 0.25],  # left_handle
        [0.42, -1.00, -0.25],  # right_handle
        [0.62, -0.34, 0.0],  # front_wheel_center
        [0.47, -0.95, 0.0],  # steering_axis_1
        [0.54, -0.72, 0.0],  # steering_axis_2
        [0.17, -0.28, -0.10],  # pedal_right
        [-0.17, -0.28, 0.10],  # pedal_left
        [0.0, -0.28, 0.0],  # pedal_axle
        [-0.18, -0.98, 0.0],  # seat
        [0.0, 0.0, 0.0],  # ground
        [-0.42, -0.34, 0.0],  # rear_wheel_center
    ]
)
# Poses are drawn from a narrowed t_z range so the toy bicycles stay large enough to see at 96 px.
TEST_TZ = (-5.0, -2.0)


def random_canonical(rng: np.random.Generator) -> np.ndarray:
    """Plausible canonical keypoints: the base bicycle scaled by 0.9..1.1 with millimetre noise."""
    k = BASE_KEYPOINTS * rng.uniform(0.9, 1.1) + rng.normal(0, 0.01, BASE_KEYPOINTS.shape)
    k[9] = 0.0
    pedal_axle = k[7].copy()
    k[5] = pedal_axle + [0.17, 0, -0.10]
    k[6] = pedal_axle + [-0.17, 0, 0.10]
    return k


def _draw(uv: np.ndarray, size: tuple[int, int], mode: str, bg) -> Image.Image:
    im = Image.new(mode, size, bg)
    d = ImageDraw.Draw(im)
    colours = [(200, 30, 30), (30, 160, 30), (30, 30, 200), (200, 160, 0)]
    for j, (a, b) in enumerate(SKELETON):
        fill = colours[j % len(colours)] + ((255,) if mode == "RGBA" else ())
        d.line([tuple(uv[a]), tuple(uv[b])], fill=fill, width=3)
    for i, (u, v) in enumerate(uv):
        fill = (20 * i, 255 - 20 * i, 128) + ((255,) if mode == "RGBA" else ())
        d.ellipse([u - 2, v - 2, u + 2, v + 2], fill=fill)
    return im


def _annotation(ann_id: int, image_id: int, uv: np.ndarray, size: tuple[int, int], alpha: np.ndarray) -> dict:
    W, H = size
    inside = (uv[:, 0] >= 0) & (uv[:, 0] < W) & (uv[:, 1] >= 0) & (uv[:, 1] < H)
    kp = np.zeros((NUM_KEYPOINTS, 3))
    kp[inside, :2] = uv[inside]
    kp[inside, 2] = VIS_VISIBLE
    kp[~inside, 2] = VIS_OUTSIDE
    ys, xs = np.nonzero(alpha)
    box = [float(xs.min()), float(ys.min()), float(xs.max() + 1 - xs.min()), float(ys.max() + 1 - ys.min())]
    return {
        "id": ann_id,
        "image_id": image_id,
        "category_id": 1,
        "bbox": box,
        "area": box[2] * box[3],
        "iscrowd": 0,
        "num_keypoints": int(inside.sum()),
        "keypoints": kp.reshape(-1).tolist(),
    }


def _category() -> dict:
    return {
        "id": 1,
        "name": "bicycle",
        "keypoints": list(NAMES),
        "skeleton": [[a + 1, b + 1] for a, b in SKELETON],
    }


def make_synthetic_set(
    root, n: int = 24, size: int = 96, seed: int = 0, n_bikes: int = 3, val_fraction: float = 0.25
) -> str:
    """A SPEC §5 synthetic dataset of n RGBA frames in `root`; returns root."""
    rng = np.random.default_rng(seed)
    os.makedirs(root, exist_ok=True)
    cam = Camera.default(size)
    bikes = [random_canonical(rng) for _ in range(n_bikes)]
    images, anns = [], []
    i = 0
    while len(images) < n:
        b = int(rng.integers(n_bikes))
        pose = sample_uniform(rng, 1)[0]
        pose[7] = rng.uniform(*TEST_TZ)
        kc = bikes[b]
        kw = repose(kc, pose)  # (11, 3)
        uv = project(kw, cam.K, cam.C)  # (11, 2)
        if not ((uv > -size) & (uv < 2 * size)).all():
            continue
        im = _draw(uv, (size, size), "RGBA", (0, 0, 0, 0))
        alpha = np.asarray(im)[..., 3] >= 128
        if alpha.sum() < 20:
            continue
        name = f"{i:05d}.png"
        im.save(os.path.join(root, name))
        images.append(
            {"id": i + 1, "file_name": name, "width": size, "height": size, "camera": cam.to_json()}
        )
        a = _annotation(i + 1, i + 1, uv, (size, size), alpha)
        lo, hi = kc.min(0) - [0.35, 0.02, 0.05], kc.max(0) + [0.35, 0.0, 0.05]
        a.update(
            pose8d=pose_to_dict(pose),
            keypoints_3d=kw.tolist(),
            keypoints_3d_canonical=kc.tolist(),
            box3d_canonical={"min": lo.tolist(), "max": hi.tolist()},
            bike_id=f"toy-{b}",
            rider_id=None,
            split="val" if len(images) > n * (1 - val_fraction) else "train",
        )
        anns.append(a)
        i += 1
    with open(os.path.join(root, "annotations.json"), "w") as f:
        json.dump({"images": images, "annotations": anns, "categories": [_category()]}, f)
    return str(root)


def make_real_set(root, n: int = 8, seed: int = 1) -> str:
    """A 2D-only COCO keypoint set: RGB images of varying size on a grey background, no 3D fields."""
    rng = np.random.default_rng(seed)
    os.makedirs(root, exist_ok=True)
    images, anns = [], []
    i = 0
    while len(images) < n:
        W, H = int(rng.integers(80, 140)), int(rng.integers(70, 120))
        cam = Camera.default(W, H)
        pose = sample_uniform(rng, 1)[0]
        pose[7] = rng.uniform(*TEST_TZ)
        uv = project(repose(random_canonical(rng), pose), cam.K, cam.C)
        im = _draw(uv, (W, H), "RGB", (128, 128, 128))
        alpha = np.abs(np.asarray(im).astype(int) - 128).sum(-1) > 0
        if alpha.sum() < 20:
            continue
        name = f"real_{i:04d}.jpg"
        im.save(os.path.join(root, name))
        images.append({"id": i + 1, "file_name": name, "width": W, "height": H})
        a = _annotation(i + 1, i + 1, uv, (W, H), alpha)
        a["split"] = "train" if len(images) <= 0.75 * n else "val"
        a["heading_deg"] = float(pose[THETA_Y])  # the frame's heading, as a labeller reads it (R = I)
        anns.append(a)
        i += 1
    with open(os.path.join(root, "annotations.json"), "w") as f:
        json.dump({"images": images, "annotations": anns, "categories": [_category()]}, f)
    return str(root)


# A network small enough for tests on one shared core.
TINY_MODEL = {
    "crop_size": 32,
    "image_size": 32,
    "conv_widths": [8, 16],
    "conv_blocks": [1, 1],
    "conv_stem": 8,
    "adaptor_channels": 16,
    "latent_dim": 64,
    "adaptor_k_size": 2,
    "adaptor_t_size": 2,
    "mid_hidden": 32,
    "feature_dim": 32,
    "head_hidden": 32,
    "token_dim": 8,
    "attn_heads": 2,
}


def truth_batch(root: str, n: int | None = None) -> dict:
    """Ground-truth tensors of a toy set's annotations (no images): what the loader yields, minus pixels."""
    import torch

    from bike8d.geometry.crop import box_info, crop_points, normalise_crop
    from bike8d.kinematics.pose import pose_from_dict

    with open(os.path.join(root, "annotations.json")) as f:
        d = json.load(f)
    ims = {im["id"]: im for im in d["images"]}
    anns = d["annotations"][:n]
    kp = np.array([np.reshape(a["keypoints"], (NUM_KEYPOINTS, 3)) for a in anns])
    box = np.array([a["bbox"] for a in anns], float)
    size = np.array([[ims[a["image_id"]]["width"], ims[a["image_id"]]["height"]] for a in anns], float)
    kp2d = normalise_crop(crop_points(kp[..., :2], box, 512), 512)
    kp2d[kp[..., 2] <= 0] = 0
    t = lambda a: torch.as_tensor(np.asarray(a), dtype=torch.float32)  # noqa: E731
    return {
        "pose": t([pose_from_dict(a["pose8d"]) for a in anns]),
        "canonical": t([a["keypoints_3d_canonical"] for a in anns]),
        "keypoints_3d": t([a["keypoints_3d"] for a in anns]),
        "K": t([ims[a["image_id"]]["camera"]["K"] for a in anns]),
        "C": t([ims[a["image_id"]]["camera"]["C"] for a in anns]),
        "box": t(box),
        "kp2d": t(kp2d),
        "vis": t(kp[..., 2]),
        "box_info": t(box_info(box, size[:, 0], size[:, 1])),
    }


# A SAM-layout ViT small enough to save and load in tests.
TINY_VIT = {"embed_dim": 32, "depth": 2, "num_heads": 2, "global_attn_indexes": (1,)}
CKPT_SIZE = 64  # the tiny checkpoint's "pretraining" image size (4 x 4 tokens)


def assert_same_function(ref, net, n: int, crop: int = 64, image: int = 32, frozen_maps: bool = False):
    """ref and net (eval mode) give the same pose, 2D and 3D keypoints on n seeded random inputs; with
    frozen_maps also when net is handed its frozen encoder's maps computed beforehand
    (train.frozen_samples)."""
    import torch

    g = torch.Generator().manual_seed(0)
    x = (torch.rand(n, 3, crop, crop, generator=g), torch.rand(n, 3, image, image, generator=g),
         torch.rand(n, 4, generator=g) * 0.2)
    with torch.no_grad():
        outs = [ref(*x), net(*x)]
        if frozen_maps:
            outs.append(net(*x, feats_k=net.encoder_k.frozen_encoder.features(x[0])))
    for k in ("pose", "kp2d", "keypoints_3d"):
        for o in outs[1:]:
            torch.testing.assert_close(o[k], outs[0][k], atol=1e-5, rtol=0)
