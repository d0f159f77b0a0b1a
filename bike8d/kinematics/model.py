"""BicycleModel: the parametric bicycle as a thin module over the pure `repose` (SPEC §3)."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from bike8d.kinematics.articulation import heading, repose


@dataclass
class BicycleOutput:
    canonical: torch.Tensor  # (B, 11, 3) body frame, zero articulation
    keypoints_3d: torch.Tensor  # (B, 11, 3) world
    heading: torch.Tensor  # (B, 3) world unit vector


class BicycleModel(nn.Module):
    """Holds the mean canonical keypoints kappa_mu (a buffer) and reposes kappa_mu + delta.

    The pose is an input, never a parameter.
    """

    def __init__(self, mean_canonical: torch.Tensor):
        super().__init__()
        if tuple(mean_canonical.shape) != (11, 3):
            raise ValueError(f"mean_canonical: expected shape (11, 3), got {tuple(mean_canonical.shape)}")
        self.register_buffer("mean_canonical", mean_canonical.float().clone())

    def forward(self, pose: torch.Tensor, delta: torch.Tensor | None = None) -> BicycleOutput:
        """pose (B, 8), delta (B, 11, 3) residuals to kappa_mu or None."""
        kc = self.mean_canonical.expand(pose.shape[0], -1, -1)
        if delta is not None:
            kc = kc + delta
        return BicycleOutput(canonical=kc, keypoints_3d=repose(kc, pose), heading=heading(kc, pose))
