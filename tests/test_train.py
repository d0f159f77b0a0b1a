"""Training: config files, the real-batch isolation, resume equivalence, outputs, evaluate, predictor, DDP."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from PIL import Image

from bike8d.data.loader import RealDataset, SyntheticDataset, heading_target, kappa_mu, load_split
from bike8d.errors import Bike8dError
from bike8d.evaluate import evaluate_checkpoint
from bike8d.kinematics.pose import THETA_Y, mirror_pose
from bike8d.model.checkpoint import default_weights, model_config, read_checkpoint
from bike8d.model.config import FIT_PREFIX, network_fields
from bike8d.model.network import build_network
from bike8d.predictor import Predictor
from bike8d.train import Config, check_heading_labels, collate, load_config, real_step, synthetic_step, train
from tests.model.toydata import TINY_MODEL, make_real_set, make_synthetic_set

ROOT = Path(__file__).resolve().parents[1]
TINY_TRAIN = {
    "epochs": 2,
    "batch_size": 4,
    "real_every": 2,
    "checkpoint_every": 2,
    "log_every": 1,
    "progress": False,
    "num_workers": 0,
    "threads": 1,
}
SPEC_KEYS = {"mae", "mae_sym", "ar3d", "recall", "add", "ar2d", "n"}


def tiny_yaml(path: Path, **train) -> Path:
    path.write_text(yaml.safe_dump({"model": TINY_MODEL, "train": {**TINY_TRAIN, **train}}))
    return path


@pytest.fixture(scope="module")
def sets(tmp_path_factory):
    root = tmp_path_factory.mktemp("train")
    return make_synthetic_set(root / "synth", n=24), make_real_set(root / "real", n=8)


@pytest.fixture(scope="module")
def full_run(sets, tmp_path_factory):
    """One uninterrupted tiny run with real batches (reused by several tests)."""
    synth, real = sets
    out = tmp_path_factory.mktemp("run") / "full"
    cfg = load_config(tiny_yaml(out.parent / "tiny.yaml"))
    metrics = train(cfg, synth, str(out), real=real)
    return out, metrics, cfg


# --- configs ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["paper", "cpu", "quick", "wild", "photo"])
def test_shipped_configs_load(name):
    cfg = load_config(ROOT / "configs" / f"{name}.yaml")
    assert isinstance(cfg, Config)
    if name == "photo":  # the shipped model's network, so that train.init can start from it, and its
        # test-time fit (model.fit_*, which touches no weight; cpu.yaml's is the one for renders)
        cpu = vars(load_config(ROOT / "configs" / "cpu.yaml").model)
        photo = vars(cfg.model)
        assert network_fields(photo) == network_fields(cpu) and cfg.train.init == "default"
        # the shipped config as the package loads it (fields added since it was made at their defaults)
        shipped = vars(model_config(read_checkpoint(default_weights())[1]))
        assert {k: v for k, v in photo.items() if k.startswith(FIT_PREFIX)} == {
            k: v for k, v in shipped.items() if k.startswith(FIT_PREFIX)
        }
    if name == "paper":
        assert (
            cfg.model.encoder,
            cfg.model.crop_size,
            cfg.train.lr,
            cfg.train.batch_size,
            cfg.train.epochs,
        ) == ("sam_vit_b", 512, 1e-3, 10, 20)


def test_config_errors_name_file_and_key(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("train:\n  learning_rate: 0.1\n")
    with pytest.raises(Bike8dError, match=r"bad\.yaml: train: unknown config key 'learning_rate'"):
        load_config(p)
    p.write_text("optimiser: {}\n")
    with pytest.raises(Bike8dError, match=r"bad\.yaml: unknown config key 'optimiser'"):
        load_config(p)
    p.write_text("train:\n  epochs: many\n")
    with pytest.raises(Bike8dError, match=r"bad\.yaml: train: epochs: expected int"):
        load_config(p)
    with pytest.raises(Bike8dError, match=r"--set model\.depth: model: unknown config key 'depth'"):
        load_config(None, ["model.depth=3"])
    with pytest.raises(Bike8dError, match="cannot be read"):
        load_config(tmp_path / "missing.yaml")
    cfg = load_config(None, ["train.lr=1e-4", "loss.disabled=[ps]"])
    assert cfg.loss.disabled == ["ps"]
    assert cfg.train.lr == 1e-4 and isinstance(cfg.train.lr, float)  # YAML 1.1 reads "1e-4" as a string
    with pytest.raises(Bike8dError, match=r"--set train\.lr: train: lr: expected a number, got 'fast'"):
        load_config(None, ["train.lr=fast"])


# --- data errors -----------------------------------------------------------------------------------
def test_loader_errors(sets, tmp_path):
    synth, real = sets
    with pytest.raises(Bike8dError, match=r"annotations\.json.*(3D|pose8d)"):
        load_split(real, "train", synthetic=True)
    bad = Path(shutil.copytree(real, tmp_path / "badreal"))
    d = json.loads((bad / "annotations.json").read_text())
    d["annotations"][0]["keypoints"] = d["annotations"][0]["keypoints"][:30]
    (bad / "annotations.json").write_text(json.dumps(d))
    with pytest.raises(Bike8dError, match=r"annotations\.json.*keypoints"):
        _, s = load_split(str(bad), "train", synthetic=False)
        RealDataset(s, str(bad), 32, 32)
    gone = Path(shutil.copytree(synth, tmp_path / "gone"))
    os.remove(gone / "00000.png")
    with pytest.raises(Bike8dError, match=r"00000\.png"):
        _, s = load_split(str(gone), "train", synthetic=True)
        SyntheticDataset(s, str(gone), 32, 32)


def test_items_and_flip(sets):
    synth, real = sets
    _, s = load_split(synth, "train", synthetic=True)
    item = SyntheticDataset(s, synth, 40, 24)[(0, 5)]
    assert item["crop"].shape == (3, 40, 40) and item["crop"].dtype == torch.uint8
    assert item["image"].shape == (3, 24, 24)
    assert torch.equal(item["crop"], SyntheticDataset(s, synth, 40, 24)[(0, 5)]["crop"])  # seeded
    _, r = load_split(real, "train", synthetic=False)
    plain = RealDataset(r, real, 32, 32, flip_p=0.0)[(0, 0)]
    flipped = RealDataset(r, real, 32, 32, flip_p=1.0)[(0, 0)]
    # the flipped crop is the mirrored crop; keypoints mirror (u -> -u) and swap left/right
    assert (
        torch.equal(flipped["crop"], plain["crop"].flip(-1))
        or (flipped["crop"].float() - plain["crop"].flip(-1).float()).abs().mean() < 2
    )
    from bike8d.kinematics.keypoints import FLIP_PERMUTATION

    vis = plain["vis"] > 0
    want = plain["kp2d"].clone()
    want[:, 0] = -want[:, 0]
    assert torch.allclose(flipped["kp2d"][list(FLIP_PERMUTATION)][vis], want[vis], atol=1e-5)


# --- the paper's training strategy -----------------------------------------------------------------
def test_real_batch_changes_only_its_modules(sets):
    """A real batch leaves every other parameter, Adam moment and BN statistic bit-identical."""
    synth, real = sets
    torch.manual_seed(0)
    cfg = load_config(None, [f"model.{k}={json.dumps(v)}" for k, v in TINY_MODEL.items()])
    _, s = load_split(synth, "train", synthetic=True)
    _, r = load_split(real, "train", synthetic=False)
    net = build_network(cfg.model, torch.tensor(kappa_mu(s)))
    opt = torch.optim.Adam(net.parameters(), lr=1e-2)
    sds = SyntheticDataset(s, synth, 32, 32)
    rds = RealDataset(r, real, 32, 32)
    synthetic_step(net, opt, collate([sds[(i, i)] for i in range(4)]), cfg)  # every param now has Adam state
    before = {k: v.clone() for k, v in net.state_dict().items()}
    moments = {id(p): {k: v.clone() for k, v in opt.state[p].items()} for p in net.parameters()}
    real_step(net, opt, collate([rds[(i, i)] for i in range(4)]), cfg)
    groups = set(net.REAL_GROUPS)
    changed, other = [], []
    for k, v in net.state_dict().items():
        (changed if k.split(".", 1)[0] in groups else other).append((k, torch.equal(v, before[k])))
    assert all(same for _, same in other), [k for k, same in other if not same]
    assert not all(same for _, same in changed)  # the real modules did move
    assert any(not same for k, same in changed if "running_mean" in k)  # and their BN stats
    real_ids = {id(p) for p in net.real_parameters()}
    for p in net.parameters():
        if id(p) not in real_ids:
            for k, v in opt.state[p].items():
                assert torch.equal(v, moments[id(p)][k])
    assert {n.split(".", 1)[0] for n, p in net.named_parameters() if id(p) in real_ids} == {
        "encoder_k",
        "encoder_t",
        "adaptor_k",
        "l_k",
        "dec_2dk",
        "adaptor_t",
        "dec_aux",
    }


def test_reprojection_on_real_batches_teaches_the_pose_heads(sets):
    """With loss.beta_reproj a real batch also moves the pose heads (its only 3D signal), still leaving the
    batch-norm statistics outside REAL_GROUPS as they were; the term lowers on repeating the batch."""
    synth, real = sets
    torch.manual_seed(0)
    cfg = load_config(None, [f"model.{k}={json.dumps(v)}" for k, v in TINY_MODEL.items()]
                      + ["loss.beta_reproj=1.0", "loss.beta_2DK=0", "loss.beta_aux=0"])
    _, s = load_split(synth, "train", synthetic=True)
    _, r = load_split(real, "train", synthetic=False)
    net = build_network(cfg.model, torch.tensor(kappa_mu(s)))
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    batch = collate([RealDataset(r, real, 32, 32)[(i, i)] for i in range(4)])
    before = {k: v.clone() for k, v in net.state_dict().items()}
    first = float(real_step(net, opt, batch, cfg)["real_reproj"])
    groups = set(net.REAL_GROUPS)
    moved = {k.split(".", 1)[0] for k, v in net.state_dict().items() if not torch.equal(v, before[k])}
    assert {"dec_r", "dec_ps", "dec_t", "dec_3d"} <= moved
    for k, v in net.state_dict().items():
        if k.split(".", 1)[0] not in groups and ("running_" in k or "num_batches" in k):
            assert torch.equal(v, before[k]), k
    for _ in range(20):
        last = float(real_step(net, opt, batch, cfg)["real_reproj"])
    assert last < 0.5 * first


def test_real_items_carry_the_labelled_heading_mirrored_with_the_image(sets):
    """A flipped photo's heading target is the mirror image's theta_y (kinematics.pose.mirror_pose);
    unlabelled samples get a zero mask."""
    _, real = sets
    _, r = load_split(real, "train", synthetic=False)
    ds = RealDataset(r, real, 32, 32, flip_p=0.5)
    flips = set()
    for i in range(len(r)):
        item = ds[(i, i)]
        h = r[i].heading_deg
        flipped = not np.isclose(float(item["heading_deg"]), h, atol=1e-4)
        flips.add(flipped)
        want = float(mirror_pose(np.array([0, 0, 0, h, 0, 0, 0, 5.0]))[THETA_Y]) if flipped else h
        assert float(item["heading_deg"]) == pytest.approx(want, abs=1e-4) and float(item["has_heading"]) == 1
    assert flips == {True, False}  # both cases were drawn
    known = ((0.0, True, -180.0), (90.0, True, 90.0), (-60.0, True, -120.0), (30.0, False, 30.0))
    for h, flip, want in known:
        assert float(heading_target(h, flip)[0]) == pytest.approx(want)
    assert [float(x) for x in heading_target(None, True)] == [0.0, 0.0]


def test_heading_on_real_batches_teaches_the_rotation_head(sets):
    """With loss.beta_heading a real batch moves Dec_R (without it Dec_R never learns from a photo),
    leaving the batch-norm statistics outside REAL_GROUPS as they were; the term lowers on repeating the
    batch. It refuses a camera-aware network and a real set without headings."""
    synth, real = sets
    _, s = load_split(synth, "train", synthetic=True)
    _, r = load_split(real, "train", synthetic=False)
    batch = collate([RealDataset(r, real, 32, 32)[(i, i)] for i in range(4)])
    moved_by = {}
    for beta in (0.0, 1.0):  # the paper's real terms alone, then the heading alone
        torch.manual_seed(0)
        only = ["loss.beta_2DK=0", "loss.beta_aux=0"] if beta else []
        cfg = load_config(None, [f"model.{k}={json.dumps(v)}" for k, v in TINY_MODEL.items()]
                          + [f"loss.beta_heading={beta}"] + only)
        net = build_network(cfg.model, torch.tensor(kappa_mu(s)))
        opt = torch.optim.Adam(net.parameters(), lr=1e-3)
        before = {k: v.clone() for k, v in net.state_dict().items()}
        logs = real_step(net, opt, batch, cfg)
        moved_by[beta] = {k.split(".", 1)[0] for k, v in net.state_dict().items()
                          if not torch.equal(v, before[k])}
        for k, v in net.state_dict().items():
            if k.split(".", 1)[0] not in net.REAL_GROUPS and ("running_" in k or "num_batches" in k):
                assert torch.equal(v, before[k]), k
        if beta:
            first = float(logs["real_heading"])
            for _ in range(40):
                last = float(real_step(net, opt, batch, cfg)["real_heading"])
            assert last < 0.5 * first
    assert "dec_r" not in moved_by[0.0] and "dec_r" in moved_by[1.0]
    cfg = load_config(None, ["loss.beta_heading=1.0", "model.camera_aware=true"])
    with pytest.raises(Bike8dError, match="camera-aware"):
        check_heading_labels(cfg, r, real)
    for x in r:
        x.heading_deg = None
    with pytest.raises(Bike8dError, match=r"annotations\.json's train split has a heading_deg"):
        check_heading_labels(load_config(None, ["loss.beta_heading=1.0"]), r, real)


def test_full_run_outputs(full_run, sets):
    out, metrics, cfg = full_run
    for name in (
        "last.safetensors",
        "best.safetensors",
        "metrics.json",
        "predictions.json",
        "train_summary.json",
    ):
        assert (out / name).is_file(), name
    m = json.loads((out / "metrics.json").read_text())
    assert SPEC_KEYS <= set(m) and m["n"] == 6 and m == json.loads(json.dumps(metrics))
    preds = json.loads((out / "predictions.json").read_text())
    assert len(preds) == 6 and {
        "image_id",
        "bbox",
        "pose8d",
        "keypoints_3d",
        "keypoints_2d",
        "heading",
    } <= set(preds[0])
    assert list(out.glob("tb/events.*"))
    tensors, meta = read_checkpoint(out / "last.safetensors")
    assert meta["state"]["step"] == 8 and meta["state"]["real_step"] == 4
    assert meta["config"]["model"]["crop_size"] == 32 and len(meta["kappa_mu"]) == 11


def test_resume_after_kill_matches_uninterrupted_run(full_run, sets, tmp_path):
    synth, real = sets
    full, _, _ = full_run
    out = tmp_path / "resumed"
    cfg_file = tiny_yaml(tmp_path / "tiny.yaml")
    train(load_config(cfg_file, ["train.max_steps=3"]), synth, str(out), real=real)  # "killed" mid-epoch
    with pytest.raises(Bike8dError, match="--resume"):
        train(load_config(cfg_file), synth, str(out), real=real)
    train(load_config(cfg_file), synth, str(out), real=real, resume=True)
    a, _ = read_checkpoint(full / "last.safetensors")
    b, _ = read_checkpoint(out / "last.safetensors")
    assert set(a) == set(b)
    for k in a:
        if k != "rng.torch":
            assert torch.allclose(a[k].float(), b[k].float(), rtol=1e-5, atol=1e-6), k
    assert json.loads((out / "metrics.json").read_text())["mae"] == pytest.approx(
        json.loads((full / "metrics.json").read_text())["mae"], rel=1e-4, abs=1e-5
    )


def test_evaluate_and_predictor(full_run, sets, tmp_path, caplog):
    synth, _ = sets
    run, _, _ = full_run
    m = evaluate_checkpoint(run, synth, tmp_path / "ev")
    assert SPEC_KEYS <= set(m) and m["n"] == 6
    assert m["mae"] == pytest.approx(json.loads((run / "metrics.json").read_text())["mae"], rel=1e-5)
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "bike8d.cli",
            "evaluate",
            "--checkpoint",
            str(run),
            "--data",
            synth,
            "--out",
            str(tmp_path / "cli"),
        ],
        capture_output=True,
        text=True,
        env=_env(),
    )
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "cli" / "predictions.json").is_file() and (tmp_path / "cli" / "metrics.json").is_file()
    p = Predictor.from_checkpoint(run / "best.safetensors")
    img = np.asarray(Image.open(Path(synth) / "00000.png").convert("RGB"))
    boxes = [[30, 30, 30, 25], [10, 20, 40, 40]]
    with caplog.at_level("INFO", logger="bike8d.predictor"):
        out = p.predict(img, boxes)
    assert "no camera given: using the SPEC default camera scaled to 96x96" in caplog.text
    assert len(out) == 2 and set(out[0]["pose8d"]) == {
        "theta_p",
        "theta_s",
        "theta_x",
        "theta_y",
        "theta_z",
        "t_x",
        "t_y",
        "t_z",
    }
    assert np.asarray(out[0]["keypoints_3d"]).shape == (11, 3) and np.asarray(
        out[0]["keypoints_2d"]
    ).shape == (11, 2)
    K = np.array([[2 * 150.0, 0, 48], [0, 2 * 150.0, 48], [0, 0, 1]])  # twice the default focal length
    far = p.predict(img, boxes, K=K)
    C = -0.75, -12.0
    z0, z1 = out[0]["pose8d"]["t_z"] - C[1], far[0]["pose8d"]["t_z"] - C[1]
    assert z1 == pytest.approx(2 * z0, rel=1e-4)  # same apparent size, twice the focal length: twice as far
    with pytest.raises(Bike8dError, match="uint8"):
        p.predict(img.astype(float), boxes)


def _env():
    env = dict(os.environ, OMP_NUM_THREADS="1")
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env


@pytest.mark.slow
def test_ddp_two_processes(sets, tmp_path):
    synth, real = sets
    cfg = tiny_yaml(tmp_path / "tiny.yaml", epochs=1)
    torchrun = Path(sys.executable).with_name("torchrun")
    r = subprocess.run(
        [
            str(torchrun),
            "--nproc-per-node",
            "2",
            "--master-port",
            "29731",
            "-m",
            "bike8d.cli",
            "train",
            "--config",
            str(cfg),
            "--data",
            synth,
            "--real",
            real,
            "--out",
            str(tmp_path / "ddp"),
        ],
        capture_output=True,
        text=True,
        env=_env(),
        timeout=300,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    _, meta = read_checkpoint(tmp_path / "ddp" / "last.safetensors")
    assert meta["state"]["step"] == 2  # 18 samples / (4 x 2 processes) = 2 steps per epoch
    assert json.loads((tmp_path / "ddp" / "metrics.json").read_text())["n"] == 6


@pytest.mark.parametrize("pairs, camera_aware, perspective", [
    ("depth", False, 0), ("axial", False, 0), ("axial", True, 0), ("axial", True, 1), ("axial", True, 2)])
def test_past_the_paper_options_train_evaluate_and_predict(sets, tmp_path, pairs, camera_aware, perspective):
    """Heatmap head + heat/near terms + pair naming + test-time fit (+ the camera-aware mode, + its
    perspective crops (1), + the translation read in the crop's camera (2)), end to end on the tiny sets
    (real batches included)."""
    synth, real = sets
    model = {
        **TINY_MODEL,
        "camera_aware": camera_aware,
        "perspective_crop": perspective > 0,
        "perspective_translation": perspective > 1,
        "keypoint_head": "heatmap",
        "heatmap_upsample": 2,
        "keypoint_pairs": pairs,
        "heads_see_keypoints": True,
        "fit_articulation": ["theta_p", "theta_s"],
        "fit_pose": True,
    }
    path = tmp_path / "past.yaml"
    path.write_text(
        yaml.safe_dump(
            {
                "model": model,
                "train": {**TINY_TRAIN, "epochs": 1},
                "loss": {"beta_heat": 0.1, "beta_near": 0.1},
            }
        )
    )
    run = tmp_path / "run"
    metrics = train(load_config(path), synth, str(run), real=real)
    assert SPEC_KEYS <= set(metrics)
    fitted = evaluate_checkpoint(run, synth, tmp_path / "fit")
    plain = evaluate_checkpoint(run, synth, tmp_path / "plain", fit=[])
    assert plain["n"] == fitted["n"]
    assert fitted["mae"] == pytest.approx(metrics["mae"], rel=1e-5)  # the config's fit, as in training
    pf = json.loads((tmp_path / "fit" / "predictions.json").read_text())
    pp = json.loads((tmp_path / "plain" / "predictions.json").read_text())
    assert [p["pose8d"]["theta_p"] for p in pf] != [p["pose8d"]["theta_p"] for p in pp]
    # a fit profile is its model.fit_* settings, as --set would give them
    from bike8d.photos.profiles import PROFILES

    sets = [f"model.{k}={json.dumps(v)}" for k, v in PROFILES["photo"].overrides.items()]
    profiled = evaluate_checkpoint(run, synth, tmp_path / "profile", fit_profile="photo")
    assert profiled["mae"] == evaluate_checkpoint(run, synth, tmp_path / "set", overrides=sets)["mae"]
    assert profiled["mae"] != fitted["mae"]
    pred = Predictor.from_checkpoint(run)
    img = np.asarray(Image.open(Path(synth) / "00000.png").convert("RGB"))
    out = pred.predict(img, [[30, 30, 30, 25]])
    assert np.isfinite(np.asarray(out[0]["keypoints_2d"])).all() and len(out[0]["pose8d"]) == 8


def test_evaluate_fit_flag_parsing():
    from bike8d.evaluate import parse_fit

    assert parse_fit(None) is None and parse_fit("none") == [] and parse_fit("NONE") == []
    assert parse_fit("theta_p, theta_s,pose") == ["theta_p", "theta_s", "pose"]


def test_evaluate_overrides_only_fit_fields(full_run, sets, tmp_path):
    from bike8d.evaluate import inference_overrides
    from bike8d.model.network import NetworkConfig

    cfg = inference_overrides(NetworkConfig(), ["model.fit_pose=true", "model.fit_sigma=0.05"])
    assert cfg.fit_pose is True and cfg.fit_sigma == 0.05
    with pytest.raises(Bike8dError, match="only model.fit_"):
        inference_overrides(NetworkConfig(), ["model.crop_size=64"])
    with pytest.raises(Bike8dError, match="fit_nonsense"):
        inference_overrides(NetworkConfig(), ["model.fit_nonsense=1"])
    synth, _ = sets
    run, _, _ = full_run
    m = evaluate_checkpoint(run, synth, tmp_path / "ev", overrides=["model.fit_articulation=[theta_p]"])
    assert m["n"] == 6


def test_detector_like_boxes(sets):
    """box_kind / box_noise: jittered boxes within their ranges, clipped to the image, targets that follow
    the box, and the crop cut from the cached context equal to the direct crop of that box."""
    from bike8d.data.loader import BOX_SCALE, BOX_SHIFT, jitter_box
    from bike8d.geometry.crop import crop_points, normalise_crop, warp_crop

    rng = np.random.default_rng(0)
    box = np.array([20.0, 30.0, 40.0, 20.0])
    for _ in range(200):
        x, y, w, h = jitter_box(rng, box, 96, 96, 1.0)
        assert x >= 0 and y >= 0 and x + w <= 96 and y + h <= 96
        assert abs(max(w, h) / 40 - 1) <= BOX_SCALE + 0.12  # scale and aspect together
        assert abs(x + w / 2 - 40) <= BOX_SHIFT * 40 + 1e-9
    edge = jitter_box(np.random.default_rng(1), np.array([80.0, 10.0, 16.0, 30.0]), 96, 96, 1.0)
    assert edge[0] + edge[2] <= 96  # clipped at the border, as a detector's box
    synth, _ = sets
    _, s = load_split(synth, "train", synthetic=True)
    with pytest.raises(Bike8dError, match="train.box_kind"):
        SyntheticDataset(s, synth, 40, 24, box_kind="rider")
    ds = SyntheticDataset(s, synth, 40, 24, box_noise=1.0, augment_p=0.0, cache=True)
    item = ds[(0, 5)]
    b = item["box"].double().numpy()
    assert not np.allclose(b, s[0].bbox)  # jittered
    kp = normalise_crop(crop_points(s[0].keypoints[:, :2], b, 40), 40)
    vis = s[0].keypoints[:, 2] > 0
    np.testing.assert_allclose(item["kp2d"].numpy()[vis], kp[vis], atol=1e-5)  # targets follow the box
    rgba = np.asarray(Image.open(s[0].file_name).convert("RGBA"))
    alpha_direct = warp_crop(rgba, b, 40)[..., 3].astype(float)
    alpha_cached = ds._foreground(0)[0]
    from bike8d.data.loader import context_box
    from bike8d.geometry.crop import recrop

    alpha_again = recrop(alpha_cached, context_box(s[0].bbox), b, 40)[..., 3].astype(float)
    assert np.abs(alpha_direct - alpha_again).mean() < 12  # the same silhouette, resampled twice
    assert torch.equal(ds[(0, 5)]["crop"], item["crop"])  # seeded


def test_init_starts_from_a_checkpoints_weights(full_run, sets, tmp_path):
    """train.init: step 0 of a new run holds the given checkpoint's weights; another network is refused."""
    synth, _ = sets
    out, _, cfg = full_run
    src, _ = read_checkpoint(out / "best.safetensors")
    cfg0 = load_config(tiny_yaml(tmp_path / "t.yaml", epochs=1, max_steps=1, lr=1e-12, warmup_steps=0),
                       [f"train.init={out}", "model.fit_sigma_spread=0.08"])  # another fit: no weight's
    train(cfg0, synth, str(tmp_path / "ft"))
    got, _ = read_checkpoint(tmp_path / "ft" / "last.safetensors")
    names = [k for k in src if k.startswith("model.") and src[k].is_floating_point() and "running_" not in k]
    assert names and all(torch.allclose(got[k], src[k], atol=1e-6) for k in names)
    wider = load_config(tiny_yaml(tmp_path / "w.yaml"), [f"train.init={out}", "model.head_hidden=7"])
    with pytest.raises(Bike8dError, match="model config differs in head_hidden"):
        train(wider, synth, str(tmp_path / "bad"))


def test_init_default_is_the_shipped_model():
    """configs/photo.yaml's train.init "default" loads the weights shipped in the package."""
    from bike8d.model.checkpoint import default_weights
    from bike8d.train import init_weights

    cfg = load_config(ROOT / "configs" / "photo.yaml")
    net = build_network(cfg.model, torch.zeros(11, 3))
    init_weights(net, cfg.model, "default")
    shipped, _ = read_checkpoint(default_weights())
    sd = net.state_dict()
    assert all(torch.equal(sd[k[len("model."):]], v) for k, v in shipped.items() if k.startswith("model."))


def test_intermediate_validation_on_the_first_val_max_samples(full_run, sets):
    """train.val_max: the first N validation samples, scored against those N alone (every one matched),
    the same numbers as the whole split's predictions cut to them."""
    from bike8d.evaluate import eval_dataset, ground_truth
    from bike8d.model.checkpoint import load_model
    from bike8d.train import _validate

    synth, _ = sets
    out, _, cfg = full_run
    net, _ = load_model(out / "best.safetensors")
    _, val = load_split(synth, "val", synthetic=True)
    ds = eval_dataset(val, synth, cfg.model, None, True)
    gt = ground_truth(synth)
    _, whole, preds = _validate(net, ds, cfg, "cpu", gt)
    _, part, part_preds = _validate(net, ds, cfg, "cpu", gt, limit=2)
    assert len(val) > 2 and len(part_preds) == 2 and part["n"] == 2 and whole["n"] == len(val)
    assert [p["image_id"] for p in part_preds] == [p["image_id"] for p in preds[:2]]
    from bike8d.metrics import compute_metrics

    ids = {p["image_id"] for p in preds[:2]}
    sub = {**gt, "images": [im for im in gt["images"] if im["id"] in ids],
           "annotations": [a for a in gt["annotations"] if a["image_id"] in ids]}
    assert part["mae"] == pytest.approx(compute_metrics(sub, preds[:2], "val")["mae"])
    assert part["ar3d"] == pytest.approx(compute_metrics(sub, preds[:2], "val")["ar3d"])


def test_evaluate_backgrounds_choice(full_run, sets, tmp_path):
    """--backgrounds: the checkpoint's (none here: procedural), procedural, or a folder of photos; seeded
    per sample, so a folder gives the same predictions twice and others than the procedural scenes."""
    synth, _ = sets
    run, _, _ = full_run

    def preds(name, bg):
        evaluate_checkpoint(run, synth, tmp_path / name, backgrounds=bg)
        return json.loads((tmp_path / name / "predictions.json").read_text())

    default, procedural = preds("default", "checkpoint"), preds("procedural", "procedural")
    assert default == procedural  # the checkpoint trained on procedural scenes
    photos = tmp_path / "photos"
    photos.mkdir()
    rng = np.random.default_rng(0)
    for k in range(2):
        Image.fromarray(rng.integers(0, 255, (64, 80, 3), dtype=np.uint8)).save(photos / f"{k}.png")
    a, b = preds("photos_a", str(photos)), preds("photos_b", str(photos))
    assert a == b and a != procedural
    with pytest.raises(Bike8dError, match="no_such_folder"):
        evaluate_checkpoint(run, synth, tmp_path / "x", backgrounds=str(tmp_path / "no_such_folder"))


def test_init_camera_aware_from_a_fixed_camera_checkpoint():
    """configs/wild.yaml from the shipped (fixed-camera) model: the crop's keypoints are the checkpoint's
    exactly (encoder and Dec_2DK loaded), L_K reads the latent vector with the checkpoint's weights and
    the view numbers with its own, and Dec_T's output layer, whose numbers now mean another thing, is
    the fresh network's."""
    from bike8d.geometry.camera import DEFAULT_C, DEFAULT_K
    from bike8d.model.checkpoint import default_weights, load_model
    from bike8d.train import init_weights

    cfg = load_config(ROOT / "configs" / "wild.yaml")
    shipped, _ = load_model(default_weights())
    torch.manual_seed(0)
    net = build_network(cfg.model, shipped.kappa_mu)
    fresh = {k: v.clone() for k, v in net.state_dict().items()}
    init_weights(net, cfg.model, "default")
    sd, ref = net.state_dict(), shipped.state_dict()
    n = cfg.model.latent_dim
    assert torch.equal(sd["l_k.net.0.weight"][:, :n], ref["l_k.net.0.weight"][:, :n])
    assert torch.equal(sd["l_k.net.0.weight"][:, n:], fresh["l_k.net.0.weight"][:, n:])
    assert sd["l_k.net.0.weight"].shape[1] > ref["l_k.net.0.weight"].shape[1]
    assert torch.equal(sd["dec_t.2.weight"], fresh["dec_t.2.weight"])
    assert not torch.equal(sd["dec_t.2.weight"], ref["dec_t.2.weight"])
    assert torch.equal(sd["dec_r.2.weight"], ref["dec_r.2.weight"])
    net.eval()
    shipped.eval()
    side = cfg.model.crop_size
    crop = torch.rand(2, 3, side, side, generator=torch.Generator().manual_seed(1))
    box = torch.tensor([[180.0, 200.0, 150.0, 110.0]])
    camera = {"K": torch.tensor(DEFAULT_K).expand(2, 3, 3), "C": torch.tensor(DEFAULT_C).expand(2, 3),
              "R": torch.eye(3).expand(2, 3, 3), "box": box.expand(2, 4),
              "size": torch.tensor([[512.0, 512.0]]).expand(2, 2)}
    with torch.no_grad():
        a = shipped(crop, torch.zeros(2, 3, 8, 8), torch.zeros(2, 4), real=True)["kp2d"]
        b = net(crop, torch.zeros(2, 3, 8, 8), torch.zeros(2, 4), real=True, camera=camera)["kp2d"]
    torch.testing.assert_close(a, b, atol=1e-6, rtol=0)


def test_perspective_crop_needs_the_camera_aware_network():
    cfg = load_config(None, ["model.perspective_crop=true"])
    with pytest.raises(Bike8dError, match="model.perspective_crop: needs model.camera_aware"):
        build_network(cfg.model, torch.zeros(11, 3))
    cfg = load_config(None, ["model.camera_aware=true", "model.perspective_translation=true"])
    with pytest.raises(Bike8dError, match="model.perspective_translation: needs model.perspective_crop"):
        build_network(cfg.model, torch.zeros(11, 3))


def test_evaluate_box_kind_and_noise(full_run, sets, tmp_path):
    """--box-kind / --box-noise: each sample read with its bicycle box, or a jittered one (seeded per
    sample: the same twice); the default is the cyclist box as before; noise refused on real sets."""
    import shutil

    from bike8d.data.coco import load_dataset

    src, real = sets
    run, _, _ = full_run
    synth = tmp_path / "with_bicycle_boxes"  # the toy set with a bicycle box below each box's top 30 %
    shutil.copytree(src, synth)
    gt = json.loads((synth / "annotations.json").read_text())
    for a in gt["annotations"]:
        x, y, w, h = a["bbox"]
        a["bbox_bicycle"] = [x + 1, y + 0.3 * h, w - 2, 0.7 * h]
    (synth / "annotations.json").write_text(json.dumps(gt))

    def run_eval(name, **kw):
        m = evaluate_checkpoint(run, synth, tmp_path / name, split="all", backgrounds="procedural", **kw)
        return m, {p["image_id"]: p for p in json.loads((tmp_path / name / "predictions.json").read_text())}

    samples = {s.image_id: s for s in load_dataset(str(synth)).samples}
    m, cyc = run_eval("cyclist")
    assert m["boxes"] == {"kind": "cyclist", "noise": 0.0}
    assert all(np.allclose(p["bbox"], samples[i].bbox) for i, p in cyc.items())
    m, bic = run_eval("bicycle", box_kind="bicycle")
    assert m["boxes"]["kind"] == "bicycle" and m["n"] == len(cyc)
    assert all(np.allclose(p["bbox"], samples[i].bbox_bicycle) for i, p in bic.items())
    assert all(bic[i]["pose8d"] != cyc[i]["pose8d"] for i in bic)  # another crop, another answer
    _, a = run_eval("noise_a", box_noise=1.0)
    _, b = run_eval("noise_b", box_noise=1.0)
    assert a == b and all(not np.allclose(p["bbox"], samples[i].bbox) for i, p in a.items())
    with pytest.raises(Bike8dError, match="--box-noise"):
        evaluate_checkpoint(run, real, tmp_path / "real", split="all", box_noise=1.0)
