"""The SAM ViT encoder loader, on small checkpoints saved here in the official layout."""

import pytest
import torch

from bike8d.errors import Bike8dError
from bike8d.model import sam
from bike8d.model.encoders import SamEncoder
from tests.model.toydata import CKPT_SIZE, TINY_VIT


def test_loads_official_layout_bit_exact(tiny_checkpoint):
    path, vit = tiny_checkpoint
    loaded = sam.load_image_encoder(path, CKPT_SIZE, TINY_VIT)
    for (k, a), (k2, b) in zip(vit.state_dict().items(), loaded.state_dict().items()):
        assert k == k2 and torch.equal(a, b), k
    x = torch.randn(1, 3, CKPT_SIZE, CKPT_SIZE)
    assert torch.allclose(vit(x), loaded(x), atol=1e-6)


def test_other_image_size_interpolates_position_tables(tiny_checkpoint):
    path, vit = tiny_checkpoint
    small = sam.load_image_encoder(path, 32, TINY_VIT)
    assert small.pos_embed.shape == (1, 2, 2, 32)
    assert small.blocks[1].attn.rel_pos_h.shape == (3, 16)  # global block: 2 * 2 - 1
    assert small.blocks[0].attn.rel_pos_h.shape == vit.blocks[0].attn.rel_pos_h.shape  # windowed: unchanged
    assert small(torch.randn(2, 3, 32, 32)).shape == (2, 256, 2, 2)
    # a constant position table stays constant under interpolation
    assert torch.allclose(
        sam._resize_tensor("pos_embed", torch.ones(1, 4, 4, 8), (1, 2, 2, 8)), torch.ones(1, 2, 2, 8)
    )


def test_encoder_preprocesses_like_sam_and_is_frozen(tiny_checkpoint):
    path, vit = tiny_checkpoint
    enc = SamEncoder(str(path), CKPT_SIZE, TINY_VIT)
    enc.train()
    assert not enc.training and not any(p.requires_grad for p in enc.parameters())
    x = torch.rand(2, 3, 32, 32)
    want = (x * 255 - torch.tensor(sam.PIXEL_MEAN).view(1, 3, 1, 1)) / torch.tensor(sam.PIXEL_STD).view(
        1, 3, 1, 1
    )
    want = torch.nn.functional.interpolate(
        want, size=(CKPT_SIZE, CKPT_SIZE), mode="bilinear", align_corners=False
    )
    got = enc(x)
    assert got.shape == (2, 256, 4, 4) and not got.requires_grad
    assert torch.allclose(got, vit.eval()(want), atol=1e-5)


def test_missing_checkpoint_names_path_and_layout(tmp_path):
    p = tmp_path / "nope" / "sam_vit_b_01ec64.pth"
    with pytest.raises(Bike8dError, match=r"nope/sam_vit_b_01ec64\.pth not found.*image_encoder"):
        sam.load_image_encoder(p)


def test_wrong_files_are_clear_errors(tmp_path, tiny_checkpoint):
    junk = tmp_path / "junk.pth"
    junk.write_bytes(b"not a checkpoint")
    with pytest.raises(Bike8dError, match="junk.pth: cannot be read"):
        sam.load_image_encoder(junk)
    other = tmp_path / "other.pth"
    torch.save({"backbone.weight": torch.zeros(3)}, other)
    with pytest.raises(Bike8dError, match=r"other.pth: no 'image_encoder\.\*' keys"):
        sam.load_image_encoder(other)
    path, _ = tiny_checkpoint
    with pytest.raises(Bike8dError, match="keys do not match"):  # tiny checkpoint given to ViT-b
        sam.load_image_encoder(path, 1024)
    wider = dict(TINY_VIT, embed_dim=48)
    with pytest.raises(
        Bike8dError, match=r"image_encoder\.\S+ has shape \(.*32\), expected \(.*48\) for this ViT"
    ):
        sam.load_image_encoder(path, CKPT_SIZE, wider)


def test_vit_b_hyper_parameters():
    vit = sam.build_vit(1024, device="meta")
    assert vit.pos_embed.shape == (1, 64, 64, 768) and len(vit.blocks) == 12
    assert [i for i, b in enumerate(vit.blocks) if b.window_size == 0] == [2, 5, 8, 11]
    assert sum(p.numel() for p in vit.parameters()) == pytest.approx(89.67e6, rel=0.01)
