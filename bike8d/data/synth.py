"""`bike8d synth`: render a synthetic SPEC §5 dataset, deterministic, sharded, resumable.

Layout of an output folder::

    OUT/synth.json          the settings that determine the content (a resumed run must match them)
    OUT/images/000123.png   frame 123, RGBA (foreground on a transparent background)
    OUT/frames/000123.json  frame 123's image and annotation entries (written after its PNG)
    OUT/annotations.json    the COCO file, assembled atomically once every frame exists

Frame i's bicycle, rider, pose, lighting, camera and split come from an RNG seeded by (seed, i) only, so
the same settings give identical frames whatever --workers and --shard; shards write disjoint frames
(i % N == I) into the same folder and the last one to finish (or `--merge`) writes annotations.json.
A frame counts as done when its JSON exists; both files are written atomically, so an interrupted run
resumes by rendering exactly the missing frames.

Cameras: `--camera spec` (default) renders every frame through the paper's camera at --size;
`--camera random` draws one per frame (data.cameras: size, field of view, height, pitch, roll,
distance, placement), for a fraction `--random-camera-fraction` of the frames (the others keep the
paper's camera). Each image records its `camera {K, C, R}` (SPEC §5).

Appearance: `--appearance random` redraws every material (colour, finish, procedural pattern) and the
lights' exposure and white balance per frame (render.appearance), from a second RNG stream of (seed, i):
poses, cameras, splits and annotations are the same as with the catalogue's look. With
`--random-appearance-fraction F` only that fraction of the frames is redrawn (a draw of a third stream,
so the redrawn frames are those of `--appearance random` itself) and the rest keep the catalogue's look.

Speed: a frame is rendered on the main thread while a writer thread encodes the previous frame's PNG
and writes its files (zlib and the file system release the GIL), and only the pixels around the
bicycle are rasterised (render.renderer); see benchmarks/synth_speed.py.
"""

from __future__ import annotations

import functools
import json
import logging
import math
import os
import shutil
import time
from dataclasses import dataclass, field

import numpy as np

from bike8d.atomic import atomic_path
from bike8d.errors import Bike8dError
from bike8d.kinematics.keypoints import NUM_KEYPOINTS, VIS_OUTSIDE
from bike8d.kinematics.pose import PARAMS, PERIODIC, pose_to_dict, sample_uniform, wrap_deg

log = logging.getLogger(__name__)

GENERATOR_VERSION = 2  # bump when a code change alters the frames a setting produces (2: bbox_bicycle)
SETTINGS = "synth.json"
IMAGES = "images"
FRAMES = "frames"
ANNOTATIONS = "annotations.json"
OWN_ENTRIES = (SETTINGS, IMAGES, FRAMES, ANNOTATIONS)

# The paper's recipe (PAPER_NOTES "Data"): 23 bicycles x 2,500 poses without rider, and
# 14,400 train / 4,500 val cyclist frames with 9 riders.
PAPER_BIKES = 23
PAPER_POSES_PER_BIKE = 2500
PAPER_RIDERS = 9
PAPER_CYCLISTS_TRAIN = 14400
PAPER_CYCLISTS_VAL = 4500
PAPER_TOTAL = PAPER_BIKES * PAPER_POSES_PER_BIKE + PAPER_CYCLISTS_TRAIN + PAPER_CYCLISTS_VAL

POSE_DECIMALS = 6  # poses are rounded before rendering, so the stored pose is exactly the rendered one
MAX_POSE_TRIES = 20  # redraw a pose (same frame RNG) until the bicycle is in view
MIN_KEYPOINTS_INSIDE = 8  # "in view": this many keypoints inside the image and a non-empty foreground
MIN_BOX_PX = 32  # random cameras: the bicycle's box side at least this, pixels (KITTI counts 25 px and up)
GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0  # low-discrepancy split sequence
PNG_COMPRESS_LEVEL = 3
WRITE_QUEUE = 2  # frames rendered but not yet stored, at most
CAMERAS = ("spec", "random")
APPEARANCES = ("catalogue", "random", "random-human")  # render.appearance, from its own RNG stream;
# random-human: skin and hair keep human tones
APPEARANCE_STREAM = 1  # frame_rng(seed, index, stream): the appearance's draws leave the frame's alone
LOOK_CHOICE_STREAM = 2  # with random_appearance_fraction < 1: whether frame i is redrawn
PRESETS = ("paper", "wild")
# --preset wild: cyclists and bare bicycles through random cameras, a fifth through the paper's camera
# (so the fixed-camera benchmarks stay in the training distribution).
WILD = {"camera": "random", "random_camera_fraction": 0.8, "rider_fraction": 0.5}
WILD_NUM = 20000  # frames of --preset wild without --num


@dataclass(frozen=True)
class SynthConfig:
    """Settings of `bike8d synth` (`content()` is what determines the frames)."""

    out: str  # output folder
    num: int | None = None  # frames (with --preset: scales the recipe; None = full preset)
    seed: int = 0
    rider_fraction: float = 0.0  # fraction of frames with a rider (not with --preset)
    bikes: tuple[str, ...] | None = None  # catalogue ids/names; None = all (preset: the first 23)
    random_bikes: int = 0  # extra random bicycles ("random-<seed>")
    size: int = 512  # square image side, pixels; K is the SPEC default scaled to it
    workers: int = 1  # rendering processes
    shard: tuple[int, int] = (0, 1)  # render frames with i % N == I
    split_by: str = "random"  # "random": val_fraction of frames; "bike": hold out whole bicycles
    val_fraction: float = 0.25
    preset: str | None = None  # "paper" or "wild" (PRESETS)
    camera: str = "spec"  # "spec" (the paper's camera) or "random" (data.cameras)
    random_camera_fraction: float = 1.0  # with camera "random": the fraction of frames drawn so
    appearance: str = "catalogue"  # "catalogue" (the assets' own materials), "random", "random-human"
    random_appearance_fraction: float = 1.0  # with a random appearance: the fraction of frames redrawn
    overwrite: bool = False  # replace a foreign/different output folder (bike8d files only)
    merge: bool = False  # only assemble annotations.json from the frames present
    samples: int = 4  # MSAA samples
    progress: bool = True

    @classmethod
    def from_cli(cls, args) -> SynthConfig:
        shard = (0, 1)
        if args.shard:
            try:
                i, n = (int(x) for x in args.shard.split("/"))
            except ValueError:
                raise Bike8dError(f"--shard: expected I/N such as 0/4, got {args.shard!r}") from None
            if not (n >= 1 and 0 <= i < n):
                raise Bike8dError(f"--shard: need 0 <= I < N, got {args.shard!r}")
            shard = (i, n)
        bikes = tuple(s.strip() for s in args.bikes.split(",") if s.strip()) if args.bikes else None
        extra = {}
        if args.preset == "wild":  # the preset's settings, unless given
            extra = {k: v for k, v in WILD.items() if getattr(args, k, None) is None}
        given = {k: getattr(args, k) for k in ("rider_fraction", "camera", "random_camera_fraction")
                 if getattr(args, k, None) is not None}
        cfg = cls(out=args.out, num=args.num, seed=args.seed, bikes=bikes,
                  random_bikes=args.random_bikes, size=args.size, workers=args.workers, shard=shard,
                  split_by=args.split_by, val_fraction=args.val_fraction, preset=args.preset,
                  appearance=args.appearance, overwrite=args.overwrite,
                  random_appearance_fraction=args.random_appearance_fraction,
                  merge=args.merge, **{**extra, **given})
        cfg.validate()
        return cfg

    def validate(self) -> None:
        if self.num is None and self.preset is None and not self.merge:
            raise Bike8dError("--num is required (or --preset paper)")
        if self.num is not None and self.num < 1:
            raise Bike8dError(f"--num: must be at least 1, got {self.num}")
        if not 0.0 <= self.rider_fraction <= 1.0:
            raise Bike8dError(f"--rider-fraction: must be in [0, 1], got {self.rider_fraction}")
        if not 0.0 <= self.val_fraction < 1.0:
            raise Bike8dError(f"--val-fraction: must be in [0, 1), got {self.val_fraction}")
        if self.size < 16:
            raise Bike8dError(f"--size: must be at least 16 pixels, got {self.size}")
        if self.workers < 1:
            raise Bike8dError(f"--workers: must be at least 1, got {self.workers}")
        if self.random_bikes < 0:
            raise Bike8dError(f"--random-bikes: must be >= 0, got {self.random_bikes}")
        if self.split_by not in ("random", "bike"):
            raise Bike8dError(f"--split-by: 'random' or 'bike', got {self.split_by!r}")
        if self.preset not in (None, *PRESETS):
            raise Bike8dError(f"--preset: one of {list(PRESETS)}, got {self.preset!r}")
        if self.camera not in CAMERAS:
            raise Bike8dError(f"--camera: one of {list(CAMERAS)}, got {self.camera!r}")
        if self.appearance not in APPEARANCES:
            raise Bike8dError(f"--appearance: one of {list(APPEARANCES)}, got {self.appearance!r}")
        if not 0.0 <= self.random_camera_fraction <= 1.0:
            raise Bike8dError(
                f"--random-camera-fraction: must be in [0, 1], got {self.random_camera_fraction}")
        if not 0.0 <= self.random_appearance_fraction <= 1.0:
            raise Bike8dError(
                f"--random-appearance-fraction: must be in [0, 1], got {self.random_appearance_fraction}")
        if self.random_appearance_fraction != 1.0 and self.appearance == "catalogue":
            raise Bike8dError("--random-appearance-fraction needs --appearance random or random-human")
        if self.preset == "paper" and self.camera != "spec":
            raise Bike8dError("--preset paper renders through the paper's camera; leave out --camera")

    def content(self) -> dict:
        """The settings that determine every frame (stored in synth.json, compared on resume)."""
        names = resolve_bikes(self.bikes, self.random_bikes, self.seed, paper=self.preset == "paper")
        plan = _preset_groups(self.num) if self.preset == "paper" else None
        num = plan[0] * len(names) + plan[1] + plan[2] if plan else (self.num or WILD_NUM)
        camera = {"camera": self.camera, "random_camera_fraction": float(self.random_camera_fraction)}
        return {
            "generator": GENERATOR_VERSION,
            "code": code_digest(),
            "num": int(num),
            "seed": int(self.seed),
            "size": int(self.size),
            "samples": int(self.samples),
            "bikes": names,
            "rider_fraction": float(self.rider_fraction) if plan is None else None,
            "riders": rider_names(PAPER_RIDERS if plan else None),
            "split_by": self.split_by,
            "val_fraction": float(self.val_fraction),
            "preset": self.preset,
            "preset_groups": list(plan) if plan else None,
            **(camera if self.camera != "spec" else {}),
            **({"appearance": self.appearance} if self.appearance != "catalogue" else {}),
            **({"random_appearance_fraction": float(self.random_appearance_fraction)}
               if self.random_appearance_fraction != 1.0 else {}),
        }


def code_digest() -> str:
    """A short hash of the code that shapes the frames (assets, renderer, this module, the cameras).

    Stored with the settings, so resuming after that code changed is refused instead of mixing frames.
    """
    import hashlib

    import bike8d

    root = os.path.dirname(bike8d.__file__)
    h = hashlib.sha256()
    for sub in ("assets", "render"):
        folder = os.path.join(root, sub)
        for name in sorted(os.listdir(folder)) if os.path.isdir(folder) else []:
            if name.endswith(".py"):
                with open(os.path.join(folder, name), "rb") as f:
                    h.update(name.encode() + f.read())
    for path in (__file__, os.path.join(root, "data", "cameras.py")):
        with open(path, "rb") as f:
            h.update(f.read())
    return h.hexdigest()[:16]


# --- assets (imported lazily: `bike8d synth --help` stays light) -----------------------------------
@functools.cache
def load_bicycle(name: str):
    """A catalogue bicycle by name, or a random one named 'random-<seed>'."""
    from bike8d.assets.catalogue import get_bicycle, random_bicycle

    if name.startswith("random-") and name[7:].isdigit():
        return random_bicycle(int(name[7:]))
    return get_bicycle(name)


@functools.cache
def load_rider(name: str):
    from bike8d.assets.rider import get_rider

    return get_rider(name)


@functools.cache
def _can_ride(rider: str, bike: str) -> bool:
    from bike8d.assets.rider import can_ride

    return bool(can_ride(load_rider(rider), load_bicycle(bike)))


def resolve_bikes(ids, random_bikes: int, seed: int, paper: bool = False) -> list[str]:
    """Catalogue ids/names -> names (all when None; the paper preset takes the first 23), plus random ones."""
    from bike8d.assets.catalogue import CATALOGUE, get_bicycle

    if ids is None:
        names = [p.name for p in CATALOGUE][: PAPER_BIKES if paper else None]
    else:
        names = [get_bicycle(int(b) if b.isdigit() else b).name for b in ids]
    if len(set(names)) != len(names):
        raise Bike8dError(f"--bikes: a bicycle is named twice in {list(ids)}")
    ss = np.random.SeedSequence([seed, 0xB1CE])
    seeds = ss.generate_state(random_bikes, dtype=np.uint32) % 1_000_000 if random_bikes else []
    return names + [f"random-{int(s)}" for s in seeds]


def rider_names(limit: int | None = None) -> list[str]:
    from bike8d.assets.rider import RIDERS

    return [r.name for r in RIDERS][:limit]


def _preset_groups(num: int | None) -> tuple[int, int, int]:
    """(poses per bicycle, cyclist train frames, cyclist val frames), scaled when --num is given."""
    f = 1.0 if num is None else num / PAPER_TOTAL
    return (max(1, round(PAPER_POSES_PER_BIKE * f)), max(1, round(PAPER_CYCLISTS_TRAIN * f)),
            max(1, round(PAPER_CYCLISTS_VAL * f)))


# --- the per-frame plan ----------------------------------------------------------------------------
@dataclass
class FramePlan:
    index: int
    bike: str
    rider: str | None
    split: str
    rng: np.random.Generator = field(repr=False)  # continues to draw poses and lighting


def frame_rng(seed: int, index: int, stream: int = 0) -> np.random.Generator:
    """Frame `index`'s RNG; another `stream` (APPEARANCE_STREAM) draws independently of stream 0."""
    key = [int(seed), int(index)] + ([int(stream)] if stream else [])
    return np.random.default_rng(np.random.SeedSequence(key))


def val_bikes(content: dict) -> frozenset[str]:
    """Bicycles held out for validation with --split-by bike: a seeded choice, at least one."""
    names = content["bikes"]
    if len(names) < 2:
        raise Bike8dError("--split-by bike needs at least 2 bicycles")
    k = min(len(names) - 1, max(1, round(content["val_fraction"] * len(names))))
    order = np.random.default_rng(np.random.SeedSequence([content["seed"], 0x5B17])).permutation(len(names))
    return frozenset(names[j] for j in order[:k])


def _random_split(content: dict, index: int) -> str:
    """val for a val_fraction of frames, spread evenly (golden-ratio sequence with a seeded offset)."""
    offset = np.random.default_rng(np.random.SeedSequence([content["seed"], 0x5B1A])).random()
    return "val" if (offset + index * GOLDEN) % 1.0 < content["val_fraction"] else "train"


def plan_frame(content: dict, index: int) -> FramePlan:
    """Bicycle, rider and split of frame `index`: a pure function of the settings and the index."""
    rng = frame_rng(content["seed"], index)
    bikes = content["bikes"]
    groups = content.get("preset_groups")
    if groups:  # the paper recipe: bicycles in blocks, then cyclists (train block, val block)
        per_bike, n_train, _ = groups
        n_plain = per_bike * len(bikes)
        if index < n_plain:
            bike, rider = bikes[index // per_bike], None
        else:
            bike, rider = _pick_cyclist(content["riders"], bikes, rng)
        if index >= n_plain and content["split_by"] == "random":
            split = "train" if index < n_plain + n_train else "val"
            return FramePlan(index, bike, rider, split, rng)
    else:
        rider = None
        if rng.random() < content["rider_fraction"]:
            bike, rider = _pick_cyclist(content["riders"], bikes, rng)
        else:
            bike = bikes[int(rng.integers(len(bikes)))]
    if content["split_by"] == "bike":
        split = "val" if bike in val_bikes(content) else "train"
    else:
        split = _random_split(content, index)
    return FramePlan(index, bike, rider, split, rng)


def _pick_cyclist(riders: list[str], bikes: list[str], rng: np.random.Generator) -> tuple[str, str]:
    """A bicycle uniform among those someone can ride, then a rider uniform among those who can ride it."""
    ridable = [b for b in bikes if any(_can_ride(r, b) for r in riders)]
    if not ridable:
        raise Bike8dError(f"no rider of {riders} can ride any of the bicycles {bikes}; choose other --bikes "
                          f"or --rider-fraction 0")
    bike = ridable[int(rng.integers(len(ridable)))]
    able = [r for r in riders if _can_ride(r, bike)]
    return bike, able[int(rng.integers(len(able)))]


def sample_pose(rng: np.random.Generator) -> np.ndarray:
    """A pose uniform in the SPEC domains, rounded to POSE_DECIMALS (periodic angles wrapped)."""
    pose = np.round(sample_uniform(rng, 1)[0], POSE_DECIMALS)
    for k, name in enumerate(PARAMS):
        if name in PERIODIC:
            pose[k] = wrap_deg(pose[k])
    return pose


# --- rendering one frame ---------------------------------------------------------------------------
def _r(x, nd: int):
    return np.round(np.asarray(x, float), nd).tolist()


def _random_camera(plan: FramePlan, content: dict) -> bool:
    """Whether frame `plan` gets a random camera (one draw, only when the settings ask for them)."""
    if content.get("camera", "spec") != "random":
        return False
    return bool(plan.rng.random() < content["random_camera_fraction"])


def _random_appearance(content: dict, index: int) -> bool:
    """Whether frame `index` gets a random look (a draw of its own stream, only for a fraction < 1)."""
    if content.get("appearance", "catalogue") == "catalogue":
        return False
    fraction = content.get("random_appearance_fraction", 1.0)
    return fraction >= 1.0 or bool(frame_rng(content["seed"], index, LOOK_CHOICE_STREAM).random() < fraction)


def render_frame(scene, content: dict, index: int) -> tuple[dict, dict, np.ndarray]:
    """Render frame `index`: (COCO image entry, annotation entry, RGBA (H, W, 4) uint8)."""
    from bike8d.render.lighting import sample_lighting

    plan = plan_frame(content, index)
    bicycle = load_bicycle(plan.bike)
    rider = load_rider(plan.rider) if plan.rider else None
    lighting = sample_lighting(plan.rng)
    looks = None
    if _random_appearance(content, index):
        from bike8d.render.appearance import RandomLooks, random_lighting

        arng = frame_rng(content["seed"], index, APPEARANCE_STREAM)
        lighting = random_lighting(lighting, arng)
        looks = RandomLooks(arng, human=content["appearance"] == "random-human")
    random_camera = _random_camera(plan, content)
    cam = scene.camera
    for _ in range(MAX_POSE_TRIES):
        pose = sample_pose(plan.rng)
        if random_camera:
            from bike8d.data.cameras import sample_camera
            from bike8d.kinematics.articulation import body_transform

            box = bicycle.box3d_canonical
            M = body_transform(pose)  # (4, 4) body -> world
            centre = M[:3, :3] @ ((np.asarray(box["min"]) + np.asarray(box["max"])) / 2) + M[:3, 3]
            cam = sample_camera(plan.rng, centre, ground_y=float(pose[PARAMS.index("t_y")]))
        pieces = None
        if rider is not None:
            from bike8d.assets.rider import mount

            pieces = mount(rider, bicycle, pose)
        frame = scene.render(bicycle, pose, pieces, lighting, cam, looks)
        if (frame.area > 0 and int((frame.keypoints[:, 2] > VIS_OUTSIDE).sum()) >= MIN_KEYPOINTS_INSIDE
                and (not random_camera or frame.bbox_bicycle[2:].max() >= MIN_BOX_PX)):
            break
    digits = max(6, len(str(content["num"] - 1)))
    image = {"id": index + 1, "file_name": f"{IMAGES}/{index:0{digits}d}.png", "width": cam.width,
             "height": cam.height, "camera": cam.to_json(9)}
    kp = frame.keypoints.copy()
    kp[:, :2] = np.round(kp[:, :2], 4)
    kp[:, 2] = np.rint(kp[:, 2])
    bx, by, bw, bh = frame.bbox
    ann = {
        "id": index + 1,
        "image_id": index + 1,
        "category_id": 1,
        "bbox": _r(frame.bbox, 2),
        "bbox_bicycle": _r(frame.bbox_bicycle, 2),
        "area": int(frame.area),
        "iscrowd": 0,
        "num_keypoints": int((kp[:, 2] > 0).sum()),
        "keypoints": [float(x) if j % 3 < 2 else int(x) for j, x in enumerate(kp.reshape(-1))],
        "pose8d": pose_to_dict(pose),
        "keypoints_3d": _r(frame.keypoints_3d, 7),
        "keypoints_3d_canonical": _r(bicycle.keypoints, 7),
        "box3d_canonical": {k: _r(v, 7) for k, v in bicycle.box3d_canonical.items()},
        "bike_id": bicycle.name,
        "rider_id": plan.rider,
        "split": plan.split,
        "truncated": bool(bx <= 0 or by <= 0 or bx + bw >= cam.width or by + bh >= cam.height),
    }
    assert len(ann["keypoints"]) == 3 * NUM_KEYPOINTS
    return image, ann, frame.image.rgba


def _frame_paths(out: str, content: dict, index: int) -> tuple[str, str]:
    digits = max(6, len(str(content["num"] - 1)))
    return (os.path.join(out, IMAGES, f"{index:0{digits}d}.png"),
            os.path.join(out, FRAMES, f"{index:0{digits}d}.json"))


def _save_png_atomic(path: str, rgba: np.ndarray) -> None:
    from PIL import Image

    with atomic_path(path, suffix=".png") as tmp:
        Image.fromarray(rgba, "RGBA").save(tmp, format="PNG", compress_level=PNG_COMPRESS_LEVEL)


def _store(out: str, content: dict, index: int, image: dict, ann: dict, rgba: np.ndarray) -> None:
    """Write frame `index`'s PNG, then its JSON (the JSON marks it done)."""
    from bike8d.data.coco import write_json_atomic

    png, js = _frame_paths(out, content, index)
    _save_png_atomic(png, rgba)
    write_json_atomic(js, {"image": image, "annotation": ann})


def write_frame(scene, out: str, content: dict, index: int) -> None:
    """Render and store frame `index`."""
    _store(out, content, index, *render_frame(scene, content, index))


def write_frames(scene, out: str, content: dict, indices, on_done=None) -> None:
    """Render frames on this thread while one writer thread stores the previous ones (at most
    WRITE_QUEUE pending); on_done() after each stored frame. A failed write stops the run with its error."""
    from concurrent.futures import ThreadPoolExecutor

    pending = []
    with ThreadPoolExecutor(1, thread_name_prefix="synth-writer") as writer:
        for i in indices:
            pending.append(writer.submit(_store, out, content, i, *render_frame(scene, content, i)))
            while len(pending) > WRITE_QUEUE or (pending and pending[0].done()):
                pending.pop(0).result()
                if on_done:
                    on_done()
        for f in pending:
            f.result()
            if on_done:
                on_done()


# --- workers ---------------------------------------------------------------------------------------
_WORKER: dict = {}


def _worker_init(out: str, content: dict, pooled: bool = False) -> None:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    if pooled:  # one llvmpipe thread per process: the processes share the cores instead
        os.environ.setdefault("LP_NUM_THREADS", "1")
    import torch

    torch.set_num_threads(1)
    from bike8d.geometry.camera import Camera
    from bike8d.render.scene import SceneRenderer

    _WORKER.update(out=out, content=content,
                   scene=SceneRenderer(Camera.default(content["size"]), samples=content["samples"]))


def _worker_run(indices: list[int]) -> int:
    write_frames(_WORKER["scene"], _WORKER["out"], _WORKER["content"], indices)
    return len(indices)


def _chunks(indices: list[int], workers: int, max_chunk: int = 16) -> list[list[int]]:
    size = max(1, min(max_chunk, math.ceil(len(indices) / (4 * workers))))
    return [indices[k:k + size] for k in range(0, len(indices), size)]


# --- the folder: refuse, resume, overwrite, merge ----------------------------------------------------
def _read_settings(out: str) -> dict | None:
    path = os.path.join(out, SETTINGS)
    if not os.path.isfile(path):
        return None
    try:
        with open(path) as f:
            return json.load(f)
    except (OSError, json.JSONDecodeError):
        return None


def _differences(a: dict, b: dict) -> str:
    keys = sorted(set(a) | set(b))
    diff = [f"{k}: {a.get(k)!r} there vs {b.get(k)!r} now" for k in keys if a.get(k) != b.get(k)]
    return "; ".join(d if len(d) < 120 else d[:117] + "..." for d in diff[:4])


def prepare_folder(out: str, content: dict, overwrite: bool) -> bool:
    """Create or check the output folder; True when it resumes an earlier run of the same settings."""
    if os.path.exists(out) and not os.path.isdir(out):
        raise Bike8dError(f"--out {out}: exists and is not a folder")
    entries = sorted(os.listdir(out)) if os.path.isdir(out) else []
    old = _read_settings(out)
    resume = bool(entries) and old == content
    if entries and not resume:
        if not overwrite:
            why = (f"its settings differ ({_differences(old, content)})" if old is not None
                   else "it is not a bike8d synth output")
            raise Bike8dError(
                f"--out {out}: the folder is not empty and {why}. To resume it, rerun with the settings "
                f"stored in {os.path.join(out, SETTINGS) if old else 'it'}; to replace it, add --overwrite; "
                f"or choose another --out")
        foreign = [e for e in entries if e not in OWN_ENTRIES and not e.startswith(".tmp-")]
        if foreign:
            raise Bike8dError(f"--out {out}: --overwrite removes only bike8d dataset files, but the folder "
                              f"also holds {foreign[:5]}; choose another --out")
        for e in entries:
            p = os.path.join(out, e)
            shutil.rmtree(p) if os.path.isdir(p) else os.unlink(p)
        log.info("--overwrite: removed the previous contents of %s", out)
    for sub in (IMAGES, FRAMES):
        os.makedirs(os.path.join(out, sub), exist_ok=True)
    if not resume:
        from bike8d.data.coco import write_json_atomic

        write_json_atomic(os.path.join(out, SETTINGS), content)
    return resume


def _done(out: str, content: dict) -> set[int]:
    done = set()
    for name in os.listdir(os.path.join(out, FRAMES)):
        stem, ext = os.path.splitext(name)
        if ext == ".json" and stem.isdigit():
            done.add(int(stem))
    return {i for i in done if i < content["num"]}


def assemble(out: str, content: dict | None = None) -> str:
    """Write OUT/annotations.json from the per-frame files; Bike8dError when frames are missing."""
    from bike8d.data.coco import CATEGORY, write_json_atomic

    content = content or _read_settings(out)
    if content is None:
        raise Bike8dError(f"--out {out}: no {SETTINGS}: not a bike8d synth output")
    missing = sorted(set(range(content["num"])) - _done(out, content))
    if missing:
        raise Bike8dError(f"--out {out}: {len(missing)} of {content['num']} frames are not rendered yet "
                          f"(first: {missing[:5]}); finish every shard, then run --merge")
    images, anns = [], []
    for i in range(content["num"]):
        with open(_frame_paths(out, content, i)[1]) as f:
            d = json.load(f)
        images.append(d["image"])
        anns.append(d["annotation"])
    path = os.path.join(out, ANNOTATIONS)
    write_json_atomic(path, {
        "info": {"description": "bike8d synthetic bicycles and cyclists (SPEC §5)", "settings": content},
        "images": images, "annotations": anns, "categories": [CATEGORY]})
    return path


def synthesize(cfg: SynthConfig) -> str:
    """Render (or resume, or merge) the dataset described by cfg; returns the output folder."""
    out = os.path.abspath(cfg.out)
    if cfg.merge:
        path = assemble(out)
        print(f"merged {path}")
        return out
    content = cfg.content()
    resumed = prepare_folder(out, content, cfg.overwrite)
    i_shard, n_shard = cfg.shard
    mine = [i for i in range(content["num"]) if i % n_shard == i_shard]
    done = _done(out, content)
    todo = [i for i in mine if i not in done]
    if resumed:
        log.info("resuming %s: %d of this shard's %d frames already rendered", out, len(mine) - len(todo),
                 len(mine))
    t0 = time.time()
    if todo:
        _render_all(out, content, todo, cfg.workers, cfg.progress)
    dt = time.time() - t0
    if todo:
        log.info("rendered %d frames in %.1f s (%.1f frames/s)", len(todo), dt, len(todo) / max(dt, 1e-9))
    if len(_done(out, content)) == content["num"]:
        print(f"wrote {assemble(out, content)} ({content['num']} frames)")
    else:
        print(f"shard {i_shard}/{n_shard} done in {out}; run `bike8d synth --out {cfg.out} --merge` "
              f"once every shard has finished")
    return out


def _render_all(out: str, content: dict, todo: list[int], workers: int, progress: bool) -> None:
    from tqdm import tqdm

    bar = tqdm(total=len(todo), unit="frame", disable=not progress, desc="synth")
    if workers == 1:
        _worker_init(out, content)
        try:
            write_frames(_WORKER["scene"], out, content, todo, on_done=lambda: bar.update(1))
        finally:
            _WORKER.pop("scene").release()
    else:
        import multiprocessing as mp

        with mp.get_context("spawn").Pool(workers, _worker_init, (out, content, True)) as pool:
            for n in pool.imap_unordered(_worker_run, _chunks(todo, workers)):
                bar.update(n)
    bar.close()
