import pytest
import torch

from bike8d.model import sam
from tests.model.toydata import CKPT_SIZE, TINY_VIT, make_real_set, make_synthetic_set


@pytest.fixture(scope="session")
def synthetic_set(tmp_path_factory) -> str:
    return make_synthetic_set(tmp_path_factory.mktemp("synth"), n=24)


@pytest.fixture(scope="session")
def real_set(tmp_path_factory) -> str:
    return make_real_set(tmp_path_factory.mktemp("real"), n=8)


@pytest.fixture(scope="session")
def tiny_checkpoint(tmp_path_factory):
    torch.manual_seed(0)
    vit = sam.build_vit(CKPT_SIZE, TINY_VIT)
    for p in vit.parameters():  # non-trivial values everywhere (rel-pos tables start at zero)
        p.data.normal_(0, 0.02)
    sd = {f"image_encoder.{k}": v for k, v in vit.state_dict().items()}
    sd["prompt_encoder.pe_layer.positional_encoding_gaussian_matrix"] = torch.randn(2, 128)
    sd["mask_decoder.iou_token.weight"] = torch.randn(1, 256)
    path = tmp_path_factory.mktemp("sam") / "sam_tiny.pth"
    torch.save(sd, path)
    return path, vit
