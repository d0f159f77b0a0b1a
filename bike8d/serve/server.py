"""Running the app: `serve` for `bike8d serve` (uvicorn in the foreground) and `background` for tests
and scripts (uvicorn in a thread on a free loopback port, stopped on exit)."""

from __future__ import annotations

import contextlib
import ipaddress
import logging
import socket
import sys
import threading
import time
from collections.abc import Iterator

import numpy as np

from bike8d.errors import Bike8dError
from bike8d.photos.profiles import AUTO

log = logging.getLogger(__name__)
LOOPBACK_NAMES = ("localhost",)
WARM_UP = 64  # px: one prediction on a blank image at start-up, so that the first user waits no longer


def is_loopback(host: str) -> bool:
    if host in LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _import_uvicorn():
    try:
        import fastapi  # noqa: F401
        import python_multipart  # noqa: F401
        import uvicorn
    except ImportError as e:
        raise Bike8dError(f"bike8d serve needs the 'serve' extra ({e.name} is missing): "
                          "pip install 'bike8d[serve]' (scripts/setup.sh installs it)") from None
    return uvicorn


def build(model: str | None = None, data: str | None = None, detector: str | None = None,
          detector_layout: str = "auto", min_score: float = 0.3, fit_profile: str = AUTO,
          detector_tiles: bool = False, keypoint_model: str | None = None, rider_pose: str | None = "built",
          second_look: bool = False):
    """The app with the model loaded (once): a checkpoint or run folder, else the shipped model; the
    detector given, else the one scripts/get_detector.py built (photos.detector.default_detector)."""
    _import_uvicorn()
    from bike8d.photos.detector import OnnxDetector, default_detector
    from bike8d.serve.app import create_app, default_examples

    det = None
    if detector is None and (detector := default_detector()) is not None:
        log.info("boxes from the detector %s where none is given", detector)
    if detector is not None:
        det = OnnxDetector(detector, detector_layout, score_threshold=min_score, tiles=detector_tiles)
    from bike8d.photos.rider import load_rider_pose

    rider = load_rider_pose(rider_pose)
    return create_app(load_predictor(model, keypoint_model, second_look), data=data, detector=det,
                      examples=default_examples(), profile=fit_profile, rider=rider)


def load_predictor(model: str | None = None, keypoint_model: str | None = None, second_look: bool = False):
    """A checkpoint or run folder, else the shipped model (with `keypoint_model`'s 2D keypoints where
    given, and the second look at cyclist boxes with `second_look`: Predictor); one prediction on a blank
    image pays the first call's costs (allocations, lazy initialisation) before any user waits for it."""
    from bike8d.predictor import Predictor

    kw = {"keypoint_model": keypoint_model, "second_look": second_look}
    predictor = Predictor.from_checkpoint(model, **kw) if model else Predictor.from_pretrained(**kw)
    predictor.predict(np.zeros((WARM_UP, WARM_UP, 3), np.uint8), [[0, 0, WARM_UP, WARM_UP]])
    return predictor


def serve(host: str = "127.0.0.1", port: int = 8000, **build_kw) -> None:
    """Serve until interrupted. A host other than loopback is said loudly: the app has no login."""
    uvicorn = _import_uvicorn()
    if not is_loopback(host):
        msg = (f"bike8d serve: listening on {host}, NOT only on this machine: anyone who can reach "
               f"{host}:{port} can upload photos and change the labels (there is no login). "
               "Use --host 127.0.0.1 unless that is what you want.")
        log.warning("%s", msg)
        print("\n" + "!" * 100 + f"\n{msg}\n" + "!" * 100 + "\n", file=sys.stderr, flush=True)
    app = build(**build_kw)
    shown = f"[{host}]" if ":" in host else host
    print(f"bike8d serve: http://{shown}:{port}/  (Try),  /label (Label),  /docs (the API)", flush=True)
    uvicorn.run(app, host=host, port=port, log_level="info")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def background(app, timeout: float = 30.0) -> Iterator[str]:
    """Serve `app` on 127.0.0.1 in a thread; yields its base URL, stops the server on exit."""
    uvicorn = _import_uvicorn()
    port = free_port()
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    t0 = time.monotonic()
    while not server.started:
        if not thread.is_alive() or time.monotonic() - t0 > timeout:
            raise RuntimeError(f"the test server did not start on 127.0.0.1:{port}")
        time.sleep(0.05)
    try:
        yield f"http://127.0.0.1:{port}"
    finally:
        server.should_exit = True
        thread.join(timeout)
