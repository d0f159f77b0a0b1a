"""numpy access to the torch geometry: numpy in -> float64 torch -> numpy out."""

from __future__ import annotations

import functools

import numpy as np
import torch


def numpy_compatible(fn):
    """Let a torch function take numpy arrays (or lists): they run in float64 and come back as numpy.

    Tensors pass through unchanged, so the torch path stays differentiable.
    """

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        if any(isinstance(a, torch.Tensor) for a in (*args, *kwargs.values())):
            return fn(*args, **kwargs)
        conv = lambda a: torch.from_numpy(np.array(a, dtype=np.float64)) if _is_arraylike(a) else a
        out = fn(*(conv(a) for a in args), **{k: conv(v) for k, v in kwargs.items()})
        return _to_numpy(out)

    return wrapper


def _is_arraylike(a) -> bool:
    return isinstance(a, np.ndarray | list | tuple) and not isinstance(a, str)


def _to_numpy(out):
    if isinstance(out, torch.Tensor):
        return out.detach().cpu().numpy()
    if isinstance(out, tuple):
        return tuple(_to_numpy(o) for o in out)
    if isinstance(out, dict):
        return {k: _to_numpy(v) for k, v in out.items()}
    return out


def check_shape(x: torch.Tensor, tail: tuple[int, ...], name: str) -> None:
    """Raise ValueError unless x has shape (..., *tail)."""
    if x.ndim < len(tail) or tuple(x.shape[x.ndim - len(tail):]) != tail:
        want = "(..., " + ", ".join(map(str, tail)) + ")"
        raise ValueError(f"{name}: expected shape {want}, got {tuple(x.shape)}")
