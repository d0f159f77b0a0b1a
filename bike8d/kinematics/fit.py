"""Articulation fitting: the pedal and steering angles that best explain observed 2D keypoints.

The network regresses theta_p and theta_s from a pooled feature vector, where thin cranks and bars
leave little trace; its 2D keypoint head sees them where they are. Given a body pose (R, T), the
canonical keypoints and 2D keypoints on I_b, each articulation angle is chosen by exhaustive search
over its SPEC domain:

1. the fixed keypoints (3, 4, 7, 8, 9, 10) are reposed, projected and mapped by H_b, and a 2D
   similarity (scale, rotation, shift; Umeyama) aligns them onto their observations — this absorbs
   the body pose's translation, depth and in-plane errors, which would otherwise decide the fit;
2. for every candidate angle the moving keypoints (5, 6 for theta_p; 0, 1, 2 for theta_s) are
   reposed, projected, aligned by the same similarity and compared with their observations;
3. the cost is their squared distance / sigma^2 (sigma: the keypoints' expected error, normalised
   crop units) plus, when `prior_deg` is given, ((candidate - estimate) / prior_deg)^2 with the
   estimate the network's angle (wrapped for theta_p). The lowest-cost candidate wins.

Everything is batched torch; candidates are a grid (`step_deg`), so the search cannot fall into a
local minimum — the crank at theta_p and theta_p + 180 deg only differs by which pedal is where.
"""

from __future__ import annotations

import torch

from bike8d.geometry.camera import depth
from bike8d.geometry.crop import world_to_crop
from bike8d.kinematics.articulation import repose
from bike8d.kinematics.keypoints import FIXED, FLIP_PAIRS, PEDALLED, STEERED
from bike8d.kinematics.pose import (
    DOMAIN_CENTRE,
    DOMAIN_HALF,
    PERIODIC,
    T_X,
    T_Z,
    THETA_P,
    THETA_S,
)
from bike8d.kinematics.pose import PARAMS as PARAM_NAMES

ARTICULATIONS = {"theta_p": (THETA_P, PEDALLED), "theta_s": (THETA_S, STEERED)}


def similarity_2d(src: torch.Tensor, dst: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Least-squares 2D similarity dst ~ s R src + t (Umeyama, no reflection), batched.

    src, dst: (B, N, 2). Returns s (B,), R (B, 2, 2), t (B, 2).
    """
    mu_s, mu_d = src.mean(1, keepdim=True), dst.mean(1, keepdim=True)
    a, b = src - mu_s, dst - mu_d
    cov = b.transpose(1, 2) @ a / src.shape[1]  # (B, 2, 2)
    # closed form for 2D: the rotation angle maximising trace(R^T cov)
    ang = torch.atan2(cov[:, 1, 0] - cov[:, 0, 1], cov[:, 0, 0] + cov[:, 1, 1])
    c, s_ = torch.cos(ang), torch.sin(ang)
    R = torch.stack([torch.stack([c, -s_], -1), torch.stack([s_, c], -1)], -2)  # (B, 2, 2)
    var = (a**2).sum((1, 2)) / src.shape[1]
    scale = (R * cov).sum((1, 2)) / var.clamp_min(1e-12)
    t = mu_d[:, 0] - scale[:, None] * torch.einsum("bij,bj->bi", R, mu_s[:, 0])
    return scale, R, t


def _wrap_deg(d: torch.Tensor) -> torch.Tensor:
    return torch.remainder(d + 180.0, 360.0) - 180.0


def fit_articulation(
    canonical: torch.Tensor,
    pose: torch.Tensor,
    kp2d: torch.Tensor,
    K: torch.Tensor,
    C: torch.Tensor,
    box: torch.Tensor,
    crop_size: int = 512,
    params: tuple[str, ...] = ("theta_p", "theta_s"),
    step_deg: float = 2.0,
    sigma: float = 0.03,
    prior_deg: float | None = None,
    pairs: str = "named",
    swap_penalty: float | torch.Tensor = 4.0,
    R: torch.Tensor | None = None,
) -> torch.Tensor:
    """Re-estimate articulation angles from 2D keypoints (see the module docstring).

    Args:
        canonical: (B, 11, 3) canonical keypoints, body frame.
        pose: (B, 8) the pose estimate, degrees / metres; its other parameters are kept.
        kp2d: (B, 11, 2) observed keypoints on I_b, normalised crop coordinates.
        K: (B, 3, 3), C: (B, 3), R: (B, 3, 3) or None (identity) the camera; box: (B, 4) COCO boxes.
        params: which angles to fit, among "theta_p", "theta_s" (fitted in that order).
        pairs: how kp2d names the handle and pedal pairs: "named" (SPEC left / right), "either" (no
            identity: each candidate is scored under the better assignment of each pair) or "depth"
            (slot left = the nearer one: scored so, or the other way round for `swap_penalty` more;
            a float, or (B, 2) per sample for the handle and pedal pairs, e.g. a confidence).
    Returns (B, 8) the pose with the fitted angles.
    """
    dt = torch.float64
    kc, pose, kp2d = canonical.to(dt), pose.to(dt).clone(), kp2d.to(dt)
    K, C, box = K.to(dt), C.to(dt), box.to(dt)
    R = None if R is None else R.to(dt)
    fixed = list(FIXED)
    pen = torch.as_tensor(swap_penalty, dtype=dt)  # (B, pairs): per sample, or one number for all
    pen = pen.expand(len(kp2d), len(FLIP_PAIRS)) if pen.ndim else pen.repeat(len(kp2d), len(FLIP_PAIRS))
    s, Q, t = similarity_2d(world_to_crop(repose(kc, pose), K, C, box, crop_size, R)[:, fixed],
                            kp2d[:, fixed])
    for name in params:
        idx, moving = ARTICULATIONS[name]
        lo, half = DOMAIN_CENTRE[idx] - DOMAIN_HALF[idx], DOMAIN_HALF[idx]
        grid = torch.arange(0.0, 2 * half + 1e-9, step_deg, dtype=dt)
        grid = grid[grid < 2 * half] if name in PERIODIC else grid
        grid = grid + lo  # (G,)
        G = grid.numel()
        cand = pose[:, None, :].repeat(1, G, 1)
        cand[..., idx] = grid
        X = repose(kc[:, None], cand)[:, :, list(moving)]  # (B, G, M, 3) world
        R_g = None if R is None else R[:, None]
        uv = world_to_crop(X, K[:, None], C[:, None], box[:, None], crop_size, R_g)
        uv = s[:, None, None, None] * torch.einsum("bij,bgkj->bgki", Q, uv) + t[:, None, None, :]
        obs = kp2d[:, None, list(moving)]  # (B, 1, M, 2)
        cost = ((uv - obs) ** 2).sum(-1) / sigma**2  # (B, G, M)
        if pairs != "named":
            cost = cost.clone()
            for k, (i, j) in enumerate(FLIP_PAIRS):
                if i not in moving or j not in moving:
                    continue
                a, b = moving.index(i), moving.index(j)
                same = cost[..., a] + cost[..., b]
                swap = (
                    ((uv[..., a, :] - obs[..., b, :]) ** 2).sum(-1)
                    + ((uv[..., b, :] - obs[..., a, :]) ** 2).sum(-1)
                ) / sigma**2
                if pairs == "depth":  # slot i holds the nearer keypoint; the other reading costs a penalty
                    z = depth(X, C[:, None], R_g)  # (B, G, M)
                    i_near = z[..., a] <= z[..., b]
                    same, swap = (
                        torch.where(i_near, same, swap),
                        torch.where(i_near, swap, same) + pen[:, k, None],
                    )
                cost[..., a], cost[..., b] = torch.minimum(same, swap), 0.0
        cost = cost.sum(-1)  # (B, G)
        if prior_deg is not None:
            d = grid[None] - pose[:, idx : idx + 1]
            if name in PERIODIC:
                d = _wrap_deg(d)
            cost = cost + (d / prior_deg) ** 2
        pose[:, idx] = grid[cost.argmin(1)]
    return pose


def swap_pairs(x: torch.Tensor, swap: torch.Tensor) -> torch.Tensor:
    """x (B, 11, ...) with the two members of left/right pair k exchanged where swap[:, k] (B, 2 bool)."""
    out = x.clone()
    for k, (i, j) in enumerate(FLIP_PAIRS):
        m = swap[:, k].view(-1, *([1] * (x.dim() - 2)))
        out[:, i] = torch.where(m, x[:, j], x[:, i])
        out[:, j] = torch.where(m, x[:, i], x[:, j])
    return out


def pair_swaps(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """(B, 2) bool: where reading pair k of a (B, 11, 2) the other way round lies nearer b (squared
    distance summed over the pair; ties keep the names)."""
    out = []
    for i, j in FLIP_PAIRS:
        same = ((a[:, i] - b[:, i]) ** 2).sum(-1) + ((a[:, j] - b[:, j]) ** 2).sum(-1)
        swap = ((a[:, i] - b[:, j]) ** 2).sum(-1) + ((a[:, j] - b[:, i]) ** 2).sum(-1)
        out.append(swap < same)
    return torch.stack(out, 1)


def assign_pairs(kp2d: torch.Tensor, reference: torch.Tensor) -> torch.Tensor:
    """Give identity-free left/right pairs of kp2d (B, 11, 2) the assignment nearer `reference`
    (B, 11, 2, e.g. the projection of a pose): each pair is swapped where that fits better."""
    return swap_pairs(kp2d, pair_swaps(kp2d, reference))


def project_to_crop(canonical, pose, K, C, box, crop_size: int = 512, R=None) -> torch.Tensor:
    """H_b(Proj(repose(canonical, pose))) in normalised crop coordinates, (B, 11, 2)."""
    return world_to_crop(repose(canonical, pose), K, C, box, crop_size, R)


def spread_2d(points: torch.Tensor) -> torch.Tensor:
    """(B,) mean distance of points (B, N, 2) from their centroid: how large a keypoint set is, whatever
    its order (so the same for either naming of the handle and pedal pairs)."""
    return (points - points.mean(-2, keepdim=True)).norm(dim=-1).mean(-1)


def depth_from_keypoints(canonical, pose, kp2d, K, C, box, R=None, iters: int = 3,
                         bounds: tuple[float, float] = (0.2, 5.0)) -> torch.Tensor:
    """The pose (B, 8) moved along the viewing ray of its ground keypoint (which keeps its pixel) until its
    projected keypoints spread as far as kp2d's (B, 11, 2), normalised crop units: depth x (projected
    spread / kp2d spread), `iters` times (perspective makes one step inexact), each step's factor clamped
    to `bounds`. Rotation, articulation and shape are unchanged."""
    pose = pose.clone()
    sl = slice(T_X, T_Z + 1)
    C = C.to(pose.dtype).expand(len(pose), 3)
    target = spread_2d(kp2d.to(pose.dtype)).clamp_min(1e-6)
    for _ in range(iters):
        s = spread_2d(project_to_crop(canonical, pose, K, C, box, R=R).to(pose.dtype)) / target
        pose[:, sl] = C + (pose[:, sl] - C) * s.clamp(*bounds)[:, None]
    return pose


def keypoint_residual(canonical, pose, kp2d, K, C, box, R=None, named: bool = False) -> torch.Tensor:
    """(B,) mean distance (normalised crop units) of the pose's projected keypoints from kp2d (B, 11, 2);
    identity-free pairs (named False) are read the nearer way round."""
    ref = project_to_crop(canonical, pose, K, C, box, R=R).to(kp2d.dtype)
    if not named:
        ref = swap_pairs(ref, pair_swaps(ref, kp2d))
    return (ref - kp2d).norm(dim=-1).mean(-1)


def refine_pose(
    canonical: torch.Tensor,
    pose: torch.Tensor,
    kp2d: torch.Tensor,
    K: torch.Tensor,
    C: torch.Tensor,
    box: torch.Tensor,
    prior_sigma,
    crop_size: int = 512,
    sigma: float | torch.Tensor = 0.03,
    iters: int = 5,
    huber: float = 2.0,
    symmetric: bool = False,
    R: torch.Tensor | None = None,
) -> torch.Tensor:
    """All eight parameters as the MAP estimate of 2D keypoints and the network's pose.

    Minimises  sum_k rho(|H_b(Proj(kappa_3D(pose)))_k - kp2d_k| / sigma)^2 + sum_i ((pose_i - prior_i) /
    prior_sigma_i)^2  by Gauss-Newton (finite-difference Jacobian, `iters` steps, Levenberg damping),
    with rho a Huber weight (IRLS: residuals beyond `huber` sigmas count linearly, so an occluded pedal
    the head misplaced cannot drag the pose). prior = the input pose; periodic angles are wrapped.

    Args as fit_articulation; prior_sigma: 8 numbers (degrees / metres, SPEC parameter order);
    sigma: a number, or one per keypoint (B, 11) to trust some keypoints less;
    symmetric: pairs are first assigned to the input pose's projection (assign_pairs).
    Returns (B, 8).
    """
    dt = torch.float64
    kc, p0, kp2d = canonical.to(dt), pose.to(dt), kp2d.to(dt)
    K, C, box = K.to(dt), C.to(dt), box.to(dt)
    R = None if R is None else R.to(dt)
    ps = torch.as_tensor(prior_sigma, dtype=dt)
    sigma = torch.as_tensor(sigma, dtype=dt)
    sigma = sigma[..., None] if sigma.dim() else sigma  # (B, 11, 1): one per keypoint, both coordinates
    periodic = torch.tensor([name in PERIODIC for name in PARAM_NAMES])
    if symmetric:
        kp2d = assign_pairs(kp2d, world_to_crop(repose(kc, p0), K, C, box, crop_size, R))

    def residuals(
        x: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor]:  # (..., B, 8) -> (..., B, 22), (..., B, 8)
        uv = world_to_crop(repose(kc, x), K, C, box, crop_size, R)
        d = torch.where(periodic, _wrap_deg(x - p0), x - p0)
        return ((uv - kp2d) / sigma).flatten(-2), d / ps

    x = p0.clone()
    eps = torch.where(periodic, 1e-3, 1e-4).to(dt) * torch.ones(8, dtype=dt)
    eye = torch.eye(8, dtype=dt)
    lam = 1e-3
    for _ in range(iters):
        r_kp, r_pr = residuals(x)
        w = (huber / r_kp.view(*r_kp.shape[:-1], -1, 2).norm(dim=-1).clamp_min(1e-9)).clamp(max=1.0)
        w = w.repeat_interleave(2, -1).sqrt()  # (B, 22) IRLS weights on the residuals
        xs = x[None] + eye[:, None, :] * eps[:, None, None]  # (8, B, 8) one parameter nudged each
        rk, rp = residuals(xs)
        Jk = ((rk - r_kp[None]) / eps[:, None, None]).permute(1, 2, 0) * w[..., None]  # (B, 22, 8)
        Jp = ((rp - r_pr[None]) / eps[:, None, None]).permute(1, 2, 0)  # (B, 8, 8)
        J = torch.cat([Jk, Jp], 1)
        r = torch.cat([r_kp * w, r_pr], 1)  # (B, 30)
        H = J.transpose(1, 2) @ J
        g = J.transpose(1, 2) @ r[..., None]
        step = torch.linalg.solve(H + lam * torch.diag_embed(H.diagonal(dim1=1, dim2=2)) + 1e-9 * eye, -g)[
            ..., 0
        ]
        x = x + step
    x = torch.where(periodic, _wrap_deg(x), x)
    return x
