"""Checkpoints: one safetensors file, written atomically, that alone rebuilds its model.

Tensors: "model.<state-dict key>" (frozen encoders left out: they are rebuilt from their own weights
file named in the config), optionally "optim.<param index>.<name>" (Adam state) and "rng.torch".
Metadata (JSON strings): format, config (the full run config), kappa_mu (11 x 3, body frame, metres),
state (training counters), optim_groups (optimizer hyper-parameters).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import torch
from safetensors import SafetensorError, safe_open
from safetensors.torch import load_file, save_file

from bike8d.atomic import atomic_path
from bike8d.errors import Bike8dError
from bike8d.model.config import network_differences, to_dict, update
from bike8d.model.network import Bike8dNet, NetworkConfig, build_network

FORMAT = "bike8d-checkpoint-1"
BEST, LAST = "best.safetensors", "last.safetensors"
HALF = (torch.float16, torch.bfloat16)  # weights stored so are read back as float32
WEIGHTS_DIR = Path(__file__).resolve().parent.parent / "weights"  # the models shipped in the package
DEFAULT_WEIGHTS = "default.safetensors"


def default_weights() -> Path:
    """The default model shipped in the package (weights only; provenance in default.json beside it)."""
    return WEIGHTS_DIR / DEFAULT_WEIGHTS


def shipped_models() -> list[str]:
    """The names of the models shipped in the package ("default", "wild", ...): NAME.safetensors in
    bike8d/weights/, NAME.json its provenance."""
    return sorted(p.stem for p in WEIGHTS_DIR.glob("*.safetensors"))


def shipped_weights(name: str) -> Path:
    """The weights file of the shipped model `name`."""
    return WEIGHTS_DIR / f"{name}.safetensors"


def save_checkpoint(
    path: str | os.PathLike,
    model: Bike8dNet,
    config: dict,
    *,
    optimizer=None,
    state: dict | None = None,
    rng: bool = False,
    dtype: torch.dtype | None = None,
) -> None:
    """Write model weights (+ optimizer state, RNG, counters) to `path` atomically. dtype: store the
    floating-point weights so (torch.float16 halves a shipped file; read_checkpoint reads them back as
    float32); None: as they are."""
    path = Path(path)
    frozen = model.frozen_prefixes()
    cast = (lambda v: v.to(dtype) if dtype is not None and v.is_floating_point() else v)
    tensors = {
        f"model.{k}": cast(v.detach().cpu()).contiguous()
        for k, v in model.state_dict().items()
        if not k.startswith(frozen)
    }
    extra = {}
    if optimizer is not None:
        sd = optimizer.state_dict()
        for i, st in sd["state"].items():
            for k, v in st.items():
                tensors[f"optim.{i}.{k}"] = torch.as_tensor(v).detach().cpu().contiguous()
        extra["optim_groups"] = json.dumps(sd["param_groups"])
    if rng:
        tensors["rng.torch"] = torch.get_rng_state()
    _write(path, tensors, config, model.kappa_mu.tolist(), state or {}, extra)


def _write(path, tensors: dict, config: dict, kappa_mu: list, state: dict, extra: dict | None = None) -> dict:
    """The checkpoint file: tensors and the metadata of FORMAT, atomically. -> the metadata written."""
    meta = {
        "format": FORMAT,
        "config": json.dumps(config),
        "kappa_mu": json.dumps(kappa_mu),
        "state": json.dumps(state),
        **(extra or {}),
    }
    with atomic_path(Path(path)) as tmp:
        save_file(tensors, tmp, metadata=meta)
    return meta


def resolve(path: str | os.PathLike) -> Path:
    """A checkpoint file, a run folder (-> its best checkpoint, else its last), or the name of a shipped
    model (shipped_models) where no such file or folder exists."""
    p = Path(path)
    if not p.exists() and str(path) in shipped_models():
        return shipped_weights(str(path))
    if p.is_dir():
        for name in (BEST, LAST):
            if (p / name).is_file():
                return p / name
        raise Bike8dError(f"run folder {p} has no {BEST} or {LAST}")
    if not p.is_file():
        raise Bike8dError(f"checkpoint {p} not found (nor a shipped model: {', '.join(shipped_models())})")
    return p


def read_checkpoint(path: str | os.PathLike) -> tuple[dict[str, torch.Tensor], dict]:
    """-> (tensors, metadata with JSON fields decoded)."""
    p = resolve(path)
    try:
        tensors = {k: v.float() if v.dtype in HALF else v for k, v in load_file(str(p)).items()}
        with safe_open(str(p), "pt") as f:
            meta = dict(f.metadata() or {})
    except (SafetensorError, OSError) as e:
        raise Bike8dError(f"checkpoint {p}: not a readable safetensors file ({e})") from None
    if meta.get("format") != FORMAT:
        raise Bike8dError(f"checkpoint {p}: format {meta.get('format')!r}, expected {FORMAT!r}")
    for k in ("config", "kappa_mu", "state", "optim_groups"):
        if k in meta:
            meta[k] = json.loads(meta[k])
    meta["path"] = str(p)
    return tensors, meta


def model_config(meta: dict) -> NetworkConfig:
    """The network config of a checkpoint's metadata (read_checkpoint)."""
    return update(NetworkConfig(), meta["config"].get("model", {}), f"checkpoint {meta['path']}: model")


def load_model(path: str | os.PathLike, device: str | torch.device = "cpu") -> tuple[Bike8dNet, dict]:
    """Rebuild the network of a checkpoint and load its weights. -> (model in eval mode, metadata)."""
    tensors, meta = read_checkpoint(path)
    model = build_network(model_config(meta), torch.tensor(meta["kappa_mu"]))
    load_weights(model, tensors, meta["path"])
    return model.to(device).eval(), meta


def model_state(tensors: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """The network's state dict in a checkpoint's tensors (their "model." keys, the prefix dropped)."""
    return {k[len("model.") :]: v for k, v in tensors.items() if k.startswith("model.")}


def load_weights(model: Bike8dNet, tensors: dict[str, torch.Tensor], where: str) -> None:
    sd = model_state(tensors)
    missing, unexpected = model.load_state_dict(sd, strict=False)
    missing = [k for k in missing if not k.startswith(model.frozen_prefixes())]
    if missing or unexpected:
        raise Bike8dError(
            f"checkpoint {where}: weights do not match the network of its config "
            f"(missing {missing[:3]}, unexpected {unexpected[:3]})"
        )


def blend_checkpoints(
    path_a: str | os.PathLike, path_b: str | os.PathLike, weight: float, out: str | os.PathLike
) -> dict:
    """Write the checkpoint whose weights are (1 - weight) * A + weight * B, for two trainings of one network.

    Weight-space interpolation between a model and its fine-tuned descendant (Wortsman et al. 2022,
    "Robust fine-tuning of zero-shot models"): weight 0 is A, 1 is B, between trades A's domain for B's.
    Floating-point tensors (batch-norm statistics included) are interpolated; integer ones (batch-norm
    counters) are B's. The config is B's, its test-time fit (model.fit_*) included; "state" records the
    blend. Refused unless both checkpoints build the same network (the model config but for the
    test-time fit, kappa_mu, tensor names and shapes). -> the written metadata.
    """
    if not 0.0 <= weight <= 1.0:
        raise Bike8dError(f"blend weight {weight}: must lie in [0, 1]")
    ta, ma = read_checkpoint(path_a)
    tb, mb = read_checkpoint(path_b)
    diff = sorted(network_differences(*(to_dict(model_config(m)) for m in (ma, mb))))  # B's fit is kept
    if diff:
        raise Bike8dError(f"cannot blend {ma['path']} and {mb['path']}: their model configs differ in {diff}")
    if ma["kappa_mu"] != mb["kappa_mu"]:
        raise Bike8dError(f"cannot blend {ma['path']} and {mb['path']}: their kappa_mu differ")
    sa, sb = model_state(ta), model_state(tb)
    bad = sorted(k for k in sa.keys() | sb.keys() if k not in sa or k not in sb or sa[k].shape != sb[k].shape)
    if bad:
        raise Bike8dError(f"cannot blend {ma['path']} and {mb['path']}: tensors differ: {bad[:3]}")
    tensors = {
        f"model.{k}": torch.lerp(sa[k], v, weight).contiguous() if v.is_floating_point() else v
        for k, v in sb.items()
    }
    return _write(out, tensors, mb["config"], mb["kappa_mu"],
                  {"blend": {"a": ma["path"], "b": mb["path"], "weight": weight}})


def load_optimizer(optimizer, tensors: dict[str, torch.Tensor], groups: list) -> None:
    state: dict = {}
    for k, v in tensors.items():
        if k.startswith("optim."):
            _, i, name = k.split(".", 2)
            state.setdefault(int(i), {})[name] = v
    optimizer.load_state_dict({"state": state, "param_groups": groups})
