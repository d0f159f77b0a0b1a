"""The seven loss terms of the paper (all L2 on domain-normalised quantities), one function each.

    L_total = b1 L_R + b2 L_T + b3 L_ps + b4 L_3D + b5 L_2DK + b6 L_2Dcon + b7 L_aux

Normalisation: non-periodic parameters by their SPEC domain ((x - centre) / half-width, so errors are
in units of the half-domain); periodic angles (theta_y, theta_p, predicted as unit (cos, sin)
vectors) by the squared chord |u_pred - u_gt|^2 / pi^2, which equals (wrapped error / 180 deg)^2 to
second order and has no seam; 3D residuals in units of delta_scale_m; 2D keypoints in normalised
crop coordinates ([-1, 1] across I_b); the box centre in box_info's normalised image coordinates.
2D terms use only keypoints with vis > 0. A term listed in `disabled` (or with weight 0) is not computed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import torch
import torch.nn.functional as F

from bike8d.errors import Bike8dError
from bike8d.geometry.camera import depth
from bike8d.geometry.crop import cell_centres, world_to_crop
from bike8d.geometry.viewing import encode_translation
from bike8d.kinematics.fit import pair_swaps, swap_pairs
from bike8d.kinematics.keypoints import FLIP_PAIRS, FLIP_PERMUTATION
from bike8d.kinematics.pose import (
    DOMAIN_CENTRE,
    DOMAIN_HALF,
    T_X,
    T_Z,
    THETA_P,
    THETA_S,
    THETA_X,
    THETA_Y,
    THETA_Z,
)

TERMS = ("R", "T", "ps", "3D", "2DK", "2Dcon", "aux")  # the paper's seven
EXTRA_TERMS = ("heat", "near", "reproj", "heading")  # ours, off by default (weight 0): loss_heat, ...
ALL_TERMS = TERMS + EXTRA_TERMS
REAL_TERMS = ("2DK", "aux", "heat", "reproj", "heading")  # what a real batch can supervise
REAL_ONLY_TERMS = ("reproj", "heading")  # never on a synthetic batch (its 3D labels say more)
POSE_REAL_TERMS = ("reproj", "heading")  # real terms that reach the pose heads (the whole network trains)
CON_TO = ("all", "no_translation", "keypoints")  # loss.con_to: what L_2Dcon's gradient reaches
# Ablation rows of the paper's Table 4 and its 6D mode, as `disabled` lists.
ABLATIONS: dict[str, tuple[str, ...]] = {
    "full": (),
    "no_ps": ("ps",),
    "no_ps_3d": ("ps", "3D"),
    "no_2dk": ("2DK", "2Dcon"),
    "6d": ("ps", "3D", "2DK", "2Dcon", "aux"),
}


@dataclass
class LossConfig:
    beta_R: float = 1.0  # body rotation
    beta_T: float = 1.0  # translation
    beta_ps: float = 2.0  # pedal and steering angles
    beta_3D: float = 0.5  # 3D keypoint residuals
    beta_2DK: float = 1.0  # 2D keypoints on I_b
    beta_2Dcon: float = 1.0  # consistency of Dec_2DK with the projected 3D keypoints
    con_to: str = "all"  # what L_2Dcon moves besides Dec_2DK: all, no_translation, keypoints (CON_TO)
    beta_aux: float = 0.2  # auxiliary 2D box centre
    beta_heat: float = 0.0  # heatmap shape (keypoint_head: heatmap), not in the paper: 0 = off
    heat_sigma: float = 1.0  # its target Gaussian's sigma, in heatmap cells
    beta_near: float = 0.0  # which point of an axial pair is nearer (keypoint_pairs: axial): 0 = off
    beta_reproj: float = 0.0  # real batches: the pose's projected keypoints at the labelled ones: 0 = off
    reproj_scale: float = 0.2  # its robust scale, normalised crop units (Cauchy: larger errors count less)
    reproj_align: bool = False  # score the projection after its best 2D shift and scale (loss_reproj)
    beta_heading: float = 0.0  # real batches: theta_y against the labelled heading (loss_heading): 0 = off
    near_min_depth_m: float = 0.05  # pairs whose depths differ less carry no near/far label
    disabled: list[str] = field(
        default_factory=list
    )  # terms switched off, e.g. [ps] or the 6D mode ("off" is a YAML boolean)

    def __post_init__(self):
        if self.con_to not in CON_TO:
            raise Bike8dError(f"loss.con_to: unknown target {self.con_to!r}; known: {', '.join(CON_TO)}")

    def weight(self, name: str) -> float:
        return getattr(self, f"beta_{name}")

    def active(self, names=ALL_TERMS) -> tuple[str, ...]:
        bad = sorted(set(self.disabled) - set(ALL_TERMS))
        if bad:
            raise Bike8dError(f"loss.disabled: unknown term(s) {bad}; terms are {list(ALL_TERMS)}")
        return tuple(n for n in names if n not in self.disabled and self.weight(n) != 0)


def _angle_vec(deg: torch.Tensor) -> torch.Tensor:
    a = torch.deg2rad(deg)
    return torch.stack([torch.cos(a), torch.sin(a)], -1)  # (..., 2)


def _chord(u_pred: torch.Tensor, deg_gt: torch.Tensor) -> torch.Tensor:
    """Squared chord between unit vectors / pi^2 ~ (wrapped error / 180 deg)^2. -> (B,)."""
    return ((u_pred - _angle_vec(deg_gt).to(u_pred.dtype)) ** 2).sum(-1) / math.pi**2


def _norm(pose: torch.Tensor, idx) -> torch.Tensor:
    return (pose[..., idx] - pose.new_tensor(DOMAIN_CENTRE[idx])) / pose.new_tensor(DOMAIN_HALF[idx])


def loss_R(out, batch) -> torch.Tensor:
    """Body rotation: theta_x, theta_z normalised L2; theta_y chord. Mean over the batch and 3 angles."""
    gt = batch["pose"].to(out["pose_norm"].dtype)
    ex = (out["pose_norm"][:, THETA_X] - _norm(gt, THETA_X)) ** 2
    ez = (out["pose_norm"][:, THETA_Z] - _norm(gt, THETA_Z)) ** 2
    ey = _chord(out["theta_y_vec"], gt[:, THETA_Y])
    return (ex + ey + ez).mean() / 3


def _R(batch, dtype):
    """The batch's camera rotations (B, 3, 3), or None (the identity) for batches without them."""
    return batch["R"].to(dtype) if "R" in batch else None


def loss_T(out, batch) -> torch.Tensor:
    """Translation: domain-normalised T; for a camera-aware head its own code (geometry.viewing: the
    ground keypoint's place in the box, focal-normalised log depth) in the camera and box the network
    decoded it with (out["t_frame"]: the image's, or the perspective crop's), the targets clipped to its
    range."""
    gt = batch["pose"].to(out["pose_norm"].dtype)
    sl = slice(T_X, T_Z + 1)
    if "t_code" in out:
        dt = torch.float64
        frame = out["t_frame"]
        target = encode_translation(batch["pose"][:, sl].to(dt), frame["K"].to(dt), batch["C"].to(dt),
                                    frame["R"].to(dt), frame["box"].to(dt)).clamp(-0.99, 0.99)
        return ((out["t_code"] - target.to(out["t_code"].dtype)) ** 2).mean()
    return ((out["pose_norm"][:, sl] - _norm(gt, sl)) ** 2).mean()


def loss_ps(out, batch) -> torch.Tensor:
    gt = batch["pose"].to(out["pose_norm"].dtype)
    ep = _chord(out["theta_p_vec"], gt[:, THETA_P])
    if "theta_p2_vec" in out:  # the double angle (pedal half-turn symmetry), same weight in all
        ep = (ep + _chord(out["theta_p2_vec"], 2 * gt[:, THETA_P])) / 2
    es = (out["pose_norm"][:, THETA_S] - _norm(gt, THETA_S)) ** 2
    return (ep + es).mean() / 2


def loss_3D(out, batch, kappa_mu: torch.Tensor, delta_scale_m: float) -> torch.Tensor:
    """Residuals Delta_kappa against the ground truth kappa_c3D - kappa_mu, in units of delta_scale_m."""
    target = (batch["canonical"].to(out["delta_norm"].dtype) - kappa_mu) / delta_scale_m  # (B, 11, 3)
    return ((out["delta_norm"] - target) ** 2).mean()


def _masked_l2(a: torch.Tensor, b: torch.Tensor, vis: torch.Tensor, symmetric: bool = False) -> torch.Tensor:
    """Mean squared error over coordinates of keypoints with vis > 0; 0 when none. a, b (B, 11, 2).

    symmetric: each left/right pair (handles, pedals) is scored under the better of its two
    assignments, per sample — the head then finds "the two pedals" without having to tell which is
    which; the pose settles that (see Bike8dNet.fit).
    """
    m = (vis > 0).to(a.dtype)  # (B, 11)
    e = ((a - b) ** 2).sum(-1) * m  # (B, 11)
    if symmetric:
        perm = list(FLIP_PERMUTATION)
        e = _better_reading(e, ((a - b[:, perm]) ** 2).sum(-1) * m[:, perm])
    return e.sum() / (2 * m.sum()).clamp_min(1)


def _better_reading(e: torch.Tensor, e_swap: torch.Tensor) -> torch.Tensor:
    """Per-keypoint costs (B, 11) under the names (e) and with every pair read the other way round
    (e_swap: slot i against pair member j) -> each pair's better total in its first slot, 0 in its
    second; the other keypoints as in e."""
    cols = list(e.unbind(1))
    for i, j in FLIP_PAIRS:
        best = torch.minimum(e[:, i] + e[:, j], e_swap[:, i] + e_swap[:, j])
        cols[i], cols[j] = best, torch.zeros_like(best)
    return torch.stack(cols, 1)


def order_pairs_by_depth(kp: torch.Tensor, vis: torch.Tensor, keypoints_3d: torch.Tensor, C: torch.Tensor,
                         R: torch.Tensor | None = None):
    """Rename each left/right pair of kp (B, 11, 2) and vis (B, 11) as (nearer, farther) by the camera
    depth of keypoints_3d (B, 11, 3) (camera C, R): slot `left` holds the nearer one. -> (kp, vis)."""
    d = depth(keypoints_3d, C, R)  # (B, 11)
    swap = torch.stack([d[:, j] < d[:, i] for i, j in FLIP_PAIRS], 1)  # (B, 2)
    return swap_pairs(kp, swap), swap_pairs(vis, swap)


def _pair_targets(target, vis, keypoints_3d, batch, pairs: str, real: bool):
    """(target, vis, symmetric) for the 2D terms under the head's pair naming (model.keypoint_pairs)."""
    if pairs == "depth" and not real:
        target, vis = order_pairs_by_depth(target, vis, keypoints_3d, batch["C"].to(keypoints_3d.dtype),
                                           _R(batch, keypoints_3d.dtype))
        return target, vis, False
    return target, vis, pairs != "named"  # "either", "axial", and "depth" without 3D (real batches)


def loss_2DK(out, batch, pairs: str = "named", real: bool = False) -> torch.Tensor:
    target, vis, sym = _pair_targets(
        batch["kp2d"].to(out["kp2d"].dtype), batch["vis"], batch.get("keypoints_3d"), batch, pairs, real
    )
    return _masked_l2(out["kp2d"], target, vis, sym)


def _on_crop(X: torch.Tensor, batch, perspective: bool) -> torch.Tensor:
    """World points (B, N, 3) on the batch's crops (normalised; P_b with `perspective`)."""
    return world_to_crop(X, batch["K"].to(X.dtype), batch["C"].to(X.dtype), batch["box"].to(X.dtype),
                         R=_R(batch, X.dtype), perspective=perspective)


def loss_2Dcon(out, batch, pairs: str = "named", perspective: bool = False, to: str = "all") -> torch.Tensor:
    """Dec_2DK against the projected 3D keypoints; under "depth" naming the projected pairs are ordered
    by the predicted 3D keypoints' depth (the visibility labels travel with the keypoints).
    to (CON_TO): where the gradient goes besides Dec_2DK. "all" (the paper's reading): the 3D keypoints
    too, so the pose, shape and translation move towards Dec_2DK as it moves towards them; "no_translation":
    the same with the translation held (X = R p + T, so T is exactly replaced by a constant);
    "keypoints": the projection is a fixed target and only Dec_2DK follows it. Regressed keypoints are
    drawn towards their centroid under doubt, and through "all" that pulls the depth out (docs/results.md,
    "Stage 2 of the perspective recipe, and a depth bias")."""
    X = out["keypoints_3d"]
    if to == "keypoints":
        X = X.detach()
    elif to == "no_translation":
        T = out["pose"][:, None, T_X:T_Z + 1]
        X = X - T + T.detach()
    projected = _on_crop(X, batch, perspective)
    target, vis, sym = _pair_targets(projected, batch["vis"], out["keypoints_3d"], batch, pairs, False)
    return _masked_l2(out["kp2d"], target, vis, sym)


def _align_shift_scale(p: torch.Tensor, q: torch.Tensor, m: torch.Tensor) -> torch.Tensor:
    """p (B, N, 2) moved by the per-sample scale and shift that best map it onto q, least squares over
    the points with weight m (B, N): what a change of translation does to a projection, to first order."""
    w = m[..., None] / m.sum(1).clamp_min(1)[:, None, None]
    pc, qc = (p * w).sum(1, keepdim=True), (q * w).sum(1, keepdim=True)
    a, b = p - pc, q - qc
    s = (w * a * b).sum((1, 2)) / (w * a * a).sum((1, 2)).clamp_min(1e-9)
    return s[:, None, None] * a + qc


def loss_reproj(out, batch, scale: float, align: bool = False, perspective: bool = False) -> torch.Tensor:
    """The pose's 3D keypoints projected through the batch's camera onto the crop against the labelled
    2D keypoints (vis > 0), under the SPEC names (the pose decides which pedal is the left one): the
    real batches' only signal to the pose heads. Cauchy-robust, scale^2 log(1 + d^2 / scale^2) per
    keypoint (d the 2D distance in normalised crop units; ~d^2 for small errors, so a pose half a turn
    off or a mislabelled point cannot dominate a batch), averaged over the labelled keypoints.
    align: first move the projection by its best shift and scale onto the labels (_align_shift_scale):
    the term then asks for the rotation, articulation and shape only, and leaves the translation, which
    the test-time fit sets from the keypoints anyway, to the renders."""
    X = out["keypoints_3d"]
    projected = _on_crop(X, batch, perspective)
    target = batch["kp2d"].to(X.dtype)
    m = (batch["vis"] > 0).to(X.dtype)
    if align:
        projected = _align_shift_scale(projected, target, m)
    d2 = ((projected - target) ** 2).sum(-1)  # (B, 11)
    rho = scale**2 * torch.log1p(d2 / scale**2)
    return (rho * m).sum() / m.sum().clamp_min(1)


def loss_heat(out, batch, sigma: float, pairs: str = "named", real: bool = False) -> torch.Tensor:
    """KL(target || heatmap): Dec_2DK's softmax heatmaps against a Gaussian of `sigma` cells at the
    labelled keypoint (vis > 0), named as for L_2DK. Integral regression alone supervises only each
    heatmap's mean, which leaves small parts blurred for long; this term asks for a peak where the part
    is (the regulariser of DSNT, Nibali et al. 2018). 0 for heads without heatmaps."""
    if "heatmap" not in out:
        return out["kp2d"].new_zeros(())
    logp = out["heatmap"]  # (B, 11, H, W) log-probabilities
    H, W = logp.shape[-2:]
    target, vis, sym = _pair_targets(
        batch["kp2d"].to(logp.dtype), batch["vis"], batch.get("keypoints_3d"), batch, pairs, real
    )
    g = _gaussians(target, H, W, sigma)  # (B, 11, H, W)
    m = (vis > 0).to(logp.dtype)
    if pairs == "axial":  # one two-peaked density a pair (both channels carry it): a two-Gaussian target
        return _heat_axial(logp, g, m)
    e = _kl(g, logp) * m
    if sym:
        perm = list(FLIP_PERMUTATION)
        e = _better_reading(e, _kl(g[:, perm], logp) * m[:, perm])
    return e.sum() / m.sum().clamp_min(1)


def _gaussians(t: torch.Tensor, H: int, W: int, sigma: float) -> torch.Tensor:
    """Normalised Gaussians of `sigma` cells at t (..., 2) (normalised coordinates) on an H x W grid of
    cell centres -> (..., H, W)."""
    xs, ys = cell_centres(W, t.dtype, t.device), cell_centres(H, t.dtype, t.device)
    s2 = 2 * (sigma * 2 / W) ** 2  # sigma cells in normalised units (2 / W per cell)
    gx = torch.exp(-((xs - t[..., :1]) ** 2) / s2)  # (..., W)
    gy = torch.exp(-((ys - t[..., 1:]) ** 2) / s2)  # (..., H)
    g = gy[..., :, None] * gx[..., None, :]
    return g / g.sum((-1, -2), keepdim=True).clamp_min(1e-12)


def _kl(g: torch.Tensor, logp: torch.Tensor) -> torch.Tensor:
    """KL(g || p) over the last two dims: (..., H, W) -> (...)."""
    return (g * (torch.log(g.clamp_min(1e-12)) - logp)).sum((-1, -2))


def _heat_axial(logp: torch.Tensor, g: torch.Tensor, m: torch.Tensor) -> torch.Tensor:
    """KL for axial pairs: the pair's density against the mean of its visible members' Gaussians.
    logp (B, 11, H, W) (a pair's two channels carry the same density), g its per-keypoint targets."""
    e = _kl(g, logp) * m  # (B, 11): the singles (pair slots are replaced below)
    cols, mcols = list(e.unbind(1)), list(m.unbind(1))
    for i, j in FLIP_PAIRS:
        w = torch.stack([m[:, i], m[:, j]], 1)  # (B, 2)
        mix = (g[:, [i, j]] * w[..., None, None]).sum(1) / w.sum(1).clamp_min(1)[:, None, None]
        any_vis = (w.sum(1) > 0).to(logp.dtype)
        cols[i], cols[j] = _kl(mix, logp[:, i]) * any_vis, torch.zeros_like(any_vis)
        mcols[i], mcols[j] = any_vis, torch.zeros_like(any_vis)
    return torch.stack(cols, 1).sum() / torch.stack(mcols, 1).sum().clamp_min(1)


def loss_near(out, batch, min_depth_m: float) -> torch.Tensor:
    """Axial pairs: BCE of Dec_2DK's near-logit (the pair's first point is the nearer one) against the
    labels: the first point is matched to the labelled member it lies nearer (in 2D, over the pair),
    whose camera depth says near or far. Pairs with a member unlabelled, or depths within min_depth_m
    (no near/far to see), are left out. 0 without near-logits."""
    if "pair_near" not in out:
        return out["kp2d"].new_zeros(())
    kp, gt, vis = out["kp2d"].detach(), batch["kp2d"].to(out["kp2d"].dtype), batch["vis"]
    z = depth(batch["keypoints_3d"].to(kp.dtype), batch["C"].to(kp.dtype), _R(batch, kp.dtype))
    z = swap_pairs(z, pair_swaps(kp, gt))  # the depth of the member each point is matched to
    losses, weights = [], []
    for k, (i, j) in enumerate(FLIP_PAIRS):
        first, other = z[:, i], z[:, j]
        label = (first < other).to(kp.dtype)
        w = ((vis[:, i] > 0) & (vis[:, j] > 0) & ((first - other).abs() > min_depth_m)).to(kp.dtype)
        bce = F.binary_cross_entropy_with_logits(out["pair_near"][:, k], label, reduction="none")
        losses.append(bce * w)
        weights.append(w)
    return torch.stack(losses).sum() / torch.stack(weights).sum().clamp_min(1)


def loss_heading(out, batch) -> torch.Tensor:
    """Real batches: the squared chord of the network's theta_y against the labelled heading (the
    dataset's `heading_deg`, camera frame; data.loader.heading_target), over the items that have one.
    The label follows the frame, as theta_y does (the heading of SPEC §3 with no tilt or steering)."""
    m = batch["has_heading"].to(out["theta_y_vec"].dtype)
    e = _chord(out["theta_y_vec"], batch["heading_deg"])
    return (e * m).sum() / m.sum().clamp(min=1.0)


def loss_aux(out, batch) -> torch.Tensor:
    return ((out["aux"] - batch["box_info"][:, :2].to(out["aux"].dtype)) ** 2).mean()


def compute_losses(
    out: dict,
    batch: dict,
    cfg: LossConfig,
    kappa_mu: torch.Tensor | None = None,
    delta_scale_m: float = 0.1,
    real: bool = False,
    pairs: str = "named",
    perspective: bool = False,
) -> dict[str, torch.Tensor]:
    """The active (unweighted) terms as {name: scalar}; a real batch gets only REAL_TERMS (2DK, aux, heat,
    reproj, heading), a synthetic one every term but REAL_ONLY_TERMS.
    pairs: how Dec_2DK names the left/right pairs (model.keypoint_pairs): "named" (the SPEC's left /
    right), "either" (no identity: the better assignment is scored) or "depth" (nearer, farther).
    perspective: the crops are perspective crops (model.perspective_crop): projections onto them by P_b."""
    terms: dict[str, torch.Tensor] = {}
    names = REAL_TERMS if real else tuple(n for n in ALL_TERMS if n not in REAL_ONLY_TERMS)
    for name in cfg.active(names):
        if name == "R":
            terms[name] = loss_R(out, batch)
        elif name == "T":
            terms[name] = loss_T(out, batch)
        elif name == "ps":
            terms[name] = loss_ps(out, batch)
        elif name == "3D":
            terms[name] = loss_3D(out, batch, kappa_mu, delta_scale_m)
        elif name == "2DK":
            terms[name] = loss_2DK(out, batch, pairs, real)
        elif name == "2Dcon":
            terms[name] = loss_2Dcon(out, batch, pairs, perspective, cfg.con_to)
        elif name == "aux":
            terms[name] = loss_aux(out, batch)
        elif name == "heat":
            terms[name] = loss_heat(out, batch, cfg.heat_sigma, pairs, real)
        elif name == "near":
            terms[name] = loss_near(out, batch, cfg.near_min_depth_m)
        elif name == "reproj":
            terms[name] = loss_reproj(out, batch, cfg.reproj_scale, cfg.reproj_align, perspective)
        elif name == "heading":
            terms[name] = loss_heading(out, batch)
    return terms


def total_loss(terms: dict[str, torch.Tensor], cfg: LossConfig) -> torch.Tensor:
    """The one place the terms are weighted and summed."""
    if not terms:
        raise Bike8dError("loss: every term is switched off (loss.disabled / zero weights)")
    return sum(cfg.weight(k) * v for k, v in terms.items())
