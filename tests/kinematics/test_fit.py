"""Articulation fitting (kinematics.fit): exact recovery, invariance to body-pose errors, the prior."""

import numpy as np
import pytest
import torch

from bike8d.geometry.camera import Camera, depth, project
from bike8d.geometry.crop import crop_points, normalise_crop
from bike8d.kinematics.articulation import repose
from bike8d.kinematics.fit import (
    assign_pairs,
    depth_from_keypoints,
    fit_articulation,
    project_to_crop,
    refine_pose,
    similarity_2d,
    spread_2d,
)
from bike8d.kinematics.keypoints import (
    FRONT_WHEEL_CENTER,
    LEFT_HANDLE,
    PEDAL_LEFT,
    PEDAL_RIGHT,
    RIGHT_HANDLE,
    SEAT,
)
from bike8d.kinematics.pose import T_X, T_Z, THETA_P, THETA_S, THETA_X, THETA_Y, THETA_Z, sample_uniform
from tests.kinematics.test_articulation import KC


def _wrap(d):
    return (d + 180.0) % 360.0 - 180.0


def _scene(n, seed=0, side_view=False):
    """n random SPEC poses of the toy bicycle: canonical, pose, camera, box, crop keypoints."""
    pose = sample_uniform(np.random.default_rng(seed), n)
    if side_view:  # right side towards the camera, upright
        pose[:, [THETA_X, THETA_Y, THETA_Z]] = 0.0
    cam = Camera.default()
    K = np.repeat(cam.K[None], n, 0)
    C = np.repeat(np.asarray(cam.C, float)[None], n, 0)
    kc = np.repeat(KC[None], n, 0)
    uv = project(repose(kc, pose), K, C)  # (n, 11, 2)
    lo, hi = uv.min(1) - 5, uv.max(1) + 5
    box = np.concatenate([lo, hi - lo], 1)
    kp = normalise_crop(crop_points(uv, box, 512), 512)
    t = {
        k: torch.as_tensor(v, dtype=torch.float64)
        for k, v in dict(kc=kc, pose=pose, K=K, C=C, box=box, kp=kp).items()
    }
    return t


def _fit(sc, start, kp=None, **kw):
    """fit_articulation on a scene: its canonical keypoints, camera and boxes; kp defaults to exact."""
    return fit_articulation(
        sc["kc"], start, sc["kp"] if kp is None else kp, sc["K"], sc["C"], sc["box"], **kw
    )


def test_similarity_2d_recovers_a_known_transform():
    g = torch.Generator().manual_seed(0)
    src = torch.randn(4, 6, 2, generator=g, dtype=torch.float64)
    ang = torch.tensor([0.3, -2.0, 3.0, 0.0], dtype=torch.float64)
    R = torch.stack([torch.stack([ang.cos(), -ang.sin()], -1), torch.stack([ang.sin(), ang.cos()], -1)], -2)
    s = torch.tensor([0.5, 2.0, 1.0, 3.3], dtype=torch.float64)
    t = torch.randn(4, 2, generator=g, dtype=torch.float64)
    dst = s[:, None, None] * torch.einsum("bij,bnj->bni", R, src) + t[:, None]
    s2, R2, t2 = similarity_2d(src, dst)
    assert torch.allclose(s2, s) and torch.allclose(R2, R) and torch.allclose(t2, t)


def test_exact_keypoints_give_the_true_angles_to_the_grid_step():
    sc = _scene(64)
    start = sc["pose"].clone()
    start[:, [THETA_P, THETA_S]] = 0.0  # the fit must not need them
    fit = _fit(sc, start, step_deg=1.0)
    assert _wrap(fit[:, THETA_P] - sc["pose"][:, THETA_P]).abs().max() <= 0.5 + 1e-9
    assert (fit[:, THETA_S] - sc["pose"][:, THETA_S]).abs().max() <= 0.5 + 1e-9
    others = [i for i in range(8) if i not in (THETA_P, THETA_S)]
    assert torch.equal(fit[:, others], start[:, others])  # the rest of the pose is kept


def test_translation_and_depth_errors_are_absorbed_by_the_alignment():
    sc = _scene(64, seed=1)
    start = sc["pose"].clone()
    start[:, [THETA_P, THETA_S]] = 0.0
    start[:, T_X : T_Z + 1] += torch.tensor([0.3, -0.2, 0.8], dtype=torch.float64)  # a wrong T
    fit = _fit(sc, start, step_deg=1.0)
    err_p = _wrap(fit[:, THETA_P] - sc["pose"][:, THETA_P]).abs()
    assert err_p.median() <= 2.0 and err_p.mean() < 5.0  # a wrong T also changes the viewing ray
    assert (fit[:, THETA_S] - sc["pose"][:, THETA_S]).abs().median() <= 3.0
    # while fitting without the alignment's help, a far worse start would mislead it: the yaw matters
    start[:, THETA_Y] += 150.0
    worse = _fit(sc, start, step_deg=1.0)
    assert _wrap(worse[:, THETA_P] - sc["pose"][:, THETA_P]).abs().mean() > 5 * err_p.mean()


def test_swapped_pedals_give_the_half_turn():
    sc = _scene(32, seed=2, side_view=True)
    kp = sc["kp"].clone()
    kp[:, [PEDAL_RIGHT, PEDAL_LEFT]] = kp[:, [PEDAL_LEFT, PEDAL_RIGHT]]
    fit = _fit(sc, sc["pose"], kp, params=("theta_p",), step_deg=1.0)
    # seen from the side the pedals' +-w offset is depth only: swapping them is the half turn, up to
    # the perspective of that offset (near bicycles: a few degrees)
    assert _wrap(fit[:, THETA_P] - sc["pose"][:, THETA_P] - 180.0).abs().max() < 15.0


def test_prior_decides_when_keypoints_say_nothing():
    sc = _scene(16, seed=3)
    start = sc["pose"].clone()
    fit = _fit(sc, start, torch.zeros_like(sc["kp"]), sigma=1e6, prior_deg=5.0)
    assert _wrap(fit[:, THETA_P] - start[:, THETA_P]).abs().max() <= 1.0 + 1e-9  # step 2: nearest cell
    assert (fit[:, THETA_S] - start[:, THETA_S]).abs().max() <= 1.0 + 1e-9


@pytest.mark.parametrize("params", [("theta_p",), ("theta_s",)])
def test_only_the_named_angle_changes(params):
    sc = _scene(8, seed=4)
    start = sc["pose"].clone()
    start[:, [THETA_P, THETA_S]] = 0.0
    fit = _fit(sc, start, params=params)
    kept = THETA_S if params == ("theta_p",) else THETA_P
    assert torch.equal(fit[:, kept], start[:, kept])
    changed = THETA_P if params == ("theta_p",) else THETA_S
    assert not torch.equal(fit[:, changed], start[:, changed])


def test_symmetric_fit_finds_the_angle_whichever_way_the_pedals_are_named():
    sc = _scene(32, seed=6)
    kp = sc["kp"].clone()
    kp[::2, [PEDAL_RIGHT, PEDAL_LEFT]] = kp[::2, [PEDAL_LEFT, PEDAL_RIGHT]]  # half of them named wrongly
    start = sc["pose"].clone()
    fit = _fit(sc, start, kp, params=("theta_p",), step_deg=1.0, pairs="either")
    # exact for one of the two assignments: the true angle, or (identity lost) nearly its half turn
    err = _wrap(fit[:, THETA_P] - sc["pose"][:, THETA_P]).abs()
    assert torch.minimum(err, 180.0 - err).median() <= 0.5 + 1e-9
    # a prior around the true angle settles the half turn
    fit2 = _fit(sc, start, kp, params=("theta_p",), step_deg=1.0, pairs="either", prior_deg=60.0, sigma=0.03)
    assert _wrap(fit2[:, THETA_P] - sc["pose"][:, THETA_P]).abs().median() <= 1.0


def test_assign_pairs_follows_the_reference():
    sc = _scene(8, seed=7)
    kp = sc["kp"].clone()
    kp[:, [PEDAL_RIGHT, PEDAL_LEFT]] = kp[:, [PEDAL_LEFT, PEDAL_RIGHT]]
    kp[:4, [LEFT_HANDLE, RIGHT_HANDLE]] = kp[:4, [RIGHT_HANDLE, LEFT_HANDLE]]
    assert torch.equal(assign_pairs(kp, sc["kp"]), sc["kp"])
    ref = project_to_crop(sc["kc"], sc["pose"], sc["K"], sc["C"], sc["box"])
    assert torch.allclose(ref, sc["kp"])


def test_refine_pose_recovers_the_pose_from_exact_keypoints():
    sc = _scene(48, seed=8)
    sig = torch.tensor([30, 15, 2.5, 15, 1.5, 0.05, 0.04, 0.5], dtype=torch.float64)
    start = (
        sc["pose"]
        + torch.randn(sc["pose"].shape, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
        * sig
        * 0.2
    )
    start[:, THETA_P] = sc["pose"][:, THETA_P] + 5.0  # within the basin: refine_pose is local
    out = refine_pose(sc["kc"], start, sc["kp"], sc["K"], sc["C"], sc["box"], sig, sigma=0.005)
    err = (out - sc["pose"]).abs()
    err[:, [THETA_P, THETA_Y]] = _wrap(out - sc["pose"])[:, [THETA_P, THETA_Y]].abs()
    before = (start - sc["pose"]).abs().median(0).values
    assert (err.median(0).values < 0.3 * before).all()
    # keypoints that say nothing (huge sigma) leave the prior: the input pose
    same = refine_pose(sc["kc"], start, sc["kp"], sc["K"], sc["C"], sc["box"], sig, sigma=1e6)
    assert torch.allclose(
        same,
        torch.where(torch.isin(torch.arange(8), torch.tensor([THETA_P, THETA_Y])), _wrap(start), start),
        atol=1e-6,
    )


def test_refine_pose_per_keypoint_sigma_discounts_the_unsure_keypoints():
    sc = _scene(24, seed=10)
    sig = torch.tensor([30, 15, 2.5, 15, 1.5, 0.05, 0.04, 0.5], dtype=torch.float64)
    start = sc["pose"].clone()
    start[:, THETA_Y] += 6.0

    def fit(kp, sigma):
        return refine_pose(sc["kc"], start, kp, sc["K"], sc["C"], sc["box"], sig, sigma=sigma)

    exact = fit(sc["kp"], 0.01)  # a number, or the same number for every keypoint
    assert torch.allclose(exact, fit(sc["kp"], torch.full((24, 11), 0.01)))
    bad = sc["kp"].clone()
    bad[:, [FRONT_WHEEL_CENTER, SEAT], 0] += 0.015  # two keypoints off by 1.5 sigma (inside the Huber)
    unsure = torch.full((24, 11), 0.01, dtype=torch.float64)
    unsure[:, [FRONT_WHEEL_CENTER, SEAT]] = 1.0  # ... and known to be unsure
    pulled = (fit(bad, 0.01) - exact).abs().max(0).values  # trusted, they pull every parameter
    kept = (fit(bad, unsure) - fit(sc["kp"], unsure)).abs().max(0).values
    assert (pulled > 0).all() and (kept < 0.05 * pulled).all()


def test_depth_ordered_pairs_settle_the_half_turn():
    sc = _scene(64, seed=9)
    X = repose(sc["kc"], sc["pose"])
    z = depth(X, sc["C"])
    kp = sc["kp"].clone()
    for i, j in ((LEFT_HANDLE, RIGHT_HANDLE), (PEDAL_RIGHT, PEDAL_LEFT)):
        swap = z[:, j] < z[:, i]  # slot i holds the nearer one
        kp[swap, i], kp[swap, j] = sc["kp"][swap, j], sc["kp"][swap, i]
    start = sc["pose"].clone()
    start[:, [THETA_P, THETA_S]] = 0.0
    fit = _fit(sc, start, kp, step_deg=1.0, pairs="depth")
    assert _wrap(fit[:, THETA_P] - sc["pose"][:, THETA_P]).abs().max() <= 0.5 + 1e-9  # the full circle
    assert (fit[:, THETA_S] - sc["pose"][:, THETA_S]).abs().max() <= 0.5 + 1e-9
    # read as SPEC names, depth-ordered keypoints give wrong angles wherever the right side is farther
    named = _fit(sc, start, kp, step_deg=1.0)
    assert _wrap(named[:, THETA_P] - sc["pose"][:, THETA_P]).abs().mean() > 20.0


def test_per_sample_swap_penalties():
    sc = _scene(16, seed=10)
    X = repose(sc["kc"], sc["pose"])
    z = depth(X, sc["C"])
    kp = sc["kp"].clone()
    swap = z[:, PEDAL_LEFT] < z[:, PEDAL_RIGHT]  # depth-ordered pedals...
    kp[swap, PEDAL_RIGHT], kp[swap, PEDAL_LEFT] = sc["kp"][swap, PEDAL_LEFT], sc["kp"][swap, PEDAL_RIGHT]
    kp[:8, [PEDAL_RIGHT, PEDAL_LEFT]] = kp[:8, [PEDAL_LEFT, PEDAL_RIGHT]]  # ...wrongly ordered in half
    pen = torch.zeros(16, 2, dtype=torch.float64)
    pen[8:] = 100.0  # trusted where the order is right, free where it is wrong
    fit = _fit(sc, sc["pose"], kp, params=("theta_p",), step_deg=1.0, pairs="depth", swap_penalty=pen)
    err = _wrap(fit[:, THETA_P] - sc["pose"][:, THETA_P]).abs()
    assert err[8:].max() <= 0.5 + 1e-9
    assert torch.minimum(err[:8], 180 - err[:8]).median() <= 0.5 + 1e-9  # free: at least the axis is right


def test_spread_2d_known_value_and_order_free():
    square = torch.tensor([[[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]]], dtype=torch.float64)
    assert torch.allclose(spread_2d(square), torch.tensor([2.0**0.5], dtype=torch.float64))
    assert torch.allclose(spread_2d(square[:, [2, 0, 3, 1]]), spread_2d(square))
    assert torch.allclose(spread_2d(3 * square + 7), 3 * spread_2d(square))


@pytest.mark.parametrize("factor", [0.4, 1.0, 2.5])
def test_depth_from_keypoints_finds_the_depth_of_exact_keypoints(factor):
    sc = _scene(16, seed=3)
    start = sc["pose"].clone()
    C = sc["C"]
    start[:, T_X : T_Z + 1] = C + (sc["pose"][:, T_X : T_Z + 1] - C) * factor  # same ray, wrong depth
    out = depth_from_keypoints(sc["kc"], start, sc["kp"], sc["K"], C, sc["box"])
    assert torch.allclose(out[:, T_X : T_Z + 1], sc["pose"][:, T_X : T_Z + 1], atol=0.02)
    assert torch.equal(out[:, :T_X], start[:, :T_X])  # rotation and articulation untouched
    # the ground keypoint keeps its pixel
    g = lambda p: project(p[:, None, T_X : T_Z + 1].numpy(), sc["K"].numpy(), sc["C"].numpy())
    assert np.allclose(g(out), g(start), atol=1e-6)
    # the input is not changed in place
    assert torch.equal(start[:, T_X : T_Z + 1], C + (sc["pose"][:, T_X : T_Z + 1] - C) * factor)


def test_depth_from_keypoints_clamps_each_step():
    sc = _scene(4, seed=5)
    far = sc["kp"] * 0.001  # keypoints a thousand times smaller: the bicycle far away, at most 5x a step
    out = depth_from_keypoints(sc["kc"], sc["pose"], far, sc["K"], sc["C"], sc["box"], iters=1)
    ratio = depth(out[:, None, T_X : T_Z + 1], sc["C"]) / depth(sc["pose"][:, None, T_X : T_Z + 1], sc["C"])
    assert torch.allclose(ratio, torch.full_like(ratio, 5.0))
