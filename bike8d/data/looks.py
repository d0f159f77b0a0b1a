"""Sim-to-real randomisation at load time: what photographs do to a render (docs/training.md, "Photos").

Each lever is a probability in `Looks` (train.colour, train.photo, train.clutter, train.mask_grey) and
draws only from the generator it is given, so an item stays a pure function of its seed. They work on
the small network inputs (the crop I_b and the resized image I), after compositing:
- colour: the foreground's brightness, contrast and saturation (frames, tyres and clothes of other
  finishes; with the paper's UV rotation at a wider angle, other colours).
- photo: a camera's look: exposure and white balance, gamma, defocus or motion blur, downscale-upscale,
  sensor noise, vignetting, JPEG artefacts. Blur sizes are in photo pixels, scaled to each input.
- clutter: a distractor (another sample's bicycle, smaller or larger, shifted) behind the bicycle and
  occluders in front of it (poles, boxes, person-like blobs). Keypoint targets are unchanged: the
  network learns to place hidden parts.
- mask_grey: the background greyed as `photos.segmenter.Segmenter.suppress` does, by the render's alpha
  spoiled the way IS-Net's masks are on photos (wheels filled, soft edges, holes, blobs of other things).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from bike8d.data.composite import alpha_blend

MAX_BLUR_PX = 3.0  # blur sigma cap in an input's own pixels (a small bicycle would be smeared away)
GREY = 128  # a greyed background's value (photos.segmenter.Segmenter.suppress)


@dataclass(frozen=True)
class Looks:
    """Probabilities of the load-time levers (0: off)."""

    colour: float = 0.0
    photo: float = 0.0
    clutter: float = 0.0
    mask_grey: float = 0.0

    def __post_init__(self):
        for name in ("colour", "photo", "clutter", "mask_grey"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"train.{name}: a probability in [0, 1], got {v}")

    @property
    def any(self) -> bool:
        return any((self.colour, self.photo, self.clutter, self.mask_grey))


def colour_jitter(rgba: np.ndarray, params: tuple[float, float, float]) -> np.ndarray:
    """The foreground (alpha > 0) with brightness x b, contrast x c about its mean, saturation x s."""
    b, c, s = params
    out = rgba.copy()
    fg = rgba[..., 3] > 0
    if not fg.any():
        return out
    x = rgba[..., :3][fg].astype(np.float32)  # (N, 3)
    grey = x @ np.array([0.299, 0.587, 0.114], np.float32)  # (N,)
    x = grey[:, None] + s * (x - grey[:, None])
    x = (x - x.mean()) * c + x.mean()
    out[..., :3][fg] = np.clip(x * b + 0.5, 0, 255).astype(np.uint8)
    return out


def draw_colour(rng: np.random.Generator) -> tuple[float, float, float]:
    return float(rng.uniform(0.55, 1.45)), float(rng.uniform(0.6, 1.4)), float(rng.uniform(0.0, 1.6))


@dataclass(frozen=True)
class PhotoLook:
    """One draw of a camera's look; `apply` it to any input with its photo-pixel scale."""

    gain: np.ndarray  # (3,) exposure x white balance
    gamma: float
    blur: float  # defocus sigma, photo px (0: none)
    motion: tuple[float, float]  # motion blur length (photo px, 0: none) and angle (rad)
    down: float  # downscale-upscale factor (1: none)
    noise: float  # sensor noise sigma, 8-bit levels
    vignette: float  # darkening at the corners (0: none)
    jpeg: int  # JPEG quality (0: none)
    seed: int  # for the noise

    @classmethod
    def draw(cls, rng: np.random.Generator) -> PhotoLook:
        def maybe(p, lo, hi):
            return float(rng.uniform(lo, hi)) if rng.random() < p else 0.0

        gain = rng.uniform(0.7, 1.4) * rng.uniform(0.88, 1.12, 3)
        return cls(
            gain=gain,
            gamma=float(rng.uniform(0.85, 1.2)),
            blur=maybe(0.3, 0.3, 1.5),
            motion=(maybe(0.15, 1.5, 5.0), float(rng.uniform(0, np.pi))),
            down=1.0 - maybe(0.3, 0.2, 0.7),
            noise=maybe(0.5, 1.0, 8.0),
            vignette=maybe(0.3, 0.1, 0.5),
            jpeg=int(maybe(0.6, 25, 90)),
            seed=int(rng.integers(2**31)),
        )

    def apply(self, rgb: np.ndarray, px: float) -> np.ndarray:
        """rgb (H, W, 3) uint8 -> same; px: this input's pixels per photo pixel (blur sizes scale)."""
        H, W = rgb.shape[:2]
        x = rgb.astype(np.float32) / 255.0
        x = np.clip(x * self.gain, 0.0, 1.0) ** self.gamma
        if self.blur * px > 0.3:
            x = cv2.GaussianBlur(x, (0, 0), min(self.blur * px, MAX_BLUR_PX))
        n = int(round(min(self.motion[0] * px, 2 * MAX_BLUR_PX)))
        if n >= 2:
            k = np.zeros((2 * n + 1, 2 * n + 1), np.float32)
            dx, dy = np.cos(self.motion[1]) * n, np.sin(self.motion[1]) * n
            p0, p1 = (int(round(n - dx)), int(round(n - dy))), (int(round(n + dx)), int(round(n + dy)))
            cv2.line(k, p0, p1, 1.0)
            x = cv2.filter2D(x, -1, k / k.sum())
        if self.down < 1.0:
            small = (max(2, round(W * self.down)), max(2, round(H * self.down)))
            x = cv2.resize(cv2.resize(x, small, interpolation=cv2.INTER_AREA), (W, H),
                           interpolation=cv2.INTER_LINEAR)
        if self.vignette:
            yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
            r2 = ((xx - W / 2) / (W / 2)) ** 2 + ((yy - H / 2) / (H / 2)) ** 2
            x = x * (1.0 - self.vignette * np.clip(r2 / 2, 0, 1))[..., None]
        x = x * 255.0
        if self.noise:
            x = x + np.random.default_rng(self.seed).normal(0.0, self.noise, x.shape).astype(np.float32)
        out = np.clip(x + 0.5, 0, 255).astype(np.uint8)
        if self.jpeg:
            ok, buf = cv2.imencode(".jpg", out[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, self.jpeg])
            out = np.ascontiguousarray(cv2.imdecode(buf, cv2.IMREAD_COLOR)[..., ::-1])
        return out


def paste(under: np.ndarray, rgba: np.ndarray, rng: np.random.Generator, scale=(0.5, 1.3),
          shift: float = 0.6) -> np.ndarray:
    """A distractor: `rgba` (h, w, 4) scaled to `scale` x the width of `under` (H, W, 3) uint8, mirrored
    at random, shifted by up to `shift` of the side and composited over it."""
    H, W = under.shape[:2]
    s = rng.uniform(*scale) * W / rgba.shape[1]
    M = np.array([[s, 0, 0], [0, s, 0]], np.float64)
    if rng.random() < 0.5:
        M[0, 0], M[0, 2] = -s, s * rgba.shape[1]
    M[:, 2] += [(W - s * rgba.shape[1]) / 2 + rng.uniform(-shift, shift) * W,
                (H - s * rgba.shape[0]) / 2 + rng.uniform(-shift / 3, shift / 3) * H]
    warped = cv2.warpAffine(rgba, M, (W, H), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
    return alpha_blend(warped, under)


def occlude(rgb: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One or two occluders in front: a pole, a box (a car's or bin's edge) or a person-like blob."""
    out = rgb.copy()
    H, W = rgb.shape[:2]
    for _ in range(int(rng.integers(1, 3))):
        colour = rng.uniform(20, 235, 3)
        mask = np.zeros((H, W), np.uint8)
        kind = int(rng.integers(3))
        if kind == 0:  # pole, full height
            w = max(2, int(W * rng.uniform(0.03, 0.1)))
            x0 = int(rng.integers(0, W - w))
            mask[:, x0:x0 + w] = 1
        elif kind == 1:  # box entering from an edge
            w, h = int(W * rng.uniform(0.15, 0.35)), int(H * rng.uniform(0.15, 0.4))
            x0 = 0 if rng.random() < 0.5 else W - w
            y0 = int(rng.integers(0, H - h))
            mask[y0:y0 + h, x0:x0 + w] = 1
        else:  # person-like: head and body ellipses at a side
            cx = int(W * (rng.uniform(0.0, 0.2) if rng.random() < 0.5 else rng.uniform(0.8, 1.0)))
            cv2.ellipse(mask, (cx, int(H * 0.65)), (int(W * 0.1), int(H * 0.3)), 0, 0, 360, 1, -1)
            cv2.circle(mask, (cx, int(H * 0.28)), int(W * 0.06), 1, -1)
        shade = np.linspace(0.7, 1.2, W, dtype=np.float32)[None, :, None] if rng.random() < 0.5 else 1.0
        fill = np.clip(colour * shade * np.ones((H, W, 3), np.float32), 0, 255)
        m = mask.astype(bool)
        out[m] = fill[m].astype(np.uint8)
    return out


@dataclass(frozen=True)
class MaskSpoil:
    """One draw of how a salient-object segmenter gets a bicycle's mask wrong on a photo."""

    fill: float  # widest hole filled, in box sides (spoked wheels come out filled); 0: none
    soft: float  # edge softness, in box sides
    holes: int  # ellipses cut out of the mask
    blobs: int  # ellipses of background kept as foreground
    floor: float  # the mask's lowest value (partly kept background)
    seed: int

    @classmethod
    def draw(cls, rng: np.random.Generator) -> MaskSpoil:
        return cls(
            fill=float(rng.uniform(0.2, 0.6)) if rng.random() < 0.7 else 0.0,
            soft=float(rng.uniform(0.002, 0.02)),
            holes=int(rng.integers(0, 3)) if rng.random() < 0.3 else 0,
            blobs=int(rng.integers(1, 3)) if rng.random() < 0.3 else 0,
            floor=float(rng.uniform(0.0, 0.25)) if rng.random() < 0.3 else 0.0,
            seed=int(rng.integers(2**31)),
        )

    def mask(self, alpha: np.ndarray, side_px: float) -> np.ndarray:
        """alpha (H, W) uint8 -> the spoiled mask (H, W) float32 in [0, 1]; side_px: the box side here."""
        m = (alpha > 127).astype(np.uint8)
        H, W = m.shape
        d = self.fill * side_px
        if d >= 1:  # holes (background not reaching the border) up to this wide are filled
            _, labels, stats, _ = cv2.connectedComponentsWithStats(1 - m, connectivity=4)
            x, y, w, h = stats[:, 0], stats[:, 1], stats[:, 2], stats[:, 3]
            fill = (x > 0) & (y > 0) & (x + w < W) & (y + h < H) & (np.maximum(w, h) <= d)
            fill[0] = False  # label 0: the foreground itself
            m[fill[labels]] = 1
        rng = np.random.default_rng(self.seed)
        ys, xs = np.nonzero(m)
        for value, n in ((0, self.holes), (1, self.blobs)):
            for _ in range(n):
                if value == 0 and len(xs):
                    k = int(rng.integers(len(xs)))
                    c = (int(xs[k]), int(ys[k]))
                else:
                    c = (int(rng.integers(W)), int(rng.integers(H)))
                ax = tuple(max(1, int(side_px * rng.uniform(0.03, 0.15))) for _ in range(2))
                cv2.ellipse(m, c, ax, float(rng.uniform(0, 180)), 0, 360, value, -1)
        m = m.astype(np.float32)
        if self.soft * side_px > 0.3:
            m = cv2.GaussianBlur(m, (0, 0), self.soft * side_px)
        return self.floor + (1.0 - self.floor) * np.clip(m, 0.0, 1.0)


def grey_background(rgb: np.ndarray, m: np.ndarray) -> np.ndarray:
    """rgb * m + GREY * (1 - m), as the segmenter's suppress."""
    m = m[..., None]
    return np.clip(rgb.astype(np.float32) * m + GREY * (1.0 - m) + 0.5, 0, 255).astype(np.uint8)
