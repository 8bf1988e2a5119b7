"""``mocap bench energy``: E_opt evaluations per second for 54 particles x 2 cameras.

One call scores a whole annealing iteration's particle set (2n + P = 54 poses) in 2 cameras.
The split is rasterization (``renderers.rasterize`` + ``points_under_pixels``, when the package
provides them) versus the rest (psi_f gathers, eq. 6, eq. 7 with its projections and geodesic
test). Without the rasterizer the non-raster part is measured on face-id maps and surface points
made analytically: each particle is a 5120-triangle ellipsoid the size of a person, translated a
little, intersected with every pixel ray (and each hit assigned the triangle whose centroid is
nearest), which gives realistic coverage and triangle-id statistics.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np
import torch

from mocap.appearance.gaussians import colour_features, fit_colour_models
from mocap.energy.model_view import model_view_fast
from mocap.energy.objective import EnergyConfig, energy_opt, make_hop_test
from mocap.energy.observation import FrameObservation
from mocap.energy.view_view import view_view_energy
from mocap.energy.window import grid_shape, window_coords

__all__ = ["run"]

PARTICLES = 54
CAMERAS = 2
SIZE = (480, 240)  # full-res window of a person ~1.6 m tall at 4 m with f = 1000 px (1080p)
STRIDE = 2
RADII = (0.25, 0.15, 0.8)  # ellipsoid semi-axes, metres (z up)


def _look_at(centre: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    z = target - centre
    z = z / np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x = x / np.linalg.norm(x)
    y = np.cross(z, x)
    r = np.stack([x, y, z])
    return r, -r @ centre


def _scene(device: torch.device, seed: int = 0):
    import trimesh

    sphere = trimesh.creation.icosphere(subdivisions=4)  # 5120 triangles
    unit = torch.from_numpy(np.array(sphere.vertices)).float()
    faces = torch.from_numpy(np.array(sphere.faces)).long()
    radii = torch.tensor(RADII)
    target = np.array([0.0, 0.0, 1.0])
    ks, rs, ts = [], [], []
    for az in (0.0, 70.0):
        a = math.radians(az)
        r, t = _look_at(np.array([4 * math.sin(a), -4 * math.cos(a), 1.2]), target)
        ks.append([[1000.0, 0, 960], [0, 1000.0, 540], [0, 0, 1]])
        rs.append(r)
        ts.append(t)
    K = torch.tensor(ks).float()
    R = torch.from_numpy(np.array(rs)).float()
    t = torch.from_numpy(np.array(ts)).float()
    # Window origin: the projected centre minus half the window.
    c_cam = (R @ torch.tensor(target).float()) + t
    uv = (K @ c_cam.unsqueeze(-1)).squeeze(-1)
    uv = uv[:, :2] / uv[:, 2:]
    origin = (uv - torch.tensor([SIZE[1] / 2, SIZE[0] / 2])).round().long()
    g = torch.Generator().manual_seed(seed)
    h, w = grid_shape(SIZE, STRIDE)
    colours = torch.rand(CAMERAS, h, w, 3, generator=g)
    # Foreground models of every (camera, triangle): 10 random pixels each, 5 clusters (the cost
    # of eq. 3 is the gather of all K clusters' weights, whatever they hold).
    nf = faces.shape[0]
    px = torch.rand(CAMERAS * nf * 10, 3, generator=g)
    region = torch.arange(CAMERAS * nf).repeat_interleave(10)
    models = fit_colour_models(px, region, CAMERAS * nf, k=5, min_pixels_per_cluster=2)
    obs = FrameObservation(
        colours=colours, features=colour_features(colours), valid=torch.ones(CAMERAS, h, w, dtype=torch.bool),
        psi_b=torch.rand(CAMERAS, h, w, generator=g), fg_weights=models.weights.view(CAMERAS, nf, 5, 10),
        K=K, R=R, t=t, origin=origin, size=SIZE, stride=STRIDE,
    )
    offsets = 0.03 * torch.randn(PARTICLES, 3, generator=g)
    offsets[0] = 0
    verts = unit * radii + torch.tensor(target).float() + offsets.unsqueeze(1)  # (B, V, 3)
    return faces, verts, offsets, obs.to(device), unit, radii, torch.tensor(target).float()


def _analytic_fragments(obs: FrameObservation, faces, unit, radii, centre, offsets):
    """face_idx (B, C, H, W) and points (B, C, H, W, 3) of translated ellipsoids, by ray casting."""
    from scipy.spatial import cKDTree

    h, w = obs.shape
    xs, ys = window_coords(obs.origin.cpu(), (h, w), obs.stride)
    pix = torch.stack([xs, ys, torch.ones_like(xs)], -1).float()  # (C, H, W, 3)
    kinv = torch.linalg.inv(obs.K.cpu())
    rt = obs.R.cpu().transpose(1, 2)
    d = torch.einsum("cij,cjk,chwk->chwi", rt, kinv, pix)  # ray directions (C, H, W, 3)
    cam = -(rt @ obs.t.cpu().unsqueeze(-1)).squeeze(-1)  # (C, 3)
    o = cam.view(1, -1, 1, 1, 3) - (centre + offsets).view(-1, 1, 1, 1, 3)  # (B, C, 1, 1, 3)
    # Ellipsoid |x / radii| = 1: quadratic in the ray parameter s.
    dd = d.unsqueeze(0) / radii
    oo = o / radii
    a = (dd * dd).sum(-1)
    b = 2 * (dd * oo).sum(-1)
    c = (oo * oo).sum(-1) - 1
    disc = b * b - 4 * a * c
    hit = disc > 0
    s = (-b - disc.clamp_min(0).sqrt()) / (2 * a)
    local = oo + s.unsqueeze(-1) * dd  # on the unit sphere
    tree = cKDTree((unit[faces].mean(1) / unit[faces].mean(1).norm(dim=1, keepdim=True)).numpy())
    _, nearest = tree.query(local[hit].numpy())
    face_idx = torch.full(hit.shape, -1, dtype=torch.long)
    face_idx[hit] = torch.from_numpy(nearest).long()
    points = (local * radii + centre + offsets.view(-1, 1, 1, 1, 3)) * hit.unsqueeze(-1)
    return face_idx, points.float().contiguous()


def _timed(fns: dict, repeats: int, sync) -> dict:
    """Best of ``repeats`` runs of each function after a warm-up, the functions interleaved round
    by round: on a shared machine other jobs' load then hits all of them alike, and the minimum is
    the figure it disturbs least."""
    for fn in fns.values():
        fn()
    sync()
    best = {k: float("inf") for k in fns}
    for _ in range(repeats):
        for k, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            sync()
            best[k] = min(best[k], time.perf_counter() - t0)
    return best


def _measure(fns_raster, fns_energy, repeats: int, sync) -> dict:
    raster_s = _timed(fns_raster, repeats, sync)["raster"] if fns_raster else None
    with torch.no_grad():
        best = _timed(fns_energy, repeats, sync)
    rest_s = best["full"]
    call_s = rest_s + (raster_s or 0.0)
    return {
        "raster_ms_per_call": None if raster_s is None else 1e3 * raster_s,
        "non_raster_ms_per_call": 1e3 * rest_s,
        "model_view_ms": 1e3 * best["mv"],
        "view_view_ms": 1e3 * best["vv"],
        "energy_evals_per_s": 1.0 / call_s,  # calls of 54 particles x 2 cameras
        "poses_per_s": PARTICLES / call_s,
        "non_raster_evals_per_s": 1.0 / rest_s,
    }


def run(quick: bool = False, device: str = "cpu", out: str | Path | None = None) -> dict:
    """Measure E_opt calls (54 particles x 2 cameras) per second; optionally write JSON to ``out``.

    On the CPU the full run measures at torch's thread count and at one thread (on a shared
    machine one thread is often faster); the top-level figures are the faster run's, and
    ``by_threads`` holds both.
    """
    dev = torch.device(device)
    sync = (lambda: torch.cuda.synchronize()) if dev.type == "cuda" else (lambda: None)
    repeats = 1 if quick else 10
    faces, verts, offsets, obs, unit, radii, centre = _scene(dev)
    cfg = EnergyConfig()
    hop = make_hop_test(faces, cfg)
    raster = None
    try:
        import renderers

        raster = getattr(renderers, "rasterize", None)
        points_fn = getattr(renderers, "points_under_pixels", None)
        if not callable(raster) or not callable(points_fn):
            raster = None
    except ImportError:
        raster = None
    result: dict = {
        "particles": PARTICLES, "cameras": CAMERAS, "triangles": int(faces.shape[0]),
        "window_full_res": list(SIZE), "stride": STRIDE, "grid": list(obs.shape),
        "device": str(dev),
    }
    fv, fa = faces.to(dev), verts.to(dev)
    fns_raster = {}
    if raster is not None:
        def rast():
            fr = raster(fa, fv, obs.K, obs.R, obs.t, obs.origin, size=obs.size, stride=obs.stride)
            return fr, points_fn(fr, fa, fv)

        fns_raster = {"raster": rast}
        frags, points = rast()
        face_idx = frags.face_idx
        result["fragments"] = "renderers.rasterize"
    else:
        face_idx, points = _analytic_fragments(obs, faces, unit, radii, centre, offsets)
        face_idx, points = face_idx.to(dev), points.to(dev)
        result["fragments"] = "analytic ellipsoids (renderers.rasterize not available)"
    result["covered_fraction"] = float((face_idx >= 0).float().mean())

    def mv():
        return model_view_fast(face_idx, obs.features, obs.fg_weights, obs.psi_b, obs.valid)

    def vv():
        return view_view_energy(points, face_idx, obs.colours, obs.valid, obs.K, obs.R, obs.t, obs.origin, obs.stride, hop)

    def full():
        return energy_opt(face_idx, points, obs, cfg, hop)

    fns_energy = {"mv": mv, "vv": vv, "full": full}
    default = torch.get_num_threads()
    counts = [default] if quick or dev.type != "cpu" or default == 1 else [default, 1]
    by_threads = {}
    try:
        for n in counts:
            torch.set_num_threads(n)
            by_threads[str(n)] = _measure(fns_raster, fns_energy, repeats, sync)
    finally:
        torch.set_num_threads(default)
    best_n = min(by_threads, key=lambda k: 1.0 / by_threads[k]["energy_evals_per_s"])
    result["threads"] = int(best_n)
    result.update(by_threads[best_n])
    if len(by_threads) > 1:
        result["by_threads"] = by_threads
    if out is not None:
        p = Path(out)
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(json.dumps(result, indent=2))
    return result
