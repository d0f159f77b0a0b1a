"""Predictor: numpy image + boxes in, SPEC §6 prediction dicts out (nn.Module stays tensor-in/out).

Each image comes with a camera {K, C, R} (geometry.camera.Camera; a bare K, or None for the SPEC
default scaled to the image), and the predictions are in that camera's world frame plus `pose_camera`.
- A camera-aware network (model.camera_aware) takes the camera as it is.
- A fixed-camera network regresses T for the camera it was trained with (the SPEC camera P, scaled to
  the image size). For another intrinsics K the regressed camera-frame position is re-read along the
  same pixel ray with depth scaled by the focal-length ratio (an object of the same apparent size is
  farther for a longer focal length): `retarget_translation`; the pose, which that network sees in
  camera axes, is then carried into the given camera's world (`camera_to_world`).

The second look (`second_look`, for cyclist boxes): a cyclist box shows the rider too, so the bicycle fills
less of its crop and its small parts are read coarser. The box is read once, the bicycle's own box is
taken from that reading (`bicycle_box`: its keypoints' and wheels' extent in the photo), the keypoint
branch reads a crop of that box, and the first reading is fitted again to those keypoints. The rotation,
shape and articulation it starts from stay the first reading's, which the rider helps (docs/predict.md,
"The second look").
"""

from __future__ import annotations

import logging

import cv2
import numpy as np
import torch

from bike8d.errors import Bike8dError
from bike8d.geometry.camera import Camera, project, retarget_translation
from bike8d.geometry.crop import (
    box_info,
    carry_points,
    denormalise_crop,
    edge_context_box,
    uncrop_points,
    warp_crop,
)
from bike8d.geometry.rotation import euler_xyz_from_matrix, euler_xyz_to_matrix
from bike8d.kinematics.articulation import heading, heading_deg, repose, wheel_rims
from bike8d.kinematics.pose import ROTATION, TRANSLATION, pose_from_dict, pose_to_dict
from bike8d.model.checkpoint import load_model, shipped_models, shipped_weights
from bike8d.model.flip import combine, flip_inputs

log = logging.getLogger(__name__)
BOX_KINDS = ("cyclist", "bicycle")  # what a box shows: bicycle and rider (SPEC §5 bbox), or bbox_bicycle
cv2.setNumThreads(1)  # OpenCV's spinning thread pool slows torch down badly on few cores (see data/loader.py)


def prepare_inputs(rgb: np.ndarray, boxes: np.ndarray, crop_size: int, image_size: int, K=None) -> dict:
    """Image (H, W, 3) uint8 + boxes (N, 4) -> inputs crop (N, 3, S, S), image (N, 3, F, F), box_info.
    K (3, 3): perspective crops through this camera (model.perspective_crop); None: the affine H_b."""
    full = cv2.resize(rgb, (image_size, image_size), interpolation=cv2.INTER_AREA).transpose(2, 0, 1)
    return {**crop_inputs(rgb, boxes, crop_size, K),
            "image": torch.from_numpy(np.ascontiguousarray(np.repeat(full[None], len(boxes), 0)))}


def crop_inputs(rgb: np.ndarray, boxes: np.ndarray, crop_size: int, K=None) -> dict:
    """prepare_inputs without the full image: crop (N, 3, S, S) and box_info (what the keypoint branch
    reads)."""
    H, W = rgb.shape[:2]
    crops = np.stack([warp_crop(rgb, b, crop_size, K=K).transpose(2, 0, 1) for b in boxes])
    return {
        "crop": torch.from_numpy(np.ascontiguousarray(crops)),
        "box_info": torch.from_numpy(
            box_info(np.asarray(boxes, float), float(W), float(H)).astype(np.float32)
        ),
    }


def to_predictions(out: dict, boxes: np.ndarray, image_ids, crop_size: int, K=None,
                   crop_boxes: np.ndarray | None = None) -> list[dict]:
    """Network outputs (batch) -> SPEC §6 dicts for the given boxes; keypoints_2d: Dec_2DK's, mapped back
    to the image through the crops' boxes (`crop_boxes`, those of model.edge_context; `boxes` when None),
    by each box's P_b with K (N, 3, 3), the cameras of perspective crops."""
    pose = out["pose"].detach().double().cpu().numpy()
    kp3d = out["keypoints_3d"].detach().double().cpu().numpy()
    head = out["heading"].detach().double().cpu().numpy()
    kp2d = uncrop_points(
        denormalise_crop(out["kp2d"].detach().double().cpu().numpy(), crop_size),
        np.asarray(boxes if crop_boxes is None else crop_boxes, float),
        crop_size,
        None if K is None else np.asarray(K, float),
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


def bicycle_box(pred: dict, cam: Camera) -> np.ndarray | None:
    """The bicycle's own box (COCO x, y, w, h) by a prediction in `cam`'s world: the extent of its 11
    keypoints and of both wheels' rims (kinematics.articulation.wheel_rims) projected into the photo,
    clipped to it. None where any of those points lies at or behind the camera, or where less than a pixel
    of their extent is inside the photo."""
    kc, pose = np.asarray(pred["keypoints_3d_canonical"], float), pose_from_dict(pred["pose8d"])
    X = np.concatenate([np.asarray(pred["keypoints_3d"], float), wheel_rims(kc, pose)])
    R = np.asarray(cam.R, float)
    if ((X - np.asarray(cam.C, float)) @ R[2] <= 1e-6).any():  # a point at or behind the camera
        return None
    uv = project(X, np.asarray(cam.K, float), np.asarray(cam.C, float), R)
    lo = np.clip(uv.min(0), 0, [cam.width, cam.height])
    hi = np.clip(uv.max(0), 0, [cam.width, cam.height])
    if (hi - lo < 1).any():
        return None
    return np.array([lo[0], lo[1], hi[0] - lo[0], hi[1] - lo[1]])


def pose_camera(pose8d: dict, C: np.ndarray, R_c: np.ndarray | None = None) -> dict:
    """SPEC §6 `pose_camera`: the body's rotation and the ground keypoint in camera coordinates,
    `R_c R` and `R_c (T - C)` (R_c: world -> camera, identity for the SPEC camera)."""
    R_c = np.eye(3) if R_c is None else np.asarray(R_c, float)
    pose = pose_from_dict(pose8d)
    R = euler_xyz_to_matrix(pose[list(ROTATION)])
    T = pose[list(TRANSLATION)]
    return {"R": (R_c @ R).tolist(), "t": (R_c @ (T - C)).tolist()}


def camera_to_world(pose8d: dict, camera: Camera) -> dict:
    """A pose in camera coordinates (body rotation R_cam, ground keypoint t_cam, as the pose8d fields
    of a camera at the origin with R = I) -> the pose8d in `camera`'s world: R = R_c^T R_cam,
    T = C + R_c^T t_cam (SPEC §1); the articulation angles are unchanged."""
    pose = pose_from_dict(pose8d)
    R_c = np.asarray(camera.R, float)
    R = R_c.T @ euler_xyz_to_matrix(pose[list(ROTATION)])
    pose[list(ROTATION)] = euler_xyz_from_matrix(R)
    pose[list(TRANSLATION)] = np.asarray(camera.C, float) + R_c.T @ pose[list(TRANSLATION)]
    return pose_to_dict(pose)


def carry_to_camera(pred: dict, canonical: np.ndarray, net: Camera, cam: Camera) -> None:
    """A fixed-camera network's prediction, made as if through `net` (its training camera: the SPEC's,
    R = I, scaled to the image), re-read for the photo's camera `cam`: the translation along the same
    pixel ray for cam's K (`retarget_translation`), then the camera-frame pose carried into cam's world
    (`camera_to_world`). Updates pose8d, keypoints_3d and heading in place; nothing when cam is net."""
    if all(np.allclose(getattr(cam, a), getattr(net, a)) for a in ("K", "C", "R")):
        return
    pose = pose_from_dict(pred["pose8d"])
    T = retarget_translation(pose[None, list(TRANSLATION)], np.asarray(net.K), np.asarray(cam.K), net.C)[0]
    pose[list(TRANSLATION)] = T - net.C  # camera coordinates (the training camera has R = I)
    pred["pose8d"] = camera_to_world(pose_to_dict(pose), cam)
    pose = pose_from_dict(pred["pose8d"])
    pred["keypoints_3d"] = np.asarray(repose(canonical, pose)).tolist()
    pred["heading"] = np.asarray(heading(canonical, pose)).tolist()


def as_camera(camera, width: int, height: int) -> Camera:
    """None (the SPEC default scaled to the image), a (3, 3) K (with the SPEC C and R) or a Camera."""
    if isinstance(camera, Camera):
        cam = camera
    else:
        d = Camera.default(width, height)
        K = d.K if camera is None else np.asarray(camera, float)
        cam = Camera(K=K, C=d.C, width=width, height=height)
    K = np.asarray(cam.K, float)
    if K.shape != (3, 3) or not np.isfinite(K).all():
        raise Bike8dError(f"K: expected a finite (3, 3) matrix, got {K.tolist()}")
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        raise Bike8dError(f"K: focal lengths must be positive, got fx {K[0, 0]}, fy {K[1, 1]}")
    return Camera(K=K, C=np.asarray(cam.C, float), width=width, height=height, R=np.asarray(cam.R, float))


def _check_image(image) -> np.ndarray:
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8 or 0 in image.shape:
        raise Bike8dError(f"image: expected (H, W, 3) uint8 RGB, got {image.shape} {image.dtype}")
    return image


def _check_boxes(boxes) -> np.ndarray:
    boxes = np.asarray(boxes, float).reshape(-1, 4)
    if not np.isfinite(boxes).all() or (boxes[:, 2:] <= 0).any():
        raise Bike8dError(f"boxes: every box needs finite x, y and w, h > 0, got {boxes.tolist()}")
    return boxes


class Predictor:
    """A trained network on the CPU (or `device`) for images and boxes from any 2D detector."""

    def __init__(self, model, meta: dict | None = None, device: str | torch.device = "cpu",
                 batch_size: int = 16, flip: bool | None = None, keypoint_model=None,
                 second_look: bool = False):
        """flip: the flip test (None: the model's model.fit_flip). keypoint_model: a checkpoint, run
        folder or shipped name whose 2D keypoints this model's test-time fit explains in place of its own
        (Bike8dNet.keypoints_from; docs/predict.md, "Keypoints from a second model"). second_look: read the
        keypoints of boxes given as cyclist boxes again from the bicycle's own box (the module's
        docstring); the keypoint model's, where there is one."""
        self.model = model.to(device).eval()
        self.flip = model.cfg.fit_flip if flip is None else bool(flip)
        self.second_look = bool(second_look)
        self.meta = dict(meta or {})
        self.device = torch.device(device)
        if keypoint_model is not None:
            other, other_meta = load_model(keypoint_model, device)
            self.model.keypoints_from(other.to(device))
            self.meta["keypoint_model"] = other_meta.get("path", str(keypoint_model))
        self.batch_size = batch_size

    @classmethod
    def from_checkpoint(cls, path, device: str | torch.device = "cpu", **kw) -> Predictor:
        """A checkpoint file or run folder (`bike8d train --out RUN`)."""
        model, meta = load_model(path, device)
        return cls(model, meta, device, **kw)

    @classmethod
    def from_pretrained(cls, device: str | torch.device = "cpu", *, name: str = "default", **kw) -> Predictor:
        """A model shipped inside the package (bike8d/weights/NAME.safetensors, provenance beside it):
        "default", or "wild", the camera-aware one for calibrated cameras (docs/predict.md)."""
        path = shipped_weights(name)
        if not path.is_file():
            known = ", ".join(shipped_models()) or "none"
            raise Bike8dError(f"the shipped model {path} is missing (shipped: {known}; a broken install?): "
                              "reinstall bike8d or pass a checkpoint (--model / Predictor.from_checkpoint)")
        return cls.from_checkpoint(path, device, **kw)

    def predict(self, image: np.ndarray, boxes, K=None, image_id: int = 0, towards=None,
                kinds=None) -> list[dict]:
        """Args:
            image: (H, W, 3) uint8 RGB.
            boxes: (N, 4) COCO [x, y, w, h] pixels.
            K: the camera: a geometry.camera.Camera {K, C, R}, or a (3, 3) intrinsics matrix (the SPEC
                C and R), or None: the SPEC default camera scaled to the image size.
            towards: (N,) which way each bicycle rides by a cue outside the network, +1 towards the camera,
                -1 away, 0 none (photos.rider.RiderPose.facing); a reading that disagrees is turned round
                before the test-time fit (Bike8dNet.turned; the prediction's `turned` says so). None: no cue.
            kinds: (N,) each box's kind, "cyclist" (bicycle and rider) or "bicycle"; with `second_look`,
                cyclist boxes get the second look (the prediction's `bicycle_box` is the box it read).
                None: none of them.
        Returns N SPEC §6 dicts in that camera's world (pose8d degrees/metres, keypoints_3d world,
        keypoints_2d image px, heading, heading_deg, pose_camera).
        """
        return self.predict_many([(image, boxes, K, image_id)], None if towards is None else [towards],
                                 None if kinds is None else [kinds])[0]

    def predict_many(self, items, towards=None, kinds=None) -> list[list[dict]]:
        """[(image, boxes, camera (as in predict) or None, image_id), ...] -> one list of dicts per item;
        the boxes of all items go through the network `batch_size` at a time (one forward a batch).
        towards, kinds: None, or one (N,) sequence per item, as in predict."""
        if towards is not None and len(towards) != len(items):
            raise Bike8dError(f"towards: {len(towards)} arrays for {len(items)} items")
        if kinds is not None and len(kinds) != len(items):
            raise Bike8dError(f"kinds: {len(kinds)} lists for {len(items)} items")
        cfg = self.model.cfg
        parts, meta = [], []  # per item: inputs; per box: (item, box, camera, image_id, crop box, cue, kind)
        for n, (image, boxes, camera, image_id) in enumerate(items):
            image, boxes = _check_image(image), _check_boxes(boxes)
            if not len(boxes):
                continue
            H, W = image.shape[:2]
            if camera is None:
                log.info("no camera given: using the SPEC default camera scaled to %dx%d", W, H)
            cam = as_camera(camera, W, H)
            seen = edge_context_box(boxes, W, H, cfg.edge_context)  # the crops' boxes
            parts.append(prepare_inputs(image, seen, cfg.crop_size, cfg.image_size,
                                        cam.K if cfg.perspective_crop else None))
            cue = np.zeros(len(boxes)) if towards is None else np.asarray(towards[n], float).reshape(-1)
            if len(cue) != len(boxes):
                raise Bike8dError(f"towards: {len(cue)} values for {len(boxes)} boxes (item {n})")
            kind = [None] * len(boxes) if kinds is None else list(kinds[n])
            if len(kind) != len(boxes) or not set(kind) <= {None, *BOX_KINDS}:
                raise Bike8dError(f"kinds: item {n} has {len(boxes)} boxes and kinds {kind}; expected one of "
                                  f"{list(BOX_KINDS)} a box")
            meta += [(n, b, cam, image_id, c, d, k) for b, c, d, k in zip(boxes, seen, cue, kind)]
        results: list[list[dict]] = [[] for _ in items]
        if not meta:
            return results
        x = {k: torch.cat([p[k] for p in parts]) for k in parts[0]}
        for s in range(0, len(meta), self.batch_size):
            rows = meta[s : s + self.batch_size]
            batch = {k: v[s : s + len(rows)] for k, v in x.items()}
            for row, pred in zip(rows, self._forward(batch, rows, items)):
                results[row[0]].append(pred)
        return results

    def _look_again(self, items, rows, reading: dict, ask: dict, preds: list[dict], nets) -> None:
        """The second look at the cyclist boxes among `rows` (the module's docstring): preds[i], the first
        answer to rows[i], replaced by the same `reading` (Bike8dNet.look's, this batch's) answered again
        with the keypoints of the bicycle's own box. ask: the first answer's other arguments
        (Bike8dNet.answer: camera, box, fit_K, towards)."""
        cfg = self.model.cfg
        again = []  # (index in the batch, the bicycle's box, its crop's box)
        for i, (row, pred) in enumerate(zip(rows, preds)):
            box = bicycle_box(pred, row[2]) if row[6] == "cyclist" else None
            if box is not None:
                seen_box = edge_context_box(box[None], row[2].width, row[2].height, cfg.edge_context)[0]
                again.append((i, box, seen_box))
        if not again:
            return
        idx = [i for i, _, _ in again]
        second = [crop_inputs(items[rows[i][0]][0], crop_box[None], cfg.crop_size,
                              rows[i][2].K if cfg.perspective_crop else None)
                  for i, _, crop_box in again]
        second = {k: torch.cat([p[k] for p in second]) for k in second[0]}
        second["box"] = np.array([crop_box for _, _, crop_box in again])
        sub = _take(ask, idx)
        crop_K = sub["camera"]["K"].double() if cfg.perspective_crop else None
        keypoints = self._second_keypoints(second, sub["camera"], sub["box"], crop_K)
        out = self.model.answer(_take(reading, idx), **sub, keypoints=keypoints)
        for (i, bike, _), pred in zip(again, self._predictions(out, [rows[i] for i in idx],
                                                               [nets[i] for i in idx])):
            pred["bicycle_box"] = [float(v) for v in bike]
            preds[i] = pred

    def _second_keypoints(self, second: dict, camera: dict, first_box: torch.Tensor, crop_K) -> dict:
        """The keypoint branch (the keypoint model's, where there is one) on the second crops, with the flip
        test where it is on, carried into the first crops' normalised coordinates (Bike8dNet.read's
        `keypoints`). crop_K: the cameras of perspective crops, or None."""
        S = self.model.cfg.crop_size
        src = self.model.keypoint_net or self.model
        box = torch.as_tensor(second["box"], dtype=first_box.dtype, device=first_box.device)
        cam = {**camera, "box": box}
        crop, info = second["crop"].to(self.device), second["box_info"].to(self.device)
        kp = src.keypoints(crop, info, cam)
        if self.flip:  # the keypoint branch reads no full image: the crop stands in for it
            fc, _, fb, fcam = flip_inputs(crop, crop, info, cam)
            kp = combine(src, kp, src.keypoints(fc, fb, fcam), cam)
        out = {"kp2d": carry_points(kp["kp2d"].double(), box, first_box, S, crop_K)}
        if "pair_near" in kp:
            out["pair_near"] = kp["pair_near"]
        if "heatmap" in kp:  # the spread in the first crop's units: the ratio of the two crops' sides (exact
            # for affine crops, the crops' centres' for perspective ones)
            spread = src.dec_2dk.spread(kp["heatmap"], src.cfg.keypoint_pairs == "axial")
            out["kp_spread"] = spread * (box[:, 2:].amax(-1) / first_box[:, 2:].amax(-1))[:, None]
        return out

    @torch.inference_mode()
    def _forward(self, x: dict, rows, items) -> list[dict]:
        """rows: meta entries (predict_many) of the batch x; items: predict_many's, whose photos the second
        look crops again."""
        aware = self.model.cfg.camera_aware
        seen = np.array([r[4] for r in rows])  # the crops' boxes
        cams = [r[2] for r in rows]
        # the camera the network works in: the photo's own (camera-aware) or its training camera
        nets = cams if aware else [Camera.spec_scaled(c.width, c.height) for c in cams]
        t = lambda a: torch.as_tensor(np.array(a), dtype=torch.float32).to(self.device)
        camera = {"K": t([c.K for c in nets]), "C": t([c.C for c in nets]), "R": t([c.R for c in nets]),
                  "box": t(seen), "size": t([[c.width, c.height] for c in nets])}
        x = {k: v.to(self.device) for k, v in x.items()}
        fit_K = None
        if self.model.cfg.fit_camera not in ("network", "photo"):
            raise Bike8dError(f"model.fit_camera: {self.model.cfg.fit_camera!r}; expected network or photo")
        if not aware and self.model.cfg.fit_camera == "photo":  # the fit through the photo's intrinsics
            nets = [Camera(K=c.K, C=n.C, R=n.R, width=n.width, height=n.height) for c, n in zip(cams, nets)]
            fit_K = t([n.K for n in nets])
        cue = torch.as_tensor([r[5] for r in rows], dtype=torch.float32)
        ask = {"camera": camera, "box": camera["box"], "fit_K": fit_K, "towards": cue if cue.any() else None}
        _, reading = self.model.look(x["crop"], x["image"], x["box_info"], camera, self.flip)
        preds = self._predictions(self.model.answer(reading, **ask), rows, nets)
        if self.second_look:
            self._look_again(items, rows, reading, ask, preds, nets)
        return preds

    def _predictions(self, out: dict, rows, nets) -> list[dict]:
        """Bike8dNet.answer's `out` for `rows` (meta entries) as SPEC §6 dicts in each photo's camera; nets:
        the cameras the network worked in."""
        aware = self.model.cfg.camera_aware
        boxes, seen = np.array([r[1] for r in rows]), np.array([r[4] for r in rows])  # given, the crops'
        cams = [r[2] for r in rows]
        preds = to_predictions(out, boxes, [r[3] for r in rows], self.model.cfg.crop_size,
                               [c.K for c in nets] if self.model.cfg.perspective_crop else None, seen)
        kc = out["canonical"].double().cpu().numpy()
        turned = out["turned"].tolist() if "turned" in out else [False] * len(preds)
        for p, k, cam, net, turn in zip(preds, kc, cams, nets, turned):
            if not aware:
                carry_to_camera(p, k, net, cam)
            p["keypoints_3d_canonical"] = k.tolist()
            p["heading_deg"] = float(heading_deg(np.asarray(p["heading"])))
            p["pose_camera"] = pose_camera(p["pose8d"], cam.C, cam.R)
            if turn:
                p["turned"] = True  # turned round by the cue of `towards` (Bike8dNet.turned)
        return preds


def _take(d, idx: list[int]):
    """The rows idx of a batch's dict (tensors batch first, nested dicts, None kept)."""
    if isinstance(d, dict):
        return {k: _take(v, idx) for k, v in d.items()}
    return d[idx] if isinstance(d, torch.Tensor) and d.dim() else d
