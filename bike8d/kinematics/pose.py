"""The 8D pose (SPEC §2): parameter order, domains, normalisation, parsing.

A pose is a tensor or array (..., 8) in `PARAMS` order, angles in degrees, lengths in metres,
or a dict with the 8 named parameters (files, JSON, CLI).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import torch

from bike8d.errors import Bike8dError

PARAMS: tuple[str, ...] = ("theta_p", "theta_s", "theta_x", "theta_y", "theta_z", "t_x", "t_y", "t_z")
NUM_PARAMS = len(PARAMS)
THETA_P, THETA_S, THETA_X, THETA_Y, THETA_Z, T_X, T_Y, T_Z = range(NUM_PARAMS)
ANGLE_PARAMS = frozenset(PARAMS[:5])
ARTICULATION = (THETA_P, THETA_S)
ROTATION = (THETA_X, THETA_Y, THETA_Z)
TRANSLATION = (T_X, T_Y, T_Z)

# SPEC §2 domains: (low, high). theta_p and theta_y are periodic, [low, high).
DOMAINS: dict[str, tuple[float, float]] = {
    "theta_p": (-180.0, 180.0),
    "theta_s": (-90.0, 90.0),
    "theta_x": (-5.0, 5.0),
    "theta_y": (-180.0, 180.0),
    "theta_z": (-5.0, 5.0),
    "t_x": (-1.0, 1.0),
    "t_y": (-0.5, 0.5),
    "t_z": (-5.0, 2.0),
}
PERIODIC = frozenset({"theta_p", "theta_y"})
PERIODIC_INDEX = [PARAMS.index(p) for p in sorted(PERIODIC)]  # their positions in a pose (..., 8)
DOMAIN_LOW = np.array([DOMAINS[p][0] for p in PARAMS])
DOMAIN_HIGH = np.array([DOMAINS[p][1] for p in PARAMS])
DOMAIN_CENTRE = (DOMAIN_LOW + DOMAIN_HIGH) / 2
DOMAIN_HALF = (DOMAIN_HIGH - DOMAIN_LOW) / 2


def wrap_deg(a):
    """Wrap angles (degrees) to [-180, 180). Works on floats, numpy arrays and tensors."""
    return (a + 180.0) % 360.0 - 180.0


# mirror_pose: the sign each parameter takes and the turn (degrees) added to it
_MIRROR_SIGN = np.array([1.0, -1.0, -1.0, -1.0, -1.0, -1.0, 1.0, 1.0])
_MIRROR_TURN = np.array([180.0, 0.0, 0.0, 180.0, 0.0, 0.0, 0.0, 0.0])


def mirror_pose(pose):
    """The pose (..., 8) of the mirror image of a bicycle, in the world mirrored by x -> -x
    (geometry.camera.MIRROR M: the world of an image flipped left-right). An involution.

    The mirror image M X of a posed bicycle is again a bicycle, the mirror of the body frame M_b (z -> -z)
    trading its left and right parts (keypoints permuted by kinematics.keypoints.FLIP_PERMUTATION):
    body rotation M R M_b = Rz(-theta_z) Ry(180 - theta_y) Rx(-theta_x); steering about an axis in the
    plane of symmetry turns the other way (-theta_s); the crank axis is normal to that plane, so the crank
    keeps its angle, but the pedal now on the right is the old left one, half a turn on (theta_p + 180);
    T -> M T. Angles come back wrapped to [-180, 180)."""
    sign, turn = _MIRROR_SIGN, _MIRROR_TURN
    if isinstance(pose, torch.Tensor):
        sign, turn = pose.new_tensor(sign), pose.new_tensor(turn)
    out = pose * sign + turn
    out[..., PERIODIC_INDEX] = wrap_deg(out[..., PERIODIC_INDEX])
    return out


def normalise(pose: torch.Tensor) -> torch.Tensor:
    """Map a pose (..., 8) to [-1, 1] per parameter by its SPEC domain."""
    c = pose.new_tensor(DOMAIN_CENTRE)
    h = pose.new_tensor(DOMAIN_HALF)
    return (pose - c) / h


def denormalise(x: torch.Tensor) -> torch.Tensor:
    """Inverse of `normalise`: (..., 8) in [-1, 1] -> degrees and metres."""
    return x * x.new_tensor(DOMAIN_HALF) + x.new_tensor(DOMAIN_CENTRE)


def pose_to_dict(pose) -> dict[str, float]:
    """A single pose (8,) -> {name: float}."""
    p = np.asarray(pose, dtype=float).reshape(NUM_PARAMS)
    return {k: float(v) for k, v in zip(PARAMS, p)}


def pose_from_dict(d: Mapping[str, float], *, where: str = "pose", fill_missing: bool = False) -> np.ndarray:
    """{name: value} -> (8,) float64 array in PARAMS order.

    Unknown names, missing names (unless `fill_missing`, then 0) and non-finite values raise
    Bike8dError naming `where` and the parameter.
    """
    unknown = sorted(set(d) - set(PARAMS))
    if unknown:
        raise Bike8dError(f"{where}: unknown pose parameter(s) {unknown}; expected {list(PARAMS)}")
    out = np.zeros(NUM_PARAMS)
    for i, k in enumerate(PARAMS):
        if k not in d:
            if fill_missing:
                continue
            raise Bike8dError(f"{where}: missing pose parameter {k!r}")
        try:
            v = float(d[k])
        except (TypeError, ValueError):
            raise Bike8dError(f"{where}: {k}={d[k]!r} is not a number") from None
        if not np.isfinite(v):
            raise Bike8dError(f"{where}: {k}={v} is not finite")
        out[i] = v
    return out


def parse_pose(text: str) -> np.ndarray:
    """Parse the CLI form 'theta_p=10,theta_s=-5,t_z=1' -> (8,); missing parameters are 0."""
    d: dict[str, str] = {}
    for item in filter(None, (s.strip() for s in text.split(","))):
        if "=" not in item:
            raise Bike8dError(f"--pose: {item!r} is not NAME=VALUE (names: {', '.join(PARAMS)})")
        k, v = (s.strip() for s in item.split("=", 1))
        if k in d:
            raise Bike8dError(f"--pose: parameter {k!r} given twice")
        d[k] = v
    return pose_from_dict(d, where="--pose", fill_missing=True)


def sample_uniform(rng: np.random.Generator, n: int) -> np.ndarray:
    """n poses uniform in the SPEC domains -> (n, 8); periodic ones in [low, high)."""
    return rng.uniform(DOMAIN_LOW, DOMAIN_HIGH, size=(n, NUM_PARAMS))
