"""A tiny random network (saved and loaded as a checkpoint, like a user's) and photo folders."""

import numpy as np
import pytest
import torch
from PIL import Image

from bike8d.model.checkpoint import save_checkpoint
from bike8d.model.config import NetworkConfig, update
from bike8d.model.network import build_network
from bike8d.predictor import Predictor
from tests.model.toydata import BASE_KEYPOINTS, TINY_MODEL


@pytest.fixture(scope="session")
def tiny_predictor(tmp_path_factory) -> Predictor:
    torch.manual_seed(0)
    kappa_mu = torch.tensor(BASE_KEYPOINTS, dtype=torch.float32)
    net = build_network(update(NetworkConfig(), TINY_MODEL, "test"), kappa_mu)
    path = tmp_path_factory.mktemp("model") / "tiny.safetensors"
    save_checkpoint(path, net, {"model": TINY_MODEL})
    return Predictor.from_checkpoint(path)


def write_photo(path, size=(160, 120), seed=0) -> None:
    """A random RGB photo (width, height) in the format its suffix says."""
    a = np.random.default_rng(seed).integers(0, 255, (size[1], size[0], 3), dtype=np.uint8)
    Image.fromarray(a).save(path)


@pytest.fixture
def photos(tmp_path):
    """DIR with a.jpg (160 x 120), b.png (200 x 100) and a text file; DIR's parent holds a secret photo."""
    d = tmp_path / "photos"
    d.mkdir()
    write_photo(d / "a.jpg")
    write_photo(d / "b.png", (200, 100), seed=1)
    (d / "notes.txt").write_text("not a photo")
    write_photo(tmp_path / "secret.jpg", seed=2)
    return d
