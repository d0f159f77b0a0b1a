"""Predictor: numpy image + boxes in, SPEC §6 prediction dicts out (nn.Module stays tensor-in/out).

The network regresses T for the camera it was trained with (the SPEC camera P, scaled to the image
size). For another intrinsics K the regressed camera-frame position is re-read along the same pixel
ray with depth scaled by the focal-length ratio (an object of the same apparent size is farther for a
longer focal length): `retarget_translation`.
"""

from __future__ import annotations

import logging

import cv2
import numpy as np
import torch

from bike8d.errors import Bike8dError
from bike8d.geometry.camera import DEFAULT_C, Camera
from bike8d.geometry.crop import box_info, denormalise_crop, uncrop_points, warp_crop
from bike8d.kinematics.articulation import heading, repose
from bike8d.kinematics.pose import TRANSLATION, pose_to_dict
from bike8d.model.checkpoint import load_model

log = logging.getLogger(__name__)
cv2.setNumThreads(1)  # OpenCV's spinning thread pool slows torch down badly on few cores (see data/loader.py)


def prepare_inputs(rgb: np.ndarray, boxes: np.ndarray, crop_size: int, image_size: int) -> dict:
    """Image (H, W, 3) uint8 + boxes (N, 4) -> inputs crop (N, 3, S, S), image (N, 3, F, F), box_info."""
    H, W = rgb.shape[:2]
    full = cv2.resize(rgb, (image_size, image_size), interpolation=cv2.INTER_AREA).transpose(2, 0, 1)
    crops = np.stack([warp_crop(rgb, b, crop_size).transpose(2, 0, 1) for b in boxes])
    return {
        "crop": torch.from_numpy(np.ascontiguousarray(crops)),
        "image": torch.from_numpy(np.ascontiguousarray(np.repeat(full[None], len(boxes), 0))),
        "box_info": torch.from_numpy(
            box_info(np.asarray(boxes, float), float(W), float(H)).astype(np.float32)
        ),
    }


def retarget_translation(
    T: np.ndarray, K_train: np.ndarray, K: np.ndarray, C: np.ndarray = DEFAULT_C
) -> np.ndarray:
    """Re-read translations (N, 3) regressed for K_train as if seen through K (same C and pixels)."""
    Xc = np.asarray(T, float) - C  # (N, 3) camera frame
    uv1 = Xc @ K_train.T
    uv = uv1[:, :2] / uv1[:, 2:3]  # (N, 2) pixel of the ground keypoint
    z = Xc[:, 2] * (K[0, 0] + K[1, 1]) / (K_train[0, 0] + K_train[1, 1])
    x = (uv[:, 0] - K[0, 2]) * z / K[0, 0]
    y = (uv[:, 1] - K[1, 2]) * z / K[1, 1]
    return np.stack([x, y, z], 1) + C


def to_predictions(out: dict, boxes: np.ndarray, image_ids, crop_size: int) -> list[dict]:
    """Network outputs (batch) -> SPEC §6 dicts; keypoints_2d: Dec_2DK's, mapped back to the image."""
    pose = out["pose"].detach().double().cpu().numpy()
    kp3d = out["keypoints_3d"].detach().double().cpu().numpy()
    head = out["heading"].detach().double().cpu().numpy()
    kp2d = uncrop_points(
        denormalise_crop(out["kp2d"].detach().double().cpu().numpy(), crop_size),
        np.asarray(boxes, float),
        crop_size,
    )
    return [
        {
            "image_id": int(i),
            "bbox": [float(v) for v in b],
            "pose8d": pose_to_dict(p),
            "keypoints_3d": k.tolist(),
            "keypoints_2d": k2.tolist(),
            "heading": h.tolist(),
        }
        for i, b, p, k, k2, h in zip(image_ids, boxes, pose, kp3d, kp2d, head)
    ]


class Predictor:
    """A trained network on the CPU (or `device`) for images and boxes from any 2D detector."""

    def __init__(self, model, meta: dict | None = None, device: str | torch.device = "cpu"):
        self.model = model.to(device).eval()
        self.meta = meta or {}
        self.device = torch.device(device)

    @classmethod
    def from_checkpoint(cls, path, device: str | torch.device = "cpu") -> Predictor:
        model, meta = load_model(path, device)
        return cls(model, meta, device)

    @torch.inference_mode()
    def predict(self, image: np.ndarray, boxes, K=None, image_id: int = 0) -> list[dict]:
        """Args:
            image: (H, W, 3) uint8 RGB.
            boxes: (N, 4) COCO [x, y, w, h] pixels.
            K: (3, 3) intrinsics of the image; None: the SPEC default camera scaled to the image size.
        Returns N SPEC §6 dicts (pose8d degrees/metres, keypoints_3d world, keypoints_2d image px, heading).
        """
        image = np.asarray(image)
        if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
            raise Bike8dError(f"image: expected (H, W, 3) uint8 RGB, got {image.shape} {image.dtype}")
        boxes = np.asarray(boxes, float).reshape(-1, 4)
        if (boxes[:, 2:] <= 0).any():
            raise Bike8dError(f"boxes: every box needs w, h > 0, got {boxes.tolist()}")
        if not len(boxes):
            return []
        H, W = image.shape[:2]
        K_train = Camera.default(W, H).K
        if K is None:
            log.info("no intrinsics K given: using the SPEC default camera scaled to %dx%d", W, H)
            K = K_train
        K = np.asarray(K, float)
        if K.shape != (3, 3):
            raise Bike8dError(f"K: expected shape (3, 3), got {K.shape}")
        cfg = self.model.cfg
        x = {
            k: v.to(self.device)
            for k, v in prepare_inputs(image, boxes, cfg.crop_size, cfg.image_size).items()
        }
        out = self.model(x["crop"], x["image"], x["box_info"])
        n = len(boxes)
        out = self.model.fit(
            out,
            torch.as_tensor(K_train, dtype=torch.float32).expand(n, 3, 3),
            torch.as_tensor(DEFAULT_C, dtype=torch.float32).expand(n, 3),
            torch.as_tensor(boxes, dtype=torch.float32),
        )
        preds = to_predictions(out, boxes, [image_id] * len(boxes), cfg.crop_size)
        if not np.allclose(K, K_train):
            kc = out["canonical"].double().cpu().numpy()
            for p, k in zip(preds, kc):
                pose = np.array(list(p["pose8d"].values()))
                pose[list(TRANSLATION)] = retarget_translation(pose[None, list(TRANSLATION)], K_train, K)[0]
                p["pose8d"] = pose_to_dict(pose)
                p["keypoints_3d"] = np.asarray(repose(k, pose)).tolist()
                p["heading"] = np.asarray(heading(k, pose)).tolist()
        return preds
