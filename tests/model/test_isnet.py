"""The frozen `isnet` encoder on a tiny ONNX model with IS-Net's interface (a mask, then multi-channel maps
at several strides; a fixed batch of 1): its features against the model run in torch, a resized export,
its errors; training over encoded samples (train.frozen_samples), resumed from the shards, train.init
from a network with another crop encoder, and conv+isnet starting as the conv network it grew from."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest
import torch
from torch import nn

from bike8d.errors import Bike8dError
from bike8d.model.checkpoint import read_checkpoint
from bike8d.model.encoders import ConvFrozenEncoder, IsNetEncoder
from bike8d.model.network import build_network
from bike8d.train import EncodedSamples, load_config, train
from tests.model.toydata import TINY_MODEL, assert_same_function

pytest.importorskip("onnx")
pytest.importorskip("onnxruntime")

ISNET_MODEL = {**TINY_MODEL, "crop_size": 64, "encoder": "isnet", "encoder_t": "conv",
               "conv_widths": [8, 16, 16], "conv_blocks": [1, 1, 1],  # strides 4, 8, 16 as IS-Net's maps
               "keypoint_head": "heatmap", "heatmap_channels": 8, "heatmap_upsample": 2}


class ToyIsNet(nn.Module):
    """(1, 3, S, S) -> a mask (1, 1, S, S) and maps at strides 2 (6 ch), 4 (4 ch), 8 (8 ch), 16 (12 ch)."""

    def __init__(self, with_stride_16: bool = True):
        super().__init__()
        torch.manual_seed(0)
        widths = (6, 4, 8, 12)[: 4 if with_stride_16 else 3]
        self.convs = nn.ModuleList(nn.Conv2d(3, c, 3, padding=1) for c in widths)

    def forward(self, x):
        maps = [conv(nn.functional.avg_pool2d(x, 2 ** (k + 1))) for k, conv in enumerate(self.convs)]
        return (torch.sigmoid(x[:, :1]), *maps)


def export(path, size: int, **kw):
    model = ToyIsNet(**kw).eval()
    n = len(model.convs)
    torch.onnx.export(model, torch.zeros(1, 3, size, size), str(path), input_names=["input"],
                      output_names=["mask", *[f"d{k}" for k in range(n)]], dynamo=False)
    return path, model


@pytest.fixture(scope="module")
def toy_isnet(tmp_path_factory):
    return export(tmp_path_factory.mktemp("isnet") / "toy.onnx", 64)


@pytest.mark.parametrize("exported", [64, 128])
def test_features_are_the_models_maps_at_strides_4_8_16(tmp_path, exported):
    """Batched crops in [0, 1] -> the model's maps of (x*255 - 128) / 256, image by image; an export for
    another side is resized to the crop's."""
    path, model = export(tmp_path / "m.onnx", exported)
    enc = IsNetEncoder(str(path), 64)
    assert enc.frozen and enc.feature_channels == [4, 8, 12] and enc.out_channels == 12
    assert enc.out_size(64) == 4
    x = torch.rand(3, 3, 64, 64)
    got = enc.features(x)
    with torch.no_grad():
        ref = model((x * 255 - 128) / 256)[2:]
    assert [tuple(g.shape) for g in got] == [(3, 4, 16, 16), (3, 8, 8, 8), (3, 12, 4, 4)]
    for g, r in zip(got, ref):
        np.testing.assert_allclose(g.numpy(), r.numpy(), atol=1e-4)
    assert torch.equal(enc(x), got[-1])
    twin = copy.deepcopy(enc)  # as benchmarks copy a network: the session is shared, not pickled
    assert twin.session is enc.session and torch.equal(twin(x), got[-1])
    assert enc.train().training is False  # frozen: always eval


def test_errors_name_the_field(tmp_path, monkeypatch):
    with pytest.raises(Bike8dError, match="model.isnet_model .*no such file"):
        IsNetEncoder(str(tmp_path / "missing.onnx"), 64)
    (tmp_path / "junk.onnx").write_bytes(b"not onnx")
    with pytest.raises(Bike8dError, match="model.isnet_model .*junk.onnx: not an ONNX model"):
        IsNetEncoder(str(tmp_path / "junk.onnx"), 64)
    cfg = load_config(None, [f"model.{k}={v}" for k, v in ISNET_MODEL.items()]
                      + [f"model.isnet_model={tmp_path / 'elsewhere.onnx'}"])
    with pytest.raises(Bike8dError, match="BIKE8D_ISNET_MODEL"):
        build_network(cfg.model)
    good, _ = export(tmp_path / "here.onnx", 64)
    monkeypatch.setenv("BIKE8D_ISNET_MODEL", str(good))  # a checkpoint trained on another machine
    assert build_network(cfg.model).encoder_k.feature_channels == [4, 8, 12]
    path, _ = export(tmp_path / "short.onnx", 64, with_stride_16=False)
    with pytest.raises(Bike8dError, match="no multi-channel output at stride 16"):
        IsNetEncoder(str(path), 64)
    cfg = load_config(None, [f"model.{k}={v}" for k, v in ISNET_MODEL.items()] + ["model.encoder_t=vgg"])
    with pytest.raises(Bike8dError, match="model.encoder_t: unknown encoder 'vgg'"):
        build_network(cfg.model)


def _config(toy_isnet, tmp_path, **train_kw):
    sets = [f"model.{k}={v}" for k, v in ISNET_MODEL.items()] + [f"model.isnet_model={toy_isnet[0]}"]
    train_sets = {"epochs": 1, "batch_size": 4, "real_every": 2, "progress": False, "num_workers": 0,
                  "threads": 1, "frozen_samples": 10, "frozen_real_passes": 2, **train_kw}
    return load_config(None, sets + [f"train.{k}={v}" for k, v in train_sets.items()])


def test_training_over_encoded_samples_resumes_from_its_shards(toy_isnet, synthetic_set, real_set, tmp_path):
    """The frozen encoder's maps are computed once an item and kept: a second run over the same shards
    never calls the encoder and sees the same items; the checkpoint leaves the frozen encoder out."""
    cfg = _config(toy_isnet, tmp_path)
    metrics = train(cfg, synthetic_set, str(tmp_path / "run"), real=real_set)
    assert metrics["n"] > 0 and metrics["mae"]["theta_y"] is not None
    shards = sorted((tmp_path / "run" / "encoded" / "train").glob("*.pt"))
    assert len(shards) == 1 and (tmp_path / "run" / "encoded" / "real").is_dir()
    tensors, _ = read_checkpoint(tmp_path / "run" / "best.safetensors")
    assert not [k for k in tensors if k.startswith("model.encoder_k.")]
    assert [k for k in tensors if k.startswith("model.encoder_t.")]  # the trained translation encoder

    class NoEncoder:
        def features(self, x):
            raise AssertionError("the shards should have been read")

    from bike8d.data.loader import SyntheticDataset, load_split

    _, samples = load_split(synthetic_set, "train", synthetic=True)
    ds = SyntheticDataset(samples, synthetic_set, 64, cfg.model.image_size, augment=True)
    folder = tmp_path / "run" / "encoded" / "train"
    key = {k: v for k, v in json.loads((folder / "key.json").read_text()).items() if k not in ("n", "seed")}
    again = EncodedSamples(ds, NoEncoder(), 10, cfg.train.seed, folder, key=key)
    first = torch.load(shards[0], weights_only=True)
    assert len(again) == 10 and torch.equal(again[(3, 99)]["crop"], first[3]["crop"])
    assert again[3]["feats_k"][0].dtype == torch.float32 and first[3]["feats_k"][0].dtype == torch.float16
    other = _config(toy_isnet, tmp_path, clutter=0.5)
    with pytest.raises(Bike8dError, match="encoded with other settings"):
        train(other, synthetic_set, str(tmp_path / "run"), real=real_set, resume=True)


def test_frozen_samples_need_a_frozen_encoder(toy_isnet, synthetic_set, tmp_path):
    cfg = _config(toy_isnet, tmp_path)
    cfg.model.encoder, cfg.model.encoder_t = "conv", ""
    with pytest.raises(Bike8dError, match="train.frozen_samples: model.encoder .conv. has no frozen part"):
        train(cfg, synthetic_set, str(tmp_path / "bad"))


def test_init_from_another_crop_encoder_loads_what_matches(toy_isnet, synthetic_set, tmp_path):
    """train.init from a conv network into an isnet one: every tensor of the same name and shape (the
    translation encoder, the heads) is the checkpoint's; another difference is still refused."""
    conv_model = {k: v for k, v in {**ISNET_MODEL, "encoder": "conv"}.items() if k != "encoder_t"}
    loop = ["train.epochs=1", "train.batch_size=4", "train.progress=false", "train.num_workers=0",
            "train.max_steps=1"]
    conv = load_config(None, [f"model.{k}={v}" for k, v in conv_model.items()] + loop)
    train(conv, synthetic_set, str(tmp_path / "conv"))
    src, _ = read_checkpoint(tmp_path / "conv" / "last.safetensors")
    cfg = _config(toy_isnet, tmp_path, init=str(tmp_path / "conv" / "last.safetensors"), max_steps=1,
                  lr=1e-12, warmup_steps=0, frozen_samples=4)
    train(cfg, synthetic_set, str(tmp_path / "ft"))
    got, _ = read_checkpoint(tmp_path / "ft" / "last.safetensors")
    same = [k for k in got if k in src and got[k].shape == src[k].shape and k.startswith("model.")
            and got[k].is_floating_point() and "running_" not in k]
    assert any(k.startswith("model.encoder_t.") for k in same)
    assert any(k.startswith("model.dec_r.") for k in same)
    assert all(torch.allclose(got[k], src[k], atol=1e-6) for k in same)
    w = "model.adaptor_k.net.0.conv1.weight"  # reads the new encoder's maps: fresh, not zero-padded
    assert got[w].shape != src[w].shape and got[w].abs().sum() > 0
    assert not torch.equal(got[w][:, : src[w].shape[1]], src[w])
    wider = _config(toy_isnet, tmp_path, init=str(tmp_path / "conv" / "last.safetensors"))
    wider.model.head_hidden = 7
    with pytest.raises(Bike8dError, match="model config differs in .*head_hidden"):
        train(wider, synthetic_set, str(tmp_path / "bad"))


def test_conv_isnet_starts_as_the_conv_network_and_trains_over_encoded_maps(
        toy_isnet, synthetic_set, real_set, tmp_path):
    """conv+isnet from a conv checkpoint: IS-Net's maps join with zero weights, so the outputs are the
    checkpoint's exactly; then it trains over encoded maps (the conv part on the kept crops)."""
    from bike8d.model.checkpoint import load_model
    from bike8d.train import init_weights

    conv_model = {k: v for k, v in {**ISNET_MODEL, "encoder": "conv"}.items() if k != "encoder_t"}
    loop = ["train.epochs=1", "train.batch_size=4", "train.progress=false", "train.num_workers=0",
            "train.max_steps=2"]
    train(load_config(None, [f"model.{k}={v}" for k, v in conv_model.items()] + loop), synthetic_set,
          str(tmp_path / "conv"))
    ref, _ = load_model(tmp_path / "conv" / "last.safetensors")
    cfg = _config(toy_isnet, tmp_path, init=str(tmp_path / "conv" / "last.safetensors"), max_steps=2)
    cfg.model.encoder = "conv+isnet"
    net = build_network(cfg.model, ref.kappa_mu)
    assert isinstance(net.encoder_k, ConvFrozenEncoder) and net.encoder_k.feature_channels == [12, 24, 28]
    init_weights(net, cfg.model, str(tmp_path / "conv" / "last.safetensors"))
    assert_same_function(ref, net.eval(), 3, frozen_maps=True)
    train(cfg, synthetic_set, str(tmp_path / "fused"), real=real_set)
    got, _ = read_checkpoint(tmp_path / "fused" / "last.safetensors")
    src, _ = read_checkpoint(tmp_path / "conv" / "last.safetensors")
    w = "model.adaptor_k.net.0.conv1.weight"
    assert got[w].shape[1] == src[w].shape[1] + 12
    assert got[w][:, 16:].abs().sum() > 0  # the weights on IS-Net's maps were learnt
    assert not torch.equal(got["model.encoder_k.stem.0.weight"], src["model.encoder_k.stem.0.weight"])
    with pytest.raises(Bike8dError, match="conv_widths .* must give strides"):
        cfg.model.conv_widths, cfg.model.conv_blocks = [8, 16], [1, 1]
        build_network(cfg.model)
