"""``calibrate_take``: moving-camera calibration of a take, end to end.

read videos (sampled frames at the working width) -> person masks -> SfM over all sampled frames
(one intrinsic model per video) -> every frame registered (tracking + PnP, else interpolated) ->
ground plane, scale, origin -> ``cameras.json`` at the videos' own size, plus a side report
``calibration_report.json`` (what was used, per-frame registration status, residuals, timings).
"""

from __future__ import annotations

import json
import shutil
import tempfile
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from mocap.cameras import Camera, CameraSet, write_cameras_json
from mocap.errors import CalibrationError, InputError

from .frames import find_videos, read_video
from .masks import feature_mask, person_masks
from .register import register_video
from .sfm import SfmOptions, run_sfm
from .world import actor_heights, build_world, centres, ground_plane, parse_scale_distance

__all__ = ["CalibrateOptions", "calibrate_take", "REPORT_NAME"]

REPORT_NAME = "calibration_report.json"
#: COLMAP camera models that map onto the contract's K + [k1, k2, p1, p2, k3]
SUPPORTED_MODELS = ("SIMPLE_PINHOLE", "PINHOLE", "SIMPLE_RADIAL", "RADIAL", "OPENCV")


@dataclass
class CalibrateOptions:
    """Options of :func:`calibrate_take` (the command's flags)."""

    every: int | None = None  # sample every k-th frame; None: spread max_frames over the video
    max_frames: int = 15  # sampled frames per video when every is None
    width: int = 480  # working width in pixels (no upscaling)
    mask: str = "auto"  # auto, segmenter, motion, none
    mask_dilate: float = 0.02  # fraction of the image height
    actor_height: float | None = None  # metres; the default scale when no scale_distance
    scale_distance: str | None = None  # 'NAME:FRAME,NAME:FRAME=METRES'
    cameras: list[str] | None = None  # subset of videos
    work: str | None = None  # keep COLMAP's database/images/model here
    sfm: SfmOptions = field(default_factory=SfmOptions)
    progress: bool = True

    DEFAULT_ACTOR_HEIGHT = 1.70


def _segmenter_used(mask: str) -> bool:
    from .masks import mediapipe_available

    return mask == "auto" and mediapipe_available()


def calibrate_take(take: str | Path, out: str | Path | None = None, options: CalibrateOptions | None = None
                   ) -> tuple[CameraSet, dict]:
    """Calibrate the moving cameras of ``take`` and write ``out`` (default ``TAKE/cameras.json``).

    -> (the CameraSet written, the report dict, also written next to ``out``).
    """
    opts = options or CalibrateOptions()
    take = Path(take)
    out = Path(out) if out is not None else take / "cameras.json"
    if opts.every is not None and opts.every < 1:
        raise InputError(f"--every must be >= 1, got {opts.every}")
    if opts.max_frames < 2:
        raise InputError(f"--max-frames must be >= 2, got {opts.max_frames}")
    if opts.width < 64:
        raise InputError(f"--width must be >= 64 pixels, got {opts.width}")
    if opts.actor_height is not None and not 0.5 <= opts.actor_height <= 2.6:
        raise InputError(f"--actor-height must be in metres (0.5 to 2.6), got {opts.actor_height}")
    if opts.sfm.camera_model not in SUPPORTED_MODELS:
        raise InputError(f"--camera-model must be one of {', '.join(SUPPORTED_MODELS)}, got {opts.sfm.camera_model!r}")
    scale_spec = parse_scale_distance(opts.scale_distance) if opts.scale_distance else None
    videos_paths = find_videos(take)
    if opts.cameras:
        missing = [c for c in opts.cameras if c not in videos_paths]
        if missing:
            raise InputError(f"camera '{missing[0]}' not in take (cameras: {', '.join(videos_paths)})")
        videos_paths = {c: videos_paths[c] for c in opts.cameras}
    if scale_spec is not None:
        for name, _ in scale_spec[:2]:
            if name not in videos_paths:
                raise InputError(f"--scale-distance: no camera '{name}' (cameras: {', '.join(videos_paths)})")

    if scale_spec is None and (opts.mask == "none" or (opts.mask in ("auto", "motion") and not _segmenter_used(opts.mask))):
        raise InputError("the metric scale needs the actor's head and feet from the segmenter (--mask segmenter, "
                         "mediapipe) or a known distance: give --scale-distance NAME:FRAME,NAME:FRAME=METRES")
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    videos = [read_video(n, p, opts.width, opts.every, opts.max_frames, progress=opts.progress)
              for n, p in videos_paths.items()]
    for v in videos:
        if scale_spec is not None:
            for name, frame in scale_spec[:2]:
                if name == v.name and not 0 <= frame < v.num_frames:
                    raise InputError(f"--scale-distance: camera '{name}' has no video frame {frame} (0..{v.num_frames - 1})")
    timings["read"] = time.perf_counter() - t0

    t = time.perf_counter()
    mask_method, observations = person_masks(videos, opts.mask, progress=opts.progress)
    masks = {k: feature_mask(o, o.mask.shape, opts.mask_dilate) for k, o in observations.items()}
    timings["masks"] = time.perf_counter() - t

    t = time.perf_counter()
    tmp = None
    if opts.work:
        work = Path(opts.work)
        work.mkdir(parents=True, exist_ok=True)
    else:
        tmp = tempfile.mkdtemp(prefix="mocap-calibrate-")
        work = Path(tmp)
    try:
        stages = iter(["features", "matching", "mapping", "bundle adjustment"])
        from tqdm import tqdm

        with tqdm(total=4 if opts.sfm.refine_principal_point else 3, desc="structure from motion",
                  disable=not opts.progress, leave=False) as bar:
            def say(stage: str) -> None:
                bar.set_postfix_str(stage)
                if stage != "features":
                    bar.update(1)

            sfm = run_sfm(videos, masks, work, opts.sfm, progress=say)
            bar.update(1)
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    timings["sfm"] = time.perf_counter() - t

    t = time.perf_counter()
    registered = {}
    for v in videos:
        registered[v.name] = register_video(v, sfm, progress=opts.progress)
    timings["register"] = time.perf_counter() - t

    # ---- world frame ------------------------------------------------------------------------
    ids, xyz = sfm.point_array()
    good = np.array([sfm.errors[int(i)] < 2.0 for i in ids], dtype=bool) if len(ids) else np.zeros(0, bool)
    pts = xyz[good]
    R_all = np.concatenate([registered[v.name][0] for v in videos])
    t_all = np.concatenate([registered[v.name][1] for v in videos])
    C_all = centres(R_all, t_all)
    up_prior = -R_all[:, 1, :].mean(0)
    up_prior /= np.linalg.norm(up_prior)
    if len(pts) < 10:
        raise CalibrationError(f"only {len(pts)} well-reconstructed points; too few for the ground plane")
    spread = np.median(np.linalg.norm(pts[:, None, :] - C_all[None, :: max(1, len(C_all) // 20), :], axis=-1))
    nrm, d0, inl = ground_plane(pts, up_prior, C_all, threshold=0.01 * spread, seed=opts.sfm.seed)
    heights, feet = actor_heights(observations, sfm.K, sfm.dist, sfm.poses, nrm, d0)
    scale_pair = None
    if scale_spec is not None:
        (na, fa), (nb, fb), metres = scale_spec
        ca = centres(registered[na][0][fa], registered[na][1][fa])
        cb = centres(registered[nb][0][fb], registered[nb][1][fb])
        scale_pair = (ca, cb, metres)
    actor_height = opts.actor_height if opts.actor_height is not None else CalibrateOptions.DEFAULT_ACTOR_HEIGHT
    sim = build_world(pts, R_all, t_all, heights=heights, feet=feet, actor_height=actor_height,
                      scale_pair=scale_pair, plane=(nrm, d0))
    if scale_spec is None and opts.actor_height is None:
        sim.notes["actor_height_assumed"] = True

    # ---- cameras at the videos' own size ----------------------------------------------------
    cams = []
    per_camera = {}
    for v in videos:
        R, tt, status, inliers = registered[v.name]
        Rw, tw = sim.apply_poses(R, tt)
        work_cam = Camera(name=v.name, width=v.work_size[0], height=v.work_size[1], fps=v.fps,
                          K=sfm.K[v.name], dist=sfm.dist[v.name], R=Rw, t=tw)
        cam = work_cam.resized(v.width, v.height) if v.scale != 1.0 else work_cam
        cams.append(cam)
        counts = {s: status.count(s) for s in ("sfm", "pnp", "interpolated")}
        per_camera[v.name] = {
            "video_frames": v.num_frames,
            "sampled_frames": v.sampled,
            "flash_frames": v.flash,
            "registration": counts,
            "frame_status": status,
            "pnp_inliers": inliers,
            "colmap_model": sfm.model[v.name],
            "mean_height_above_ground_m": float(np.mean(centres(Rw, tw)[:, 2])),
        }
    rig = CameraSet(cams, up=(0.0, 0.0, 1.0))
    write_cameras_json(out, rig)
    timings["total"] = time.perf_counter() - t0

    report = {
        "method": f"structure from motion (pycolmap {opts.sfm.mapper} mapping) over sampled frames of all videos; "
                  "other frames registered by Lucas-Kanade tracking + PnP, else interpolated",
        "frame_status": "per camera, one of sfm (a sampled frame registered by SfM), pnp (tracked and solved), "
                        "interpolated (slerp/linear between neighbours)",
        "options": {k: v for k, v in asdict(opts).items() if k not in ("progress",)},
        "mask_method": mask_method,
        "images": sfm.num_images,
        "registered_sampled": int(sum(len(p) for p in sfm.poses.values())),
        "points3D": len(sfm.points),
        "reprojection_error_px": sfm.reprojection_error,
        "ground_inliers": int(inl.sum()),
        "world": {**sim.notes, "scale_m_per_unit": sim.s,
                  "axes": "z up from the ground plane (ground at z = 0), +y the cameras' mean horizontal "
                          "viewing direction, origin on the ground under the actor"},
        "actor_height_measured_units": [float(h) for h in heights],
        "cameras": per_camera,
        "seconds": timings,
    }
    (out.parent / REPORT_NAME).write_text(json.dumps(report, indent=1) + "\n", encoding="utf-8")
    return rig, report
