"""Measuring ``mocap calibrate`` against the true cameras of synthetic takes.

``compare_calibrations(est, truth)`` aligns the estimated camera centres of every video frame to
the true ones with a similarity (Umeyama) and reports, per frame and overall:

* ``rotation_deg``: the angle between the true rotation and the estimated one carried into the true
  world by the alignment's rotation;
* ``position_cm`` and ``position_pct``: the distance of the aligned centres from the true ones, in
  cm and in % of the camera-to-actor distance (true pelvis, ``gt/motion.npz``, or the take's
  nominal distance);
* ``relative_rotation_deg``: alignment-free, the error of the rotation between every pair of frames;
* ``world``: how the written world matches the truth -- the angle between the estimated and the
  true up direction seen from each camera (``up_error_deg``, alignment-free: ``R_est z`` against
  ``R_true z``) and the metric scale error (``scale_error_pct``, the alignment's scale minus one);
* ``intrinsics``: focal length error (%) and principal point error (px) per camera.

Camera centres of handheld operators at about the same height lie near a plane, so the
centres-only alignment is weak about the in-plane axes; the rotation error then includes that
tilt. ``benchmark`` also reports the rotation error after the best rotation-only alignment of the
orientations (``rotation_deg_orient_aligned``), which separates the two.

``benchmark(takes, ...)`` copies each take without its ``cameras.json``, calibrates it, compares,
and writes ``benchmarks/results/calibrate.json``; ``run(quick=...)`` generates small takes with
``mocap synth`` first (the ``mocap bench`` convention).
"""

from __future__ import annotations

import json
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from mocap.cameras import CameraSet, read_cameras_json

__all__ = ["umeyama", "compare_calibrations", "benchmark", "run"]


def umeyama(src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
    """Similarity dst ~ s Q src + o from corresponding points src, dst (N, 3) -> Q (3, 3), s, o (3,)."""
    ms, md = src.mean(0), dst.mean(0)
    A, B = src - ms, dst - md
    H = B.T @ A / len(src)
    U, S, Vt = np.linalg.svd(H)
    D = np.eye(3)
    D[2, 2] = np.sign(np.linalg.det(U @ Vt)) or 1.0
    Q = U @ D @ Vt
    s = float(np.trace(np.diag(S) @ D) / (A ** 2).sum(1).mean())
    return Q, s, md - s * Q @ ms


def _angle(Ra: np.ndarray, Rb: np.ndarray) -> np.ndarray:
    """Angles (...,) in degrees between rotations Ra, Rb (..., 3, 3)."""
    c = (np.einsum("...ij,...ij->...", Ra, Rb) - 1) / 2
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


def _stats(x: np.ndarray) -> dict:
    return {"mean": float(np.mean(x)), "median": float(np.median(x)), "max": float(np.max(x))}


def compare_calibrations(est: CameraSet, truth: CameraSet, actor_distance: float) -> dict:
    """Errors of ``est`` against ``truth`` over every frame both calibrate (see the module docstring)."""
    Re, Ce, Rt, Ct, who = [], [], [], [], []
    intr = {}
    for cam in est:
        if cam.name not in truth:
            continue
        tc = truth[cam.name]
        n = min(cam.num_frames or 1, tc.num_frames or 1)
        f = np.arange(n)
        R1, t1 = (x.numpy() for x in cam.pose_at(f))
        R2, t2 = (x.numpy() for x in tc.pose_at(f))
        Re.append(R1)
        Rt.append(R2)
        Ce.append(-np.einsum("fji,fj->fi", R1, t1))
        Ct.append(-np.einsum("fji,fj->fi", R2, t2))
        who += [cam.name] * n
        Ke, Kt = cam.K.numpy(), tc.K.numpy()
        intr[cam.name] = {"focal_error_pct": float(100 * (Ke[0, 0] / Kt[0, 0] - 1)),
                          "principal_point_error_px": float(np.linalg.norm(Ke[:2, 2] - Kt[:2, 2])),
                          "k1_est": float(cam.dist[0]), "k1_true": float(tc.dist[0])}
    Re, Rt, Ce, Ct = (np.concatenate(x) for x in (Re, Rt, Ce, Ct))
    Q, s, o = umeyama(Ce, Ct)
    aligned = s * Ce @ Q.T + o
    pos = np.linalg.norm(aligned - Ct, axis=1)
    rot = _angle(Re @ Q.T, Rt)
    # best rotation-only alignment of the orientations: Q' = proj_SO3(sum_i Rt_i^T Re_i)
    U, _, Vt = np.linalg.svd(np.einsum("fji,fjk->ik", Rt, Re))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt)) or 1.0])
    Qo = U @ D @ Vt
    rot_o = _angle(Re @ Qo.T, Rt)
    rng = np.random.default_rng(0)
    i, j = rng.integers(0, len(Re), (2, min(20000, len(Re) ** 2)))
    rel = _angle(Re[i] @ np.swapaxes(Re[j], -1, -2), Rt[i] @ np.swapaxes(Rt[j], -1, -2))
    # up seen from each camera (alignment-free): R_est up_est against R_true up_true
    ue = Re @ np.asarray(est.up)
    ut = Rt @ np.asarray(truth.up)
    up_err = np.degrees(np.arccos(np.clip(np.einsum("fi,fi->f", ue, ut), -1, 1)))
    per_camera = {}
    for name in dict.fromkeys(who):
        m = np.array([w == name for w in who])
        per_camera[name] = {"rotation_deg": _stats(rot[m]), "position_cm": _stats(100 * pos[m]),
                            "frames": int(m.sum()), **intr[name]}
    return {
        "frames": int(len(Re)),
        "actor_distance_m": float(actor_distance),
        "rotation_deg": _stats(rot),
        "rotation_deg_orient_aligned": _stats(rot_o),
        "relative_rotation_deg": _stats(rel),
        "position_cm": _stats(100 * pos),
        "position_pct": _stats(100 * pos / actor_distance),
        "world": {"up_error_deg": _stats(up_err), "scale_error_pct": float(100 * (s - 1))},
        "cameras": per_camera,
    }


def _actor_distance(take: Path, truth: CameraSet) -> float:
    """Mean distance from the true camera centres to the true pelvis (gt/motion.npz), else synth.json's."""
    mot = take / "gt" / "motion.npz"
    sync = {}
    if (take / "sync.json").is_file():
        sync = json.loads((take / "sync.json").read_text()).get("offsets", {})
    if mot.is_file():
        data = np.load(mot, allow_pickle=False)
        if "joints" in data and "joint_names" in data:
            names = [str(n) for n in data["joint_names"]]
            jp = data["joints"][:, 0] if "pelvis" not in [n.lower() for n in names] else \
                data["joints"][:, [n.lower() for n in names].index("pelvis")]
            d = []
            for cam in truth:
                off = int(sync.get(cam.name, 0))
                frames = np.arange(len(jp)) + off
                frames = frames[frames < (cam.num_frames or 1)]
                c = cam.center_at(frames).numpy()
                d.append(np.linalg.norm(c - jp[: len(frames)], axis=1))
            return float(np.mean(np.concatenate(d)))
    meta = take / "synth.json"
    if meta.is_file():
        return float(json.loads(meta.read_text()).get("distance_m", 3.5))
    return 3.5


def _true_height(take: Path) -> float | None:
    """The actor's height (m) in a synthetic take: median over frames of the mesh's vertical extent."""
    mot = take / "gt" / "motion.npz"
    if not mot.is_file():
        return None
    data = np.load(mot, allow_pickle=False)
    if "vertices" not in data:
        return None
    v = data["vertices"].astype(np.float32)
    return float(np.median(v[..., 2].max(1) - v[..., 2].min(1)))


def _synth_config(take: Path) -> dict | None:
    """The ``mocap synth`` settings of a synthetic take (its synth.json), for the record."""
    meta = take / "synth.json"
    if not meta.is_file():
        return None
    cfg = json.loads(meta.read_text()).get("config", {})
    keys = ("motion", "cameras", "frames", "seed", "width", "height", "fps", "separation", "distance", "light", "shadows")
    return {k: cfg[k] for k in keys if k in cfg}


def benchmark(takes: list[str | Path], out: str | Path | None = "benchmarks/results/calibrate.json",
              work: str | Path | None = None, progress: bool = True, **calibrate_options) -> dict:
    """Calibrate copies of synthetic ``takes`` (their cameras.json is the truth) and measure.

    The actor height given to the calibration is the true mesh's median standing extent, so the
    scale error measures the height measurement. -> {"takes": {name: figures}, ...}; written to
    ``out`` (JSON) unless out is None.
    """
    from .pipeline import CalibrateOptions, calibrate_take

    results = {}
    base = Path(work) if work else Path(tempfile.mkdtemp(prefix="mocap-calbench-"))
    try:
        for take in map(Path, takes):
            truth = read_cameras_json(take / "cameras.json")
            copy = base / take.name
            shutil.rmtree(copy, ignore_errors=True)
            copy.mkdir(parents=True)
            shutil.copytree(take / "videos", copy / "videos")
            height = _true_height(take)
            opts = CalibrateOptions(progress=progress, actor_height=height, **calibrate_options)
            t = time.perf_counter()
            est, report = calibrate_take(copy, options=opts)
            seconds = time.perf_counter() - t
            fig = compare_calibrations(est, truth, _actor_distance(take, truth))
            fig.update(seconds=seconds, actor_height_m=height, mask_method=report["mask_method"],
                       sampled_frames=report["images"], registered_sampled=report["registered_sampled"],
                       registration={n: c["registration"] for n, c in report["cameras"].items()},
                       reprojection_error_px=report["reprojection_error_px"],
                       video_size=[truth[0].width, truth[0].height], synth=_synth_config(take))
            results[take.name] = fig
    finally:
        if not work:
            shutil.rmtree(base, ignore_errors=True)
    doc = {"benchmark": "calibrate", "machine": platform.processor() or platform.machine(),
           "options": {k: v for k, v in calibrate_options.items()}, "takes": results}
    if out is not None:
        out = Path(out)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(doc, indent=1, default=str) + "\n", encoding="utf-8")
    return doc


#: the takes ``run`` generates: (name, mocap synth arguments)
SYNTH_TAKES = [
    ("walk2_s3", ["--motion", "builtin", "--cameras", "2", "--frames", "40", "--seed", "3", "--width", "480", "--height", "270"]),
    ("walk3_s5", ["--motion", "builtin", "--cameras", "3", "--frames", "60", "--seed", "5", "--width", "480", "--height", "270",
                  "--separation", "20"]),
]


def run(quick: bool = False, device: str = "cpu", out: str | Path | None = None, takes_dir: str | Path | None = None) -> dict:
    """Generate the synthetic takes (``mocap synth``, skipped when present in ``takes_dir``) and benchmark."""
    base = Path(takes_dir) if takes_dir else Path(tempfile.gettempdir()) / "mocap-calbench-takes"
    chosen = SYNTH_TAKES[:1] if quick else SYNTH_TAKES
    paths = []
    for name, args in chosen:
        p = base / name
        if not (p / "cameras.json").is_file():
            subprocess.run([sys.executable, "-m", "mocap", "synth", *args, "--out", str(p), "--quiet", "--force"], check=True)
        paths.append(p)
    return benchmark(paths, out=out)
