"""The seven loss terms: zero at the ground truth, positive otherwise, switchable, vis-masked."""

import math

import pytest
import torch

from bike8d.errors import Bike8dError
from bike8d.kinematics.articulation import heading, repose
from bike8d.kinematics.keypoints import LEFT_HANDLE, PEDAL_LEFT, PEDAL_RIGHT
from bike8d.kinematics.pose import DOMAIN_CENTRE, DOMAIN_HALF, T_X, T_Z, THETA_P, THETA_S, THETA_X, THETA_Y
from bike8d.losses import (
    ABLATIONS,
    CON_TO,
    TERMS,
    LossConfig,
    compute_losses,
    loss_heading,
    loss_reproj,
    total_loss,
)
from tests.model.toydata import make_synthetic_set, truth_batch

DELTA_SCALE = 0.1


@pytest.fixture(scope="module")
def batch(tmp_path_factory):
    return truth_batch(make_synthetic_set(tmp_path_factory.mktemp("losses"), n=6))


def outputs_from(
    pose: torch.Tensor, canonical: torch.Tensor, kp2d: torch.Tensor, aux: torch.Tensor, kappa_mu: torch.Tensor
) -> dict:
    """Network-shaped outputs for a given pose/keypoints (what a perfect network would return)."""
    norm = (pose - pose.new_tensor(DOMAIN_CENTRE)) / pose.new_tensor(DOMAIN_HALF)
    vec = lambda deg: torch.stack([torch.cos(torch.deg2rad(deg)), torch.sin(torch.deg2rad(deg))], -1)  # noqa: E731
    return {
        "pose": pose,
        "pose_norm": norm,
        "theta_y_vec": vec(pose[:, THETA_Y]),
        "theta_p_vec": vec(pose[:, THETA_P]),
        "theta_p2_vec": vec(2 * pose[:, THETA_P]),
        "delta_norm": (canonical - kappa_mu) / DELTA_SCALE,
        "canonical": canonical,
        "keypoints_3d": repose(canonical, pose),
        "heading": heading(canonical, pose),
        "kp2d": kp2d.clone(),
        "aux": aux.clone(),
    }


def truth(batch):
    kmu = batch["canonical"].mean(0)
    return outputs_from(batch["pose"], batch["canonical"], batch["kp2d"], batch["box_info"][:, :2], kmu), kmu


def test_all_terms_zero_at_ground_truth(batch):
    out, kmu = truth(batch)
    terms = compute_losses(out, batch, LossConfig(), kmu, DELTA_SCALE)
    assert set(terms) == set(TERMS)
    for k, v in terms.items():
        assert float(v) < 1e-8, k


@pytest.mark.parametrize(
    "change, hit",
    [
        (lambda o: o["pose_norm"].__setitem__((slice(None), THETA_X), o["pose_norm"][:, THETA_X] + 0.3), "R"),
        (lambda o: o.__setitem__("theta_y_vec", torch.flip(o["theta_y_vec"], [1])), "R"),
        (lambda o: o["pose_norm"].__setitem__((slice(None), T_Z), o["pose_norm"][:, T_Z] - 0.2), "T"),
        (lambda o: o.__setitem__("theta_p_vec", -o["theta_p_vec"]), "ps"),
        (
            lambda o: o["pose_norm"].__setitem__(
                (slice(None), THETA_S), o["pose_norm"][:, THETA_S] * 0.5 + 0.1
            ),
            "ps",
        ),
        (lambda o: o.__setitem__("delta_norm", o["delta_norm"] + 0.5), "3D"),
        (lambda o: o.__setitem__("aux", o["aux"] + 0.1), "aux"),
    ],
)
def test_each_term_positive_when_its_quantity_is_wrong(batch, change, hit):
    out, kmu = truth(batch)
    change(out)
    terms = compute_losses(out, batch, LossConfig(), kmu, DELTA_SCALE)
    assert float(terms[hit]) > 1e-4
    for k, v in terms.items():
        if k != hit:
            assert float(v) < 1e-8, k


def test_pedal_double_angle_is_supervised(batch):
    out, kmu = truth(batch)
    out["theta_p2_vec"] = -out["theta_p2_vec"]  # 2 theta_p off by 180: theta_p off by 90
    assert float(compute_losses(out, batch, LossConfig(), kmu, DELTA_SCALE)["ps"]) > 0.1
    del out["theta_p2_vec"]  # single-angle networks (model.pedal_double_angle false)
    assert float(compute_losses(out, batch, LossConfig(), kmu, DELTA_SCALE)["ps"]) < 1e-8


def test_2d_terms_and_consistency(batch):
    out, kmu = truth(batch)
    out["kp2d"] = out["kp2d"] + 0.05  # moves Dec_2DK away from both the labels and the projection
    terms = compute_losses(out, batch, LossConfig(), kmu, DELTA_SCALE)
    assert float(terms["2DK"]) == pytest.approx(0.05**2, rel=1e-4)
    assert float(terms["2Dcon"]) == pytest.approx(0.05**2, rel=1e-3)
    # a wrong translation moves the projected 3D keypoints: only 2Dcon (and T) react
    pose = batch["pose"].clone()
    pose[:, T_Z] += 0.5
    out2 = outputs_from(pose, batch["canonical"], batch["kp2d"], batch["box_info"][:, :2], kmu)
    t2 = compute_losses(out2, batch, LossConfig(), kmu, DELTA_SCALE)
    assert float(t2["2Dcon"]) > 1e-5 and float(t2["2DK"]) < 1e-10


def test_2d_terms_ignore_invisible_keypoints(batch):
    out, kmu = truth(batch)
    b = dict(batch)
    b["vis"] = batch["vis"].clone()
    b["vis"][:, 0] = 0
    out["kp2d"][:, 0] += 0.7  # only an invisible keypoint is wrong
    terms = compute_losses(out, b, LossConfig(), kmu, DELTA_SCALE)
    assert float(terms["2DK"]) < 1e-10 and float(terms["2Dcon"]) < 1e-8


def test_periodic_angles_have_no_seam(batch):
    """179 deg vs -179 deg is a 2 deg error, not 358."""
    out, kmu = truth(batch)
    b = dict(batch)
    b["pose"] = batch["pose"].clone()
    b["pose"][:, THETA_Y] = 179.0
    out["theta_y_vec"] = torch.tensor([[math.cos(math.radians(-179)), math.sin(math.radians(-179))]]).expand(
        len(b["pose"]), 2
    )
    terms = compute_losses(out, b, LossConfig(disabled=["3D", "2Dcon"]), kmu, DELTA_SCALE)
    assert float(terms["R"]) == pytest.approx((2 / 180) ** 2 / 3, rel=1e-3)


def test_switching_terms_off_removes_them(batch):
    out, kmu = truth(batch)
    out["aux"] = out["aux"] + 0.3
    on = compute_losses(out, batch, LossConfig(), kmu, DELTA_SCALE)
    off = compute_losses(out, batch, LossConfig(disabled=["aux"]), kmu, DELTA_SCALE)
    assert "aux" in on and "aux" not in off
    assert float(total_loss(on, LossConfig())) > float(total_loss(off, LossConfig(disabled=["aux"])))
    zero = compute_losses(out, batch, LossConfig(beta_aux=0.0), kmu, DELTA_SCALE)
    assert "aux" not in zero
    six = compute_losses(out, batch, LossConfig(disabled=list(ABLATIONS["6d"])), kmu, DELTA_SCALE)
    assert set(six) == {"R", "T"}


def test_total_is_the_weighted_sum_with_paper_weights(batch):
    cfg = LossConfig()
    assert [cfg.weight(t) for t in TERMS] == [1, 1, 2, 0.5, 1, 1, 0.2]
    terms = {t: torch.tensor(float(i + 1)) for i, t in enumerate(TERMS)}
    assert float(total_loss(terms, cfg)) == pytest.approx(1 + 2 + 2 * 3 + 0.5 * 4 + 5 + 6 + 0.2 * 7)


def test_real_batches_get_only_2dk_and_aux(batch):
    out, kmu = truth(batch)
    assert set(compute_losses(out, batch, LossConfig(), kmu, DELTA_SCALE, real=True)) == {"2DK", "aux"}


def test_reprojection_term_known_values(batch):
    """loss_reproj: 0 where the pose projects onto the labels; a known Cauchy value for a known offset;
    on real batches only."""
    out, kmu = truth(batch)
    cfg = LossConfig(beta_reproj=1.0, reproj_scale=0.2)
    assert "reproj" not in compute_losses(out, batch, cfg, kmu, DELTA_SCALE)
    real = compute_losses(out, batch, cfg, kmu, DELTA_SCALE, real=True)
    assert set(real) == {"2DK", "aux", "reproj"}
    assert float(real["reproj"]) == pytest.approx(0.0, abs=1e-8)
    for dx, dy in ((0.1, 0.0), (0.3, -0.4), (5.0, 0.0)):
        moved = {**batch, "kp2d": batch["kp2d"] + torch.tensor([dx, dy])}
        got = float(loss_reproj(out, moved, 0.2))
        assert got == pytest.approx(0.04 * math.log1p((dx * dx + dy * dy) / 0.04), rel=1e-4)
    assert float(loss_reproj(out, {**batch, "kp2d": batch["kp2d"] + 5.0}, 0.2)) < 0.3  # robust: not 50
    # aligned: blind to a shift and scale of the whole projection, not to a change of its shape
    grown = {**batch, "kp2d": batch["kp2d"] * 1.3 + torch.tensor([0.2, -0.1])}
    assert float(loss_reproj(out, grown, 0.2, align=True)) == pytest.approx(0.0, abs=1e-8)
    assert float(loss_reproj(out, grown, 0.2)) > 1e-3
    bent = batch["kp2d"].clone()
    bent[:, 0] += torch.tensor([0.3, 0.0])
    assert float(loss_reproj(out, {**batch, "kp2d": bent}, 0.2, align=True)) > 1e-4


def test_heading_term_known_values(batch):
    """loss_heading: 0 at the labelled heading, the squared chord 4 sin^2(err / 2) / pi^2 (~ (err / 180
    deg)^2), 4 / pi^2 half a turn off, items without a label left out; on real batches only."""
    out, kmu = truth(batch)
    B = batch["pose"].shape[0]
    labelled = {**batch, "heading_deg": batch["pose"][:, THETA_Y], "has_heading": torch.ones(B)}
    cfg = LossConfig(beta_heading=1.0)
    assert "heading" not in compute_losses(out, labelled, cfg, kmu, DELTA_SCALE)
    real = compute_losses(out, labelled, cfg, kmu, DELTA_SCALE, real=True)
    assert set(real) == {"2DK", "aux", "heading"}
    assert float(real["heading"]) == pytest.approx(0.0, abs=1e-10)
    for err in (1.0, 10.0):
        off = {**labelled, "heading_deg": labelled["heading_deg"] + err}
        want = 4 * math.sin(math.radians(err) / 2) ** 2 / math.pi**2
        assert float(loss_heading(out, off)) == pytest.approx(want, rel=1e-5)
        assert want == pytest.approx((err / 180.0) ** 2, rel=3e-3)
    turned = {**labelled, "heading_deg": labelled["heading_deg"] + 180.0}
    assert float(loss_heading(out, turned)) == pytest.approx(4 / math.pi**2, rel=1e-6)
    # one item labelled half a turn off, the rest unlabelled: the mean over the labelled one alone
    mask = torch.zeros(B)
    mask[0] = 1.0
    one = float(loss_heading(out, {**turned, "has_heading": mask}))
    assert one == pytest.approx(4 / math.pi**2, rel=1e-6)
    assert float(loss_heading(out, {**turned, "has_heading": torch.zeros(B)})) == 0.0


def test_unknown_or_all_off_terms_are_errors(batch):
    with pytest.raises(Bike8dError, match="unknown term"):
        LossConfig(disabled=["LR"]).active()
    with pytest.raises(Bike8dError, match="every term"):
        total_loss({}, LossConfig())


def test_gradients_reach_every_prediction(batch):
    out, kmu = truth(batch)
    leaves = {}
    for k in ("pose_norm", "theta_y_vec", "theta_p_vec", "delta_norm", "kp2d", "aux"):
        leaves[k] = (out[k] + 0.01).requires_grad_(True)
        out[k] = leaves[k]
    pose = out["pose_norm"] * out["pose_norm"].new_tensor(DOMAIN_HALF) + out["pose_norm"].new_tensor(
        DOMAIN_CENTRE
    )
    out["keypoints_3d"] = repose(kmu + out["delta_norm"] * DELTA_SCALE, pose)
    total_loss(compute_losses(out, batch, LossConfig(), kmu, DELTA_SCALE), LossConfig()).backward()
    for k, v in leaves.items():
        assert v.grad is not None and v.grad.abs().sum() > 0, k


def test_symmetric_2d_terms_score_either_assignment_of_each_pair(batch):
    out, kmu = truth(batch)
    perm = list(range(11))
    perm[PEDAL_RIGHT], perm[PEDAL_LEFT] = PEDAL_LEFT, PEDAL_RIGHT  # the head names the pedals the other way
    out["kp2d"] = out["kp2d"][:, perm]
    plain = compute_losses(out, batch, LossConfig(), kmu, DELTA_SCALE)
    sym = compute_losses(out, batch, LossConfig(), kmu, DELTA_SCALE, pairs="either")
    assert float(plain["2DK"]) > 1e-4 and float(plain["2Dcon"]) > 1e-4
    assert float(sym["2DK"]) < 1e-10 and float(sym["2Dcon"]) < 1e-8
    # a real error is still an error, and the better assignment is taken per sample and per pair
    out["kp2d"][0, LEFT_HANDLE] += 0.1
    sym2 = compute_losses(out, batch, LossConfig(), kmu, DELTA_SCALE, pairs="either")
    nvis = float((batch["vis"] > 0).sum())
    expected = 2 * 0.1**2 / (2 * nvis) if batch["vis"][0, LEFT_HANDLE] > 0 else 0.0
    assert float(sym2["2DK"]) == pytest.approx(expected, rel=1e-3, abs=1e-12)


def test_symmetric_pair_uses_the_matched_keypoints_visibility(batch):
    out, kmu = truth(batch)
    b = dict(batch)
    b["vis"] = batch["vis"].clone()
    b["vis"][:, PEDAL_LEFT] = 0
    out["kp2d"][:, PEDAL_LEFT] += 0.5  # wrong only where nothing is labelled: free under either assignment
    terms = compute_losses(out, b, LossConfig(), kmu, DELTA_SCALE, pairs="either")
    assert float(terms["2DK"]) < 1e-10


def test_depth_named_pairs_are_scored_nearer_first(batch):
    from bike8d.geometry.camera import depth
    from bike8d.losses import order_pairs_by_depth

    out, kmu = truth(batch)
    z = depth(batch["keypoints_3d"], batch["C"])
    kp, vis = order_pairs_by_depth(batch["kp2d"], batch["vis"], batch["keypoints_3d"], batch["C"])
    for i, j in ((LEFT_HANDLE, 1), (PEDAL_RIGHT, PEDAL_LEFT)):
        near_i = z[:, i] <= z[:, j]
        assert torch.equal(kp[near_i, i], batch["kp2d"][near_i, i])
        assert torch.equal(kp[~near_i, i], batch["kp2d"][~near_i, j])
        assert torch.equal(vis[~near_i, i], batch["vis"][~near_i, j])
    out["kp2d"] = kp.clone()  # a head that names pairs nearer-first
    depth_terms = compute_losses(out, batch, LossConfig(), kmu, DELTA_SCALE, pairs="depth")
    assert float(depth_terms["2DK"]) < 1e-10 and float(depth_terms["2Dcon"]) < 1e-8
    if not torch.equal(kp, batch["kp2d"]):  # some pair of the set is nearer-right: "named" sees an error
        assert float(compute_losses(out, batch, LossConfig(), kmu, DELTA_SCALE)["2DK"]) > 1e-6
    # real batches (no 3D) fall back to either assignment
    real = compute_losses(out, batch, LossConfig(), kmu, DELTA_SCALE, real=True, pairs="depth")
    assert float(real["2DK"]) < 1e-10


def _gaussian_logp(kp2d: torch.Tensor, H: int, W: int, sigma: float) -> torch.Tensor:
    xs = (2 * torch.arange(W, dtype=torch.float64) + 1) / W - 1
    ys = (2 * torch.arange(H, dtype=torch.float64) + 1) / H - 1
    d2 = (xs - kp2d[..., :1].double()) ** 2
    e2 = (ys - kp2d[..., 1:].double()) ** 2
    logits = -(e2[..., :, None] + d2[..., None, :]) / (2 * (sigma * 2 / W) ** 2)
    return torch.log_softmax(logits.flatten(2), -1).view(*kp2d.shape[:2], H, W)


def test_heatmap_term_is_zero_at_the_target_and_respects_pairs_and_visibility(batch):
    from bike8d.losses import loss_heat

    out, kmu = truth(batch)
    out["heatmap"] = _gaussian_logp(batch["kp2d"], 24, 24, 1.0)
    assert float(loss_heat(out, batch, 1.0)) == pytest.approx(0.0, abs=1e-9)
    assert float(loss_heat(out, batch, 2.0)) > 0.05  # a wider target: a different distribution
    uniform = dict(out, heatmap=torch.full_like(out["heatmap"], -math.log(24 * 24)))
    assert float(loss_heat(uniform, batch, 1.0)) > 1.0
    # a peak at the other pedal: wrong for SPEC names, right when pairs carry no identity
    perm = list(range(11))
    perm[PEDAL_RIGHT], perm[PEDAL_LEFT] = PEDAL_LEFT, PEDAL_RIGHT
    swapped = dict(out, heatmap=out["heatmap"][:, perm])
    assert float(loss_heat(swapped, batch, 1.0)) > 0.1
    assert float(loss_heat(swapped, batch, 1.0, pairs="either")) == pytest.approx(0.0, abs=1e-9)
    b = dict(batch, vis=batch["vis"].clone())
    b["vis"][:, [PEDAL_RIGHT, PEDAL_LEFT]] = 0
    assert float(loss_heat(swapped, b, 1.0)) == pytest.approx(0.0, abs=1e-9)
    # off by default (weight 0: the paper's seven terms only); on, it joins the real-batch terms
    assert "heat" not in compute_losses(out, batch, LossConfig(), kmu, DELTA_SCALE)
    on = LossConfig(beta_heat=0.1)
    assert "heat" in compute_losses(out, batch, on, kmu, DELTA_SCALE, real=True)


def test_heatmap_term_joins_synthetic_batches_when_weighted(batch):
    out, kmu = truth(batch)
    out["heatmap"] = _gaussian_logp(batch["kp2d"], 12, 12, 1.0)
    terms = compute_losses(out, batch, LossConfig(beta_heat=0.1), kmu, DELTA_SCALE)
    assert "heat" in terms and float(terms["heat"]) == pytest.approx(0.0, abs=1e-9)
    assert float(total_loss(terms, LossConfig(beta_heat=0.1))) == pytest.approx(0.0, abs=1e-6)


def test_axial_pair_terms(batch):
    from bike8d.geometry.camera import depth
    from bike8d.losses import loss_heat, loss_near

    out, kmu = truth(batch)
    logp = _gaussian_logp(batch["kp2d"], 24, 24, 1.0)
    for i, j in ((LEFT_HANDLE, 1), (PEDAL_RIGHT, PEDAL_LEFT)):  # one two-peaked density a pair
        mix = torch.log((logp[:, i].exp() + logp[:, j].exp()) / 2)
        logp[:, i], logp[:, j] = mix, mix
    out["heatmap"] = logp
    assert float(loss_heat(out, batch, 1.0, pairs="axial")) == pytest.approx(0.0, abs=1e-6)
    assert float(loss_heat(out, batch, 1.0)) > 0.1  # read as named channels it is wrong
    # near-logits: right with the true depth order, wrong reversed; slots matched in 2D either way
    z = depth(batch["keypoints_3d"], batch["C"])
    sign = torch.stack([(z[:, 1] > z[:, 0]), (z[:, PEDAL_LEFT] > z[:, PEDAL_RIGHT])], 1).double() * 2 - 1
    out["pair_near"] = 20.0 * sign
    assert float(loss_near(out, batch, 0.0)) < 1e-6
    assert float(loss_near(dict(out, pair_near=-out["pair_near"]), batch, 0.0)) > 10.0
    perm = [1, 0, 2, 3, 4, 6, 5, 7, 8, 9, 10]  # the head put the points the other way round: labels follow
    flipped = dict(out, kp2d=out["kp2d"][:, perm], pair_near=-out["pair_near"])
    assert float(loss_near(flipped, batch, 0.0)) < 1e-6


@pytest.mark.parametrize("to", CON_TO)
def test_consistency_reaches_what_it_is_told(batch, to):
    """loss.con_to: the same L_2Dcon value whatever it reaches; its gradient reaches Dec_2DK's keypoints
    always, the translation only under "all", the rotation and articulation under "all" and
    "no_translation"."""
    _, kmu = truth(batch)
    pose = batch["pose"].clone()
    pose[:, T_Z] += 0.5  # the projection off the labels
    pose[:, THETA_Y] += 20.0
    pose.requires_grad_(True)
    kp2d = batch["kp2d"].clone().requires_grad_(True)
    out = outputs_from(pose, batch["canonical"], kp2d, batch["box_info"][:, :2], kmu)
    con = compute_losses(out, batch, LossConfig(con_to=to), kmu, DELTA_SCALE)["2Dcon"]
    plain = outputs_from(pose.detach(), batch["canonical"], batch["kp2d"], batch["box_info"][:, :2], kmu)
    reference = compute_losses(plain, batch, LossConfig(), kmu, DELTA_SCALE)
    assert float(con) == pytest.approx(float(reference["2Dcon"]))
    g_pose, g_kp = torch.autograd.grad(con, [pose, kp2d], allow_unused=True)
    assert float(g_kp.abs().sum()) > 1e-6
    g_pose = torch.zeros_like(pose) if g_pose is None else g_pose
    assert (float(g_pose[:, T_X:T_Z + 1].abs().sum()) > 1e-6) == (to == "all")
    assert (float(g_pose[:, THETA_Y].abs().sum()) > 1e-6) == (to != "keypoints")


def test_consistency_target_is_checked():
    with pytest.raises(Bike8dError, match="loss.con_to"):
        LossConfig(con_to="pose")
