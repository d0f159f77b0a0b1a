"""An optional salient-object segmenter pretrained on real photos (IS-Net, as ONNX), to grey the
background around a bicycle before the pose network sees it (docs/predict.md, "Segmenter").

No weights ship with bike8d: `scripts/get_segmenter.py` assembles IS-Net from the npm package
`@imgly/background-removal-data` (licence AGPL-3.0) into a cache folder, never into the repository.
The model takes 1 x 3 x S x S (S = 1024 for that export) RGB normalised as (x - 128) / 256 and returns
the foreground probability as its first output (1 x 1 x S x S, in [0, 1]); the photo is stretched to
S x S and the mask stretched back, as its own web runtime does. `bike8d.model.isnet.resize_model`
rewrites the export for a smaller S (`scripts/get_segmenter.py --size 512`: about 4x faster, nearly the
same masks).
"""

from __future__ import annotations

import os

import cv2
import numpy as np

from bike8d.data.looks import grey_background  # the same greying as training's simulated masks
from bike8d.errors import Bike8dError
from bike8d.model.isnet import MEAN, STD


class Segmenter:
    """foreground probability (H, W) of a photo; `suppress` greys what is not foreground."""

    def __init__(self, path: str | os.PathLike, threads: int = 0):
        import onnxruntime as ort

        path = os.fspath(path)
        if not os.path.isfile(path):
            raise Bike8dError(f"--segmenter {path}: no such file (scripts/get_segmenter.py fetches one)")
        opts = ort.SessionOptions()
        if threads:
            opts.intra_op_num_threads = threads
        try:
            self.session = ort.InferenceSession(path, opts, providers=["CPUExecutionProvider"])
        except Exception as e:  # noqa: BLE001 - any loader failure is the same user error
            raise Bike8dError(f"--segmenter {path}: not a loadable ONNX model ({e})") from None
        inp = self.session.get_inputs()[0]
        shape = inp.shape
        if len(shape) != 4 or shape[1] != 3 or not isinstance(shape[2], int) or shape[2] != shape[3]:
            raise Bike8dError(f"--segmenter {path}: expected an input of shape (1, 3, S, S), got {shape}")
        self.path, self.input, self.size = path, inp.name, int(shape[2])

    def mask(self, rgb: np.ndarray) -> np.ndarray:
        """(H, W, 3) uint8 RGB -> (H, W) float32 foreground probability in [0, 1]."""
        H, W = rgb.shape[:2]
        x = cv2.resize(rgb, (self.size, self.size), interpolation=cv2.INTER_LINEAR).astype(np.float32)
        x = ((x - MEAN) / STD).transpose(2, 0, 1)[None]
        out = self.session.run(None, {self.input: np.ascontiguousarray(x)})[0]
        m = np.asarray(out, np.float32).reshape(self.size, self.size)
        return np.clip(cv2.resize(m, (W, H), interpolation=cv2.INTER_LINEAR), 0.0, 1.0)

    def suppress(self, rgb: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
        """The photo blended towards grey where the mask says background: rgb * m + GREY * (1 - m)."""
        return grey_background(rgb, self.mask(rgb) if mask is None else mask)
