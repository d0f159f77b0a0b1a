"""`bike8d synth`: SPEC §5 fields, determinism over workers and shards, resume, refusal, merge."""

import json
import os

import numpy as np
import pytest
from PIL import Image

from bike8d.cli import build_parser
from bike8d.data import synth
from bike8d.data.coco import load_dataset
from bike8d.data.synth import SynthConfig, synthesize
from bike8d.errors import Bike8dError
from bike8d.geometry.camera import project
from bike8d.kinematics.articulation import repose
from bike8d.kinematics.keypoints import GROUND

BIKES = ("road-1", "city-1")
NUM = 6


def _cfg(out, **kw):
    args = dict(out=str(out), num=NUM, seed=3, rider_fraction=0.5, bikes=BIKES, size=64, progress=False)
    args.update(kw)
    return SynthConfig(**args)


def _annotations(out):
    with open(os.path.join(out, "annotations.json")) as f:
        return json.load(f)


def _pixels(out):
    folder = os.path.join(out, "images")
    return [np.asarray(Image.open(os.path.join(folder, n))) for n in sorted(os.listdir(folder))]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("ref") / "ds"
    synthesize(_cfg(out))
    return str(out)


def test_dataset_fields_match_spec(reference):
    ann = _annotations(reference)
    cat = ann["categories"][0]
    assert len(cat["keypoints"]) == 11 and min(min(e) for e in cat["skeleton"]) == 1
    ds = load_dataset(reference, require_3d=True)
    assert len(ds.samples) == NUM and ds.has_3d
    for s, a in zip(ds.samples, ann["annotations"]):
        np.testing.assert_allclose(s.keypoints_3d, repose(s.keypoints_3d_canonical, s.pose8d), atol=1e-6)
        vis = s.keypoints[:, 2]
        uv = project(s.keypoints_3d, s.K, s.C)
        np.testing.assert_allclose(s.keypoints[vis > 0, :2], uv[vis > 0], atol=1e-3)
        assert a["num_keypoints"] == int((vis > 0).sum()) and s.bike_id in BIKES
        rgba = np.asarray(Image.open(s.file_name))
        assert rgba.shape == (64, 64, 4)
        ys, xs = np.nonzero(rgba[..., 3] >= 128)
        assert list(s.bbox) == [xs.min(), ys.min(), xs.max() + 1 - xs.min(), ys.max() + 1 - ys.min()]
    assert {a["split"] for a in ann["annotations"]} == {"train", "val"}
    riders = [a["rider_id"] for a in ann["annotations"]]
    assert any(riders) and not all(riders)


def test_same_frames_whatever_shards(reference, tmp_path):
    out = tmp_path / "sharded"
    synthesize(_cfg(out, shard=(1, 2)))
    assert not (out / "annotations.json").exists()  # half the frames: waits for the other shard
    with pytest.raises(Bike8dError, match="not rendered yet"):
        synthesize(_cfg(out, merge=True))
    synthesize(_cfg(out, shard=(0, 2)))  # the last shard assembles the file
    assert _annotations(out)["annotations"] == _annotations(reference)["annotations"]
    assert all(np.array_equal(a, b) for a, b in zip(_pixels(out), _pixels(reference)))


@pytest.mark.slow
def test_same_frames_whatever_workers(reference, tmp_path):
    out = tmp_path / "workers"
    synthesize(_cfg(out, workers=2))
    assert _annotations(out)["annotations"] == _annotations(reference)["annotations"]
    assert all(np.array_equal(a, b) for a, b in zip(_pixels(out), _pixels(reference)))


def test_resume_after_interruption(reference, tmp_path, monkeypatch):
    out = tmp_path / "resumed"
    real, calls = synth.render_frame, []

    def dying(scene, content, i):
        if len(calls) == 3:
            raise KeyboardInterrupt  # killed while rendering the 4th frame
        calls.append(i)
        return real(scene, content, i)

    monkeypatch.setattr(synth, "render_frame", dying)
    with pytest.raises(KeyboardInterrupt):
        synthesize(_cfg(out))
    # the frames rendered before are stored by the writer thread, the 4th is not
    assert not (out / "annotations.json").exists() and len(os.listdir(out / "frames")) == 3
    calls.clear()
    monkeypatch.setattr(synth, "render_frame", lambda *a: (calls.append(a[2]), real(*a))[1])
    synthesize(_cfg(out))
    assert calls == [3, 4, 5]  # only the missing frames
    assert _annotations(out)["annotations"] == _annotations(reference)["annotations"]
    calls.clear()
    synthesize(_cfg(out))  # complete: nothing to do
    assert calls == []


def test_refuses_foreign_or_different_folders(reference, tmp_path):
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    with pytest.raises(Bike8dError, match="not a bike8d synth output.*--overwrite"):
        synthesize(_cfg(foreign))
    with pytest.raises(Bike8dError, match="only bike8d dataset files"):
        synthesize(_cfg(foreign, overwrite=True))
    assert (foreign / "notes.txt").read_text() == "mine"
    with pytest.raises(Bike8dError, match="settings differ.*seed"):
        synthesize(_cfg(reference, seed=4))


def test_overwrite_replaces_a_previous_dataset(tmp_path):
    out = tmp_path / "ds"
    synthesize(_cfg(out, num=2, seed=1, rider_fraction=0.0))
    synthesize(_cfg(out, num=2, seed=2, rider_fraction=0.0, overwrite=True))
    assert _annotations(out)["info"]["settings"]["seed"] == 2 and len(os.listdir(out / "images")) == 2


def test_cli_parsing_and_errors(tmp_path):
    p = build_parser()
    a = p.parse_args(["synth", "--out", str(tmp_path), "--num", "4", "--shard", "1/3",
                      "--bikes", "road-1,city-1"])
    cfg = SynthConfig.from_cli(a)
    assert cfg.shard == (1, 3) and cfg.bikes == BIKES
    for bad, msg in ((["--shard", "3/3"], "--shard"), (["--shard", "x"], "--shard"),
                     (["--rider-fraction", "2"], "--rider-fraction"), (["--num", "0"], "--num")):
        a = p.parse_args(["synth", "--out", str(tmp_path), "--num", "4", *bad])
        with pytest.raises(Bike8dError, match=msg):
            SynthConfig.from_cli(a)


def test_paper_preset_plan():
    content = _cfg("unused", num=None, preset="paper", bikes=None).content()
    assert content["num"] == 23 * 2500 + 14400 + 4500 and len(content["bikes"]) == 23
    assert len(content["riders"]) == 9 and content["preset_groups"] == [2500, 14400, 4500]
    p0, p_last_plain = synth.plan_frame(content, 0), synth.plan_frame(content, 23 * 2500 - 1)
    assert p0.rider is None and p0.bike == content["bikes"][0] and p_last_plain.bike == content["bikes"][-1]
    assert synth.plan_frame(content, 23 * 2500).split == "train"
    assert synth.plan_frame(content, 76399).split == "val"


def test_split_by_bike_holds_out_whole_bicycles():
    content = _cfg("unused", split_by="bike", rider_fraction=0.0).content()
    splits = {}
    for i in range(40):
        p = synth.plan_frame(content, i)
        splits.setdefault(p.bike, set()).add(p.split)
    assert all(len(s) == 1 for s in splits.values()) and {"train", "val"} == set().union(*splits.values())


# --- random cameras (SPEC §1 "Any camera") -----------------------------------------------------------
@pytest.fixture(scope="module")
def random_cameras(tmp_path_factory):
    out = tmp_path_factory.mktemp("random") / "ds"
    synthesize(_cfg(out, num=8, camera="random", seed=5))
    return str(out)


def test_random_cameras_annotations_follow_each_camera(random_cameras):
    ds = load_dataset(random_cameras, require_3d=True)
    sizes, rotated = set(), 0
    for s in ds.samples:
        rgba = np.asarray(Image.open(s.file_name))
        assert rgba.shape == (s.height, s.width, 4)
        sizes.add((s.width, s.height))
        rotated += not np.allclose(s.R, np.eye(3))
        vis = s.keypoints[:, 2]
        uv = project(s.keypoints_3d, s.K, s.C, s.R)
        np.testing.assert_allclose(s.keypoints[vis > 0, :2], uv[vis > 0], atol=1e-3)
        # every visible keypoint lies on the rendered foreground (the conformance kit's check); the ground
        # point lies on no surface (SPEC §5)
        on_parts = (vis == 2) & (np.arange(len(vis)) != GROUND)
        for u, v in s.keypoints[on_parts, :2]:
            assert rgba[int(v), int(u), 3] > 0, (s.image_id, u, v)
        # the bicycle's own box lies inside the cyclist's box and is at least MIN_BOX_PX
        x, y, w, h = s.bbox
        bx, by, bw, bh = s.bbox_bicycle
        assert bx >= x - 1 and by >= y - 1 and bx + bw <= x + w + 1 and by + bh <= y + h + 1
        assert max(bw, bh) >= synth.MIN_BOX_PX
        assert 480 <= s.width <= 1280 and min(abs(s.width / s.height - a) for a in (1, 4 / 3, 16 / 9)) < 0.01
    assert len(sizes) > 1 and rotated == len(ds.samples)  # image sizes and orientations vary


def test_random_cameras_same_frames_whatever_shards(random_cameras, tmp_path):
    out = tmp_path / "sharded"
    for i in (1, 0):
        synthesize(_cfg(out, num=8, camera="random", seed=5, shard=(i, 2)))
    assert _annotations(out)["images"] == _annotations(random_cameras)["images"]
    assert _annotations(out)["annotations"] == _annotations(random_cameras)["annotations"]
    assert all(np.array_equal(a, b) for a, b in zip(_pixels(out), _pixels(random_cameras)))


def test_wild_preset_and_camera_options(tmp_path):
    argv = ["synth", "--out", str(tmp_path / "w"), "--preset", "wild", "--num", "5"]
    args = build_parser().parse_args(argv)
    cfg = SynthConfig.from_cli(args)
    assert (cfg.camera, cfg.random_camera_fraction, cfg.rider_fraction) == ("random", 0.8, 0.5)
    args = build_parser().parse_args(["synth", "--out", str(tmp_path / "w"), "--preset", "wild", "--num", "5",
                                      "--rider-fraction", "0"])
    assert SynthConfig.from_cli(args).rider_fraction == 0.0  # a given option wins over the preset
    with pytest.raises(Bike8dError, match="--random-camera-fraction"):
        SynthConfig(out="x", num=1, camera="random", random_camera_fraction=1.5).validate()
    with pytest.raises(Bike8dError, match="--preset paper"):
        SynthConfig(out="x", preset="paper", camera="random").validate()


# --- random appearance (render.appearance) -----------------------------------------------------------
def test_random_appearance_changes_pixels_not_annotations(reference, tmp_path):
    out = tmp_path / "looks"
    synthesize(_cfg(out, appearance="random"))
    a, ref = _annotations(out), _annotations(reference)
    assert a["annotations"] == ref["annotations"] and a["images"] == ref["images"]  # geometry untouched
    for new, old in zip(_pixels(out), _pixels(reference)):
        assert np.array_equal(new[..., 3] >= 128, old[..., 3] >= 128)  # the same silhouette
        assert np.abs(new[..., :3].astype(int) - old[..., :3]).max() > 40  # other colours
    assert json.load(open(out / "synth.json"))["appearance"] == "random"
    assert "appearance" not in json.load(open(os.path.join(reference, "synth.json")))  # old folders resume
    again = tmp_path / "again"  # deterministic per (seed, frame), whatever the shards
    for i in (1, 0):
        synthesize(_cfg(again, appearance="random", shard=(i, 2)))
    assert all(np.array_equal(x, y) for x, y in zip(_pixels(again), _pixels(out)))


def test_random_appearance_fraction_mixes_the_two_looks(reference, tmp_path):
    looks = tmp_path / "looks"
    synthesize(_cfg(looks, appearance="random"))
    out = tmp_path / "mix"
    synthesize(_cfg(out, appearance="random", random_appearance_fraction=0.5, num=NUM))
    assert _annotations(out)["annotations"] == _annotations(reference)["annotations"]
    redrawn = [synth._random_appearance(json.load(open(out / "synth.json")), i) for i in range(NUM)]
    assert 0 < sum(redrawn) < NUM  # both looks among the frames (seed 3)
    for r, new, cat, rand in zip(redrawn, _pixels(out), _pixels(reference), _pixels(looks)):
        assert np.array_equal(new, rand if r else cat)  # each frame exactly one of the two looks
    content = json.load(open(out / "synth.json"))
    assert content["random_appearance_fraction"] == 0.5
    assert "random_appearance_fraction" not in json.load(open(looks / "synth.json"))  # old folders resume
    many = {"appearance": "random", "random_appearance_fraction": 0.3, "seed": 3}
    share = np.mean([synth._random_appearance(many, i) for i in range(4000)])
    assert abs(share - 0.3) < 0.03


def test_appearance_option(tmp_path):
    argv = ["synth", "--out", str(tmp_path / "a"), "--num", "2", "--appearance", "random"]
    args = build_parser().parse_args(argv)
    assert SynthConfig.from_cli(args).appearance == "random"
    with pytest.raises(Bike8dError, match="--appearance"):
        SynthConfig(out="x", num=1, appearance="glossy").validate()
    args = build_parser().parse_args(argv + ["--random-appearance-fraction", "0.25"])
    assert SynthConfig.from_cli(args).random_appearance_fraction == 0.25
    with pytest.raises(Bike8dError, match="--random-appearance-fraction: must be in"):
        SynthConfig(out="x", num=1, appearance="random", random_appearance_fraction=1.5).validate()
    with pytest.raises(Bike8dError, match="needs --appearance random"):
        SynthConfig(out="x", num=1, random_appearance_fraction=0.5).validate()


@pytest.mark.parametrize("context", [False, True])
def test_perspective_crops_keep_the_keypoints_on_the_foreground(random_cameras, context):
    """SyntheticDataset(perspective=True) on random cameras: every visible part keypoint of an item lies on
    the crop's foreground (alpha of the crop cut the same way: directly, or from the cached context crop
    when boxes are jittered), and its target is crop_points through the sample's own camera."""
    from bike8d.data.loader import SyntheticDataset
    from bike8d.geometry.crop import crop_points, denormalise_crop

    ds = load_dataset(random_cameras, require_3d=True)
    kw = dict(box_noise=0.5) if context else {}
    data = SyntheticDataset(ds.samples, random_cameras, 96, 32, augment=context, augment_p=0.0, cache=True,
                            perspective=True, **kw)
    for i, s in enumerate(ds.samples):
        item = data[(i, i)]
        box = item["box"].double().numpy()
        kp = denormalise_crop(item["kp2d"].double().numpy(), 96)
        np.testing.assert_allclose(kp[s.keypoints[:, 2] > 0],
                                   crop_points(s.keypoints[:, :2], box, 96, K=s.K)[s.keypoints[:, 2] > 0],
                                   atol=1e-3)
        alpha = data._cache[i][0][..., 3] if not context else None
        if alpha is None:
            continue
        on_parts = (s.keypoints[:, 2] == 2) & (np.arange(11) != GROUND)
        for u, v in kp[on_parts]:
            if 0 <= u < 96 and 0 <= v < 96:  # the parts inside the crop
                near = alpha[max(int(v) - 1, 0):int(v) + 2, max(int(u) - 1, 0):int(u) + 2]
                assert near.max() > 0, (i, u, v)


def test_edge_context_items_crop_the_grown_box(random_cameras):
    """SyntheticDataset(edge_context=...) (model.edge_context), validation items: the crop's box is the
    annotation's grown beyond the image borders it touches, the keypoints' targets follow it, and a box
    inside the image is left as it is."""
    from bike8d.data.loader import SyntheticDataset
    from bike8d.geometry.crop import crop_points, denormalise_crop, edge_context_box

    ds = load_dataset(random_cameras, require_3d=True)
    data = SyntheticDataset(ds.samples, random_cameras, 96, 32, augment=False, perspective=True,
                            edge_context=0.25)
    grown = 0
    for i, s in enumerate(ds.samples):
        item = data[(i, i)]
        box = item["box"].double().numpy()
        np.testing.assert_allclose(box, edge_context_box(s.bbox, s.width, s.height, 0.25), atol=1e-4)
        grown += not np.allclose(box, s.bbox)
        seen = s.keypoints[:, 2] > 0
        kp = denormalise_crop(item["kp2d"].double().numpy(), 96)
        np.testing.assert_allclose(kp[seen], crop_points(s.keypoints[:, :2], box, 96, K=s.K)[seen], atol=1e-3)
    touching = [s for s in ds.samples if s.bbox[0] <= 0.5 or s.bbox[1] <= 0.5
                or s.bbox[0] + s.bbox[2] >= s.width - 0.5 or s.bbox[1] + s.bbox[3] >= s.height - 0.5]
    assert grown == len(touching) > 0, (grown, len(touching))
