"""The two-branch network: shapes, output domains, the bicycle model inside, checkpoints, SAM variant."""

import os

import numpy as np
import pytest
import torch

from bike8d.errors import Bike8dError
from bike8d.kinematics.articulation import repose
from bike8d.kinematics.pose import DOMAIN_HIGH, DOMAIN_LOW
from bike8d.model import sam
from bike8d.model.checkpoint import blend_checkpoints, load_model, read_checkpoint, save_checkpoint
from bike8d.model.config import update
from bike8d.model.network import NetworkConfig, build_network
from tests.model.toydata import BASE_KEYPOINTS, CKPT_SIZE, TINY_MODEL, TINY_VIT

KMU = torch.tensor(BASE_KEYPOINTS, dtype=torch.float32)


def tiny(**kw):
    return update(NetworkConfig(), {**TINY_MODEL, **kw}, "test")


def inputs(b, cfg, seed=0):
    g = torch.Generator().manual_seed(seed)
    return (
        torch.randint(0, 256, (b, 3, cfg.crop_size, cfg.crop_size), dtype=torch.uint8, generator=g),
        torch.randint(0, 256, (b, 3, cfg.image_size, cfg.image_size), dtype=torch.uint8, generator=g),
        torch.rand(b, 4, generator=g),
    )


@pytest.mark.parametrize("b", [1, 2, 5])
def test_output_shapes_and_domains(b):
    torch.manual_seed(0)
    cfg = tiny()
    net = build_network(cfg, KMU)
    out = net(*inputs(b, cfg))
    shapes = {
        "kp2d": (b, 11, 2),
        "aux": (b, 2),
        "pose": (b, 8),
        "pose_norm": (b, 8),
        "theta_y_vec": (b, 2),
        "theta_p_vec": (b, 2),
        "theta_p2_vec": (b, 2),
        "delta_norm": (b, 11, 3),
        "canonical": (b, 11, 3),
        "keypoints_3d": (b, 11, 3),
        "heading": (b, 3),
    }
    assert {k: tuple(v.shape) for k, v in out.items()} == shapes
    pose = out["pose"].detach().numpy()
    assert (pose >= DOMAIN_LOW - 1e-4).all() and (pose <= DOMAIN_HIGH + 1e-4).all()
    assert out["kp2d"].abs().max() <= 1
    assert torch.allclose(out["theta_y_vec"].norm(dim=1), torch.ones(b))
    assert torch.allclose(out["canonical"], KMU.expand(b, -1, -1))  # Dec_3D starts at kappa_mu
    assert torch.allclose(out["keypoints_3d"], repose(out["canonical"], out["pose"]), atol=1e-5)
    real = net(*inputs(b, cfg), real=True)
    assert set(real) == {"kp2d", "aux"}


def test_channels_last_matches_contiguous():
    torch.manual_seed(0)
    cfg = tiny()
    net = build_network(cfg, KMU).eval()
    x = inputs(3, cfg)
    a = net(*x)["pose"]
    net = net.to(memory_format=torch.channels_last)
    b = net(
        x[0].contiguous(memory_format=torch.channels_last),
        x[1].contiguous(memory_format=torch.channels_last),
        x[2],
    )["pose"]
    assert torch.allclose(a, b, atol=1e-4)


def test_every_trainable_parameter_gets_a_gradient():
    torch.manual_seed(0)
    cfg = tiny()
    net = build_network(cfg, KMU)
    out = net(*inputs(4, cfg))
    sum(v.float().pow(2).mean() for k, v in out.items() if v.requires_grad).backward()
    missing = [n for n, p in net.named_parameters() if p.grad is None or not p.grad.abs().sum() > 0]
    assert not [n for n in missing if not n.startswith("dec_3d.0")], (
        missing
    )  # behind the zero-initialised last layer


def test_checkpoint_rebuilds_model_alone(tmp_path):
    torch.manual_seed(0)
    cfg = tiny()
    net = build_network(cfg, KMU + 0.01).eval()
    save_checkpoint(tmp_path / "m.safetensors", net, {"model": cfg.__dict__})
    loaded, meta = load_model(tmp_path / "m.safetensors")
    x = inputs(2, cfg)
    for k, v in net(*x).items():
        assert torch.equal(v, loaded(*x)[k]), k
    assert np.allclose(meta["kappa_mu"], (KMU + 0.01).numpy())
    assert torch.equal(loaded.kappa_mu, net.kappa_mu)


def test_run_folder_resolution_and_bad_files(tmp_path):
    with pytest.raises(Bike8dError, match="has no best.safetensors or last.safetensors"):
        load_model(tmp_path)
    bad = tmp_path / "x.safetensors"
    bad.write_bytes(b"garbage")
    with pytest.raises(Bike8dError, match="x.safetensors: not a readable safetensors file"):
        read_checkpoint(bad)


def test_shipped_models_by_name_unless_a_path_of_that_name_exists(tmp_path, monkeypatch):
    from bike8d.model.checkpoint import default_weights, resolve, shipped_models, shipped_weights

    assert "default" in shipped_models() and resolve("default") == default_weights()
    assert all(resolve(n) == shipped_weights(n) and shipped_weights(n).is_file() for n in shipped_models())
    monkeypatch.chdir(tmp_path)
    torch.manual_seed(0)
    (tmp_path / "default").mkdir()
    own = tmp_path / "default" / "best.safetensors"
    save_checkpoint(own, build_network(tiny(), KMU), {"model": TINY_MODEL})
    assert resolve("default").resolve() == own  # the user's own folder first
    with pytest.raises(Bike8dError, match="nor a shipped model: default"):
        resolve("no_such_model")


def test_unknown_encoder_and_config_key():
    with pytest.raises(Bike8dError, match="unknown encoder 'resnet'.*conv.*sam_vit_b"):
        build_network(tiny(encoder="resnet"))
    with pytest.raises(Bike8dError, match="unknown config key 'widths'"):
        update(NetworkConfig(), {"widths": [1]}, "test")


@pytest.fixture()
def tiny_sam(tiny_checkpoint, monkeypatch):
    monkeypatch.setattr(sam, "VIT_B", TINY_VIT)
    return tiny_checkpoint[0]


def test_sam_network_shares_the_frozen_encoder_and_leaves_it_out_of_checkpoints(tiny_sam, tmp_path):
    torch.manual_seed(0)
    cfg = tiny(
        encoder="sam_vit_b",
        sam_checkpoint=str(tiny_sam),
        sam_image_size=CKPT_SIZE,
        crop_size=48,
        image_size=40,
    )
    net = build_network(cfg, KMU)
    assert net.shared_encoder and net.frozen_prefixes() == ("encoder_k.",)
    out = net(*inputs(2, cfg))
    assert out["pose"].shape == (2, 8)
    assert not any(p.requires_grad for p in net.encoder_k.parameters())
    save_checkpoint(tmp_path / "s.safetensors", net, {"model": cfg.__dict__})
    tensors, _ = read_checkpoint(tmp_path / "s.safetensors")
    assert not [k for k in tensors if k.startswith("model.encoder_k.")]
    loaded, _ = load_model(tmp_path / "s.safetensors")
    x = inputs(2, cfg, seed=1)
    assert torch.allclose(net.eval()(*x)["pose"], loaded(*x)["pose"])


def test_pedal_half_turn_resolution():
    from bike8d.model.network import _resolve_half_turn

    half = torch.tensor([10.0, -80.0, 80.0, 0.0, 89.0])
    full = torch.tensor([185.0, -85.0, -100.0, 170.0, -95.0])
    assert torch.allclose(
        _resolve_half_turn(half, full), torch.tensor([-170.0, -80.0, -100.0, -180.0, -91.0])
    )


def test_single_angle_head_option():
    cfg = tiny(pedal_double_angle=False)
    out = build_network(cfg, KMU)(*inputs(2, cfg))
    assert "theta_p2_vec" not in out and out["pose"].shape == (2, 8)


@pytest.mark.parametrize(
    "variant",
    [
        {},
        {"keypoint_head": "heatmap"},
        {"keypoint_head": "heatmap", "heatmap_upsample": 2},
        {"keypoint_head": "heatmap", "heatmap_upsample": 3},  # past the finest encoder map: plain upsampling
        {"keypoint_head": "heatmap", "keypoint_pairs": "axial"},
        {"heads_see_keypoints": True},
    ],
)
def test_keypoint_head_variants_train_every_parameter(variant):
    torch.manual_seed(0)
    cfg = tiny(**variant)
    net = build_network(cfg, KMU)
    out = net(*inputs(3, cfg))
    assert out["kp2d"].shape == (3, 11, 2) and out["kp2d"].abs().max() < 1
    sum(v.float().pow(2).mean() for k, v in out.items() if v.requires_grad).backward()
    missing = [n for n, p in net.named_parameters() if p.grad is None or not p.grad.abs().sum() > 0]
    assert not [n for n in missing if not n.startswith("dec_3d.0")], missing


def test_soft_argmax_reads_the_peak_position():
    from bike8d.model.blocks import HeatmapKeypointDecoder

    logits = torch.full((1, 2, 8, 8), -1e4)
    logits[0, 0, 2, 5] = 0.0  # row 2, column 5 -> cell centre x = (2*5+1)/8-1, y = (2*2+1)/8-1
    logits[0, 1, :, :] = 0.0  # flat -> the centre
    xy = HeatmapKeypointDecoder.soft_argmax(logits)
    assert torch.allclose(xy[0, 0], torch.tensor([11 / 8 - 1, 5 / 8 - 1]))
    assert torch.allclose(xy[0, 1], torch.zeros(2), atol=1e-6)


def test_unknown_keypoint_head_or_pair_naming_is_an_error():
    with pytest.raises(Bike8dError, match="keypoint_head"):
        build_network(tiny(keypoint_head="dense"), KMU)
    with pytest.raises(Bike8dError, match="keypoint_pairs"):
        build_network(tiny(keypoint_pairs="mirror"), KMU)
    with pytest.raises(Bike8dError, match="axial needs"):
        build_network(tiny(keypoint_pairs="axial"), KMU)


def test_fit_is_a_no_op_by_default_and_checks_its_config():
    torch.manual_seed(0)
    cfg = tiny()
    net = build_network(cfg, KMU).eval()
    out = net(*inputs(2, cfg))
    K = torch.eye(3).expand(2, 3, 3)
    assert net.fit(out, K, torch.zeros(2, 3), torch.ones(2, 4)) is out
    bad = build_network(tiny(fit_articulation=["theta_x"]), KMU).eval()
    with pytest.raises(Bike8dError, match="fit_articulation"):
        bad.fit(bad(*inputs(2, cfg)), K, torch.zeros(2, 3), torch.ones(2, 4))


def test_fit_with_symmetric_keypoints_names_the_pairs_by_the_pose():
    from bike8d.geometry.camera import Camera
    from bike8d.kinematics.fit import project_to_crop

    torch.manual_seed(0)
    cfg = tiny(keypoint_pairs="either", fit_articulation=["theta_p", "theta_s"])
    net = build_network(cfg, KMU).eval()
    with torch.no_grad():
        out = net(*inputs(4, cfg))
    cam = Camera.default()
    K = torch.tensor(cam.K, dtype=torch.float32).expand(4, 3, 3)
    C = torch.tensor(np.asarray(cam.C), dtype=torch.float32).expand(4, 3)
    box = torch.tensor([[150.0, 200.0, 200.0, 150.0]]).expand(4, 4)
    # observed keypoints: the projection of a known articulation, pedals and handles named the other way
    truth = out["pose"].clone()
    truth[:, 0] = torch.tensor([40.0, -100.0, 170.0, 10.0])
    truth[:, 1] = torch.tensor([20.0, -30.0, 5.0, 60.0])
    obs = project_to_crop(out["canonical"], truth, K, C, box).float()
    out = {**out, "kp2d": obs[:, [1, 0, 2, 3, 4, 6, 5, 7, 8, 9, 10]]}
    fitted = net.fit(out, K, C, box)
    assert (fitted["pose"][:, 1] - truth[:, 1]).abs().max() <= 1.0 + 1e-4
    err = ((fitted["pose"][:, 0] - truth[:, 0] + 180) % 360 - 180).abs()
    assert torch.minimum(err, 180 - err).max() <= 1.0 + 1e-4  # the half turn needs more than geometry
    # the output keypoints are named like the fitted pose's projection
    ref = project_to_crop(fitted["canonical"], fitted["pose"], K, C, box).float()
    same = ((fitted["kp2d"] - ref) ** 2).sum(-1)[:, [0, 1, 5, 6]].sum(-1)
    swapped = ((fitted["kp2d"][:, [1, 0, 6, 5]] - ref[:, [0, 1, 5, 6]]) ** 2).sum(-1).sum(-1)
    assert (same <= swapped).all()
    assert torch.equal(fitted["pose"][:, 2:], out["pose"][:, 2:])


def test_half_turn_fit_keeps_the_heading_the_keypoints_explain():
    """The network's yaw half a turn off, keypoints the exact projection of the true pose: the fit from the
    network's pose alone stays on the wrong heading (its prior); with model.fit_half_turn the fit from
    the turned yaw explains the keypoints and is kept. Where the network is right, nothing changes."""
    from bike8d.geometry.camera import Camera
    from bike8d.kinematics.fit import project_to_crop
    from bike8d.kinematics.pose import THETA_Y, wrap_deg

    torch.manual_seed(0)
    cam = Camera.default()
    K = torch.tensor(cam.K, dtype=torch.float32).expand(4, 3, 3)
    C = torch.tensor(np.asarray(cam.C), dtype=torch.float32).expand(4, 3)
    box = torch.tensor([[150.0, 200.0, 200.0, 150.0]]).expand(4, 4)
    plain = build_network(tiny(keypoint_pairs="named", fit_pose=True), KMU).eval()
    with torch.no_grad():
        out = plain(*inputs(4, plain.cfg))
    truth = out["pose"].clone().double()
    truth[:, THETA_Y] = torch.tensor([20.0, 95.0, -80.0, 160.0], dtype=torch.float64)  # side and head-on
    truth[:, 5:] = torch.tensor([0.2, 0.0, 12.0], dtype=torch.float64)  # in front of the camera
    seen = truth.clone()
    seen[:, THETA_Y] = wrap_deg(truth[:, THETA_Y] + torch.tensor([180.0, 180.0, 0.0, 180.0]).double())
    obs = project_to_crop(out["canonical"].double(), truth, K.double(), C.double(), box.double()).float()
    out = {**out, "pose": seen.float(), "kp2d": obs}
    yaw_err = lambda f: wrap_deg(f["pose"][:, THETA_Y].double() - truth[:, THETA_Y]).abs()
    assert (yaw_err(plain.fit(out, K, C, box))[[0, 1, 3]] > 45).all()  # not found from the wrong heading
    turning = build_network(tiny(keypoint_pairs="named", fit_pose=True, fit_half_turn=True), KMU).eval()
    turning.load_state_dict(plain.state_dict())
    assert (yaw_err(turning.fit(out, K, C, box)) < 2.0).all()


def test_conv_encoder_features_end_in_the_latent():
    from bike8d.model.encoders import ConvEncoder

    enc = ConvEncoder((8, 16, 24), (1, 2, 1), 8).eval()
    x = torch.rand(2, 3, 64, 64)
    feats = enc.features(x)
    assert [f.shape[1] for f in feats] == enc.feature_channels == [8, 16, 24]
    assert [f.shape[-1] for f in feats] == [16, 8, 4]  # strides 4, 8, 16
    assert torch.equal(feats[-1], enc(x)) and enc.out_size(64) == 4


def test_axial_points_read_two_peaks_and_their_axis():
    from bike8d.model.blocks import HeatmapKeypointDecoder as D

    W = 32
    xs = (2 * torch.arange(W, dtype=torch.float64) + 1) / W - 1
    pts = torch.tensor([[[0.3, -0.2], [-0.1, 0.4]], [[0.5, 0.5], [0.5, -0.5]]], dtype=torch.float64)
    g = torch.exp(-((xs[None, None, :, None] - pts[..., 1, None, None]) ** 2
                    + (xs[None, None, None, :] - pts[..., 0, None, None]) ** 2) / (2 * 0.05**2))
    g = g / g.sum((-1, -2), keepdim=True)
    p = g.mean(1)  # (2, H, W): two equal peaks each
    two = D.axial_points(p)
    for b in range(2):
        got = {tuple(round(v, 2) for v in q) for q in two[b].tolist()}
        want = {tuple(round(v, 2) for v in q) for q in pts[b].tolist()}
        assert got == want, (got, want)
    assert (two[:, 0, 0] >= two[:, 1, 0]).all()  # canonical sign: the first point is to the right


def test_heatmap_spread_is_the_blur_of_each_point():
    from bike8d.kinematics.keypoints import FLIP_PAIRS
    from bike8d.model.blocks import HeatmapKeypointDecoder as D

    W, sd = 64, 0.05
    xs = (2 * torch.arange(W, dtype=torch.float64) + 1) / W - 1

    def blob(x, y):
        g = torch.exp(-((xs[:, None] - y) ** 2 + (xs[None, :] - x) ** 2) / (2 * sd**2))
        return g / g.sum()

    p = torch.stack([blob(0.1 * k - 0.5, 0.3) for k in range(11)])[None]  # (1, 11, H, W)
    p[0, 10] = 1.0 / W**2  # a flat map: the spread of a uniform density on (-1, 1)
    for i, j in FLIP_PAIRS:  # each pair one two-peaked density, far apart: its spread is one peak's blur
        p[0, i] = p[0, j] = (blob(-0.4, -0.2) + blob(0.5, 0.3)) / 2
    logp = p.clamp_min(1e-300).log()
    s = D.spread(logp, axial_pairs=True)[0]
    assert torch.allclose(s[:10], torch.full((10,), sd, dtype=torch.float64), rtol=0.02), s
    assert abs(float(s[10]) - 3**-0.5) < 0.01
    plain = D.spread(logp, axial_pairs=False)[0]  # read as single points, the pairs look very unsure
    assert (plain[[k for ij in FLIP_PAIRS for k in ij]] > 0.3).all()


def test_order_by_logits_puts_the_nearer_point_first():
    from bike8d.model.network import order_by_logits

    kp = torch.arange(2 * 11 * 2, dtype=torch.float32).view(2, 11, 2)
    near = torch.tensor([[1.0, -1.0], [-2.0, 3.0]])  # sample 0: pedals swapped; sample 1: handles swapped
    out = order_by_logits(kp, near)
    assert torch.equal(out[0], kp[0][[0, 1, 2, 3, 4, 6, 5, 7, 8, 9, 10]])
    assert torch.equal(out[1], kp[1][[1, 0, 2, 3, 4, 5, 6, 7, 8, 9, 10]])


def test_blend_interpolates_weights_and_refuses_other_networks(tmp_path):
    torch.manual_seed(0)
    cfg = tiny()
    A, B, X = (str(tmp_path / f"{n}.safetensors") for n in ("a", "b", "x"))
    a, b = build_network(cfg, KMU), build_network(cfg, KMU)
    b.train()(*inputs(4, cfg))  # moves b's batch-norm statistics and counters away from a's
    save_checkpoint(A, a.eval(), {"model": cfg.__dict__})
    save_checkpoint(B, b.eval(), {"model": cfg.__dict__})
    blend_checkpoints(A, B, 0.25, tmp_path / "ab.safetensors")
    ab, meta = load_model(tmp_path / "ab.safetensors")
    sa, sb, sab = a.state_dict(), b.state_dict(), ab.state_dict()
    moved = [k for k in sa if sa[k].is_floating_point() and not torch.equal(sa[k], sb[k])]
    assert any("running_mean" in k for k in moved) and any(k.endswith("weight") for k in moved)
    for k in sa:
        want = 0.75 * sa[k] + 0.25 * sb[k] if sa[k].is_floating_point() else sb[k]
        assert torch.allclose(sab[k], want, atol=1e-6), k
    assert meta["state"]["blend"]["weight"] == 0.25
    for w, ref in ((0.0, a), (1.0, b)):  # the ends are the two models themselves
        blend_checkpoints(A, B, w, tmp_path / "e.safetensors")
        x = inputs(2, cfg, seed=3)
        end, _ = load_model(tmp_path / "e.safetensors")
        assert torch.allclose(end(*x)["pose"], ref(*x)["pose"], atol=1e-6)
    refit = tiny(fit_sigma_spread=0.08)  # another test-time fit, the same network: blended, B's fit kept
    save_checkpoint(tmp_path / "f.safetensors", b, {"model": refit.__dict__})
    blend_checkpoints(A, tmp_path / "f.safetensors", 0.5, tmp_path / "af.safetensors")
    assert read_checkpoint(tmp_path / "af.safetensors")[1]["config"]["model"]["fit_sigma_spread"] == 0.08
    wide = tiny(conv_widths=[8, 24])
    save_checkpoint(tmp_path / "c.safetensors", build_network(wide, KMU), {"model": wide.__dict__})
    with pytest.raises(Bike8dError, match=r"model configs differ in \['conv_widths'\]"):
        blend_checkpoints(A, tmp_path / "c.safetensors", 0.5, X)
    save_checkpoint(tmp_path / "k.safetensors", build_network(cfg, KMU + 0.01), {"model": cfg.__dict__})
    with pytest.raises(Bike8dError, match="kappa_mu differ"):
        blend_checkpoints(A, tmp_path / "k.safetensors", 0.5, X)
    with pytest.raises(Bike8dError, match="blend weight 1.5"):
        blend_checkpoints(A, B, 1.5, X)
    assert not os.path.exists(X)


def test_keypoints_from_another_network_replace_only_its_2d_keypoints(tmp_path):
    from bike8d.predictor import Predictor
    from tests.photos.test_run import MODEL

    cfg = update(NetworkConfig(), MODEL, "test")
    torch.manual_seed(0)
    a = build_network(cfg, KMU).eval()
    torch.manual_seed(1)
    b = build_network(cfg, KMU).eval()
    x = inputs(2, cfg)
    with torch.no_grad():
        own, theirs = a(*x), b(*x)
        a.keypoints_from(b)
        mixed = a(*x)
    for k in mixed:
        want = theirs[k] if k in ("kp2d", "heatmap", "pair_near") else own[k]
        assert torch.equal(mixed[k], want), k
    assert not torch.equal(own["kp2d"], theirs["kp2d"])
    assert set(a.state_dict()) == set(b.state_dict())  # b is no submodule: a's checkpoints stay a's
    a.keypoints_from(None)
    with torch.no_grad():
        assert torch.equal(a(*x)["kp2d"], own["kp2d"])
    # a tokens head reads the box numbers too: the other network's own, prepared its own way
    tokens = tiny(keypoint_head="tokens")
    torch.manual_seed(2)
    c, d = build_network(tokens, KMU).eval(), build_network(tokens, KMU).eval()
    with torch.no_grad():
        c.keypoints_from(d)
        assert torch.equal(c(*inputs(2, tokens))["kp2d"], d(*inputs(2, tokens))["kp2d"])
    with pytest.raises(Bike8dError, match="model.crop_size is 64 there, 32 here"):
        a.keypoints_from(build_network(update(NetworkConfig(), {**MODEL, "crop_size": 64}, "test"), KMU))
    # through the Predictor: the fit now explains b's keypoints, so the pose's answer moves
    path_a, path_b = tmp_path / "a.safetensors", tmp_path / "b.safetensors"
    save_checkpoint(path_a, a, {"model": MODEL})
    save_checkpoint(path_b, b, {"model": MODEL})
    rgb = np.random.default_rng(0).integers(0, 255, (120, 160, 3), dtype=np.uint8)
    alone = Predictor.from_checkpoint(path_a).predict(rgb, [[10, 10, 100, 80]])[0]
    paired = Predictor.from_checkpoint(path_a, keypoint_model=path_b)
    both = paired.predict(rgb, [[10, 10, 100, 80]])[0]
    assert paired.meta["keypoint_model"] == str(path_b)
    assert not np.allclose(alone["keypoints_2d"], both["keypoints_2d"])
    assert not np.allclose(alone["keypoints_3d"], both["keypoints_3d"])
