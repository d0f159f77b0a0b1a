"""The web app: `create_app(predictor, ...)` -> a FastAPI application.

    GET  /                       the Try page (static/index.html)
    GET  /label                  the Label page (static/label.html), with --data
    GET  /docs, /openapi.json    the HTTP API, documented (FastAPI's OpenAPI)
    GET  /api/info               model, keypoint names and skeleton, limits, what is enabled
    POST /api/predict            photo (+ box, camera) -> SPEC §6 predictions (JSON list)
    POST /api/picture            the same inputs -> the picture (overlay + bird's-eye), PNG
    POST /api/detect             photo -> the detector's boxes, with --detector
    GET  /api/examples[/NAME]    the example photos and their boxes
    GET  /api/labels             the --data folder's images and how much of each is labelled
    GET  /api/labels/NAME        one image's labels (+ revision); PUT replaces them (saved at once)
    GET  /api/images/NAME        one image's pixels as stored (the frame its labels are in)
    GET  /api/suggest/NAME?box=  the model's keypoints for that image and box (a labelling start)

The predictor is loaded once, by the caller, and shared by every request (one forward at a time);
labels are written by one `LabelStore` under its lock. Requests run in FastAPI's thread pool.
"""

from __future__ import annotations

import io
import json
import threading
from importlib import resources
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from fastapi import Body, FastAPI, File, Form, Query, Request, UploadFile
from fastapi.responses import FileResponse, JSONResponse, Response
from fastapi.staticfiles import StaticFiles
from PIL import Image

from bike8d.errors import Bike8dError
from bike8d.kinematics.keypoints import NAMES, SKELETON
from bike8d.photos.boxes import Box, check_box, parse_box, read_detections
from bike8d.photos.draw import picture
from bike8d.photos.images import IMAGE_SUFFIXES, camera_for, parse_intrinsics
from bike8d.photos.profiles import AUTO, fit_profile, resolve_profile, with_profile
from bike8d.predictor import Predictor
from bike8d.serve.labels import LabelConflict, LabelStore, UnknownImage
from bike8d.serve.uploads import Limits, UploadError, display_name, read_photo

STATIC = resources.files("bike8d.serve") / "static"
BROWSER_FORMATS = ("JPEG", "PNG", "WEBP", "BMP", "GIF")  # shown by a browser as they are
EXIF_ORIENTATION = 0x0112
EXAMPLE_DETECTIONS = "detections.json"

BoxKind = Literal["cyclist", "bicycle"]
ImageField = Annotated[UploadFile, File(description="the photo: JPEG, PNG, WebP, BMP or TIFF")]
BoxField = Annotated[str | None, Form(description="x,y,w,h in pixels (COCO); absent: the detector's boxes")]
FovField = Annotated[float | None, Form(description="horizontal field of view, degrees")]
IntrinsicsField = Annotated[str | None, Form(description="fx,fy,cx,cy in pixels")]
BoxKindField = Annotated[BoxKind, Form(description="what the box covers: bicycle and rider, or the bicycle")]


def _unprefixed(e: Bike8dError) -> Bike8dError:
    """The photos module's messages name command-line options (`--fov: ...`); here they are form fields."""
    return Bike8dError(str(e).removeprefix("--"))


class _BodyLimit:
    """ASGI middleware: a POST/PUT without Content-Length is refused (411), one above `max_body` (413),
    before its body is read. (The server never reads past a declared Content-Length.)"""

    def __init__(self, app, max_body: int):
        self.app, self.max_body = app, max_body

    async def __call__(self, scope, receive, send):
        if scope["type"] == "http" and scope["method"] in ("POST", "PUT"):
            headers = dict(scope["headers"])
            length = headers.get(b"content-length")
            status, detail = None, None
            if length is None or not length.isdigit():
                status, detail = 411, "a Content-Length header is needed"
            elif int(length) > self.max_body:
                status, detail = 413, f"request of {int(length)} bytes, over the limit of {self.max_body}"
            if status is not None:
                await JSONResponse({"detail": detail}, status_code=status)(scope, receive, send)
                return
        await self.app(scope, receive, send)


def _examples(folder: Path | None) -> dict[str, dict]:
    """{name: {path, boxes}} of a folder's photos and their boxes (its detections.json, cyclist boxes)."""
    if folder is None or not folder.is_dir():
        return {}
    boxes = {}
    if (folder / EXAMPLE_DETECTIONS).is_file():
        boxes = read_detections(folder / EXAMPLE_DETECTIONS, "cyclist").boxes
    return {p.name: {"path": p, "boxes": [list(b.xywh) for b in boxes.get(p.name, [])]}
            for p in sorted(folder.iterdir()) if p.suffix.lower() in IMAGE_SUFFIXES}


def default_examples() -> Path | None:
    """The source checkout's examples/ folder, when bike8d runs from one."""
    folder = Path(__file__).resolve().parents[2] / "examples"
    return folder if folder.is_dir() else None


def create_app(predictor: Predictor, data: str | None = None, detector=None,
               examples: Path | None = None, limits: Limits | None = None,
               profile: str = AUTO, rider=None) -> FastAPI:
    """The app around one loaded `predictor`.

    Args:
        data: the photo folder to label (annotations.json inside), or None (no Label page).
        detector: a `photos.detector.OnnxDetector`, or None (boxes must be given).
        examples: a folder of example photos (with detections.json), or None.
        limits: upload caps (None: Limits()).
        profile: the test-time fit for photos (photos.profiles, `bike8d predict --fit-profile`; AUTO
            resolved for the predictor's model): set on the predictor's model config here, and its field
            of view given to photos with no camera.
        rider: a `photos.rider.RiderPose` (`predict --rider-pose`), or None.
    """
    limits = limits or Limits()
    profile = resolve_profile(profile, predictor.model.cfg)
    chosen = fit_profile(profile)
    predictor.model.cfg = with_profile(predictor.model.cfg, chosen)
    app = FastAPI(title="bike8d", version="0.1.0",
                  description="The 8D pose of bicycles from one photo, and a labelling tool for real photos "
                  "(docs/serve.md). Angles in degrees, lengths in metres, pixels in COCO coordinates.")
    app.add_middleware(_BodyLimit, max_body=limits.max_body)
    store = LabelStore(data) if data is not None else None
    example_files = _examples(examples)
    forward_lock = threading.Lock()

    @app.exception_handler(Bike8dError)
    def _bad_input(request: Request, e: Bike8dError):
        status = (e.status if isinstance(e, UploadError) else 404 if isinstance(e, UnknownImage)
                  else 409 if isinstance(e, LabelConflict) else 422)
        return JSONResponse({"detail": str(e)}, status_code=status)

    def labels() -> LabelStore:
        if store is None:
            raise UnknownImage("no photo folder: start bike8d serve with --data DIR to label photos")
        return store

    def predict_boxes(rgb: np.ndarray, boxes: list[Box], K: np.ndarray) -> list[dict]:
        xywh = [b.xywh for b in boxes]
        towards = None if rider is None else rider.facing(rgb, xywh, [b.kind for b in boxes])
        with forward_lock:
            preds = predictor.predict(rgb, xywh, K, towards=towards, kinds=[b.kind for b in boxes])
        for j, (p, b) in enumerate(zip(preds, boxes)):
            p["box_kind"] = b.kind
            if towards is not None:
                p["rider_facing"] = int(towards[j])
            if b.score is not None:
                p["score"] = b.score
        return preds

    def run(image: UploadFile, box, fov, intrinsics, box_kind) -> tuple:
        name = display_name(image.filename)
        photo = read_photo(image.file.read(limits.max_bytes + 1), name, image.content_type, limits)
        if fov is not None and intrinsics:
            raise Bike8dError("give the camera one way: intrinsics or fov")
        try:
            given = parse_intrinsics(intrinsics) if intrinsics else None
            K, source = camera_for(photo, given, fov, chosen.fov)
            if box:
                boxes = [Box(check_box(parse_box(box), photo.width, photo.height, "box"), kind=box_kind)]
            elif detector is not None:
                boxes = detector.boxes(photo.rgb, box_kind)
                if not boxes:
                    raise Bike8dError("the detector found no bicycle in this photo: give a box (x,y,w,h)")
            else:
                raise Bike8dError("a box is needed: give box=x,y,w,h (pixels), or start bike8d serve with "
                                  "--detector MODEL.onnx to have boxes found")
        except Bike8dError as e:
            raise _unprefixed(e) from None
        preds = predict_boxes(photo.rgb, boxes, K)
        for p in preds:
            p["file_name"] = name
        headers = {"X-Camera-Source": source, "X-Camera-K": json.dumps(np.round(K, 3).tolist()),
                   "X-Image-Size": f"{photo.width}x{photo.height}"}
        return photo, preds, K, headers

    @app.get("/", include_in_schema=False)
    def try_page():
        return FileResponse(STATIC / "index.html")

    @app.get("/favicon.ico", include_in_schema=False)
    def favicon():
        return Response(status_code=204)

    @app.get("/label", include_in_schema=False)
    def label_page():
        return FileResponse(STATIC / "label.html")

    app.mount("/static", StaticFiles(directory=str(STATIC)), name="static")

    @app.get("/api/info", summary="The model, the keypoints and what this server offers")
    def info() -> dict:
        return {"model": predictor.meta.get("path"), "fit_profile": profile,
                "second_look": predictor.second_look, "rider_pose": None if rider is None else rider.path,
                "keypoints": list(NAMES),
                "skeleton": [list(e) for e in SKELETON], "detector": detector is not None,
                "labelling": None if store is None else str(store.root),
                "limits": {"max_bytes": limits.max_bytes, "max_pixels": limits.max_pixels}}

    @app.post("/api/predict", summary="Predict the 8D pose of the bicycles in a photo",
              response_description="SPEC §6 predictions, one a box; headers X-Camera-Source (intrinsics, "
              "fov, exif, profile or default), X-Camera-K and X-Image-Size")
    def predict(image: ImageField, box: BoxField = None, fov: FovField = None,
                intrinsics: IntrinsicsField = None, box_kind: BoxKindField = "cyclist") -> JSONResponse:
        _, preds, _, headers = run(image, box, fov, intrinsics, box_kind)
        return JSONResponse(preds, headers=headers)

    @app.post("/api/picture", summary="The picture of a prediction: overlay and bird's-eye view (PNG)",
              response_class=Response, responses={200: {"content": {"image/png": {}}}})
    def picture_png(image: ImageField, box: BoxField = None, fov: FovField = None,
                    intrinsics: IntrinsicsField = None, box_kind: BoxKindField = "cyclist") -> Response:
        photo, preds, K, headers = run(image, box, fov, intrinsics, box_kind)
        pic = picture(photo.rgb, preds, K, [np.asarray(p["keypoints_3d_canonical"]) for p in preds])
        buf = io.BytesIO()
        pic.save(buf, format="PNG", compress_level=1)
        return Response(buf.getvalue(), media_type="image/png", headers=headers)

    @app.post("/api/detect", summary="The detector's boxes in a photo (with --detector)")
    def detect(image: ImageField, box_kind: BoxKindField = "cyclist") -> list[dict]:
        if detector is None:
            raise UnknownImage("no detector: start bike8d serve with --detector MODEL.onnx")
        photo = read_photo(image.file.read(limits.max_bytes + 1), display_name(image.filename),
                           image.content_type, limits)
        return [{"bbox": list(b.xywh), "score": b.score, "box_kind": b.kind}
                for b in detector.boxes(photo.rgb, box_kind)]

    @app.get("/api/examples", summary="The example photos and their cyclist boxes")
    def examples_list() -> list[dict]:
        return [{"name": n, "url": f"/api/examples/{n}", "boxes": e["boxes"]}
                for n, e in example_files.items()]

    @app.get("/api/examples/{name}", summary="One example photo", response_class=FileResponse)
    def example(name: str):
        if name not in example_files:
            raise UnknownImage(f"{name!r} is not an example photo")
        return FileResponse(example_files[name]["path"])

    @app.get("/api/labels", summary="The photo folder's images and how much of each is labelled")
    def labels_list() -> dict:
        s = labels()
        return {"folder": str(s.root), "annotations": str(s.file), "images": s.listing()}

    @app.get("/api/labels/{name:path}", summary="One image's labels")
    def labels_get(name: str) -> dict:
        return labels().get(name)

    @app.put("/api/labels/{name:path}", summary="Replace one image's labels (written to annotations.json)")
    def labels_put(
        name: str,
        bicycles: Annotated[list[dict], Body(description="[{bbox_bicycle: [x,y,w,h], bbox: [x,y,w,h] (the "
                                              "cyclist box; absent: the bicycle box), keypoints: 11 x "
                                              "[u, v, vis]}] in SPEC order, vis 0/1/2")],
        revision: Annotated[str | None, Body(description="the revision the edit started from (409 when "
                                              "stale); absent: overwrite")] = None,
    ) -> dict:
        return labels().save(name, bicycles, revision)

    @app.get("/api/images/{name:path}", summary="One image of the photo folder, as stored (no EXIF rotation)",
             response_class=Response, responses={200: {"content": {"image/*": {}}}})
    def image_file(name: str):
        path = labels().path(name)
        with Image.open(path) as im:
            if im.format in BROWSER_FORMATS and im.getexif().get(EXIF_ORIENTATION, 1) == 1:
                return FileResponse(path)
            buf = io.BytesIO()
            im.convert("RGB").save(buf, format="PNG", compress_level=1)  # a browser would rotate it
        return Response(buf.getvalue(), media_type="image/png")

    @app.get("/api/suggest/{name:path}", summary="The model's keypoints for an image of the folder and a box")
    def suggest(name: str, box: Annotated[str, Query(description="x,y,w,h pixels (the cyclist box, else "
                                                      "the bicycle box)")]) -> dict:
        path = labels().path(name)
        with Image.open(path) as im:  # as the training loader reads it: no EXIF rotation
            rgb = np.asarray(im.convert("RGB"))
        try:
            xywh = check_box(parse_box(box), rgb.shape[1], rgb.shape[0], "box")
        except Bike8dError as e:
            raise _unprefixed(e) from None
        return predict_boxes(rgb, [Box(xywh)], None)[0]

    return app
