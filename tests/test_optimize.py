"""The optimizers: ISA on toy energies (accuracy, batching, seeding, limits, hierarchy), the
shooting solver against a brute-force reference, the edge search, and the refinement on a
synthetic two-camera scene rendered by a reference rasterizer (cv2.fillConvexPoly)."""

from __future__ import annotations

import dataclasses
import itertools
import math

import cv2
import numpy as np
import pytest
import torch

from mocap.body import DEFAULT_PARTITION, NUM_DOFS, dof_index, resolve_partition
from mocap.body.topology import face_normals
from mocap.cameras import camera_centers, project
from mocap.config import field_docs, from_dict, to_dict
from mocap.errors import ConfigError, InputError
from mocap.optimize import (
    ISAConfig,
    RefineConfig,
    adaptive_beta,
    apply_limits,
    ar_prediction,
    contour_points,
    data_linearization,
    edge_map,
    effective_fraction,
    find_correspondences,
    find_edge_correspondences,
    hierarchical_isa,
    initial_spreads,
    isa_optimize,
    lasso_objective,
    refine_pose,
    regularizer_energy,
    select,
    shooting,
    soft_threshold,
    systematic_indices,
)
from mocap.optimize import refine as refine_mod


def gen(seed: int) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def quadratic(c):
    return lambda x: ((x - c) ** 2).sum(-1)


def rastrigin(c):
    def f(x):
        d = x - c
        return (d**2 - torch.cos(2 * math.pi * d)).sum(-1) + d.shape[-1]

    return f


class Counting:
    """Wraps an energy and records the batches it is called with."""

    def __init__(self, fn):
        self.fn, self.batches = fn, []

    def __call__(self, x):
        self.batches.append(x.clone())
        return self.fn(x)


# ----------------------------------------------------------------------------- ISA


def test_isa_finds_shifted_quadratic_minimum_in_11d():
    n = 11
    c = torch.linspace(-0.5, 0.5, n)
    box = torch.full((n,), 2.0)
    r = isa_optimize(quadratic(c), torch.zeros(n), -box, box, ISAConfig(), gen(0), torch.full((n,), 0.5))
    assert (r.estimate - c).abs().max() < 0.05
    assert torch.equal(r.estimate, r.weighted_mean)  # the paper's estimate
    assert r.best_energy <= r.energies.min() + 1e-12
    assert r.energies.shape == (25, 2 * n + 40) and r.weights.sum().item() == pytest.approx(1.0, abs=1e-5)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_isa_finds_rastrigin_global_minimum_in_6d(seed):
    n = 6
    c = torch.linspace(-0.4, 0.45, n)
    box = torch.full((n,), 2.0)
    r = isa_optimize(rastrigin(c), torch.zeros(n), -box, box, ISAConfig(), gen(seed), torch.full((n,), 0.5))
    assert (r.estimate - c).abs().max() < 0.05


def test_isa_polynomial_schedule_and_multinomial_resampling():
    n = 6
    c = torch.linspace(-0.3, 0.3, n)
    cfg = ISAConfig(schedule="polynomial", beta0=5.0, beta_exponent=1.0, resampling="multinomial")
    r = isa_optimize(quadratic(c), torch.zeros(n), torch.full((n,), -2.0), torch.full((n,), 2.0), cfg, gen(3), torch.full((n,), 0.3))
    assert torch.allclose(r.betas, 5.0 * torch.arange(1, 26, dtype=torch.float64))
    assert (r.estimate - c).abs().max() < 0.05


def test_isa_calls_energy_once_per_iteration_with_all_particles():
    n = 8
    f = Counting(quadratic(torch.zeros(n)))
    cfg = ISAConfig(iterations=7)
    isa_optimize(f, torch.ones(n), torch.full((n,), -3.0), torch.full((n,), 3.0), cfg, gen(0), torch.full((n,), 0.2))
    assert len(f.batches) == 7
    assert all(b.shape == (2 * n + 40, n) for b in f.batches)


def test_isa_is_seeded_and_resumable():
    n = 7
    args = (rastrigin(torch.full((n,), 0.2)), torch.zeros(n), torch.full((n,), -1.0), torch.full((n,), 1.0), ISAConfig())
    a = isa_optimize(*args, gen(11), torch.full((n,), 0.4))
    b = isa_optimize(*args, gen(11), torch.full((n,), 0.4))
    c = isa_optimize(*args, gen(12), torch.full((n,), 0.4))
    assert torch.equal(a.particles, b.particles) and torch.equal(a.estimate, b.estimate)
    assert not torch.equal(a.particles, c.particles)
    # a checkpoint: save the generator state, run, restore it, run again
    g = gen(5)
    state = g.get_state()
    first = isa_optimize(*args, g, torch.full((n,), 0.4))
    assert torch.equal(first.generator_state, g.get_state())
    g.set_state(state)
    again = isa_optimize(*args, g, torch.full((n,), 0.4))
    assert torch.equal(first.particles, again.particles)


@pytest.mark.parametrize("mode", ["reflect", "clamp"])
def test_isa_particles_stay_inside_limits(mode):
    n = 6
    lower = torch.tensor([-0.5, -0.2, 0.0, -math.inf, -1.0, -0.1])
    upper = torch.tensor([0.5, 0.3, 0.4, math.inf, 1.0, 0.1])
    target = torch.tensor([2.0, -2.0, 1.0, 0.6, 0.5, 0.0])  # mostly outside: particles press on the bounds
    f = Counting(quadratic(target))
    r = isa_optimize(f, torch.zeros(n), lower, upper, ISAConfig(limit_mode=mode), gen(0), torch.full((n,), 0.5))
    allp = torch.cat(f.batches)
    assert bool(((allp >= lower) & (allp <= upper)).all())
    expect = torch.maximum(torch.minimum(target, upper), lower)
    assert (r.estimate - expect).abs().max() < 0.08  # constrained minimum on the box


def test_apply_limits_reflect_and_clamp():
    lo, hi = torch.tensor([0.0, -math.inf, 0.0]), torch.tensor([1.0, 0.0, math.inf])
    x = torch.tensor([[1.25, 0.5, -0.3], [-0.25, -2.0, 4.0], [2.5, 0.0, 0.0]])
    r = apply_limits(x, lo, hi, "reflect")
    assert torch.allclose(r, torch.tensor([[0.75, -0.5, 0.3], [0.25, -2.0, 4.0], [0.5, 0.0, 0.0]]))
    c = apply_limits(x, lo, hi, "clamp")
    assert torch.allclose(c, torch.tensor([[1.0, 0.0, 0.0], [0.0, -2.0, 4.0], [1.0, 0.0, 0.0]]))


def test_systematic_resampling_and_selection_kernel():
    w = torch.tensor([0.5, 0.25, 0.125, 0.125], dtype=torch.float64)
    idx = systematic_indices(w, 8, gen(0))
    assert torch.bincount(idx, minlength=4).tolist() == [4, 2, 1, 1]  # exactly N w_i here
    # the best particle always keeps its slot; the others keep theirs with prob w_i / max w
    w2 = torch.tensor([0.7, 0.1, 0.1, 0.1], dtype=torch.float64)
    kept = torch.stack([select(w2, "multinomial", gen(s)) == torch.arange(4) for s in range(400)]).double()
    assert bool(kept[:, 0].all())
    assert kept[:, 1:].mean().item() == pytest.approx(1 / 7 + (6 / 7) * 0.1, abs=0.05)


def test_adaptive_beta_reaches_target_ess():
    e = torch.rand(62, generator=gen(0), dtype=torch.float64) * 10
    beta = adaptive_beta(e, 0.3)
    assert float(effective_fraction(e, beta)) == pytest.approx(0.3, abs=1e-4)
    assert adaptive_beta(e, 0.3, beta_min=10 * beta) == 10 * beta  # monotone schedule
    assert adaptive_beta(torch.ones(5), 0.3, beta_min=2.0) == 2.0  # flat energies


def test_hierarchical_isa_recovers_separable_minimum_over_39_dofs(body):
    stages = resolve_partition(DEFAULT_PARTITION)
    lower, upper = body.skeleton.lower, body.skeleton.upper
    cfg = ISAConfig()
    spreads = initial_spreads(cfg)
    target = (torch.rand(NUM_DOFS, generator=gen(1)) * 2 - 1) * spreads  # within a spread of the start
    target = torch.maximum(torch.minimum(target, upper - 0.01), lower + 0.01)
    scale = 1.0 / spreads**2  # every DoF as hard to find as the others
    f = Counting(lambda p: (scale * (p - target) ** 2).sum(-1))
    pose, spread, info = hierarchical_isa(f, torch.zeros(NUM_DOFS), stages, cfg, gen(0), spreads, lower, upper)
    assert list(info) == list(stages)
    assert len(f.batches) == cfg.iterations * len(stages)
    assert {b.shape for b in f.batches} == {(2 * len(d) + 40, NUM_DOFS) for d in stages.values()}
    assert ((pose - target).abs() / spreads).max() < 0.15
    assert spread.shape == (NUM_DOFS,) and bool((spread < spreads).all())


def test_hierarchical_isa_stage_holds_other_dofs_fixed():
    D = 10
    pose = torch.arange(D, dtype=torch.float32) / 10
    f = Counting(lambda p: ((p - 0.5) ** 2).sum(-1))
    res = hierarchical_isa(f, pose, {"a": [2, 3]}, ISAConfig(iterations=3), gen(0), torch.full((D,), 0.1))
    others = [i for i in range(D) if i not in (2, 3)]
    assert all(torch.equal(b[:, others], pose[others].expand(b.shape[0], -1)) for b in f.batches)
    assert torch.equal(res.pose[others], pose[others])


def test_isa_config_from_dict_and_docs():
    cfg = from_dict(ISAConfig, {"iterations": 10, "stage_spread_scale": {"torso": 0.5}})
    assert cfg.iterations == 10 and from_dict(ISAConfig, to_dict(cfg)) == cfg
    docs = field_docs(ISAConfig) | field_docs(RefineConfig)
    assert all(doc and src in ("paper", "chosen") for doc, src in docs.values())
    assert docs["iterations"][1] == "paper" and docs["lambda_reg"][1] == "paper"
    with pytest.raises(ConfigError):
        from_dict(ISAConfig, {"target_ess": 1.5})
    with pytest.raises(ConfigError):
        from_dict(RefineConfig, {"solver": "sgd"})


# ----------------------------------------------------------------------------- shooting


def test_soft_threshold():
    z = torch.tensor([-2.0, -0.5, 0.0, 0.3, 1.5])
    assert torch.allclose(soft_threshold(z, 0.5), torch.tensor([-1.5, 0.0, 0.0, 0.0, 1.0]))
    assert torch.allclose(soft_threshold(z, torch.tensor([0.0, 1.0, 1.0, 0.1, 2.0])), torch.tensor([-2.0, 0.0, 0.0, 0.2, 0.0]))


def brute_force_box_lasso(Q, q, lam, c, lo, hi):
    """Dense reference: try every pattern (at lower, at upper, at c, free with sign +/-) per
    coordinate, solve the stationarity equations of the free ones, keep the best feasible point."""
    n = len(q)
    best, best_x = np.inf, None
    for pattern in itertools.product(range(5), repeat=n):
        x = np.zeros(n)
        free = [j for j in range(n) if pattern[j] >= 3]
        fixed = [j for j in range(n) if pattern[j] < 3]
        for j in fixed:
            x[j] = (lo[j], hi[j], c[j])[pattern[j]]
        if free:
            s = np.array([1.0 if pattern[j] == 3 else -1.0 for j in free])
            rhs = q[free] - Q[np.ix_(free, fixed)] @ x[fixed] - lam * s
            x[free] = np.linalg.solve(Q[np.ix_(free, free)], rhs)
        if np.any(x < lo - 1e-12) or np.any(x > hi + 1e-12):
            continue
        val = 0.5 * x @ Q @ x - q @ x + lam * np.abs(x - c).sum()
        if val < best:
            best, best_x = val, x
    return best_x, best


@pytest.mark.parametrize("seed", [0, 1])
def test_shooting_matches_brute_force_box_lasso(seed):
    rng = np.random.default_rng(seed)
    n = 5
    A = rng.normal(size=(8, n))
    Q = A.T @ A + 0.1 * np.eye(n)
    q = rng.normal(size=n) * 3
    c = rng.normal(size=n) * 0.3
    lo, hi = -np.full(n, 0.8), np.full(n, 0.6)
    lam = 0.7
    ref_x, ref_val = brute_force_box_lasso(Q, q, lam, c, lo, hi)
    T = lambda a: torch.tensor(a, dtype=torch.float64)  # noqa: E731
    x, sweeps = shooting(T(Q), T(q), lam, T(c), torch.zeros(n, dtype=torch.float64), T(lo), T(hi), sweeps=2000, tol=1e-13)
    assert sweeps < 2000
    assert float(lasso_objective(T(Q), T(q), torch.full((n,), lam, dtype=torch.float64), T(c), x)) == pytest.approx(ref_val, abs=1e-9)
    assert np.allclose(x.numpy(), ref_x, atol=1e-5)


def test_shooting_plain_lasso_kkt_and_warm_start():
    rng = np.random.default_rng(3)
    A = torch.tensor(rng.normal(size=(30, 12)))
    b = torch.tensor(rng.normal(size=30))
    Q, q, lam = A.T @ A, A.T @ b, 2.0
    x, s_cold = shooting(Q, q, lam, torch.zeros(12, dtype=torch.float64), torch.zeros(12, dtype=torch.float64), sweeps=5000, tol=1e-12)
    g = q - Q @ x  # KKT of 0.5||Ax-b||^2 + lam||x||_1: g = lam sign(x) on the support, |g| <= lam off it
    on = x.abs() > 1e-9
    assert torch.allclose(g[on], lam * torch.sign(x[on]), atol=1e-6)
    assert bool((g[~on].abs() <= lam + 1e-6).all()) and 0 < int(on.sum()) < 12
    _, s_warm = shooting(Q, q, lam, torch.zeros(12, dtype=torch.float64), x, sweeps=5000, tol=1e-12)
    assert s_warm < s_cold


# ----------------------------------------------------------------------------- regularizer


def test_ar_prediction_and_regularizer():
    p = [torch.tensor([0.0, 1.0]), torch.tensor([1.0, 1.0]), torch.tensor([3.0, 1.0])]
    assert ar_prediction([], (3, -3, 1)) is None
    assert torch.equal(ar_prediction(p[-1:]), p[-1])  # constant position
    assert torch.equal(ar_prediction(p[-2:]), torch.tensor([5.0, 1.0]))  # constant velocity
    assert torch.equal(ar_prediction(p), torch.tensor([6.0, 1.0]))  # constant acceleration 3,-3,1
    assert torch.equal(ar_prediction(p, (2.5, -2.0, 0.5)), torch.tensor([5.5, 1.0]))
    x = torch.tensor([4.0, 0.0])
    e = regularizer_energy(x, p[-1], torch.tensor([6.0, 1.0]), 1.0, 2.0, squared=True)
    assert float(e) == pytest.approx(2.0 + 2 * 5.0)
    e1 = regularizer_energy(x, p[-1], torch.tensor([6.0, 1.0]), 1.0, 2.0, squared=False)
    assert float(e1) == pytest.approx(2.0 + 2 * math.sqrt(5.0))
    assert float(regularizer_energy(x, None, None)) == 0.0


# ----------------------------------------------------------------------------- edges


def step_image(H=60, W=80, x_edge=50):
    img = np.zeros((H, W, 3), np.uint8)
    img[:, :x_edge] = 255  # white left of column x_edge
    return img


def test_edge_search_finds_known_edge_at_known_offset():
    em = edge_map(step_image())
    uv = torch.tensor([[42.0, 30.0], [57.0, 20.0], [42.0, 30.0], [20.0, 30.0], [45.0, 25.0]])
    normals = torch.tensor([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [1.0, 0.0], [0.8, 0.6]])
    matched, valid = find_edge_correspondences(uv, normals, em.edges, em.angle, em.image, window=15)
    cols = torch.nonzero(em.edges[30]).reshape(-1)
    assert 49 <= int(cols.min()) and int(cols.max()) <= 50  # Canny puts the step at 49/50
    assert valid.tolist() == [True, True, False, False, True]  # parallel normal; edge 30 px away
    assert matched[0, 0].item() in cols.tolist() and matched[0, 1] == 30  # 7-8 px along +x
    assert matched[1, 0].item() in cols.tolist() and matched[1, 1] == 20  # searching along -x
    assert matched[4, 0].item() in cols.tolist()  # along a diagonal normal
    assert torch.equal(matched[3], uv[3])  # rejected rows keep the contour point


def test_edge_search_prefers_colour_then_distance():
    img = np.zeros((40, 80, 3), np.uint8)
    img[:, 20:40] = (255, 0, 0)  # red band, edges at x ~ 20 and ~ 40
    img[:, 40:60] = (0, 0, 255)  # blue band, edge at x ~ 60
    em = edge_map(img, low=20, high=60)
    uv = torch.tensor([[50.0, 20.0], [50.0, 20.0]])
    n = torch.tensor([[1.0, 0.0], [1.0, 0.0]])
    blue, red = torch.tensor([0.0, 0.0, 1.0]), torch.tensor([1.0, 0.0, 0.0])
    m, v = find_edge_correspondences(uv, n, em.edges, em.angle, em.image, window=15, ref_colour=torch.stack([blue, red]))
    assert bool(v.all())
    assert 58 <= m[0, 0] <= 61  # blue inside: the outer edge of the blue band
    assert 39 <= m[1, 0] <= 41  # red inside: the red/blue edge


# ----------------------------------------------------------------------------- synthetic scene


def look_at(eye, target, up=(0.0, 0.0, 1.0)):
    eye, target, up = (np.asarray(v, float) for v in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    R = np.stack([x, np.cross(z, x), z])
    return R, -R @ eye


@dataclasses.dataclass
class Cams:
    K: torch.Tensor
    R: torch.Tensor
    t: torch.Tensor


SIZE = (400, 400)


def two_cameras():
    f, H, W = 450.0, *SIZE
    K = np.array([[f, 0, W / 2 - 0.5], [0, f, H / 2 - 0.5], [0, 0, 1]])
    Rs, ts = zip(*(look_at(e, (0, 0, 0.9)) for e in [(0.3, -3.0, 1.0), (2.6, -1.5, 1.2)]))
    T = lambda a: torch.tensor(np.stack(a), dtype=torch.float32)  # noqa: E731
    return Cams(T([K, K]), T(Rs), T(ts))


def render_masks(verts, faces, cams):
    """Reference silhouettes: every projected triangle filled with cv2.fillConvexPoly."""
    uv, _ = project(verts[None], cams.K, cams.R, cams.t)
    tris = faces.numpy()
    masks = []
    for c in range(uv.shape[0]):
        m = np.zeros(SIZE, np.uint8)
        pts = np.round(uv[c].numpy() * 16).astype(np.int32)  # 4 bits of sub-pixel precision
        for tri in pts[tris]:
            cv2.fillConvexPoly(m, tri, 1, lineType=cv2.LINE_8, shift=4)
        masks.append(m)
    return uv, masks


def tiny_silhouette_contour(verts, faces, K, R, t, image_size, grazing=0.3, band=1.5):
    """Test stand-in for renderers.silhouette_contour: vertices whose normal is near-perpendicular
    to the view ray and that project within ``band`` px of the reference silhouette's outline;
    normals from the gradient of the outline's signed distance (outward)."""
    v = verts[0]
    uv, masks = render_masks(v, faces, Cams(K, R, t))
    fn = face_normals(v, faces)
    vn = torch.zeros_like(v).index_add_(0, faces.reshape(-1), fn.repeat_interleave(3, 0))
    vn = vn / vn.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    centres = camera_centers(R, t)
    H, W = image_size
    picks = []
    for c, m in enumerate(masks):
        sdf = cv2.distanceTransform(1 - m, cv2.DIST_L2, 5) - cv2.distanceTransform(m, cv2.DIST_L2, 5)
        smooth = cv2.GaussianBlur(sdf, (0, 0), 1.5)
        gx, gy = (torch.from_numpy(cv2.Sobel(smooth, cv2.CV_32F, *d)) for d in ((1, 0), (0, 1)))
        view = v - centres[c]
        graze = (vn * view).sum(-1).abs() < grazing * view.norm(dim=-1)
        ix = uv[c, :, 0].round().long().clamp(0, W - 1)
        iy = uv[c, :, 1].round().long().clamp(0, H - 1)
        near = torch.from_numpy(sdf)[iy, ix].abs() <= band
        sel = torch.nonzero(graze & near).reshape(-1)
        nrm = torch.stack([gx[iy[sel], ix[sel]], gy[iy[sel], ix[sel]]], -1)
        ok = nrm.norm(dim=-1) > 1e-6
        picks.append((sel[ok], uv[c, sel[ok]], nrm[ok] / nrm[ok].norm(dim=-1, keepdim=True)))
    M = max(len(p[0]) for p in picks)
    C = len(picks)
    out = {"vertex_idx": torch.zeros(1, C, M, dtype=torch.long), "uv": torch.zeros(1, C, M, 2),
           "normal": torch.zeros(1, C, M, 2), "mask": torch.zeros(1, C, M, dtype=torch.bool)}  # fmt: skip
    for c, (sel, p, nrm) in enumerate(picks):
        k = len(sel)
        out["vertex_idx"][0, c, :k], out["uv"][0, c, :k], out["normal"][0, c, :k] = sel, p, nrm
        out["mask"][0, c, :k] = True
    return out


TRUE_POSE = {"l_shoulder_abd": -0.6, "r_shoulder_abd": -0.3, "l_elbow_flex": 0.4}


@pytest.fixture(scope="module")
def scene(body):
    cams = two_cameras()
    true = body.pose_from_dict(TRUE_POSE)
    _, masks = render_masks(body.vertices(true[None])[0], body.faces, cams)
    frames = torch.stack([torch.from_numpy(m).float()[..., None].expand(-1, -1, 3) for m in masks])  # white on black
    return cams, true, frames


def test_data_linearization_matches_autograd(body, scene):
    cams, true, frames = scene
    cfg = RefineConfig()
    verts = body.vertices(true[None])[0]
    contour = contour_points(body, verts, None, cams, SIZE, silhouette_fn=tiny_silhouette_contour)
    maps = [edge_map(f) for f in frames]
    corr = find_correspondences(verts, contour, cams, maps, cfg)
    assert corr.count > 300
    sub = refine_mod.Correspondences(*(f[::25] for f in corr))
    pose = true + 0.02 * torch.randn(NUM_DOFS, generator=gen(0))
    r0, A = data_linearization(body, pose, sub, cfg)

    def residuals(p):
        return refine_mod._residuals(body.vertices(p[None])[0], sub, cfg.distance_scale).reshape(-1)

    J = torch.autograd.functional.jacobian(residuals, pose)
    assert torch.allclose(r0, residuals(pose), atol=1e-4)
    assert torch.allclose(A, J, atol=2e-3 * float(J.abs().max()))


ARM = ["l_shoulder_abd", "l_shoulder_flex", "l_elbow_flex"]


def perturbed(true):
    start = true.clone()
    for name, d in zip(ARM, (0.1, 0.04, -0.05)):  # a few degrees on the left arm
        start[dof_index(name)] += d
    return start


@pytest.mark.parametrize("solver", ["shooting", "adam"])
def test_refinement_decreases_energy_and_moves_arm_toward_truth(body, scene, solver):
    cams, true, frames = scene
    start = perturbed(true)
    cfg = RefineConfig(solver=solver, outer_iterations=5)
    res = refine_pose(body, start, cams, frames, history=[start], cfg=cfg, silhouette_fn=tiny_silhouette_contour)
    arm = [dof_index(n) for n in ARM]
    err0 = (start[arm] - true[arm]).norm()
    err1 = (res.pose[arm] - true[arm]).norm()
    assert res.energy_after < 0.8 * res.energy_before
    assert err1 < 0.85 * err0
    abd = dof_index("l_shoulder_abd")
    assert abs(res.pose[abd] - true[abd]) < 0.5 * abs(start[abd] - true[abd])
    assert res.n_matches > 300
    assert bool(((res.pose >= body.skeleton.lower) & (res.pose <= body.skeleton.upper)).all())


def test_refinement_uses_extra_energy_and_uint8_frames(body, scene):
    cams, true, frames = scene
    wrist = dof_index("l_wrist_dev")  # hardly visible in the silhouettes
    extra = lambda p: 200.0 * (p[0, wrist] - 0.2) ** 2  # noqa: E731
    frames_u8 = [(f.numpy() * 255).astype(np.uint8) for f in frames]
    cfg = RefineConfig(outer_iterations=2)
    res = refine_pose(body, true, cams, frames_u8, history=[true], cfg=cfg, extra_energy=extra, silhouette_fn=tiny_silhouette_contour)
    assert res.pose[wrist] > 0.15  # pulled by the extra term against the L1 term (lambda_reg = 3)
    off = refine_pose(body, true, cams, frames_u8, history=[true], cfg=dataclasses.replace(cfg, use_extra_energy=False),
                      extra_energy=extra, silhouette_fn=tiny_silhouette_contour)  # fmt: skip
    assert abs(off.pose[wrist]) < 0.02


def test_refinement_rejects_bad_input(body, scene):
    cams, true, frames = scene
    with pytest.raises(InputError):
        refine_pose(body, true[:10], cams, frames, silhouette_fn=tiny_silhouette_contour)
    with pytest.raises(InputError):
        refine_pose(body, true, cams, frames[:1], silhouette_fn=tiny_silhouette_contour)
    # no edges at all (a black image): nothing to match, the pose is left as it is
    black = torch.zeros_like(frames)
    res = refine_pose(body, true, cams, black, silhouette_fn=tiny_silhouette_contour)
    assert res.n_matches == 0 and torch.equal(res.pose, true)


@pytest.mark.parametrize(
    "overrides",
    [{"solver": "lbfgs", "outer_iterations": 2, "torch_steps": 10}, {"l2_squared": False, "outer_iterations": 3}],
)
def test_refinement_variants_decrease_energy(body, scene, overrides):
    cams, true, frames = scene
    start = perturbed(true)
    history = [start - 0.01, start - 0.005, start]  # three previous frames: the AR(3) prediction
    cfg = from_dict(RefineConfig, overrides)
    res = refine_pose(body, start, cams, frames, history=history, cfg=cfg, silhouette_fn=tiny_silhouette_contour)
    assert res.energy_after < res.energy_before and 1 <= res.rounds <= cfg.outer_iterations


def test_contour_points_on_edges_and_renderer_like_output():
    from mocap.optimize import as_contour_points, contour_points_3d

    verts = torch.tensor([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 2.0, 0.0]])
    p = contour_points_3d(verts, torch.tensor([[0, 1], [1, 2], [2, 2]]), torch.tensor([0.25, 0.5, 0.0]))
    assert torch.allclose(p, torch.tensor([[0.25, 0.0, 0.0], [0.5, 1.0, 0.0], [0.0, 2.0, 0.0]]))
    out = {"edge_idx": torch.zeros(1, 2, 3, 2, dtype=torch.long), "alpha": torch.zeros(1, 2, 3),
           "uv": torch.zeros(1, 2, 3, 2), "normals": torch.zeros(1, 2, 3, 2), "valid": torch.ones(1, 2, 3)}  # fmt: skip
    cp = as_contour_points(out)
    assert cp.vidx.shape == (2, 3, 2) and cp.mask.dtype == torch.bool and cp.alpha.shape == (2, 3)
    with pytest.raises(InputError):
        as_contour_points({"uv": torch.zeros(2, 3, 2)})
