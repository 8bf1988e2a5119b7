"""Timing of the rasterizer on the sampler's workload (what ``mocap bench`` reports).

The case the issue sizes: a ~5000-triangle body, B = 54 poses (the largest stage's 2n+P),
C = 2 cameras, a 400x300 (H x W, a standing person) rectangle of a 960x540 image, stride 1
and 2. Measured: the batched call, the same work as a Python loop over poses (the ratio is the
point), the sampler's static+moving path (static body rendered once, only the moving arm per
particle, composited in the z-buffer, output buffers recycled), and soft coverage of one pose
at 100x75 px. Eagerly and, unless ``quick``, with ``torch.compile``d kernels (compile time
reported); on CUDA too when a GPU is present.

Times are wall-clock milliseconds, the minimum over repeats (the median too), and on CPU the
process CPU time of the fastest repeat (``cpu_ms``): on a shared machine that, at one torch
thread, is the honest figure. Run ``python -m renderers.benchmark [--quick] [--threads 1,2]
[--out FILE]``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import time
from pathlib import Path

import numpy as np
import torch

from renderers import kernels
from renderers.rasterize import rasterize
from renderers.soft import soft_coverage
from renderers.standin import PART_NAMES, random_poses, standin_body, standin_cameras

RECT = (400, 300)  # (H, W) full-res pixels
IMAGE = (540, 960)


def _cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def _timeit(fn, reps: int, device: torch.device) -> dict:
    """Wall-clock ms (min and median) and, on CPU, the process CPU ms of the fastest repeat:
    on a shared machine the wall clock counts other jobs' time slices, the CPU time does not
    (with one torch thread it is what the wall clock would be on an idle machine)."""
    sync = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)
    fn()
    sync()
    ts, cs = [], []
    for _ in range(reps):
        c0 = time.process_time()
        t0 = time.perf_counter()
        fn()
        sync()
        ts.append((time.perf_counter() - t0) * 1e3)
        cs.append((time.process_time() - c0) * 1e3)
    out = {"ms": round(min(ts), 3), "median_ms": round(statistics.median(ts), 3), "reps": reps}
    if device.type == "cpu":
        out["cpu_ms"] = round(min(cs), 3)
    return out


class _Workload:
    """Mesh, poses, cameras and the moving/static split of the benchmark."""

    def __init__(self, mesh, B: int, C: int, device: torch.device, seed: int = 0):
        g = torch.Generator().manual_seed(seed)
        if mesh is None:
            body = standin_body()
            self.faces = body.faces
            moving = [PART_NAMES.index(n) for n in ("upperarm_l", "forearm_l", "hand_l")]
            self.verts = random_poses(body, B, seed=seed)
            self.verts_part = random_poses(body, B, moving_parts=moving, seed=seed + 1)
            self.moving = torch.isin(body.face_part, torch.tensor(moving))
            up, centre = 2, (0.0, 0.0, 0.85)
            self.mesh = "stand-in: 16 ellipsoids, 5120 triangles"
        else:
            v, f = mesh
            v = torch.as_tensor(np.asarray(v) if not isinstance(v, torch.Tensor) else v).float()
            self.faces = torch.as_tensor(np.asarray(f) if not isinstance(f, torch.Tensor) else f).long()
            lo, hi = v.min(0).values, v.max(0).values
            up = int(torch.argmax(hi - lo))
            centre = tuple(float(x) for x in (lo + hi) / 2)
            # poses: small rigid jitter of the whole mesh; for the static+moving path the
            # faces on one side (the top 20% along a horizontal axis, an arm) rotate about
            # their centroid
            side = [a for a in range(3) if a != up][0]
            vm = v[:, side] > torch.quantile(v[:, side], 0.8)
            self.moving = vm[self.faces].all(1)
            self.verts = torch.stack([_jitter(v, None, g) for _ in range(B)])
            self.verts_part = torch.stack([_jitter(v, vm, g) for _ in range(B)])
            self.mesh = f"given: {v.shape[0]} vertices, {self.faces.shape[0]} triangles"
        K, R, t, origin = standin_cameras(C, image_size=IMAGE, rect=RECT, centre=centre, up=up)
        self.cams = (K.to(device), R.to(device), t.to(device), origin.to(device))
        self.verts = self.verts.to(device)
        self.verts_part = self.verts_part.to(device)
        self.faces = self.faces.to(device)
        self.moving = self.moving.to(device)


def _jitter(v: torch.Tensor, sel, g: torch.Generator) -> torch.Tensor:
    aa = torch.randn(3, generator=g) * 0.05
    th = aa.norm()
    k = aa / th
    Kx = torch.tensor([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    Rm = torch.eye(3) + torch.sin(th) * Kx + (1 - torch.cos(th)) * Kx @ Kx
    pts = v if sel is None else v[sel]
    c = pts.mean(0)
    moved = (pts - c) @ Rm.T + c + (torch.randn(3, generator=g) * 0.01 if sel is None else 0)
    if sel is None:
        return moved
    out = v.clone()
    out[sel] = moved
    return out


def _cases(w: _Workload, device, reps: int, quick: bool) -> dict:
    K, R, t, origin = w.cams
    B = w.verts.shape[0]
    res: dict = {}
    for stride in (1, 2):
        call = lambda s=stride: rasterize(w.verts, w.faces, K, R, t, origin, RECT, s)  # noqa: E731
        fr = call()
        res[f"batched_stride{stride}"] = _timeit(call, reps, device)
        res[f"batched_stride{stride}"]["covered_px"] = int(fr.mask.sum())
        outbuf = fr
        res[f"batched_stride{stride}_out"] = _timeit(
            lambda s=stride, o=outbuf: rasterize(w.verts, w.faces, K, R, t, origin, RECT, s, out=o),
            reps,
            device,
        )
        if stride == 2 or not quick:

            def loop(s=stride):
                for b in range(B):
                    rasterize(w.verts[b : b + 1], w.faces, K, R, t, origin, RECT, s)

            res[f"loop_stride{stride}"] = _timeit(loop, max(1, reps // 3), device)
            res[f"loop_ratio_stride{stride}"] = round(
                res[f"loop_stride{stride}"]["ms"] / res[f"batched_stride{stride}"]["ms"], 2
            )
    # the sampler's path: static part once, moving part per particle on top of it
    stride = 2
    static_call = lambda: rasterize(  # noqa: E731
        w.verts_part[:1], w.faces, K, R, t, origin, RECT, stride, face_subset=~w.moving
    )
    static = static_call()
    res["static_once_stride2"] = _timeit(static_call, reps, device)
    mv = rasterize(w.verts_part, w.faces, K, R, t, origin, RECT, stride, face_subset=w.moving, background=static)
    res["moving_on_static_stride2"] = _timeit(
        lambda: rasterize(
            w.verts_part, w.faces, K, R, t, origin, RECT, stride,
            face_subset=w.moving, background=static, out=mv,
        ),
        reps,
        device,
    )  # fmt: skip
    res["moving_faces"] = int(w.moving.sum())
    return res


def _soft_case(w: _Workload, device, reps: int) -> dict:
    K, R, t, origin = w.cams
    v = w.verts[:1].detach().clone()
    stride = 4  # 400x300 -> 100x75 px
    fwd = lambda: soft_coverage(v, w.faces, K, R, t, origin, RECT, stride, sigma=1.0)  # noqa: E731

    def fwd_bwd():
        x = v.clone().requires_grad_(True)
        soft_coverage(x, w.faces, K, R, t, origin, RECT, stride, sigma=1.0).sum().backward()

    H, W = math.ceil(RECT[0] / stride), math.ceil(RECT[1] / stride)
    return {
        "grid": [H, W],
        "sigma_px": 1.0,
        "forward": _timeit(fwd, reps, device),
        "forward_backward": _timeit(fwd_bwd, reps, device),
    }


def run(quick: bool = False, mesh=None, B: int = 54, C: int = 2, threads: int | None = None) -> dict:
    """Measure the rasterizer; returns a dict of figures (ms per call, ratios, machine).

    quick: fewer repeats, no loop at stride 1, no compiled variant (a smoke run).
    mesh: None for the stand-in body, or (verts (V, 3), faces (F, 3)) numpy/tensors.
    threads: torch intra-op threads for the run (default: leave as is).
    """
    old_threads = torch.get_num_threads()
    if threads is not None:
        torch.set_num_threads(int(threads))
    try:
        return _run(quick, mesh, B, C)
    finally:
        torch.set_num_threads(old_threads)


def _run(quick: bool, mesh, B: int, C: int) -> dict:
    reps = 3 if quick else 7
    dev = torch.device("cpu")
    w = _Workload(mesh, B, C, dev)
    out: dict = {
        "mesh": w.mesh,
        "faces": int(w.faces.shape[0]),
        "B": B,
        "C": C,
        "rect_hw": list(RECT),
        "image_hw": list(IMAGE),
        "machine": {
            "cpu": _cpu_name(),
            "cores": os.cpu_count(),
            "torch_threads": torch.get_num_threads(),
            "torch": torch.__version__,
            "load_avg_1min": round(os.getloadavg()[0], 2) if hasattr(os, "getloadavg") else None,
        },
    }
    was = kernels.compile_enabled()
    try:
        kernels.set_compile(False)
        out["cpu_eager"] = _cases(w, dev, reps, quick)
        out["soft_coverage_cpu"] = _soft_case(w, dev, reps)
        if not quick:
            kernels.set_compile(True)
            K, R, t, origin = w.cams
            t0 = time.perf_counter()
            for s in (1, 2):  # first calls compile (or load from the on-disk cache)
                rasterize(w.verts, w.faces, K, R, t, origin, RECT, s)
                rasterize(w.verts[:1], w.faces, K, R, t, origin, RECT, s)
            out["compile_s"] = round(time.perf_counter() - t0, 1)
            out["cpu_compiled"] = _cases(w, dev, reps, quick)
        if torch.cuda.is_available():
            cuda = torch.device("cuda")
            kernels.set_compile(False)
            wc = _Workload(mesh, B, C, cuda)
            out["cuda_device"] = torch.cuda.get_device_name(0)
            out["cuda_eager"] = _cases(wc, cuda, reps, quick)
            out["soft_coverage_cuda"] = _soft_case(wc, cuda, reps)
    finally:
        kernels.set_compile(was)
    if hasattr(os, "getloadavg"):
        out["machine"]["load_avg_1min_after"] = round(os.getloadavg()[0], 2)
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--B", type=int, default=54)
    ap.add_argument(
        "--threads", default=None, help="torch threads, or a comma list to run once per count"
    )
    ap.add_argument("--out", type=Path, default=None, help="write the figures as JSON here")
    a = ap.parse_args(argv)
    counts = [int(x) for x in a.threads.split(",")] if a.threads else [None]
    if len(counts) == 1:
        res = run(quick=a.quick, B=a.B, threads=counts[0])
    else:
        res = {f"threads_{n}": run(quick=a.quick, B=a.B, threads=n) for n in counts}
    text = json.dumps(res, indent=2)
    print(text)
    if a.out is not None:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(text + "\n")


if __name__ == "__main__":
    main()
