"""`bike8d predict PATH... --out OUT`: photos in, SPEC §6 predictions and pictures out.

Boxes come from exactly one source: `--box` (one photo), `--detections FILE` or `--detector MODEL.onnx`;
with none of them, a single folder's own `detections.json` (how `examples/` ships its boxes), else the
detector scripts/get_detector.py built, where it is (photos.detector.default_detector).
Photos are read one at a time and only their crops are kept until a batch of boxes is full, so a folder
of large photos needs the memory of one photo plus a batch. A photo that cannot be read, or a box that
is not usable, is reported on one line and skipped; the others are still predicted, and the run ends
with a summary and a non-zero exit. Outputs are written atomically:

    OUT/predictions.json   SPEC §6 list (+ file_name, score, box_kind, heading_deg, pose_camera; with a
                           rider model rider_facing, and turned where it turned a reading round)
    OUT/run.json           the model, each photo's size and camera {K, C, R} with where K came from, errors
    OUT/<photo>.png        the picture (photos.draw), unless vis=False

Camera: K from --intrinsics, --fov, the photo's EXIF, the --fit-profile's field of view (photos.profiles)
or the SPEC default (camera_for); C and R from
--camera FILE (images.read_camera_file, which may give K too), else from the image's own `camera` when
--detections names a COCO dataset whose images carry one (all of K, C, R), else the SPEC's. The
predictions are in that camera's world frame, with `pose_camera` in its axes.
Rider model: --rider-pose MODEL.onnx, "built" (the default: the one scripts/get_detector.py --rider-pose
built, where it did), "auto" (that one, which must be there) or "none" (photos.rider.rider_pose_path).
It tells which way each rider faces (photos.rider), and readings that disagree are turned round before
the fit.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from bike8d.atomic import atomic_path, write_json_atomic
from bike8d.errors import Bike8dError
from bike8d.geometry.camera import Camera
from bike8d.photos.boxes import BOX_KINDS, Box, Detections, check_box, read_detections
from bike8d.photos.detector import default_detector
from bike8d.photos.draw import picture
from bike8d.photos.images import camera_for, list_images, load_image
from bike8d.photos.profiles import AUTO, fit_profile, resolve_profile, with_profile
from bike8d.photos.rider import RiderPose, load_rider_pose
from bike8d.predictor import Predictor

log = logging.getLogger(__name__)
FOLDER_DETECTIONS = "detections.json"  # a photo folder's own boxes, used when no others are given


@dataclass
class PredictOptions:
    boxes: list[tuple[float, float, float, float]] = field(default_factory=list)  # --box
    detections: str | None = None
    detector: str | None = None
    detector_layout: str = "auto"
    detector_tiles: bool = False  # the detector also on square tiles of wide photos (photos.detector.tiles)
    keypoint_model: str | None = None  # a second model's 2D keypoints for the fit (Bike8dNet.keypoints_from)
    second_look: bool = False  # --second-look: cyclist boxes' keypoints read again from the bicycle's box
    min_score: float = 0.3
    model: str | None = None  # checkpoint or run folder; None: the shipped model
    K: np.ndarray | None = None
    fov: float | None = None
    camera: dict | None = None  # --camera FILE: {"K": (3, 3) or None, "C": (3,), "R": (3, 3)}
    segmenter: str | None = None  # --segmenter MODEL.onnx or FOLDER: grey the background first (photos)
    box_kind: str = "cyclist"
    vis: bool = True
    batch_size: int = 16
    flip: bool | None = None  # --flip: the flip test (the network reads the photo mirrored too)
    fit_camera: str | None = None  # --fit-camera: network or photo (model.fit_camera; None: the model's)
    fit_profile: str = AUTO  # --fit-profile: photos.profiles, resolved (--fit-camera / --flip still win)
    rider_pose: str | None = "built"  # --rider-pose: a body-pose ONNX, built, auto or none (photos.rider)


def relative_names(paths: list[str], images: list[str]) -> dict[str, str]:
    """Each image's name relative to the folder it was found in (a file given by name: its own name)."""
    names = {}
    for p in paths:
        p = Path(p)
        for im in images:
            if im in names:
                continue
            if p.is_dir() and Path(im).parent == p:
                names[im] = Path(im).relative_to(p).as_posix()
            elif Path(im) == p:
                names[im] = p.name
    return names


def _picture_name(name: str) -> str:
    return name.replace("/", "__").rsplit(".", 1)[0] + ".png"


class _Run:
    def __init__(self, predictor: Predictor, out: Path, opts: PredictOptions, rider: RiderPose | None = None):
        self.predictor, self.out, self.opts, self.rider = predictor, out, opts, rider
        self.pending: list[tuple] = []  # (image id, name, photo, camera, camera source, boxes, network's rgb)
        self.n_boxes = 0
        self.predictions: list[dict] = []
        self.images: list[dict] = []
        self.errors: list[str] = []
        self.pictures: list[str] = []

    def add(self, image_id: int, name, photo, K, source: str, boxes: list[Box], rgb=None) -> None:
        """rgb: what the network sees, when not the photo itself (the segmenter's greyed photo)."""
        self.pending.append((image_id, name, photo, K, source, boxes, photo.rgb if rgb is None else rgb))
        self.n_boxes += len(boxes)
        if self.n_boxes >= self.opts.batch_size:
            self.flush()

    def flush(self) -> None:
        if not self.pending:
            return
        items = [(rgb, [b.xywh for b in bx], K, iid) for iid, _, _, K, _, bx, rgb in self.pending]
        towards = None
        if self.rider is not None:  # the photo itself, not the segmenter's greyed one
            towards = [self.rider.facing(photo.rgb, [b.xywh for b in bx], [b.kind for b in bx])
                       for _, _, photo, _, _, bx, _ in self.pending]
        kinds = [[b.kind for b in bx] for _, _, _, _, _, bx, _ in self.pending]
        results = self.predictor.predict_many(items, towards, kinds)
        for n, ((iid, name, photo, K, source, boxes, _), preds) in enumerate(zip(self.pending, results)):
            for j, (p, b) in enumerate(zip(preds, boxes)):
                p["file_name"] = name
                p["score"] = b.score
                p["box_kind"] = b.kind
                if towards is not None:
                    p["rider_facing"] = int(towards[n][j])  # +1 towards the camera, -1 away, 0 no cue
            self.predictions += preds
            entry = {"id": iid, "file_name": name, "width": photo.width, "height": photo.height,
                     "camera": {"K": np.asarray(K.K).tolist(), "C": np.asarray(K.C).tolist(),
                                "R": np.asarray(K.R).tolist()}, "camera_source": source,
                     "boxes": len(boxes)}
            if self.opts.vis:
                pic = picture(photo.rgb, preds, K, [np.asarray(p["keypoints_3d_canonical"]) for p in preds])
                path = self.out / _picture_name(name)
                with atomic_path(path, suffix=".png") as tmp:
                    pic.save(tmp, format="PNG")
                entry["picture"] = path.name
                self.pictures.append(str(path))
            self.images.append(entry)
        self.pending, self.n_boxes = [], 0


def _camera(photo, name: str, opts: PredictOptions, detections: Detections | None) -> tuple[Camera, str]:
    """The photo's camera and where its K came from (module docstring)."""
    W, H = photo.width, photo.height
    default_fov = fit_profile(opts.fit_profile).fov
    if opts.camera is not None:
        K, source = ((opts.camera["K"], "camera file") if opts.camera["K"] is not None
                     else camera_for(photo, opts.K, opts.fov, default_fov))
        cam = Camera(K=np.asarray(K, float), C=opts.camera["C"], R=opts.camera["R"], width=W, height=H)
        return cam, source
    if detections is not None and name in detections.cameras and opts.K is None and opts.fov is None:
        c = detections.cameras[name]
        return Camera(K=c.K, C=c.C, R=c.R, width=W, height=H), "dataset"
    K, source = camera_for(photo, opts.K, opts.fov, default_fov)
    return Camera(K=np.asarray(K, float), width=W, height=H), source


def _rider(opts: PredictOptions) -> RiderPose | None:
    """The rider model of --rider-pose (photos.rider.load_rider_pose); opts.rider_pose set to its path."""
    rider = load_rider_pose(opts.rider_pose)
    opts.rider_pose = None if rider is None else rider.path
    if rider is not None:
        log.info("which way each rider faces: %s", rider.path)
    return rider


def predict_photos(paths: list[str], out: str | os.PathLike, opts: PredictOptions) -> dict:
    """Run the predictor over photos; write OUT/predictions.json, run.json and pictures.
    Returns the run summary; raises Bike8dError after writing when any photo or box failed."""
    if opts.box_kind not in BOX_KINDS:
        raise Bike8dError(f"--box-kind: {opts.box_kind!r} is not one of {list(BOX_KINDS)}")
    sources = [bool(opts.boxes), opts.detections is not None, opts.detector is not None]
    folder_file = [Path(p) / FOLDER_DETECTIONS for p in paths if (Path(p) / FOLDER_DETECTIONS).is_file()]
    if sum(sources) == 0 and len(paths) == 1 and folder_file:
        opts.detections, sources[1] = str(folder_file[0]), True
        log.info("boxes from %s (the folder's own detections file)", folder_file[0])
    if sum(sources) == 0 and (found := default_detector()) is not None:
        opts.detector, sources[2] = found, True
        log.info("boxes from the detector %s (no boxes given)", found)
    if sum(sources) == 0:
        raise Bike8dError("no boxes: give --box X,Y,W,H (one photo), --detections FILE (COCO results or "
                          "dataset) or --detector MODEL.onnx (a COCO-class YOLO-style detector; "
                          "`python scripts/get_detector.py` builds one that is then used by default)")
    if sum(sources) > 1:
        raise Bike8dError("give boxes one way only: --box, --detections or --detector")
    if opts.batch_size < 1:
        raise Bike8dError(f"--batch-size must be at least 1, got {opts.batch_size}")
    images = list_images(paths)
    if not images:
        raise Bike8dError(f"no image files in {' '.join(map(str, paths))} "
                          "(looked for JPEG, PNG, WebP, BMP, TIFF)")
    if opts.boxes and len(images) != 1:
        raise Bike8dError(f"--box is for a single photo; {len(images)} were given (use --detections)")
    names = relative_names(paths, images)
    detections: Detections | None = None
    if opts.detections is not None:
        detections = read_detections(opts.detections, opts.box_kind)
    detector = None
    if opts.detector is not None:
        from bike8d.photos.detector import OnnxDetector

        detector = OnnxDetector(opts.detector, opts.detector_layout, score_threshold=opts.min_score,
                                tiles=opts.detector_tiles)
    rider = _rider(opts)  # a missing rider model is refused before the model loads, as the detector is
    if opts.fit_profile != AUTO:
        fit_profile(opts.fit_profile)  # an unknown name is refused before the model loads
    kw = dict(batch_size=opts.batch_size, flip=opts.flip, keypoint_model=opts.keypoint_model,
              second_look=opts.second_look)
    predictor = Predictor.from_checkpoint(opts.model, **kw) if opts.model else Predictor.from_pretrained(**kw)
    opts.fit_profile = resolve_profile(opts.fit_profile, predictor.model.cfg)
    log.info("test-time fit profile %s", opts.fit_profile)
    predictor.model.cfg = with_profile(predictor.model.cfg, fit_profile(opts.fit_profile))
    if opts.fit_camera is not None:
        predictor.model.cfg.fit_camera = opts.fit_camera
    segmenter = None
    if opts.segmenter is not None:
        from bike8d.photos.segmenter import open_segmenter

        segmenter = open_segmenter(opts.segmenter)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    run = _Run(predictor, out, opts, rider)
    if detections is not None:
        missing = sorted(set(n for n, b in detections.boxes.items() if b) - set(names.values()))
        for n in missing:
            run.errors.append(f"--detections {opts.detections}: file_name {n!r} is not among the photos")
    for n, path in enumerate(tqdm(images, desc="predict", unit="photo", disable=len(images) < 2), 1):
        name = names[path]
        image_id = detections.image_ids.get(name, n) if detections is not None else n
        try:
            photo = load_image(path)
            if opts.boxes:
                raw = [Box(tuple(b), kind=opts.box_kind) for b in opts.boxes]
            elif detections is not None:
                raw = detections.boxes.get(name, [])
            else:
                raw = detector.boxes(photo.rgb, opts.box_kind)
            boxes = []
            for k, b in enumerate(raw):
                try:
                    b.xywh = check_box(b.xywh, photo.width, photo.height, f"{path}: box {k}")
                    boxes.append(b)
                except Bike8dError as e:
                    run.errors.append(str(e))
            camera, source = _camera(photo, name, opts, detections)
        except Bike8dError as e:
            run.errors.append(str(e))
            continue
        log.info("%s: %d box(es), camera K from %s (fx %.0f px)", name, len(boxes), source, camera.K[0, 0])
        run.add(image_id, name, photo, camera, source, boxes,
                segmenter.suppress(photo.rgb, boxes=[b.xywh for b in boxes])
                if segmenter is not None and boxes else None)
    run.flush()
    write_json_atomic(out / "predictions.json", run.predictions)
    box_source = ["--box", "--detections", "--detector"][sources.index(True)]
    summary = {"model": predictor.meta.get("path"), "keypoint_model": predictor.meta.get("keypoint_model"),
               "fit_profile": opts.fit_profile, "second_look": opts.second_look,
               "segmenter": opts.segmenter, "rider_pose": opts.rider_pose, "box_source": box_source,
               "box_kind": opts.box_kind, "images": run.images, "errors": run.errors}
    write_json_atomic(out / "run.json", summary, indent=1)
    summary["pictures"] = run.pictures
    if run.errors:
        for e in run.errors:
            log.error("%s", e)
        raise Bike8dError(f"{len(run.errors)} problem(s) (listed above and in {out / 'run.json'}); "
                          f"{len(run.images)} of {len(images)} photo(s) predicted, "
                          f"{len(run.predictions)} bicycle(s), written to {out}")
    return summary
