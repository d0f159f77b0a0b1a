"""The frozen SAM ViT image encoder (Kirillov et al. 2023) and its checkpoint loader.

`segment_anything/__init__.py` imports torchvision (for its predictor), which is not installed here,
so the package is never imported: its `modeling` folder is loaded as a private package of its own,
`image_encoder.py` and `common.py` only.

Checkpoints use the official layout (`sam_vit_b_01ec64.pth`): a torch-saved state dict of the whole
SAM model whose image-encoder weights are the keys `image_encoder.*`. Other image sizes than the
checkpoint's (1024) interpolate the absolute position embedding (bicubic) and the relative position
tables of the global-attention blocks (linear, as SAM's own `get_rel_pos` does).
"""

from __future__ import annotations

import functools
import importlib
import importlib.util
import os
import sys
import types
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from bike8d.errors import Bike8dError

PREFIX = "image_encoder."
PATCH_SIZE = 16
CHECKPOINT_IMAGE_SIZE = 1024
# SAM's ViT-b (segment_anything/build_sam.py, build_sam_vit_b).
VIT_B = {"embed_dim": 768, "depth": 12, "num_heads": 12, "global_attn_indexes": (2, 5, 8, 11)}
VIT_FIXED = {
    "patch_size": PATCH_SIZE,
    "mlp_ratio": 4.0,
    "out_chans": 256,
    "qkv_bias": True,
    "use_rel_pos": True,
    "window_size": 14,
}
PIXEL_MEAN = (123.675, 116.28, 103.53)  # SAM's preprocessing, on 0..255 RGB
PIXEL_STD = (58.395, 57.12, 57.375)
_PRIVATE_PACKAGE = "_bike8d_sam_modeling"


@functools.cache
def image_encoder_class() -> type[nn.Module]:
    """segment_anything.modeling.image_encoder.ImageEncoderViT, imported without the package __init__."""
    spec = importlib.util.find_spec("segment_anything")
    if spec is None or not spec.submodule_search_locations:
        raise Bike8dError("encoder sam_vit_b needs the segment-anything package (pip install 'bike8d[sam]')")
    modeling = Path(next(iter(spec.submodule_search_locations))) / "modeling"
    if _PRIVATE_PACKAGE not in sys.modules:
        pkg = types.ModuleType(_PRIVATE_PACKAGE)
        pkg.__path__ = [str(modeling)]
        sys.modules[_PRIVATE_PACKAGE] = pkg
    return importlib.import_module(f"{_PRIVATE_PACKAGE}.image_encoder").ImageEncoderViT


def build_vit(
    image_size: int, vit: dict | None = None, device: str | torch.device | None = None
) -> nn.Module:
    """An ImageEncoderViT for square inputs of `image_size` px (multiple of 16); `vit`: VIT_B default."""
    if image_size % PATCH_SIZE:
        raise Bike8dError(f"sam image_size={image_size} must be a multiple of {PATCH_SIZE}")
    kw = {**VIT_FIXED, **(vit or VIT_B)}
    with torch.device(device or "cpu"):
        return image_encoder_class()(
            img_size=image_size, norm_layer=functools.partial(nn.LayerNorm, eps=1e-6), **kw
        )


def _resize_tensor(name: str, t: torch.Tensor, shape: tuple[int, ...]) -> torch.Tensor:
    """Interpolate a position table of another image size to `shape`; others pass unchanged."""
    if tuple(t.shape) == shape:
        return t
    if name == "pos_embed" and t.ndim == 4 and t.shape[-1] == shape[-1]:  # (1, h, w, C)
        x = F.interpolate(t.permute(0, 3, 1, 2).float(), size=shape[1:3], mode="bicubic", align_corners=False)
        return x.permute(0, 2, 3, 1).to(t.dtype)
    if name.endswith(("rel_pos_h", "rel_pos_w")) and t.ndim == 2 and t.shape[1] == shape[1]:  # (L, C)
        x = F.interpolate(t.T[None].float(), size=shape[0], mode="linear")
        return x[0].T.to(t.dtype)
    return t


def load_image_encoder(
    path: str | os.PathLike, image_size: int = CHECKPOINT_IMAGE_SIZE, vit: dict | None = None
) -> nn.Module:
    """Build the ViT and load its weights from a SAM checkpoint (keys 'image_encoder.*').

    Raises Bike8dError naming the path and what was expected when the file is missing, unreadable, has
    no image-encoder keys, lacks or adds keys, or holds a tensor of another shape than this ViT's.
    """
    path = Path(path).expanduser()
    want = (
        "a SAM checkpoint in the official sam_vit_b_01ec64.pth layout "
        "(a state dict with 'image_encoder.*' keys)"
    )
    if not path.is_file():
        raise Bike8dError(
            f"SAM checkpoint {path} not found; expected {want} (set model.sam_checkpoint in the config)"
        )
    try:
        sd = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - any unreadable file is the same user error
        raise Bike8dError(
            f"SAM checkpoint {path}: cannot be read ({type(e).__name__}: {e}); expected {want}"
        ) from None
    if isinstance(sd, dict) and "model" in sd and isinstance(sd["model"], dict):
        sd = sd["model"]
    if not isinstance(sd, dict):
        raise Bike8dError(f"SAM checkpoint {path}: holds a {type(sd).__name__}; expected {want}")
    enc = {k[len(PREFIX) :]: v for k, v in sd.items() if isinstance(k, str) and k.startswith(PREFIX)}
    if not enc:
        raise Bike8dError(f"SAM checkpoint {path}: no '{PREFIX}*' keys; expected {want}")
    model = build_vit(image_size, vit, device="meta")  # shapes only, no memory
    expected = {k: tuple(v.shape) for k, v in model.state_dict().items()}
    missing, extra = sorted(set(expected) - set(enc)), sorted(set(enc) - set(expected))
    if missing or extra:
        raise Bike8dError(
            f"SAM checkpoint {path}: image-encoder keys do not match the ViT "
            f"(missing {missing[:3]}{'...' if len(missing) > 3 else ''}, "
            f"unexpected {extra[:3]}{'...' if len(extra) > 3 else ''})"
        )
    for k, shape in expected.items():
        enc[k] = _resize_tensor(k.rsplit(".", 1)[-1] if k == "pos_embed" else k, enc[k], shape)
        if tuple(enc[k].shape) != shape:
            raise Bike8dError(
                f"SAM checkpoint {path}: {PREFIX}{k} has shape {tuple(enc[k].shape)}, "
                f"expected {shape} for this ViT"
            )
    model.load_state_dict({k: v.float().contiguous() for k, v in enc.items()}, assign=True)
    return model
