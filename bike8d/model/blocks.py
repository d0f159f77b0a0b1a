"""Building blocks: residual conv blocks, adaptors (A_K, A_T), MLPs (L_K, L_T, heads), Dec_2DK."""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from bike8d.geometry.crop import cell_centres
from bike8d.kinematics.keypoints import FLIP_PAIRS, NUM_KEYPOINTS


class ResBlock(nn.Module):
    """conv3x3(stride)-BN-ReLU-conv3x3-BN plus a skip path (1x1 conv + BN if the shape changes), ReLU."""

    def __init__(self, cin: int, cout: int, stride: int = 1):
        super().__init__()
        self.conv1 = nn.Conv2d(cin, cout, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(cout)
        self.conv2 = nn.Conv2d(cout, cout, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(cout)
        self.skip = (
            nn.Identity()
            if (cin == cout and stride == 1)
            else nn.Sequential(nn.Conv2d(cin, cout, 1, stride, bias=False), nn.BatchNorm2d(cout))
        )
        self.relu = nn.ReLU(inplace=True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.relu(self.bn1(self.conv1(x)))
        y = self.bn2(self.conv2(y))
        return self.relu(y + self.skip(x))


class Adaptor(nn.Module):
    """A_K / A_T: trainable conv stages (BN, skip paths, ReLU) from an encoder latent to a flat vector.

    (B, cin, h, h) -> stride-2 ResBlocks while the side stays >= out_size -> adaptive average pool to
    out_size -> 1x1 conv + BN + ReLU to out_dim / out_size^2 channels -> (B, out_dim).
    """

    def __init__(self, cin: int, in_size: int, channels: int, out_size: int, out_dim: int):
        super().__init__()
        if out_dim % (out_size * out_size):
            raise ValueError(f"adaptor out_dim={out_dim} is not divisible by out_size^2={out_size**2}")
        n = max(0, math.floor(math.log2(max(in_size, 1) / out_size)))  # stride-2 stages, never below out_size
        layers: list[nn.Module] = []
        c = cin
        for _ in range(n):
            layers.append(ResBlock(c, channels, stride=2))
            c = channels
        if n == 0:
            layers.append(ResBlock(c, channels))
            c = channels
        layers += [
            nn.AdaptiveAvgPool2d(out_size),
            nn.Conv2d(c, out_dim // out_size**2, 1, bias=False),
            nn.BatchNorm2d(out_dim // out_size**2),
            nn.ReLU(inplace=True),
        ]
        self.net = nn.Sequential(*layers)
        self.out_dim = out_dim

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        return self.net(z).flatten(1)  # (B, out_dim)


def mlp(din: int, hidden: int, dout: int, dropout: float = 0.0, layers: int = 2) -> nn.Sequential:
    """Linear - ReLU - Dropout ... - Linear; `layers` linear layers in all."""
    mods: list[nn.Module] = []
    d = din
    for _ in range(layers - 1):
        mods += [nn.Linear(d, hidden), nn.ReLU(inplace=True)]
        if dropout > 0:
            mods.append(nn.Dropout(dropout))
        d = hidden
    mods.append(nn.Linear(d, dout))
    return nn.Sequential(*mods)


class MidStage(nn.Module):
    """L_K / L_T: (latent vector ++ 4 box numbers) -> linear layers with dropout -> f (B, feature_dim)."""

    def __init__(self, din: int, hidden: int, dout: int, dropout: float):
        super().__init__()
        self.net = nn.Sequential(
            nn.Linear(din, hidden),
            nn.ReLU(inplace=True),
            nn.Dropout(dropout),
            nn.Linear(hidden, dout),
            nn.ReLU(inplace=True),
            nn.Dropout(dropout),
        )

    def forward(self, z: torch.Tensor, box_info: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([z, box_info], 1))  # (B, dout)


class KeypointDecoder(nn.Module):
    """Dec_2DK: f_K -> linear -> 11 keypoint tokens -> one self-attention stage -> linear -> tanh.

    Returns (B, 11, 2) keypoints on I_b in normalised crop coordinates [-1, 1].
    """

    def __init__(self, din: int, token_dim: int, heads: int, dropout: float = 0.0):
        super().__init__()
        self.token_dim = token_dim
        self.proj = nn.Linear(din, NUM_KEYPOINTS * token_dim)
        self.embed = nn.Parameter(torch.randn(NUM_KEYPOINTS, token_dim) * 0.02)  # which keypoint a token is
        self.attn = nn.MultiheadAttention(token_dim, heads, dropout=dropout, batch_first=True)
        self.norm1 = nn.LayerNorm(token_dim)
        self.ffn = nn.Sequential(
            nn.Linear(token_dim, 2 * token_dim), nn.ReLU(inplace=True), nn.Linear(2 * token_dim, token_dim)
        )
        self.norm2 = nn.LayerNorm(token_dim)
        self.out = nn.Linear(token_dim, 2)

    def forward(self, f: torch.Tensor) -> torch.Tensor:
        t = self.proj(f).view(f.shape[0], NUM_KEYPOINTS, self.token_dim) + self.embed  # (B, 11, d)
        t = self.norm1(t + self.attn(t, t, t, need_weights=False)[0])
        t = self.norm2(t + self.ffn(t))
        return torch.tanh(self.out(t))  # (B, 11, 2)


class HeatmapKeypointDecoder(nn.Module):
    """Dec_2DK, spatial variant: encoder maps -> top-down path (x2 upsampling, plus the encoder's map
    of that resolution when it has one, as in a feature pyramid) -> 11 heatmaps -> spatial softmax ->
    expected position (integral regression, "soft-argmax").

    The token decoder reads the keypoints from f_K, a 256-vector after global pooling, which keeps
    where the bicycle is but blurs where its small parts are (on the CPU default the pedals stayed a
    crank length off). Heatmaps keep the image's layout, so a pedal is found where it is seen.
    Returns (B, 11, 2) in normalised crop coordinates (cell centres: within (-1, 1), like tanh).
    """

    def __init__(
        self, feature_channels: list[int], channels: int, upsample: int = 1, axial_pairs: bool = False
    ):
        super().__init__()
        self.axial_pairs = axial_pairs
        self.top = ResBlock(feature_channels[-1], channels)
        finer = list(reversed(feature_channels[:-1]))[:upsample]  # the maps the path meets, coarse first
        self.lateral = nn.ModuleList(nn.Conv2d(c, channels, 1, bias=False) for c in finer)
        self.up = nn.ModuleList(ResBlock(channels, channels) for _ in range(upsample))
        self.out = nn.Conv2d(channels, NUM_KEYPOINTS, 1)
        # axial pairs: which of a pair's two points is nearer the camera, from the features at both
        self.near = (
            nn.Sequential(nn.Linear(2 * channels, channels), nn.ReLU(inplace=True), nn.Linear(channels, 1))
            if axial_pairs
            else None
        )

    @staticmethod
    def _grids(p: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        H, W = p.shape[-2:]
        return cell_centres(W, p.dtype, p.device), cell_centres(H, p.dtype, p.device)

    @classmethod
    def expectation(cls, p: torch.Tensor) -> torch.Tensor:
        """(B, K, H, W) probabilities -> (B, K, 2) expected (x, y) in normalised coordinates of the map."""
        xs, ys = cls._grids(p)
        return torch.stack([(p.sum(2) * xs).sum(-1), (p.sum(3) * ys).sum(-1)], -1)

    @classmethod
    def soft_argmax(cls, logits: torch.Tensor) -> torch.Tensor:
        """(B, K, H, W) logits -> (B, K, 2) expected (x, y) in normalised coordinates of the map."""
        return cls.expectation(torch.softmax(logits.flatten(2).float(), -1).view_as(logits))

    @classmethod
    def _moments(cls, p: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """Densities p (..., H, W) -> their means mx, my and covariances sxx, syy, sxy, each (...)."""
        xs, ys = cls._grids(p)
        px, py = p.sum(-2), p.sum(-1)  # (..., W), (..., H) marginals
        mx, my = (px * xs).sum(-1), (py * ys).sum(-1)
        dx, dy = xs - mx[..., None], ys - my[..., None]  # (..., W), (..., H)
        sxx, syy = (px * dx**2).sum(-1), (py * dy**2).sum(-1)
        sxy = (p * dy[..., :, None] * dx[..., None, :]).sum((-1, -2))
        return mx, my, sxx, syy, sxy

    @classmethod
    def axial_points(cls, p: torch.Tensor, eps: float = 1e-6) -> torch.Tensor:
        """Two points from one two-peaked density p (B, H, W): mean +- v, v along the principal axis of
        its covariance with |v|^2 = lambda_max - lambda_min (the isotropic blur of the peaks cancels).
        Two points +-v about their midpoint have covariance v v^T, so this is exact for them; the sign
        is canonical (v_x >= 0: the first point is the right one in the image). -> (B, 2, 2)."""
        mx, my, sxx, syy, sxy = cls._moments(p)
        phi = 0.5 * torch.atan2(2 * sxy, sxx - syy)
        gap = torch.sqrt((sxx - syy) ** 2 + 4 * sxy**2 + eps**2) - eps  # lambda_max - lambda_min >= 0
        v = torch.sqrt(gap + eps**2)[:, None] * torch.stack([torch.cos(phi), torch.sin(phi)], -1)
        m = torch.stack([mx, my], -1)
        return torch.stack([m + v, m - v], 1)

    @classmethod
    def spread(cls, logp: torch.Tensor, axial_pairs: bool) -> torch.Tensor:
        """How sure each keypoint is: the per-axis standard deviation of its heatmap density, in
        normalised crop units, from forward's log-probabilities (B, 11, H, W). -> (B, 11).

        A single keypoint: sqrt(trace(cov) / 2). An axial pair's shared two-peaked density: sqrt of its
        covariance's smaller eigenvalue, the blur of each peak (the peaks' separation is the other)."""
        _, _, sxx, syy, sxy = cls._moments(logp.exp())
        std = torch.sqrt((sxx + syy) / 2)
        if axial_pairs:
            small = (sxx + syy) / 2 - torch.sqrt(((sxx - syy) / 2) ** 2 + sxy**2)
            pair = torch.zeros(std.shape[-1], dtype=torch.bool, device=std.device)
            pair[[k for ij in FLIP_PAIRS for k in ij]] = True
            std = torch.where(pair, torch.sqrt(small.clamp_min(0)), std)
        return std

    def forward(self, feats: list[torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """-> (keypoints (B, 11, 2), log-probability heatmaps (B, 11, H, W), near-logits (B, 2) or None).

        axial_pairs: each pair (handles, pedals) is one two-peaked density (the mean of its two
        channels, both channels then carry it), read by axial_points; near-logits > 0 say the pair's
        first point is the nearer one."""
        x = self.top(feats[-1])
        finer = list(reversed(feats[:-1]))
        for k, block in enumerate(self.up):
            x = F.interpolate(x, scale_factor=2, mode="bilinear", align_corners=False)
            if k < len(self.lateral):
                x = x + self.lateral[k](finer[k])
            x = block(x)
        logits = self.out(x).float()
        logp = torch.log_softmax(logits.flatten(2), -1).view_as(logits)
        probs = logp.exp()
        kp = self.expectation(probs)
        if not self.axial_pairs:
            return kp, logp, None
        kp, logp, near = list(kp.unbind(1)), logp.clone(), []
        for i, j in FLIP_PAIRS:
            p = (probs[:, i] + probs[:, j]) / 2
            two = self.axial_points(p)  # (B, 2, 2)
            kp[i], kp[j] = two[:, 0], two[:, 1]
            lp = torch.log(p.clamp_min(1e-30))
            logp[:, i], logp[:, j] = lp, lp
            f = F.grid_sample(x.float(), two[:, None], mode="bilinear", align_corners=False)  # (B, C, 1, 2)
            near.append(self.near(torch.cat([f[:, :, 0, 0], f[:, :, 0, 1]], 1))[:, 0])
        return torch.stack(kp, 1), logp, torch.stack(near, 1)
